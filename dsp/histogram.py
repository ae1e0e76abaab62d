"""Log-binned histograms of nanosecond durations, filled inside compiled loops (8 bins per octave).

The loop's compute time and wake lateness, and a link's input-to-output latency, go into 256 bins
covering 1 ns to about 4 s; :func:`percentiles_us` reads a quantile back as its bin's upper edge (up to
9 % high), ``None`` for an empty histogram.
"""

import math

import numpy as np
from numba import njit

HIST_BINS = 256
HIST_PER_OCTAVE = 8


# 2^(j/8), j = 1..7: the bin edges within an octave
_EDGES_IN_OCTAVE = 2.0 ** (np.arange(1, HIST_PER_OCTAVE) / HIST_PER_OCTAVE)


@njit(cache=True, nogil=True)
def histogram_bin(nanoseconds):
    """Log-binned index, 8 bins per octave of nanoseconds: floor(8 log2(ns)), 0 below 1 ns, capped.

    Without a logarithm (it costs a tick more than the rest of the statistics): the octave from
    the exponent, the bin within it by comparing the mantissa with the edges 2^(j/8).
    """
    if nanoseconds < 1:
        return 0
    mantissa, exponent = math.frexp(float(nanoseconds))  # ns = mantissa 2^exponent, mantissa in [0.5, 1)
    fraction = 2.0 * mantissa
    index = HIST_PER_OCTAVE * (exponent - 1)
    for edge in _EDGES_IN_OCTAVE:
        if fraction >= edge:
            index += 1
    return min(index, HIST_BINS - 1)


def percentiles_us(histogram, quantiles=(0.5, 0.99, 0.999, 0.9999), max_us=None):
    """Upper bin edges (us) at the given quantiles of a log-binned histogram; None if empty.

    A bin's upper edge can lie above every value in it; given the largest value seen (``max_us``), each
    percentile is capped there, so none is ever printed above the max."""
    total = histogram.sum()
    if total == 0:
        return [None] * len(quantiles)
    cumulative = np.cumsum(histogram) / total
    edges = 2.0 ** ((np.arange(histogram.size) + 1) / HIST_PER_OCTAVE) / 1e3
    values = [float(edges[np.searchsorted(cumulative, q)]) for q in quantiles]
    return values if max_us is None else [min(value, float(max_us)) for value in values]
