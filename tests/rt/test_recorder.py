"""HDF5 recordings: complete and bit-identical at --pace fast, losses marked, a killed run keeps all but its last
second in a file plain h5py opens, SIGTERM ends a run as Ctrl-C does, bad output paths refused before any work."""

import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from hil.config import RigConfig, overlay
from hil.recording_file import open_recording
from hil.rig import load_rotor, rig_layout
from rt.cli import main
from rt.session import run
from rt.recorder import Recorder
from rt.rings import Ring, push_row


def decoded(ticks):
    """A compact recording's values as any HDF5 tool gets them: offset + scale * count, from /ticks' attrs."""
    counts = ticks[:]
    assert counts.dtype == np.int32 and ticks.attrs["coding"] == "int32 counts"
    return ticks.attrs["offset"] + ticks.attrs["scale"] * counts


def record(path, seed):
    assert run(overlay(RigConfig(), pace="fast", duration_s=1.5, seed=seed), record=path).exit_status == 0
    with h5py.File(path, "r") as f:
        return decoded(f["ticks"]), f.attrs["rows_lost"], dict(f["ticks"].attrs)


def test_fast_recordings_are_complete_and_bit_identical_for_one_seed(tmp_path):
    first, lost, attrs = record(tmp_path / "a.h5", 7)
    second, _, _ = record(tmp_path / "b.h5", 7)
    other, _, _ = record(tmp_path / "c.h5", 8)
    assert lost == 0 and first.shape[0] >= 15000
    np.testing.assert_array_equal(first, second)
    assert not np.array_equal(first[:, 4:8], other[:, 4:8])  # every virtual sensor sees other noise
    assert list(attrs["columns"])[:2] == ["time_s", "speed_rpm"] and list(attrs["units"])[:2] == ["s", "rpm"]
    np.testing.assert_allclose(np.diff(first[:, 0]), 1e-4, rtol=1e-6)


def column_bytes(path, width):
    """(width,) compressed bytes of each column over a recording's parts (each chunk holds one column)."""
    sizes = np.zeros(width)
    for part in sorted((path.parent / f"{path.name}.parts").glob("part-*.h5")):
        with h5py.File(part, "r") as f:
            ticks = f["ticks"]
            for i in range(ticks.id.get_num_chunks()):
                info = ticks.id.get_chunk_info(i)
                sizes[info.chunk_offset[1]] += info.size
    return sizes


def sensor_entropy_bytes_per_s(layout, rate_hz=10_000.0):
    """The least any lossless coder needs for the spec sensors' white noise at their stated noise and the [adc]
    resolution they are stored at: a Gaussian of s counts rounded to counts carries log2(s sqrt(2 pi e)) bits."""
    from hil.layout import SENSOR_RESOLUTIONS

    bits = sum(np.log2(s.noise_rms / SENSOR_RESOLUTIONS[s.kind](layout.spec.adc) * np.sqrt(2 * np.pi * np.e))
               for s in layout.sensors)
    return bits / 8.0 * rate_hz


def test_a_compact_recording_holds_the_full_one_to_half_a_resolution_in_at_most_0_24_mb_per_second(tmp_path):
    """The issue's budget for the stacks' 30 columns, on the IMS rig with both controllers acting (their
    commands are the least compressible); the 12 spec sensors' columns the ring carries since are white noise
    above a slow signal, so they are held to 2.5 x the entropy of that noise, 74 kB/s here (measured 2.0 x:
    deflate does not predict the slow signal under the noise); the two runs are the same to the bit (one seed, --pace fast)."""
    config = overlay(RigConfig(), pace="fast", duration_s=8.0, seed=3, controller="ppf+fxlms", fxlms_on_s=0.2)
    compact = run(config, record=tmp_path / "compact.h5").summary["recording"]
    full = run(config, record=tmp_path / "full.h5", record_precision="full").summary["recording"]
    assert (compact["precision"], full["precision"]) == ("compact", "full")
    layout = rig_layout(load_rotor("ims_testbench"))
    sensors = column_bytes(tmp_path / "compact.h5", layout.ring.width)[layout.ring.sensors:].sum()
    entropy = sensor_entropy_bytes_per_s(layout)
    assert entropy == pytest.approx(74e3, rel=0.01)
    assert (compact["bytes"] - sensors) / 8.0 <= 0.24e6 < full["bytes"] / 8.0
    assert entropy <= sensors / 8.0 <= 2.5 * entropy
    on_disk = sum(p.stat().st_size for p in (tmp_path / "compact.h5.parts").iterdir()) + \
        (tmp_path / "compact.h5").stat().st_size
    assert on_disk == compact["bytes"] and compact["values_saturated"] == 0
    small, whole = open_recording(tmp_path / "compact.h5"), open_recording(tmp_path / "full.h5")
    assert whole.coding == "float64" and small.coding == "int32 counts"
    error = np.abs(small.ticks() - whole.ticks())
    assert np.all(error <= small.scales / 2 * (1 + 1e-9))
    commands = whole.ticks(["command_2H_v"])[:, 0]
    assert np.ptp(commands) > 1.0  # the controllers acted
    from hil.rig import chain_taps

    np.testing.assert_array_equal(small.selfsense_taps, chain_taps(config))  # rt-diag need not design them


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


def start_recording_run(path, *extra):
    """An rt-loop recording in real time, in another process, once its recording holds 2 s (about a second
    more, at random, before it returns): (process, rows seen)."""
    process = subprocess.Popen([sys.executable, "-m", "rt.cli", "--driver", "sim", "--duration", "60", "--quiet",
                                "--record", str(path), *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    deadline = time.monotonic() + 150
    seen = 0
    while time.monotonic() < deadline and seen < 20000 and process.poll() is None:
        time.sleep(0.5)
        if path.exists():
            with h5py.File(path, "r") as f:  # plain h5py, while the writer runs
                seen = f["ticks"].shape[0]
    if seen < 20000:
        process.kill()
        raise AssertionError(f"the recording did not grow: {process.communicate()[1][-2000:]}")
    time.sleep(np.random.default_rng().uniform(0.0, 1.0))  # a random moment
    with h5py.File(path, "r") as f:
        seen = f["ticks"].shape[0]
    return process, seen


def test_a_killed_run_keeps_all_but_the_last_second_in_a_file_every_reader_opens(tmp_path):
    path = tmp_path / "killed.h5"
    process, seen = start_recording_run(path)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    with h5py.File(path, "r") as f:  # no h5clear, no swmr flag
        kept = decoded(f["ticks"])
        assert not f.attrs["complete"]
    # the loop ran about 1 s (one flush interval) past the last flush a reader can see; at most that is lost
    assert seen <= kept.shape[0] <= seen + 10_000 + 2_000
    np.testing.assert_allclose(np.diff(kept[:, 0]), 1e-4, rtol=1e-6)
    recording = open_recording(path)
    assert "did not end cleanly" in recording.describe_end()
    np.testing.assert_array_equal(recording.ticks(), kept)
    assert main(["--driver", "replay", "--recording", str(path), "--replay-pace", "fast", "--quiet",
                 "--duration", "0.5"]) == 0  # the replay driver reads it


def test_sigterm_ends_a_recording_run_as_ctrl_c_does_and_a_second_signal_changes_nothing(tmp_path):
    path, summary = tmp_path / "term.h5", tmp_path / "term.json"
    process, seen = start_recording_run(path, "--summary-json", str(summary))
    process.send_signal(signal.SIGTERM)
    # impatient: more signals while the stacks ramp down, the summary is written and the interpreter shuts
    # down cut nothing short and never turn the exit status into a kill
    while process.poll() is None:
        time.sleep(0.01)
        try:
            process.send_signal(signal.SIGINT)
        except ProcessLookupError:
            break
    out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err[-2000:]
    assert "ran " in out and f"to {path}" in out and "SIGTERM: stopping" in err and "Traceback" not in err
    written = json.loads(summary.read_text())
    recording = open_recording(path)
    assert recording.complete and recording.summary["ticks"] == written["ticks"] == recording.rows >= seen
    assert written["recording"]["rows"] == recording.rows


@pytest.mark.parametrize("flags,message", [
    (["--summary-json", "{tmp}/missing/s.json"], "--summary-json {tmp}/missing/s.json: the folder {tmp}/missing "
                                                  "does not exist"),
    (["--save-reference", "{tmp}/missing/r.json"], "--save-reference {tmp}/missing/r.json: the folder"),
    (["--record", "{tmp}/missing/r.h5"], "--record {tmp}/missing/r.h5: the folder {tmp}/missing does not exist"),
    (["--summary-json", "{tmp}"], "is a folder, not a file name"),
    (["--overwrite"], "--overwrite applies to --record only"),
    (["--record-precision", "full"], "--record-precision applies to --record only"),
    (["--record", "{tmp}/x.h5", "--duration", "1e9"], "a compact recording holds at most 2147483646 ticks (59.7 h "
                                                      "at 10000 Hz), the run is 1e+09 s: use --record-precision full"),
    (["--record", "{tmp}/x.h5", "--summary-json", "{tmp}/x.h5"], "--record {tmp}/x.h5 is also --summary-json: one "
                                                                "of them would destroy the other"),
    (["--save-reference", "{tmp}/s.json", "--summary-json", "{tmp}/s.json"], "--summary-json {tmp}/s.json is also "
                                                                             "--save-reference"),
    (["--duration", "inf"], "--duration must be a finite number of seconds, got inf"),
    (["--duration", "nan"], "--duration must be a finite number of seconds, got nan"),
])
def test_an_output_that_cannot_be_written_is_refused_before_the_run(tmp_path, capsys, flags, message):
    argv = [flag.format(tmp=tmp_path) for flag in flags]
    assert main(["--driver", "sim", "--pace", "fast", "--duration", "0.1", "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message.format(tmp=tmp_path) in err[-1] and "Traceback" not in "".join(err)
    assert not any("preparing the loop" in line for line in err)  # refused before the build


def test_an_existing_recording_is_kept_unless_overwrite_is_given(tmp_path, capsys):
    path = tmp_path / "r.h5"
    base = ["--driver", "sim", "--pace", "fast", "--duration", "0.2", "--quiet", "--record", str(path)]
    assert main(base) == 0
    rows = open_recording(path).rows
    capsys.readouterr()
    assert main(base[:5] + ["0.1"] + base[6:]) == 2
    err = capsys.readouterr().err
    assert "a recording is there already, or being recorded (--overwrite replaces one that no process is recording)" \
        in err and "preparing the loop" not in err
    assert open_recording(path).rows == rows
    assert main(base[:5] + ["0.1"] + base[6:] + ["--overwrite"]) == 0
    assert open_recording(path).rows < rows


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs (less than two seconds of full-precision ticks), mounted for the test."""
    folder = tmp_path / "disk"
    folder.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(folder)], capture_output=True,
                             text=True)
    if mounted.returncode != 0:
        pytest.skip(f"mounting a small tmpfs needs root: {mounted.stderr.strip()}")
    yield folder
    subprocess.run(["umount", "-l", str(folder)], check=False)


def test_a_disk_that_fills_stops_the_recording_cleanly_and_the_run_goes_on(small_disk, tmp_path, capsys):
    path, summary = small_disk / "full.h5", tmp_path / "s.json"
    # pace fast: the loop waits for the recorder, so a recorder that stopped taking rows would stall it
    status = main(["--driver", "sim", "--pace", "fast", "--duration", "3", "--quiet", "--record", str(path),
                   "--record-precision", "full", "--summary-json", str(summary)])
    err = capsys.readouterr().err
    assert status == 3, err
    assert "the recording stopped early (the disk filled (No space left on device))" in err
    written = json.loads(summary.read_text())
    recording = written["recording"]
    assert written["ticks"] >= 30_000 and recording["error"]
    assert recording["rows"] + recording["rows_not_recorded"] == written["ticks"]  # every tick accounted for
    kept = open_recording(path)  # what was flushed before stays a readable recording
    assert not kept.complete and kept.rows == recording["rows"]
    assert "the recording stopped early (the disk filled" in kept.describe_end()  # not taken for a killed run
    assert not [p for p in (small_disk / "full.h5.parts").iterdir() if p.name.endswith(".tmp")]


def test_a_writer_that_fails_mid_run_stops_recording_and_keeps_draining_the_ring(tmp_path, monkeypatch):
    """The recorder thread's own path (the tmpfs test above mostly ends in the final flush): after the
    failure it keeps taking rows, so a loop that waits for it (pace fast) is never held up."""
    import hil.recording_file as recording_file

    real_write, parts = os.write, set()

    def failing_after_one_part(fd, data):  # the disk fills after the first part (indexes still go through)
        target = os.readlink(f"/proc/self/fd/{fd}")
        if "part-" in target:
            parts.add(target)
            if len(parts) > 1:
                raise OSError(28, "No space left on device")
        return real_write(fd, data)

    ring = Ring(200, 21)
    recorder = Recorder(tmp_path / "r.h5", ring, RigConfig(), 10_000.0, poll_s=0.001, flush_s=0.0)
    monkeypatch.setattr(recording_file.os, "write", failing_after_one_part)
    recorder.start()
    row = np.zeros(21)
    deadline = time.monotonic() + 60
    for tick in range(5000):  # 25 ring lengths: it would stall here unless the recorder keeps reading
        row[0] = tick * 1e-4
        while ring.counter[0] - ring.consumed[0] >= ring.data.shape[0] - 1:  # the loop's backpressure
            assert time.monotonic() < deadline, f"the recorder stopped taking rows at tick {tick}"
            time.sleep(0.0005)
        push_row(ring.data, ring.counter, row)
    written, lost = recorder.stop({"ticks": 5000})
    monkeypatch.undo()
    assert isinstance(recorder.error, OSError) and "No space left" in str(recorder.error)
    assert lost == 0 and written + recorder.rows_not_recorded == 5000 and 0 < written < 5000
    kept = open_recording(tmp_path / "r.h5")
    assert not kept.complete and kept.rows == written  # as last flushed, not marked complete
    np.testing.assert_array_equal(kept.ticks()[:, 0], np.arange(written) * 1e-4)
