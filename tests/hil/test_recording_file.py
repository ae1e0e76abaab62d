"""The recording format (hil.recording_file): durable parts behind an atomically replaced index, an exclusive
writer, damage named by its rows and time, the single-file format of earlier builds still read."""

import contextlib
import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from hil.recording_file import FORMAT, RecordingError, RecordingWriter, being_recorded, open_recording, parts_folder

COLUMNS = ["time_s", "speed_rpm", "value"]
RATE_HZ = 10_000.0
ATTRS = {"config": json.dumps({}), "rate_hz": RATE_HZ}


def rows(first, count):
    """``count`` rows from tick ``first``: time (s), a constant speed and the tick index as the value."""
    ticks = np.arange(first, first + count, dtype=np.float64)
    return np.column_stack([(ticks + 1) / RATE_HZ, np.full(count, 8000.0), ticks])


def writer(path, **options):
    return RecordingWriter(path, COLUMNS, ["s", "rpm", "1"], ATTRS, **options)


def recorded(path, parts, rows_each, summary=None):
    """A finished recording of ``parts`` parts of ``rows_each`` rows (:func:`rows` from tick 0 on)."""
    w = writer(path)
    for k in range(parts):
        w.append(rows(rows_each * k, rows_each))
        w.flush()
    w.finish(summary)
    return path


def test_each_flush_is_a_readable_recording_and_the_end_marks_it_complete(tmp_path):
    path = tmp_path / "run.h5"
    w = writer(path)
    with h5py.File(path, "r") as handle:  # readable before the first row
        assert handle["ticks"].shape == (0, 3) and not handle.attrs["complete"]
    w.append(rows(0, 5000))
    w.flush()
    w.append(rows(5000, 3000))  # queued, not flushed: not in the file yet
    with h5py.File(path, "r") as handle:  # plain h5py, while the writer is open
        np.testing.assert_array_equal(handle["ticks"][:], rows(0, 5000))
        assert handle.attrs["format"] == FORMAT
    w.finish({"ticks": 8000})
    recording = open_recording(path)
    assert recording.complete and recording.summary == {"ticks": 8000} and recording.rows == 8000
    np.testing.assert_array_equal(recording.ticks(), rows(0, 8000))
    assert sorted(p.name for p in parts_folder(path).iterdir()) == [".lock", "part-000000.h5", "part-000001.h5"]


def test_a_second_writer_is_refused_and_the_first_stays_intact(tmp_path):
    path = tmp_path / "run.h5"
    first = writer(path)
    first.append(rows(0, 100))
    first.flush()
    for overwrite in (False, True):  # not even with --overwrite
        with pytest.raises(RecordingError, match="another process is recording to it"):
            writer(path, overwrite=overwrite)
    first.append(rows(100, 100))
    first.finish()
    np.testing.assert_array_equal(open_recording(path).ticks(), rows(0, 200))


@contextlib.contextmanager
def writer_in_another_process(path, rows_flushed=0):
    """A RecordingWriter on ``path`` held open by another process (``rows_flushed`` one-column rows flushed) for
    the ``with`` block, then killed, as a killed rt-loop leaves its recording."""
    script = ("import sys; sys.path.insert(0, sys.argv[2]);"
              "from hil.recording_file import RecordingWriter;"
              "w = RecordingWriter(sys.argv[1], ['a'], ['1'], {'config': '{}', 'rate_hz': 1.0});"
              "n = int(sys.argv[3]); w.append([[1.0]] * n) if n else None; w.flush() if n else None;"
              "print('locked', flush=True); sys.stdin.read()")
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    holder = subprocess.Popen([sys.executable, "-c", script, str(path), root, str(rows_flushed)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        yield holder
    finally:
        holder.kill()
        holder.wait()


def test_the_lock_dies_with_a_killed_writer(tmp_path):
    path = tmp_path / "run.h5"
    with writer_in_another_process(path):
        with pytest.raises(RecordingError, match="another process"):
            writer(path, overwrite=True)
    writer(path, overwrite=True).finish({})  # no stale lock: the kernel dropped it with the process
    assert open_recording(path).complete


def test_an_existing_recording_needs_overwrite_and_is_then_replaced_whole(tmp_path):
    path = recorded(tmp_path / "run.h5", 3, 100)
    with pytest.raises(RecordingError, match="a recording is there already"):
        writer(path)
    assert open_recording(path).rows == 300  # refused: untouched
    new = writer(path, overwrite=True)
    new.append(rows(0, 10))
    new.finish()
    assert open_recording(path).rows == 10
    # none of the old; the new parts are of the next generation (their names free while the old still stood)
    assert sorted(p.name for p in parts_folder(path).iterdir()) == [".lock", "part-g1-000000.h5"]
    again = writer(path, overwrite=True)  # and the one after: the generation after that
    again.append(rows(0, 7))
    again.finish({})
    assert sorted(p.name for p in parts_folder(path).iterdir()) == [".lock", "part-g2-000000.h5"]
    np.testing.assert_array_equal(open_recording(path).ticks(), rows(0, 7))


def test_overwrite_keeps_the_old_recording_whole_until_the_new_one_has_its_first_part(tmp_path):
    """A run told to --overwrite that is killed (here: its writer abandoned, as a killed process leaves it) or
    that never starts (discarded) before its first flush leaves the old recording as it was, readable by our
    reader and by plain h5py; its first part replaces the old one whole."""
    path = recorded(tmp_path / "run.h5", 2, 100, summary={"old": True})
    old = sorted(p.name for p in parts_folder(path).iterdir())
    for end in ("abandon", "discard", "fail"):
        new = writer(path, overwrite=True)
        new.append(rows(0, 10))  # queued, not flushed: no part yet
        getattr(new, end)(*((OSError(28, "No space left on device"),) if end == "fail" else ()))
        assert sorted(p.name for p in parts_folder(path).iterdir()) == old, end
        kept = open_recording(path)
        assert kept.complete and kept.summary == {"old": True} and kept.rows == 200, end
        with h5py.File(path, "r") as handle:  # the index's virtual dataset still maps the old parts
            np.testing.assert_array_equal(handle["ticks"][...], rows(0, 200))
    new = writer(path, overwrite=True)
    new.append(rows(0, 10))
    new.flush()  # the first part: from now on the recording is the new one
    assert open_recording(path).rows == 10 and not open_recording(path).complete
    assert sorted(p.name for p in parts_folder(path).iterdir()) == [".lock", ".reserve", "part-g1-000000.h5"]
    new.finish({})


@pytest.mark.parametrize("name,message", [
    ("missing/run.h5", "the folder .*missing does not exist"),
    (".", "is a folder"),
])
def test_a_path_that_cannot_be_recorded_to_is_refused_before_anything_is_written(tmp_path, name, message):
    with pytest.raises(RecordingError, match=message):
        writer(tmp_path / name)
    assert list(tmp_path.iterdir()) == []


def damage_chunk(part, first_row, column):
    """Overwrite the middle of the stored chunk of a part's /ticks from ``first_row`` of ``column`` with other
    bytes."""
    with h5py.File(part, "r") as handle:
        info = handle["ticks"].id.get_chunk_info_by_coord((first_row, column))
    with open(part, "r+b") as handle:  # 8 bytes: compressed chunks are small, the damage stays inside this one
        handle.seek(info.byte_offset + info.size // 2)
        handle.write(bytes(range(1, 9)))


def test_a_damaged_chunk_is_named_by_its_rows_and_time_and_never_read(tmp_path):
    path = tmp_path / "run.h5"
    w = writer(path)
    w.append(rows(0, 40_000))
    w.flush()
    w.append(rows(40_000, 40_000))
    w.finish()
    # 40 000 rows in 3 equal chunks of at most 16384: 13334 each, so the second is the part's rows 13334-26667
    damage_chunk(parts_folder(path) / "part-000001.h5", 13334, 2)
    with pytest.raises(RecordingError) as raised:
        open_recording(path).ticks()
    text = str(raised.value)
    assert "damaged data in part-000001.h5, rows 53334-66667, loop time 5.333-6.667 s, column value:" in text
    np.testing.assert_array_equal(open_recording(path).ticks(["time_s"])[:, 0], rows(0, 80_000)[:, 0])  # intact
    with h5py.File(path, "r") as handle:  # plain HDF5 checks the same checksum
        with pytest.raises(OSError):
            handle["ticks"][53334:66668]


def test_a_missing_part_is_named_not_filled_in(tmp_path):
    path = recorded(tmp_path / "run.h5", 2, 5000)
    (parts_folder(path) / "part-000000.h5").unlink()
    with pytest.raises(RecordingError,
                       match=r"part part-000000.h5 \(rows 0-4999, loop time 0.000-0.500 s\) is missing"):
        open_recording(path).ticks()


def test_a_lost_stretch_is_in_the_gaps_and_shifts_the_named_times(tmp_path):
    path = tmp_path / "run.h5"
    w = writer(path)
    w.append(rows(0, 1000))
    w.add_gap(1000, 4000)
    w.append(rows(5000, 1000))
    w.finish()
    recording = open_recording(path)
    assert recording.gaps.tolist() == [[1000, 4000]] and recording.rows == 2000
    assert recording._time_of(1000) == pytest.approx(0.5)  # row 1000 is tick 5000
    # rows 0-999 are ticks 0-999: they end at tick 1000 (0.1 s), the gap after them not counted in
    assert recording._where(0, 1000) == "rows 0-999, loop time 0.000-0.100 s"
    assert recording._where(1000, 2000) == "rows 1000-1999, loop time 0.500-0.600 s"


def test_a_single_file_recording_of_earlier_builds_still_reads(tmp_path):
    path = tmp_path / "old.h5"
    with h5py.File(path, "w") as handle:
        ticks = handle.create_dataset("ticks", data=rows(0, 50), chunks=(16, 3))
        ticks.attrs["columns"] = COLUMNS
        handle.create_dataset("gaps", data=np.zeros((0, 2), dtype=np.int64))
        handle.attrs["config"] = "{}"
        handle.attrs["rate_hz"] = RATE_HZ
        handle.attrs["summary"] = json.dumps({"ticks": 50})
    recording = open_recording(path)
    assert recording.format == "rotorsense-recording-1" and recording.complete
    np.testing.assert_array_equal(recording.ticks(), rows(0, 50))


def test_a_file_an_older_killed_writer_left_flagged_open_is_named_with_its_fix(tmp_path):
    path = tmp_path / "swmr.h5"
    script = ("import h5py, os, sys; f = h5py.File(sys.argv[1], 'w', libver='latest');"
              "d = f.create_dataset('ticks', shape=(0, 1), maxshape=(None, 1), chunks=(4, 1));"
              "f.swmr_mode = True; f.flush(); os._exit(0)")  # ends without closing: the flag stays set
    subprocess.run([sys.executable, "-c", script, str(path)], check=True)
    with pytest.raises(RecordingError, match=r"left flagged open by a killed writer.*h5clear -s"):
        open_recording(path)


@pytest.mark.parametrize("content,message", [(b"", "not an HDF5 file"), (b"x" * 4096, "not an HDF5 file")])
def test_what_is_not_a_recording_is_one_clear_error(tmp_path, content, message):
    path = tmp_path / "bad.h5"
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=message):
        open_recording(path)
    with pytest.raises(RecordingError, match="no such file"):
        open_recording(tmp_path / "absent.h5")


def test_only_a_summary_marks_a_recording_complete_and_a_discarded_one_leaves_nothing(tmp_path):
    w = writer(tmp_path / "cut.h5")
    w.append(rows(0, 10))
    w.finish()  # no summary: the run did not end cleanly
    cut = open_recording(tmp_path / "cut.h5")
    assert not cut.complete and cut.rows == 10 and "did not end cleanly" in cut.describe_end()
    w = writer(tmp_path / "never.h5")
    w.append(rows(0, 10))
    w.flush()
    w.discard()  # a run that never started
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.h5", "cut.h5.parts"]
    writer(tmp_path / "never.h5").finish({})  # and the lock is gone


def test_a_writer_that_cannot_write_its_first_index_releases_the_lock_and_its_folder(tmp_path, monkeypatch):
    import hil.recording_file as recording_file

    def full(fd, data):
        raise OSError(28, "No space left on device")

    with monkeypatch.context() as patched:
        patched.setattr(recording_file.os, "write", full)
        with pytest.raises(RecordingError, match="the disk is full"):
            writer(tmp_path / "run.h5")
    assert list(tmp_path.iterdir()) == []  # nothing left behind, so nothing blocks the next try
    writer(tmp_path / "run.h5").finish({})


@pytest.mark.parametrize("name", ["speed_100%.h5", "a%b%d.h5"])
def test_a_percent_sign_in_the_name_is_a_literal_for_hdf5_too(tmp_path, name):
    path = tmp_path / name
    w = writer(path)
    w.append(rows(0, 20))
    w.finish({})
    with h5py.File(path, "r") as handle:  # HDF5 would read % as a printf pattern in a virtual source's name
        np.testing.assert_array_equal(handle["ticks"][:], rows(0, 20))
    np.testing.assert_array_equal(open_recording(path).ticks(), rows(0, 20))


def test_columns_are_read_alone_by_name(tmp_path):
    recording = open_recording(recorded(tmp_path / "run.h5", 3, 100, {}))
    np.testing.assert_array_equal(recording.column("value"), np.arange(300.0))
    np.testing.assert_array_equal(recording.ticks(["value", "time_s"]), rows(0, 300)[:, [2, 0]])
    with pytest.raises(RecordingError, match="no column 'nope'"):
        recording.column("nope")


def test_a_newer_format_and_a_file_without_ticks_are_refused_by_name(tmp_path):
    newer = tmp_path / "newer.h5"
    w = writer(newer)
    w.finish({})
    with h5py.File(newer, "r+") as handle:
        handle.attrs["format"] = "rotorsense-recording-9"
    with pytest.raises(RecordingError, match="written in 'rotorsense-recording-9', which this rotorsense cannot "
                                             "read"):
        open_recording(newer)
    bare = tmp_path / "bare.h5"
    with h5py.File(bare, "w") as handle:
        handle.attrs["rate_hz"] = 1.0
    with pytest.raises(RecordingError, match=r"not an rt-loop recording \(no /ticks dataset\)"):
        open_recording(bare)


def test_rows_of_the_wrong_width_are_refused(tmp_path):
    w = writer(tmp_path / "run.h5")
    with pytest.raises(ValueError, match=r"rows must be \(n, 3\)"):
        w.append(np.zeros((4, 2)))
    w.finish()


def test_the_index_maps_fewer_than_a_group_per_level_however_many_parts(tmp_path, monkeypatch):
    import hil.recording_file as recording_file

    monkeypatch.setattr(recording_file, "GROUP_SIZE", 3)  # 3 parts a group, 3 groups a group of groups
    path = tmp_path / "run.h5"
    w = writer(path)
    for k in range(14):  # 14 = 9 (one level-2 group) + 3 (one level-1 group) + 2 parts
        w.append(rows(10 * k, 10))
        w.flush()
        with h5py.File(path, "r") as handle:
            assert handle["ticks"].shape[0] == 10 * (k + 1)
            assert len(handle["ticks"].virtual_sources()) <= 3 * 2 + 2  # < GROUP_SIZE entries per level
    w.finish()
    with h5py.File(path, "r") as handle:  # plain HDF5 follows the groups down to the parts
        np.testing.assert_array_equal(handle["ticks"][:], rows(0, 140))
        names = sorted(source.file_name for source in handle["ticks"].virtual_sources())
    assert names == ["run.h5.parts/group-1-000003.h5", "run.h5.parts/group-2-000000.h5",
                     "run.h5.parts/part-000012.h5", "run.h5.parts/part-000013.h5"]
    np.testing.assert_array_equal(open_recording(path).ticks(), rows(0, 140))


def test_a_parts_folder_holding_only_its_lock_file_is_no_recording(tmp_path):
    path = tmp_path / "run.h5"
    w = writer(path)
    w.append(rows(0, 10))
    w.finish({})
    path.unlink()
    for part in parts_folder(path).glob("*.h5"):  # what `rm run.h5 run.h5.parts/*` leaves: the dot file
        part.unlink()
    w = writer(path)  # not refused as "a recording is there already"
    w.finish({})
    assert open_recording(path).rows == 0


# -- compact recordings: int32 counts at stated resolutions -----------------------------------------------------
SCALES, OFFSETS = np.array([1e-4, 0.5, 0.05]), np.array([0.0, 16384.0, 500.0])


def test_counts_round_trip_exactly_for_values_a_daq_delivers_and_to_half_a_resolution_otherwise():
    from hil.recording_file import decode_counts, encode_counts

    counts = np.random.default_rng(1).integers(-32768, 32768, size=(1000, 3))
    delivered = OFFSETS + SCALES * counts.astype(np.float64)  # as drivers.wire decodes a DAQ block
    stored, saturated = encode_counts(delivered, SCALES, OFFSETS)
    assert stored.dtype == np.int32 and not saturated.any()
    assert np.array_equal(decode_counts(stored, SCALES, OFFSETS), delivered)  # bit for bit
    anywhere = np.random.default_rng(2).uniform(-1e3, 1e3, size=(1000, 3)) + OFFSETS
    back = decode_counts(encode_counts(anywhere, SCALES, OFFSETS)[0], SCALES, OFFSETS)
    assert np.all(np.abs(back - anywhere) <= SCALES / 2 * (1 + 1e-9))


def test_non_finite_samples_stay_what_they_were_and_values_beyond_int32_saturate_counted():
    from hil.recording_file import COUNT_HIGHEST, COUNT_LOWEST, decode_counts, encode_counts

    values = np.array([[np.nan, np.inf, -np.inf], [1e300, -1e300, 500.0], [1e5, 0.0, 500.0 + 0.05 * 2 ** 31]])
    stored, saturated = encode_counts(values, SCALES, OFFSETS)
    back = decode_counts(stored, SCALES, OFFSETS)
    assert np.isnan(back[0, 0]) and back[0, 1] == np.inf and back[0, 2] == -np.inf
    assert stored[1].tolist() == [COUNT_HIGHEST, COUNT_LOWEST, 0] and stored[2, 2] == COUNT_HIGHEST
    assert saturated.tolist() == [1, 1, 1]  # 1e300, -1e300 and 2**31 counts; 1e5 s at 1e-4 s (1e9 counts) fits
    assert back[2, 0] == 1e5


def compact_writer(path):
    return writer(path, codings=(SCALES, OFFSETS))


def test_a_compact_recording_reads_back_to_half_a_resolution_and_any_hdf5_tool_decodes_it(tmp_path):
    path = tmp_path / "run.h5"
    w = compact_writer(path)
    data = rows(0, 5000)
    data[:, 2] = 500.0 + 0.013 * data[:, 2]  # off the 0.05 grid
    data[17, 2] = np.nan
    w.append(data)
    w.finish({"ticks": 5000})
    recording = open_recording(path)
    assert (recording.format, recording.coding) == (FORMAT, "int32 counts") and not recording.saturated.any()
    back = recording.ticks()
    assert np.isnan(back[17, 2]) and np.isnan(data[17, 2])
    keep = ~np.isnan(data[:, 2])
    assert np.all(np.abs(back[keep] - data[keep]) <= SCALES / 2 * (1 + 1e-9))
    with h5py.File(path, "r") as handle:  # plain h5py: counts and the attrs that decode them
        ticks = handle["ticks"]
        assert ticks.dtype == np.int32 and ticks.attrs["coding"] == "int32 counts"
        plain = ticks.attrs["offset"] + ticks.attrs["scale"] * ticks[:]
        assert ticks[17, 2] == ticks.attrs["count_nan"]
        np.testing.assert_array_equal(plain[keep], back[keep])


def test_columns_read_in_either_memory_layout_and_a_bad_layout_is_refused(tmp_path):
    recording = open_recording(recorded(tmp_path / "run.h5", 3, 700))
    by_columns = recording.ticks(["value", "time_s"], order="F")
    assert by_columns.flags.f_contiguous and not recording.ticks().flags.f_contiguous
    np.testing.assert_array_equal(by_columns, rows(0, 2100)[:, [2, 0]])
    with pytest.raises(ValueError, match="order must be 'C' or 'F', got 'K'"):
        recording.ticks(order="K")


def test_a_part_coded_otherwise_than_its_index_is_refused(tmp_path):
    path = tmp_path / "run.h5"
    w = compact_writer(path)
    w.append(rows(0, 100))
    w.finish({})
    other = tmp_path / "other.h5"
    w = writer(other)  # full precision
    w.append(rows(0, 100))
    w.finish({})
    os.replace(parts_folder(other) / "part-000000.h5", parts_folder(path) / "part-000000.h5")
    with pytest.raises(RecordingError, match="part-000000.h5 .* is coded otherwise than the index says"):
        open_recording(path).ticks()


@pytest.mark.parametrize("codings,message", [
    ((SCALES[:2], OFFSETS), "codings must be two arrays of 3"),
    ((np.array([1e-4, 0.0, 0.05]), OFFSETS), "every scale must be finite and > 0"),
    ((SCALES, np.array([0.0, np.inf, 0.0])), "every offset finite"),
])
def test_bad_codings_are_refused_before_anything_is_written(tmp_path, codings, message):
    with pytest.raises(ValueError, match=message):
        writer(tmp_path / "run.h5", codings=codings)
    assert list(tmp_path.iterdir()) == []


def test_a_format_2_recording_of_the_build_before_reads_as_it_was_written(tmp_path):
    """tests/hil/data/format2.h5(.parts): float64 parts without codings, written by commit 0d71574's writer from
    this file's :func:`rows` (300 rows, then 200); read from a copy, as a user's old recording is."""
    import shutil
    from pathlib import Path

    data = Path(__file__).with_name("data")
    shutil.copy(data / "format2.h5", tmp_path / "old.h5")
    shutil.copytree(data / "format2.h5.parts", tmp_path / "old.h5.parts")
    recording = open_recording(tmp_path / "old.h5")
    assert (recording.format, recording.coding, recording.complete) == ("rotorsense-recording-2", "float64", True)
    assert recording.part_rows == [300, 200] and recording.summary == {"ticks": 500}
    np.testing.assert_array_equal(recording.ticks(), rows(0, 500))
    np.testing.assert_array_equal(recording.ticks(["value"])[:, 0], np.arange(500.0))


def test_a_clock_that_started_days_ago_is_stored_from_the_recordings_start_not_saturated(tmp_path):
    """A DAQ's sample index runs from its power-on: 3.5 days at 10 kHz is 3e9 ticks, beyond int32. With the
    offset NaN (hil.layout's time coding) the writer stores time from the first row's."""
    from hil.recording_file import decode_counts

    path = tmp_path / "run.h5"
    w = writer(path, codings=(SCALES, np.array([np.nan, 16384.0, 500.0])))
    data = rows(0, 3000)
    data[:, 0] += 300_000.0  # s
    w.append(data[:1000])
    w.flush()
    w.append(data[1000:])
    w.finish({})
    recording = open_recording(path)
    assert recording.offsets[0] == data[0, 0] and not recording.saturated.any()
    back = recording.ticks()
    assert np.all(np.abs(back[:, 0] - data[:, 0]) <= 1e-4 / 2 * (1 + 1e-6))
    np.testing.assert_array_equal(np.round(back[:, 0] * RATE_HZ), np.round(data[:, 0] * RATE_HZ))  # same ticks
    with h5py.File(path, "r") as handle:  # every part carries the resolved offset
        counts = handle["ticks"][:, 0]
        assert counts[0] == 0 and counts[-1] == 2999
        np.testing.assert_array_equal(decode_counts(counts, 1e-4, handle["ticks"].attrs["offset"][0]), back[:, 0])


@pytest.mark.parametrize("parts,rows_each", [(2, 5000), (3, 100)])  # column by column, and parts read whole
def test_a_column_asked_for_twice_comes_back_twice(tmp_path, parts, rows_each):
    path = recorded(tmp_path / "run.h5", parts, rows_each)
    back = open_recording(path).ticks(["value", "value", "time_s"])
    expected = rows(0, parts * rows_each)
    np.testing.assert_array_equal(back, expected[:, [2, 2, 0]])


@pytest.mark.parametrize("field", ["rig_description", "config", "columns"])
def test_an_index_with_16_bytes_flipped_is_named_damaged_never_read_as_other_data(tmp_path, field):
    """Sixteen bytes flipped inside one of the index's attributes (the rig description, the config, the
    column names): the reader names the index damaged instead of reading a changed spec or other columns."""
    path = tmp_path / "run.h5"
    description = json.dumps({"model_spec": "[rotor]\nname = 'a rig of ours, described at length'\n" + "#\n" * 40,
                              "plant_spec": "[rotor]\nname = 'its plant'\n"})
    config = json.dumps({"loop": {"rate_hz": RATE_HZ, "comment": "a config long enough to flip inside"}})
    w = RecordingWriter(path, ["time_s", "speed_rpm", "value_of_the_run"], ["s", "rpm", "1"],
                        {"config": config, "rate_hz": RATE_HZ, "rig_description": description})
    w.append(rows(0, 100))
    w.finish({})
    assert open_recording(path).rig_description == json.loads(description)  # intact: reads
    marker = {"rig_description": b"described at length", "config": b"long enough to flip",
              "columns": b"value_of_the_run"}[field]
    data = bytearray(path.read_bytes())
    at = data.find(marker)
    assert at > 0 and data.find(marker, at + 1) < 0  # the text is stored once: the flip lands in that attribute
    data[at:at + 16] = bytes(b ^ 0xFF for b in data[at:at + 16])
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="a damaged index: its checksum"):
        open_recording(path)


@pytest.fixture
def small_disk(tmp_path):
    """A 1.5 MiB tmpfs (root only: skipped where mounting is not allowed), unmounted after the test."""
    mount = tmp_path / "disk"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1536k", "tmpfs", str(mount)], capture_output=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {made.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", str(mount)], check=True)


def test_a_disk_that_fills_is_named_in_the_last_index_not_taken_for_a_killed_run(small_disk):
    path = small_disk / "run.h5"
    w = writer(path)
    rng = np.random.default_rng(1)
    written = 0
    with pytest.raises(OSError) as full:
        for _ in range(100):  # random float64 does not compress: a few parts fill the disk
            chunk = rows(written, 5000)
            chunk[:, 2] = rng.standard_normal(5000)
            w.append(chunk)
            w.flush()
            written += 5000
    assert full.value.errno == 28 and written > 0
    w.fail(full.value)
    recording = open_recording(path)
    assert recording.rows == written and not recording.complete
    assert recording.describe_end() == (f"{written} rows; the recording stopped early (the disk filled (No space "
                                        "left on device)), its run went on")
    assert sorted(p.name for p in parts_folder(path).iterdir() if not p.name.startswith("part-")) == [".lock"]


def test_a_disk_without_room_for_the_last_index_is_refused_before_anything_is_written(small_disk):
    (small_disk / "filler").write_bytes(b"\0" * (1024 * 1024))  # leaves less than the 1 MiB held for the index
    with pytest.raises(RecordingError, match="the disk is full"):
        writer(small_disk / "run.h5")
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]


def test_being_recorded_sees_a_writer_in_another_process(tmp_path):
    path = tmp_path / "run.h5"
    assert not being_recorded(path)
    with writer_in_another_process(path):
        assert being_recorded(path)
    assert not being_recorded(path)
