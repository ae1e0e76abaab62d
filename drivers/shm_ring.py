"""Writing and reading one slot of a shared-memory ring (drivers.shm_layout), compiled, lock-free.

Each ring has one writer and one reader, in two processes. Slot ``k`` (the
k-th block written, from 1) lives at row ``(k - 1) % slots``. The rules:

Writer (:func:`write_slot`, :func:`publish`)::

    begin = k;  release fence;  index, stamp, values;  release fence;  end = k;
    release fence;  published = k

Reader (:func:`read_slot`)::

    k <= published (acquire)?  end == k?  acquire fence;  copy index, stamp, values;
    acquire fence;  begin == k?

The stamps are a sequence lock: a reader that saw ``end == k`` saw all of
block k's words (they were stored before it); if ``begin`` is still ``k``
after the copy, the writer has not started overwriting the slot (its next
use, block ``k + slots``, stores ``begin`` before any value). So a block is:

- whole: ``end == begin == k`` (``READ_OK``);
- overwritten (``READ_OVERWRITTEN``): ``end > k`` before the copy, or
  ``begin != k`` after it: the reader was lapped, the block is lost;
- torn (``READ_TORN``): published but ``end < k``: the writer published a
  block it never finished (a DAQ that crashed mid-write, or the fake DAQ's
  injected corruption).

numba has no atomics: the fences are LLVM ``fence`` instructions
(:mod:`dsp.ordering`), which the optimiser never moves a load or store
across, and aligned 64-bit loads and stores are single instructions on
x86-64 and AArch64, so a stamp is never seen half-written.
"""

from numba import njit

from drivers.shm_layout import SLOT_BEGIN, SLOT_INDEX, SLOT_STAMP_NS, SLOT_VALUES
from dsp.ordering import acquire_fence, release_fence

READ_OK, READ_TORN, READ_OVERWRITTEN = 0, 1, 2


@njit(cache=True, nogil=True)
def write_slot(ring_i64, ring_f64, k, index, stamp_ns, values, complete):
    """Write block ``k`` (sample ``index``, the writer's clock ``stamp_ns``, ``values`` (channels,)).

    ``complete`` False leaves the end stamp as it was: a torn block (fault injection only)."""
    channels = values.shape[0]
    slot = (k - 1) % ring_i64.shape[0]
    ring_i64[slot, SLOT_BEGIN] = k
    release_fence()
    ring_i64[slot, SLOT_INDEX] = index
    ring_i64[slot, SLOT_STAMP_NS] = stamp_ns
    for j in range(channels):
        ring_f64[slot, SLOT_VALUES + j] = values[j]
    release_fence()
    if complete:
        ring_i64[slot, SLOT_VALUES + channels] = k


@njit(cache=True, nogil=True)
def publish(header, word, k):
    """Make blocks up to ``k`` visible to the reader (``header[word] = k`` after a release fence)."""
    release_fence()
    header[word] = k


@njit(cache=True, nogil=True)
def published(header, word):
    """How many blocks the writer has published (then an acquire fence: the slots' loads come after)."""
    k = header[word]
    acquire_fence()
    return k


@njit(cache=True, nogil=True)
def read_slot(ring_i64, ring_f64, k, values, meta):
    """Copy block ``k`` into ``values`` (channels,) and ``meta`` (index, stamp ns); READ_OK, READ_TORN or
    READ_OVERWRITTEN (then ``values`` and ``meta`` are not to be used)."""
    channels = values.shape[0]
    slot = (k - 1) % ring_i64.shape[0]
    end = ring_i64[slot, SLOT_VALUES + channels]
    acquire_fence()
    if end > k:
        return READ_OVERWRITTEN
    if end != k:
        return READ_TORN
    meta[0] = ring_i64[slot, SLOT_INDEX]
    meta[1] = ring_i64[slot, SLOT_STAMP_NS]
    for j in range(channels):
        values[j] = ring_f64[slot, SLOT_VALUES + j]
    acquire_fence()
    if ring_i64[slot, SLOT_BEGIN] != k:
        return READ_OVERWRITTEN
    return READ_OK


@njit(cache=True, nogil=True)
def slot_stamp(ring_i64, k):
    """The writer's clock (ns) in block ``k``'s slot as it is now (a hint: the slot may be mid-rewrite)."""
    return ring_i64[(k - 1) % ring_i64.shape[0], SLOT_STAMP_NS]


# The rig PC's counters (int64), kept by the compiled loop (rt.shm_loop.run_shm_loop) and ShmDriver.read():
# samples taken fresh, samples lost (indices never taken: dropped by the DAQ, torn, overwritten, a stall),
# gaps, blocks whose index came again or too late (duplicates, reordered), torn blocks, blocks overwritten
# before they were read (the reader lapped), blocks passed over to sync to the newest, syncs, command blocks
# written, the DAQ index the run started at, the index expected next, why the run ended (ENDED_*), the largest
# DAQ-write-to-command latency (ns), gaps longer than the watchdog bridged by one marked row.
R_RECEIVED, R_LOST, R_GAPS, R_DUPLICATES, R_TORN, R_OVERWRITTEN, R_SKIPPED, R_SYNCS, R_COMMANDS, R_FIRST_SAMPLE, \
    R_NEXT_INDEX, R_ENDED, R_LATENCY_MAX_NS, R_JUMPS = range(14)
READER_COUNTERS = 14
ENDED_RUNNING, ENDED_TICKS, ENDED_STOP, ENDED_WRITER, ENDED_SILENCE = range(5)
SYNC_LOG_ROWS = 64  # sync log (rows, 3) int64: DAQ index started at, blocks skipped, samples lost at that sync


def sync_log_append(log, count, first_sample, skipped, lost):
    """Append one sync to the log (the newest ``SYNC_LOG_ROWS`` kept); returns the new count."""
    row = count % log.shape[0]
    log[row, 0] = first_sample
    log[row, 1] = skipped
    log[row, 2] = lost
    return count + 1


sync_log_append = njit(cache=True, nogil=True)(sync_log_append)


def warm():
    """Compile the slot functions for a ring's array types on scratch arrays (from numba's cache when warm):
    a reader that compiled them at its first read of a live stream would lose the samples of the compile."""
    import numpy as np

    header = np.zeros(64, dtype=np.int64)
    ring = np.zeros((2, 8), dtype=np.int64)
    values, meta = np.zeros(3), np.zeros(2, dtype=np.int64)
    write_slot(ring, ring.view(np.float64), 1, 0, 0, values, True)
    publish(header, 1, 1)
    published(header, 1)
    read_slot(ring, ring.view(np.float64), 1, values, meta)
    slot_stamp(ring, 1)
    sync_log_append(np.zeros((SYNC_LOG_ROWS, 3), dtype=np.int64), 0, 0, 0, 0)
