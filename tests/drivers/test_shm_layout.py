"""The shared-memory segment (drivers.shm_layout) and its slot rules (drivers.shm_ring), checked against the C
header a DAQ compiles against, against hand-made torn and overwritten slots, and against bad segments."""

import hashlib
import os
import shutil
import struct
import subprocess
import time
import uuid
from pathlib import Path

import numpy as np
from numba import njit
import pytest

from drivers import shm_layout as sl
from drivers import shm_ring as sr
from hil.config import RigConfig
from hil.rig import model_rotor, rig_layout

HEADER_C = Path(__file__).resolve().parents[2] / "drivers" / "rotorsense_shm.h"

# The IMS preset's contract, spelled out by hand from docs/wire-formats.md: a DAQ author reads it there, so
# the hash of this text is what a DAQ must write (not whatever the code happens to produce).
IMS_CONTRACT_10K = (
    "rotorsense shared memory v1\n"
    "rate_hz 10000\n"
    "input time_s,speed_rpm,angle_rad,zero_mark,voltage_2H_v,voltage_2V_v,voltage_3H_v,voltage_3V_v,"
    "current_2H_a,current_2V_a,current_3H_a,current_3V_a,eddy_a_y,eddy_a_z,eddy_b_y,eddy_b_z,strain_2H,strain_2V,"
    "strain_3H,strain_3V,force_2H,force_2V,force_3H,force_3V,true_stack_2H_m,true_stack_2V_m,true_stack_3H_m,"
    "true_stack_3V_m\n"
    "command command_2H_v,command_2V_v,command_3H_v,command_3V_v\n")


@pytest.fixture(scope="module")
def layout():
    return rig_layout(model_rotor(RigConfig()))


@pytest.fixture
def shm_path():
    path = Path("/dev/shm") / f"rotorsense-test-{uuid.uuid4().hex[:12]}"
    yield path
    if path.exists():
        path.unlink()


def test_the_contract_and_its_hash_are_the_documented_ones(layout):
    assert sl.contract_text(layout, 10_000.0) == IMS_CONTRACT_10K
    assert sl.contract_hash(layout, 10_000.0) == hashlib.sha256(IMS_CONTRACT_10K.encode()).digest()
    assert sl.contract_hash(layout, 5_000.0) != sl.contract_hash(layout, 10_000.0)


def test_slots_are_whole_cache_lines():
    # begin, index, stamp, 16 values, end = 20 words -> 24; 4 commands: 8 words exactly
    assert sl.slot_words(16) == 24
    assert sl.slot_words(4) == 8
    assert sl.slot_words(5) == 16


def test_rings_shorter_than_100_ms_are_refused():
    with pytest.raises(sl.ShmLayoutError, match="at least 100 ms"):
        sl.Geometry(10_000.0, 16, 4, 999, 1000)
    sl.Geometry(10_000.0, 16, 4, 1000, 1000)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler (gcc) on this machine")
def test_the_c_header_puts_every_field_where_python_reads_it(tmp_path):
    fields = {"magic": sl.H_MAGIC, "version": sl.H_VERSION, "header_bytes": sl.H_HEADER_BYTES,
              "rig_hash": sl.H_HASH, "rate_hz": sl.H_RATE_HZ, "in_channels": sl.H_IN_CHANNELS,
              "out_channels": sl.H_OUT_CHANNELS, "in_slots": sl.H_IN_SLOTS, "out_slots": sl.H_OUT_SLOTS,
              "in_offset": sl.H_IN_OFFSET, "out_offset": sl.H_OUT_OFFSET, "in_slot_words": sl.H_IN_SLOT_WORDS,
              "out_slot_words": sl.H_OUT_SLOT_WORDS, "total_bytes": sl.H_TOTAL_BYTES, "writer_pid": sl.H_WRITER_PID,
              "writer_state": sl.H_WRITER_STATE, "in_published": sl.H_IN_PUBLISHED,
              "writer_heartbeat_ns": sl.H_WRITER_HEARTBEAT_NS, "out_published": sl.H_OUT_PUBLISHED,
              "reader_heartbeat_ns": sl.H_READER_HEARTBEAT_NS, "reader_pid": sl.H_READER_PID,
              "reader_state": sl.H_READER_STATE}
    prints = "\n".join(f'    printf("{name} %zu\\n", offsetof(rs_shm_header, {name}));' for name in fields)
    source = tmp_path / "offsets.c"
    source.write_text('#include <stddef.h>\n#include <stdio.h>\n#include "rotorsense_shm.h"\nint main(void) {\n'
                      f'{prints}\n    printf("slot16 %lld\\n", (long long)rs_shm_slot_words(16));\n'
                      '    printf("total %lld\\n", (long long)rs_shm_total_bytes(16, 4, 1000, 1000));\n'
                      '    return 0;\n}\n')
    binary = tmp_path / "offsets"
    subprocess.run(["gcc", "-std=c11", "-Wall", "-Werror", "-I", str(HEADER_C.parent), "-o", str(binary),
                    str(source)], check=True)
    printed = dict(line.split() for line in subprocess.run([str(binary)], capture_output=True, text=True,
                                                           check=True).stdout.splitlines())
    for name, word in fields.items():
        assert int(printed[name]) == word * sl.WORD, name
    assert int(printed["slot16"]) == sl.slot_words(16)
    assert int(printed["total"]) == sl.Geometry(10_000.0, 16, 4, 1000, 1000).total_bytes
    # the C header's enums are the Python constants
    text = HEADER_C.read_text()
    for name, value in (("RS_WRITER_STREAMING", sl.WRITER_STREAMING), ("RS_WRITER_ENDED", sl.WRITER_ENDED),
                        ("RS_READ_TORN", sr.READ_TORN), ("RS_READ_OVERWRITTEN", sr.READ_OVERWRITTEN),
                        ("RS_SHM_SLOT_VALUES", sl.SLOT_VALUES)):
        assert f"{name} = {value}" in text or f"{name} {value}" in text, name


def _ring(slots=4, channels=3):
    data = np.zeros((slots, sl.slot_words(channels)), dtype=np.int64)
    return data, data.view(np.float64)


def test_a_whole_block_reads_back_with_its_index_and_stamp():
    ring_i, ring_f = _ring()
    sr.write_slot(ring_i, ring_f, 1, 70, 123_456, np.array([1.5, -2.0, np.pi]), True)
    values, meta = np.zeros(3), np.zeros(2, dtype=np.int64)
    assert sr.read_slot(ring_i, ring_f, 1, values, meta) == sr.READ_OK
    assert list(meta) == [70, 123_456]
    assert list(values) == [1.5, -2.0, np.pi]


def test_a_block_published_but_never_finished_reads_torn():
    ring_i, ring_f = _ring()
    sr.write_slot(ring_i, ring_f, 1, 0, 0, np.ones(3), True)
    sr.write_slot(ring_i, ring_f, 2, 1, 0, np.ones(3), False)  # the end stamp is never written
    assert sr.read_slot(ring_i, ring_f, 2, np.zeros(3), np.zeros(2, dtype=np.int64)) == sr.READ_TORN


def test_a_block_the_writer_lapped_reads_overwritten():
    ring_i, ring_f = _ring(slots=4)
    for k in range(1, 6):  # block 5 lands in block 1's slot
        sr.write_slot(ring_i, ring_f, k, k - 1, 0, np.full(3, float(k)), True)
    assert sr.read_slot(ring_i, ring_f, 1, np.zeros(3), np.zeros(2, dtype=np.int64)) == sr.READ_OVERWRITTEN
    values = np.zeros(3)
    assert sr.read_slot(ring_i, ring_f, 5, values, np.zeros(2, dtype=np.int64)) == sr.READ_OK
    assert list(values) == [5.0] * 3


def test_a_block_the_writer_began_to_overwrite_during_the_copy_reads_overwritten():
    # the state a reader meets when the writer stored block k + slots's begin stamp while it copied: the end
    # stamp it checked first still says k
    ring_i, ring_f = _ring(slots=4)
    sr.write_slot(ring_i, ring_f, 2, 1, 0, np.ones(3), True)
    ring_i[1, sl.SLOT_BEGIN] = 6
    assert sr.read_slot(ring_i, ring_f, 2, np.zeros(3), np.zeros(2, dtype=np.int64)) == sr.READ_OVERWRITTEN


def test_a_segment_made_by_the_daq_is_attached_and_read_by_the_rig_pc(layout, shm_path):
    geometry = sl.geometry_for(layout, 10_000.0, 0.1)
    daq = sl.create(shm_path, layout, geometry)
    try:
        assert (os.stat(shm_path).st_mode & 0o777) == 0o660
        assert shm_path.stat().st_size == geometry.total_bytes
        rig = sl.attach(shm_path, layout, 10_000.0)
        sr.write_slot(daq.in_i64, daq.in_f64, 1, 42, 7, np.arange(16.0), True)
        sr.publish(daq.header, sl.H_IN_PUBLISHED, 1)
        assert sr.published(rig.header, sl.H_IN_PUBLISHED) == 1
        values, meta = np.zeros(16), np.zeros(2, dtype=np.int64)
        assert sr.read_slot(rig.in_i64, rig.in_f64, 1, values, meta) == sr.READ_OK
        assert list(values) == list(np.arange(16.0)) and meta[0] == 42
        with pytest.raises(sl.ShmLayoutError, match="another rig PC"):
            sl.attach(shm_path, layout, 10_000.0)  # one reader at a time
        rig.close()
        sl.attach(shm_path, layout, 10_000.0).close()  # the lock went with the first reader
        with pytest.raises(sl.ShmLayoutError, match="another DAQ"):
            sl.create(shm_path, layout, geometry)
    finally:
        daq.close()
    assert not shm_path.exists()  # the DAQ removes its segment


def test_a_segment_of_another_rig_or_version_is_refused_naming_what_differs(layout, shm_path):
    daq = sl.create(shm_path, layout, sl.geometry_for(layout, 5_000.0, 0.1))
    try:
        with pytest.raises(sl.ShmLayoutError, match=r"another rig.*5000 Hz.*10000 Hz"):
            sl.attach(shm_path, layout, 10_000.0)
        daq.header[sl.H_VERSION] = 2
        with pytest.raises(sl.ShmLayoutError, match="layout version 2"):
            sl.attach(shm_path, layout, 5_000.0)
        daq.header[sl.H_VERSION] = sl.LAYOUT_VERSION
        daq.header[sl.H_MAGIC] = struct.unpack("<q", b"NOTOURS!")[0]
        with pytest.raises(sl.ShmLayoutError, match="not a rotorsense segment"):
            sl.attach(shm_path, layout, 5_000.0)
    finally:
        daq.close()


def test_missing_short_ended_and_orphaned_segments_are_refused(layout, shm_path):
    with pytest.raises(sl.ShmLayoutError, match="no shared-memory segment"):
        sl.attach(shm_path, layout, 10_000.0)
    shm_path.write_bytes(b"\0" * 100)
    with pytest.raises(sl.ShmLayoutError, match="100 bytes"):
        sl.attach(shm_path, layout, 10_000.0)
    shm_path.unlink()
    daq = sl.create(shm_path, layout, sl.geometry_for(layout, 10_000.0, 0.1))
    try:
        daq.header[sl.H_WRITER_STATE] = sl.WRITER_ENDED
        with pytest.raises(sl.ShmLayoutError, match="has ended its stream"):
            sl.attach(shm_path, layout, 10_000.0)
        daq.header[sl.H_WRITER_STATE] = sl.WRITER_STREAMING
        gone = _dead_pid()
        daq.header[sl.H_WRITER_PID] = gone
        with pytest.raises(sl.ShmLayoutError, match=f"pid {gone}.*is gone"):
            sl.attach(shm_path, layout, 10_000.0)
        sl.create(shm_path, layout, sl.geometry_for(layout, 10_000.0, 0.1)).close()  # a dead DAQ's is replaced
    finally:
        daq.close()


def _dead_pid():
    """The pid of a process that has ended (and been reaped)."""
    child = subprocess.Popen(["true"])
    child.wait()
    return child.pid


def test_a_file_that_is_not_a_segment_is_refused_never_removed(layout, shm_path, tmp_path):
    shm_path.write_text("someone's notes\n")
    with pytest.raises(sl.ShmLayoutError, match="exists and is not a rotorsense segment"):
        sl.create(shm_path, layout, sl.geometry_for(layout, 10_000.0, 0.1))
    assert shm_path.read_text() == "someone's notes\n"
    shm_path.unlink()
    folder = tmp_path / "a-folder"
    folder.mkdir()
    with pytest.raises(sl.ShmLayoutError, match="not a regular file"):
        sl.create(folder, layout, sl.geometry_for(layout, 10_000.0, 0.1))
    assert folder.is_dir()


def test_a_segment_still_being_made_is_not_ready_and_one_without_room_is_refused(layout, shm_path):
    shm_path.write_bytes(b"\0" * sl.HEADER_BYTES)  # a DAQ between its open and its magic
    with pytest.raises(sl.ShmNotReadyError, match="no magic yet"):
        sl.attach(shm_path, layout, 10_000.0)
    shm_path.unlink()
    free = os.statvfs("/dev/shm").f_bavail * os.statvfs("/dev/shm").f_frsize
    rings_s = 2 * free / (10_000.0 * 8 * (sl.slot_words(16) + sl.slot_words(4)))  # twice what /dev/shm holds
    with pytest.raises(sl.ShmLayoutError, match=r"no room for a segment of .* MiB free\): shorter rings"):
        sl.create(shm_path, layout, sl.geometry_for(layout, 10_000.0, rings_s))
    assert not shm_path.exists()


STOP_WORD = 40  # the racing test's own header word: the writer tells the reader it is done


@njit(nogil=True, cache=True)
def _write_blocks(header, ring_i64, ring_f64, values, reads, counts, min_reads, max_blocks):
    """Write blocks until the reader has made ``min_reads`` reads and seen a block overwritten under it (or
    ``max_blocks``), then tell it to stop."""
    while sr.published(reads, 1) == 0:  # the reader runs
        pass
    k = 0
    while k < max_blocks:
        k += 1
        for j in range(values.shape[0]):
            values[j] = k + j / 1000.0
        sr.write_slot(ring_i64, ring_f64, k, k, k, values, True)
        sr.publish(header, sl.H_IN_PUBLISHED, k)
        if k % 1024 == 0 and sr.published(reads, 0) >= min_reads and counts[2] > 0:
            break
    sr.publish(header, STOP_WORD, 1)
    return k


@njit(nogil=True, cache=True)
def _read_blocks(header, ring_i64, ring_f64, values, meta, counts, reads):
    """Copy the newest block, or one to three behind it, over and over: counts [whole, torn, overwritten, whole
    blocks whose values are not block k's]; ``reads[0]`` the reads so far, ``reads[1]`` set once running."""
    sr.publish(reads, 1, 1)
    while sr.published(header, STOP_WORD) == 0:
        newest = sr.published(header, sl.H_IN_PUBLISHED)
        if newest < 4:
            continue
        k = newest - (newest % 4)  # 0 to 3 behind the newest: 3 behind is the slot the writer fills next
        status = sr.read_slot(ring_i64, ring_f64, k, values, meta)
        counts[status] += 1
        if status == sr.READ_OK:
            for j in range(values.shape[0]):
                if values[j] != meta[0] + j / 1000.0 or meta[0] != k:
                    counts[3] += 1
                    break
        sr.publish(reads, 0, reads[0] + 1)


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="the race needs two cores")
def test_a_reader_racing_a_writer_on_two_cores_never_takes_a_mixed_block():
    """The sequence lock under real concurrency: a writer thread laps a ring of 4 slots while a reader thread
    copies slots the writer is rewriting, until the reader has made 200 000 reads; every block the reader
    calls whole holds exactly one block's values (a mixed copy would be counted: a reader without the begin
    check takes tens of thousands), and the race is real (blocks were overwritten mid-copy)."""
    import threading

    channels = 16
    header = np.zeros(64, dtype=np.int64)
    ring_i64 = np.zeros((4, sl.slot_words(channels)), dtype=np.int64)
    ring_f64 = ring_i64.view(np.float64)
    counts = np.zeros(4, dtype=np.int64)
    reads = np.zeros(2, dtype=np.int64)
    scratch = (np.zeros(64, dtype=np.int64), np.zeros_like(ring_i64))
    _write_blocks(scratch[0], scratch[1], scratch[1].view(np.float64), np.zeros(channels), np.ones(2, np.int64),
                  np.ones(4, np.int64), 0, 1)
    stopped = np.zeros(64, dtype=np.int64)
    stopped[STOP_WORD] = 1
    _read_blocks(stopped, scratch[1], scratch[1].view(np.float64), np.zeros(channels), np.zeros(2, np.int64),
                 np.zeros(4, np.int64), np.zeros(2, np.int64))  # both compiled before the race
    reader = threading.Thread(target=_read_blocks, args=(header, ring_i64, ring_f64, np.zeros(channels),
                                                         np.zeros(2, dtype=np.int64), counts, reads))
    reader.start()
    _write_blocks(header, ring_i64, ring_f64, np.zeros(channels), reads, counts, 200_000, 500_000_000)
    reader.join(timeout=120)
    assert not reader.is_alive()
    whole, torn, overwritten, mixed = counts
    assert mixed == 0 and torn == 0  # the writer finishes every block: nothing is torn, nothing mixed
    # both outcomes happen, so the check is real: on a busy host (a suite beside other work) the reader got 965
    # whole blocks of 200 000 once, the rest overwritten; a hundred checked whole blocks prove the point
    assert whole > 100 and overwritten > 0, counts


def test_a_python_reader_away_longer_than_the_watchdog_resyncs_to_the_newest(layout, shm_path):
    """ShmDriver.read(): blocks written with a stamp older than the watchdog while the reader was away are
    passed over (skipped), the indices the DAQ never wrote are lost, and the sync is logged."""
    from drivers.shm import ShmDriver

    daq = sl.create(shm_path, layout, sl.geometry_for(layout, 10_000.0, 0.1))
    daq.header[sl.H_WRITER_STATE] = sl.WRITER_STREAMING
    values = np.zeros(len(layout.link_channels))
    now = time.monotonic_ns()

    def write(k, index, stamp_ns):
        sr.write_slot(daq.in_i64, daq.in_f64, k, index, stamp_ns, values, True)
        sr.publish(daq.header, sl.H_IN_PUBLISHED, k)

    try:
        with ShmDriver(10_000.0, layout, path=shm_path, watchdog_s=0.1, give_up_s=1.0) as driver:
            for k in range(1, 6):
                write(k, 100 + k, now)
            driver.read()  # joins at block 5 (sample 105), 4 skipped
            for k in range(6, 41):  # written while the reader was away: 1 s old
                write(k, 100 + k, now - 1_000_000_000)
            for k in range(41, 51):  # then the DAQ skipped 7 indices (a gap of its own) and wrote fresh ones
                write(k, 107 + k, time.monotonic_ns())
            frame = driver.read()
            counts = driver.counts()
            log = driver.summary()["sync_log"]
    finally:
        daq.close()
    assert frame[layout.link_frame.time] * 10_000.0 == pytest.approx(157)  # the newest block's sample
    # blocks 6-49 passed over (block 50 is read); of the 51 indices 106-156 between the samples read, those
    # 44 blocks held 106-140 and 148-156, the DAQ never wrote 141-147
    assert counts["syncs"] == 2 and counts["samples_skipped"] == 4 + 44
    assert counts["samples_lost"] == 7 and counts["gaps"] == 0
    assert log[1] == {"first_sample": 157, "samples_skipped": 44, "samples_lost": 7}


def test_a_daq_killed_while_making_its_segment_leaves_nothing_in_the_way(layout, shm_path):
    """The segment is made under PATH.making-PID and linked whole: what a DAQ killed meanwhile leaves is that
    name only, never a half-made PATH, and the next DAQ removes it."""
    abandoned = Path(f"{shm_path}.making-{_dead_pid()}")
    abandoned.write_bytes(b"\0" * 100)
    daq = sl.create(shm_path, layout, sl.geometry_for(layout, 10_000.0, 0.1))
    try:
        assert not abandoned.exists() and not Path(f"{shm_path}.making-{os.getpid()}").exists()
        reader = sl.attach(shm_path, layout, 10_000.0)  # whole from the moment it is there
        reader.close()
    finally:
        daq.close()
    assert not shm_path.exists()
