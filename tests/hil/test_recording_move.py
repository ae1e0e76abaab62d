"""rt-recording mv: a recording renamed with its parts folder still reads in plain h5py, not as fill values."""

import os

import h5py
import numpy as np
import pytest

from hil.recording_cli import main as rt_recording
from hil.recording_file import GROUP_SIZE, open_recording, parts_folder
from tests.hil.test_recording_file import recorded, rows, writer_in_another_process


def plain_rows(path):
    with h5py.File(path, "r") as handle:
        return handle["ticks"][...]


def test_a_plain_rename_reads_as_fill_values_in_h5py_and_rt_recording_mv_keeps_the_rows(tmp_path):
    parts = GROUP_SIZE + 3  # enough parts for a group file: its members are named without the folder
    path = recorded(tmp_path / "run.h5", parts, 20, summary={"ok": True})
    expected = rows(0, 20 * parts)
    np.testing.assert_array_equal(plain_rows(path), expected)
    os.rename(parts_folder(path), tmp_path / "bare.h5.parts")  # what a user's mv of both does
    os.rename(path, tmp_path / "bare.h5")
    assert np.isnan(plain_rows(tmp_path / "bare.h5")).all()  # the problem: silently the fill value
    os.rename(tmp_path / "bare.h5.parts", parts_folder(path))
    os.rename(tmp_path / "bare.h5", path)

    (tmp_path / "elsewhere").mkdir()
    assert rt_recording(["mv", str(path), str(tmp_path / "elsewhere" / "renamed.h5")]) == 0
    moved = tmp_path / "elsewhere" / "renamed.h5"
    assert not path.exists() and not parts_folder(path).exists()
    np.testing.assert_array_equal(plain_rows(moved), expected)
    recording = open_recording(moved)  # the checksum of the rewritten index holds
    assert recording.complete and recording.summary == {"ok": True}
    np.testing.assert_array_equal(recording.ticks(), expected)


def test_mv_refuses_an_existing_target_and_a_recording_being_made_and_moves_nothing(tmp_path, capsys):
    path = recorded(tmp_path / "run.h5", 2, 10)
    other = recorded(tmp_path / "other.h5", 1, 10)
    assert rt_recording(["mv", str(path), str(other)]) == 2
    assert capsys.readouterr().err == (f"rt-recording: {other}: a recording (or its parts folder) is there already; "
                                       "remove it or give another name\n")
    live = tmp_path / "live.h5"
    with writer_in_another_process(live, rows_flushed=1):
        assert rt_recording(["mv", str(live), str(tmp_path / "moved.h5")]) == 2
    assert "another process is recording to it" in capsys.readouterr().err
    assert live.exists() and not (tmp_path / "moved.h5").exists()
    assert open_recording(path).rows == 20


@pytest.mark.parametrize("argv", [["info"], ["mv", "a.h5"]])
def test_missing_arguments_are_a_usage_error(argv):
    with pytest.raises(SystemExit) as done:
        rt_recording(argv)
    assert done.value.code == 2
