"""HDF5 recordings: complete and bit-identical at --pace fast, losses marked, a killed run keeps its ticks."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np

from hil.config import RigConfig, overlay
from rt.session import run
from rt.recorder import Recorder
from rt.rings import Ring, push_row


def record(path, seed):
    assert run(overlay(RigConfig(), pace="fast", duration_s=1.5, seed=seed), record=path).exit_status == 0
    with h5py.File(path, "r") as f:
        return f["ticks"][:], f.attrs["rows_lost"], dict(f["ticks"].attrs)


def test_fast_recordings_are_complete_and_bit_identical_for_one_seed(tmp_path):
    first, lost, attrs = record(tmp_path / "a.h5", 7)
    second, _, _ = record(tmp_path / "b.h5", 7)
    other, _, _ = record(tmp_path / "c.h5", 8)
    assert lost == 0 and first.shape[0] >= 15000
    np.testing.assert_array_equal(first, second)
    assert not np.array_equal(first[:, 4:8], other[:, 4:8])  # every virtual sensor sees other noise
    assert list(attrs["columns"])[:2] == ["time_s", "speed_rpm"] and list(attrs["units"])[:2] == ["s", "rpm"]
    np.testing.assert_allclose(np.diff(first[:, 0]), 1e-4, rtol=1e-6)


def test_a_lapped_recorder_marks_the_gap_and_keeps_the_time_axis(tmp_path):
    ring = Ring(100, 21)
    recorder = Recorder(tmp_path / "gap.h5", ring, RigConfig(), 10_000.0)
    row = np.zeros(21)
    for tick in range(350):  # nobody reads while 350 rows go into a 100-row ring
        row[0] = tick * 1e-4
        push_row(ring.data, ring.counter, row)
    recorder._append()
    written, lost = recorder.stop()
    # a lapped reader also gives up the oldest surviving row (its slot may be mid-overwrite)
    assert (written, lost) == (99, 251)
    with h5py.File(tmp_path / "gap.h5", "r") as f:
        assert f["gaps"][:].tolist() == [[0, 251]]
        np.testing.assert_allclose(f["ticks"][:, 0], np.arange(251, 350) * 1e-4)
        assert f.attrs["rows_lost"] == 251


def test_a_killed_run_keeps_all_but_the_last_second(tmp_path):
    path = tmp_path / "killed.h5"
    process = subprocess.Popen([sys.executable, "-m", "rt.cli", "--driver", "sim", "--duration", "60", "--quiet",
                                "--record", str(path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        ticks = 0
        while time.monotonic() < deadline and ticks < 20000:
            time.sleep(0.5)
            if path.exists():
                try:
                    with h5py.File(path, "r", swmr=True) as f:
                        ticks = f["ticks"].shape[0]
                except (OSError, KeyError):
                    ticks = 0
        assert ticks >= 20000, "the recording did not grow"
    finally:
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
    with h5py.File(path, "r", swmr=True) as f:
        kept = f["ticks"][:]
    assert kept.shape[0] >= ticks
    np.testing.assert_allclose(np.diff(kept[:, 0]), 1e-4, rtol=1e-6)
