"""Single-producer / single-consumer ring buffers between the compiled loop and Python threads.

A ring is a preallocated (capacity, width) float64 array and a monotonically
increasing write counter (int64, never wraps in practice: 2^63 ticks at
10 kHz is 29 million years). The producer (the loop, compiled) writes a row
at ``counter % capacity`` and then publishes it by incrementing the counter.
The consumer remembers how far it has read; if the producer has lapped it,
the consumer knows exactly how many rows it lost, and it re-checks the
counter after copying, so rows overwritten *while* it copied are counted as
lost too, never delivered torn. A lapped reader also gives up the oldest
surviving row: the producer may be writing into its slot at that moment.

Memory ordering: the data store must become visible before the counter
store. x86-64 keeps stores in order (TSO), and :func:`publish` also emits an
LLVM release fence, which is free on x86 and a barrier on ARM. The consumer
side is Python (numpy copies), which issues no acquire fence: on ARM a
reader could in principle see the new counter before the row. rotorsense
targets x86-64 rig PCs; on ARM treat the last row of each read as suspect
(or read one row behind), which this module does not do for you.
"""

import numpy as np
from numba import njit

from dsp._checks import require
from dsp.ordering import release_fence


@njit(cache=True, nogil=True)
def publish(counter):
    """Make the rows written so far visible: release fence, then counter += 1."""
    release_fence()
    counter[0] += 1


@njit(cache=True, nogil=True)
def push_row(data, counter, values):
    """Write ``values`` (width,) as the next row and publish it."""
    row = counter[0] % data.shape[0]
    for column in range(data.shape[1]):
        data[row, column] = values[column]
    publish(counter)


class Ring:
    """A ring of ``capacity`` rows of ``width`` float64 values, named columns optional."""

    def __init__(self, capacity, width, columns=None):
        require(int(capacity) >= 2, f"capacity must be >= 2, got {capacity}")
        require(int(width) >= 1, f"width must be >= 1, got {width}")
        if columns is not None:
            require(len(columns) == int(width), f"columns must name all {width} columns, got {len(columns)}")
        self.data = np.zeros((int(capacity), int(width)))
        self.counter = np.zeros(1, dtype=np.int64)
        # How far the tracking reader (the recorder) has consumed: lets a producer that may
        # wait (the sim at --pace fast) apply backpressure instead of lapping it.
        self.consumed = np.zeros(1, dtype=np.int64)
        self.columns = list(columns) if columns is not None else None

    @property
    def capacity(self):
        return self.data.shape[0]

    @property
    def produced(self):
        return int(self.counter[0])

    def reader(self, tracks_consumption=False):
        return RingReader(self, tracks_consumption=tracks_consumption)


class RingReader:
    """The consumer side; keeps its own position, counts what it lost."""

    def __init__(self, ring, start_at_now=False, tracks_consumption=False):
        self.ring = ring
        self.tracks_consumption = tracks_consumption
        self.position = ring.produced if start_at_now else 0
        self.lost = 0
        self.delivered = 0

    def read(self, max_rows=None):
        """Copy the rows published since the last read: returns (rows (k, width), lost_now)."""
        data, capacity = self.ring.data, self.ring.capacity
        end = int(self.ring.counter[0])
        lost = max(0, end - self.position - capacity)
        start = self.position + lost
        if max_rows is not None:
            end = min(end, start + int(max_rows))
        rows = np.take(data, np.arange(start, end) % capacity, axis=0)
        # Rows the producer overwrote while we copied are not trusted. The producer writes
        # row `after` (into the slot of row `after - capacity`) before publishing it, so that
        # row may be half-overwritten too: hence the + 1.
        after = int(self.ring.counter[0])
        overwritten = max(0, after + 1 - capacity - start)
        if overwritten:
            overwritten = min(overwritten, rows.shape[0])
            rows = rows[overwritten:]
            lost += overwritten
            start += overwritten
        self.position = start + rows.shape[0]
        if self.tracks_consumption:
            self.ring.consumed[0] = self.position
        self.lost += lost
        self.delivered += rows.shape[0]
        return rows, lost
