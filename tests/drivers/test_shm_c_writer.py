"""A DAQ written in C against drivers/rotorsense_shm.h (tests/drivers/c/shm_writer.c), compiled here and run in
its own process, read by the shm driver sample by sample: every value as the C side wrote it, in order, and
every command back as the rig PC wrote it; and rt-loop on a C DAQ streaming a steady rig whose one current
sample is 10x and 1e6x the converter's range (shared memory carries any float64): a fault in that tick, the
commands at the offset from it on."""

import json
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from drivers import DriverIOError, driver_class
from drivers.shm_layout import contract_hash
from hil.config import RigConfig
from hil.plausibility import channel_range
from hil.rig import model_rotor, rig_layout

HERE = Path(__file__).resolve().parent
RATE_HZ = 1000.0  # Python reads each sample here (driver.read): 1 kHz leaves it time on a shared 2-core host
SAMPLES = 1500

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler (gcc) to build the C DAQ")


@pytest.fixture(scope="module")
def writer(tmp_path_factory):
    binary = tmp_path_factory.mktemp("c") / "shm_writer"
    subprocess.run(["gcc", "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(HERE.parents[1] / "drivers"),
                    "-o", str(binary), str(HERE / "c" / "shm_writer.c"), "-lm"], check=True)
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


@pytest.mark.parametrize("times_range", [10.0, 1.0e6])
def test_rt_loop_on_a_c_daq_faults_in_the_tick_of_one_current_sample_beyond_its_range(writer, tmp_path, times_range):
    rate_hz, offset_v = 10_000.0, 500.0
    config = RigConfig()
    layout = rig_layout(model_rotor(config))
    channels = layout.link_channels
    frame = np.zeros(len(channels))
    frame[layout.link_frame.speed] = 8000.0
    frame[layout.link_frame.voltage:layout.link_frame.voltage + layout.n_actuators] = offset_v
    frame[layout.link_frame.true:layout.link_frame.true + layout.n_actuators] = np.nan  # not measured
    column = channels.index("current_2H_a")
    spike = times_range * channel_range(layout.spec, "current_2H_a")[1]
    path = Path("/dev/shm") / f"rotorsense-c-{uuid.uuid4().hex[:12]}"
    daq = subprocess.Popen([str(writer), str(path), contract_hash(layout, rate_hz).hex(), str(rate_hz),
                            str(len(channels)), str(layout.n_actuators), "2000", str(int(600 * rate_hz)),
                            ",".join(repr(float(v)) for v in frame), str(layout.link_frame.time),
                            str(layout.link_frame.angle), str(layout.link_frame.speed), "5000", str(column),
                            repr(spike)], stdout=subprocess.PIPE, text=True)
    summary_path = tmp_path / "summary.json"
    try:
        # the link watchdog raised to 1 s: the C DAQ's clock runs unprivileged on this shared host, and the
        # fault asked for is the spike's
        loop = subprocess.run([sys.executable, "-m", "rt.cli", "--driver", "shm", "--shm-path", str(path), "--rate",
                               str(rate_hz), "--controller", "fxlms", "--fxlms-on", "0.1", "--duration", "1.5",
                               "--watchdog-ms", "1000", "--quiet", "--summary-json", str(summary_path)],
                              capture_output=True, text=True, timeout=600, cwd=tmp_path)
        out, _ = daq.communicate(timeout=60)  # it ends once the rig PC has left
    finally:
        if daq.poll() is None:
            daq.kill()
        if path.exists():
            path.unlink()
    assert loop.returncode == 1, loop.stdout + loop.stderr  # the latched fault
    report = json.loads(out)
    summary = json.loads(summary_path.read_text())
    (fault,) = summary["faults"]
    assert report["spiked_at"] >= 0 and summary["link"]["samples_lost"] == 0
    assert fault["tick"] == report["spiked_at"] - summary["link"]["first_sample"]  # in the tick it arrived
    low, high = channel_range(layout.spec, "current_2H_a")[:2]
    assert fault["reason"] == (f"input sample outside its plausible range: current_2H_a = {spike:g} A, plausible "
                               f"{low:g}..{high:g} A ([adc] coding)")
    assert summary["samples_refused"] == 1
    # every command answering the spiked sample or one of the 5000 after it (0.5 s, before the stop ramp takes
    # the stacks from the offset down to 0 V): at the offset, the latched fault's target, from that very tick
    assert report["after_low"] == offset_v and report["after_high"] == offset_v, report
