"""SPSC rings: delivered + lost = produced, in order, also with a slow reader on another thread."""

import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from rt.rings import Ring, RingReader, push_row


@njit(cache=True, nogil=True)
def produce(data, counter, first, count):
    row = np.empty(data.shape[1])
    for k in range(count):
        row[0] = first + k
        push_row(data, counter, row)


def check_sequence(chunks, produced, lost):
    values = np.concatenate([c[:, 0] for c in chunks]) if chunks else np.zeros(0)
    assert values.size + lost == produced
    assert np.all(np.diff(values) > 0), "rows must come in order"
    return values


@settings(max_examples=30, deadline=None)
@given(capacity=st.integers(2, 4096), steps=st.lists(st.tuples(st.integers(0, 9000), st.integers(1, 5000)),
                                                       min_size=1, max_size=40))
def test_interleaved_producer_and_reader_account_for_every_row(capacity, steps):
    ring = Ring(capacity, 2)
    reader = RingReader(ring)
    produced, chunks = 0, []
    for pushed, readable in steps:
        produce(ring.data, ring.counter, produced, pushed)
        produced += pushed
        rows, _ = reader.read(readable)
        chunks.append(rows)
    rows, _ = reader.read()
    chunks.append(rows)
    values = check_sequence(chunks, produced, reader.lost)
    if values.size:
        assert values[-1] == produced - 1  # the newest row is never lost at the end


def test_ten_million_rows_with_a_randomly_slow_reader_on_another_thread():
    ring = Ring(8192, 1)
    reader = RingReader(ring)
    total = 10_000_000
    produce(ring.data, ring.counter, 0, 10)  # compile before timing matters
    ring.counter[0] = 0
    writer = threading.Thread(target=produce, args=(ring.data, ring.counter, 0, total))
    rng = np.random.default_rng(4)
    chunks = []
    writer.start()
    while writer.is_alive():
        rows, _ = reader.read(int(rng.integers(1, 20000)))
        chunks.append(rows)
        if rng.random() < 0.3:
            time.sleep(float(rng.uniform(0, 0.002)))
    writer.join()
    while reader.position < ring.produced:
        chunks.append(reader.read()[0])
    values = check_sequence(chunks, total, reader.lost)
    assert reader.delivered + reader.lost == total
    assert values[-1] == total - 1
    assert np.all(values == np.round(values))  # never a torn or stale row


def test_bad_geometry_is_refused():
    with pytest.raises(ValueError, match="capacity must be >= 2"):
        Ring(1, 1)
    with pytest.raises(ValueError, match="columns must name all 2 columns"):
        Ring(4, 2, columns=["a"])
