"""A DAQ written in C against drivers/rotorsense_shm.h (tests/drivers/c/shm_writer.c), compiled here and run in
its own process, read by the shm driver sample by sample: every value as the C side wrote it, in order, and
every command back as the rig PC wrote it."""

import json
import shutil
import subprocess
import uuid
from pathlib import Path

import numpy as np
import pytest

from drivers import DriverIOError, driver_class
from drivers.shm_layout import contract_hash
from hil.config import RigConfig
from hil.rig import model_rotor, rig_layout

HERE = Path(__file__).resolve().parent
RATE_HZ = 1000.0  # Python reads each sample here (driver.read): 1 kHz leaves it time on a shared 2-core host
SAMPLES = 1500

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler (gcc) to build the C DAQ")


@pytest.fixture(scope="module")
def writer(tmp_path_factory):
    binary = tmp_path_factory.mktemp("c") / "shm_writer"
    subprocess.run(["gcc", "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(HERE.parents[1] / "drivers"),
                    "-o", str(binary), str(HERE / "c" / "shm_writer.c")], check=True)
    return binary


def test_samples_from_a_c_daq_arrive_whole_and_in_order_and_commands_go_back(writer):
    layout = rig_layout(model_rotor(RigConfig()))
    path = Path("/dev/shm") / f"rotorsense-c-{uuid.uuid4().hex[:12]}"
    channels = len(layout.link_channels)
    daq = subprocess.Popen([str(writer), str(path), contract_hash(layout, RATE_HZ).hex(), str(RATE_HZ), str(channels),
                            str(layout.n_actuators), "200", str(SAMPLES)], stdout=subprocess.PIPE, text=True)
    taken = []
    try:
        with driver_class("shm")(RATE_HZ, layout, path=path, watchdog_s=1.0, give_up_s=10.0) as driver:
            while True:
                try:
                    frame = driver.read()
                except DriverIOError as error:
                    assert "ended its stream" in str(error)
                    break
                index = int(round(frame[layout.link_frame.time] * RATE_HZ))
                # value j of sample i is i + j / 1000 (the time column is the index over the rate, as documented)
                expected = index + np.arange(channels) / 1000.0
                expected[layout.link_frame.time] = index / RATE_HZ
                assert np.array_equal(frame, expected), index
                taken.append(index)
                driver.write(index + np.arange(layout.n_actuators) / 100.0)
            counts = driver.counts()
        out, _ = daq.communicate(timeout=30)
    finally:
        if daq.poll() is None:
            daq.kill()
        if path.exists():
            path.unlink()
    assert daq.returncode == 0
    report = json.loads(out)
    assert taken == list(range(taken[0], SAMPLES))  # joined at the newest, then every sample in order
    assert counts["samples_lost"] == 0 and counts["torn"] == 0 and counts["overwritten"] == 0
    assert report == {"written": SAMPLES, "commands": len(taken), "wrong": 0, "torn": 0}
