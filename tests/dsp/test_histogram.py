"""The log-binned histograms: the bin of a duration is floor(8 log2(ns)), read back as its upper edge."""

import numpy as np

from dsp.histogram import HIST_BINS, histogram_bin, percentiles_us


def test_the_bin_is_floor_of_eight_log2_without_computing_a_logarithm():
    exact_powers = 2 ** np.arange(0, 40)
    near_edges = np.unique(np.round(2.0 ** (np.arange(8, 300) / 8.0)).astype(np.int64))
    spread = np.unique(np.logspace(0, 11, 20_000).astype(np.int64))
    for values in (np.arange(1, 3000), exact_powers, near_edges, near_edges - 1, near_edges + 1, spread):
        values = values[values >= 1]
        expected = np.minimum(np.floor(8 * np.log2(values.astype(float))).astype(int), HIST_BINS - 1)
        got = np.array([histogram_bin(int(v)) for v in values])
        np.testing.assert_array_equal(got, expected)


def test_below_one_ns_and_beyond_the_last_bin_are_clamped():
    assert histogram_bin(0) == 0 and histogram_bin(-5) == 0
    assert histogram_bin(2 ** 40) == HIST_BINS - 1


def test_a_percentile_is_the_upper_edge_of_its_bin():
    histogram = np.zeros(HIST_BINS, dtype=np.int64)
    histogram[histogram_bin(1000)] += 99  # 1 us: bin 79, upper edge 2^(80/8) ns = 1.024 us
    histogram[histogram_bin(1_000_000)] += 1
    p50, p99, p999 = percentiles_us(histogram, (0.5, 0.99, 0.999))
    assert p50 == p99 == 2.0 ** (80 / 8) / 1e3
    assert p999 == 2.0 ** ((histogram_bin(1_000_000) + 1) / 8) / 1e3
    assert percentiles_us(np.zeros(HIST_BINS, dtype=np.int64)) == [None] * 4


def test_a_percentile_never_lies_above_the_max_it_is_given():
    """1000 ns ten times: its bin's upper edge is 2^(80/8) = 1024 ns, above every value; capped at the max."""
    from dsp.histogram import HIST_BINS, histogram_bin, percentiles_us

    counts = np.zeros(HIST_BINS, dtype=np.int64)
    counts[histogram_bin(1000)] = 10
    assert percentiles_us(counts, (0.5, 0.99)) == [1.024, 1.024]  # the edge alone: above the max
    assert percentiles_us(counts, (0.5, 0.99), max_us=1.0) == [1.0, 1.0]
    assert percentiles_us(counts, (0.5,), max_us=5.0) == [1.024]  # a larger max changes nothing
    assert percentiles_us(np.zeros(HIST_BINS, dtype=np.int64), (0.5,), max_us=1.0) == [None]
