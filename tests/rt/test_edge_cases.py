"""The edges a new user meets first: an empty recording, a flag out of range, a speed the rig cannot run at,
output piped into a reader that stops early. Each answers in one line with its exit status, nothing run."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from diag.cli import main as rt_diag
from hil.layout import RigLayout
from hil.presets import preset_path
from hil.spec import read_spec
from rt.cli import main as rt_loop
from rt.identify_cli import main as rt_identify
from tests.hil.test_recording_file import writer_in_another_process

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def killed_in_its_first_second(tmp_path):
    """A recording whose writer process died before its first flush (as rt-loop killed within its first
    second): the index the writer made on opening, no rows."""
    path = tmp_path / "killed.h5"
    columns = RigLayout.from_spec(read_spec(preset_path("ims_testbench"))).ring_columns
    script = ("import os, sys; sys.path.insert(0, sys.argv[2]);"
              "from hil.recording_file import RecordingWriter;"
              "RecordingWriter(sys.argv[1], sys.argv[3].split(','), ['1'] * len(sys.argv[3].split(',')),"
              " {'config': '{}', 'rate_hz': 10000.0});"
              "os._exit(9)")
    done = subprocess.run([sys.executable, "-c", script, str(path), str(ROOT), ",".join(columns)])
    assert done.returncode == 9 and path.exists()
    return path


def one_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    return [line for line in err if not line.startswith("note:")]


def test_replay_of_an_empty_recording_is_refused_in_one_line(killed_in_its_first_second, capsys):
    path = killed_in_its_first_second
    assert rt_loop(["--driver", "replay", "--recording", str(path), "--replay-pace", "fast"]) == 2
    assert one_line(capsys) == [f"rt-loop: --recording: {path}: the recording holds no rows, nothing to read (its "
                                "run was stopped before its first flush, within its first second: killed?)"]


def test_rt_diag_of_an_empty_recording_is_refused_in_one_line(killed_in_its_first_second, capsys):
    path = killed_in_its_first_second
    assert rt_diag([str(path), "--reference", str(path)]) == 2
    lines = [line for line in one_line(capsys) if not line.startswith("rt-diag: reading")]
    assert lines == [f"rt-diag: {path}: the recording holds no rows, nothing to read (its run was stopped before "
                     "its first flush, within its first second: killed?)"]


def test_rt_identify_of_an_empty_recording_is_refused_in_one_line(killed_in_its_first_second, tmp_path, capsys):
    path = killed_in_its_first_second
    assert rt_identify(["chirp", str(path), "--input", "2H", "--output", "2H", "--out", str(tmp_path / "f.npz")]) == 2
    assert one_line(capsys)[-1].endswith("the recording holds no rows, nothing to read (its run was stopped before "
                                         "its first flush, within its first second: killed?)")
    assert not (tmp_path / "f.npz").exists()


@pytest.mark.parametrize("argv, message", [
    (["--rate", "inf"], "--rate must be a finite number > 0, got inf"),
    (["--rate", "nan"], "--rate must be a finite number > 0, got nan"),
    (["--duration", "-1"], "--duration must be a finite number > 0, got -1"),
    (["--speed-rpm", "-5"], "--speed-rpm must be a finite number >= 0, got -5"),
    (["--speed-rpm", "250000"], "--speed-rpm: the speed program reaches 250000 rpm, outside the rig's operating "
                                "range 0..17700 rpm ([limits] of "),
    (["--ramp-rpm", "4000:20000:10"], "--ramp-rpm: the speed program reaches 20000 rpm, outside the rig's "
                                      "operating range 0..17700 rpm"),
])
def test_a_flag_out_of_range_is_named_by_its_flag_before_anything_is_built(argv, message, capsys):
    """The IMS preset states 0-17700 rpm ([limits]; docs/rotor-model.md's table of the rig)."""
    assert rt_loop(argv + ["--pace", "fast", "--duration", "0.1"] if "--duration" not in argv else argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rt-loop: {message}") and "preparing the loop" not in err and err.count("\n") == 1


@pytest.mark.parametrize("argv", [["rt-doctor", "--json"], ["rt-layout"]])
def test_output_piped_into_a_reader_that_stops_early_ends_quietly(argv):
    """``rt-doctor --json | head -1``: a reader that closes the pipe before the command is done writing (here
    before it starts, so the write is sure to find it closed); the command ends with the status of a process
    ended by SIGPIPE (141) and no traceback."""
    module = {"rt-doctor": "rt.doctor.cli", "rt-layout": "rt.layout_cli"}[argv[0]]
    code = f"import sys; from {module} import main; sys.exit(main(sys.argv[1:]))"
    reader, writer = os.pipe()
    process = subprocess.Popen([sys.executable, "-c", code, *argv[1:]], stdout=writer, stderr=subprocess.PIPE,
                               cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    os.close(writer)
    os.close(reader)
    _, err = process.communicate(timeout=300)
    assert process.returncode == 141, err.decode()
    assert b"Traceback" not in err and b"BrokenPipeError" not in err


def test_overwrite_of_a_recording_being_made_is_refused_before_the_preparation(tmp_path, capsys):
    path = tmp_path / "run.h5"
    with writer_in_another_process(path):
        assert rt_loop(["--pace", "fast", "--duration", "0.1", "--record", str(path), "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert err == (f"rt-loop: --record {path}: another process is recording to it (not even --overwrite replaces a "
                   "recording being made)\n")


def test_rt_diag_names_an_out_of_range_flag_before_reading_anything(tmp_path, capsys):
    assert rt_diag([str(tmp_path / "a.h5"), "--reference", str(tmp_path / "b.h5"), "--revolutions", "0"]) == 2
    assert capsys.readouterr().err == "rt-diag: --revolutions must be >= 1, got 0\n"
