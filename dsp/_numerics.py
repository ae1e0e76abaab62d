"""Numerical primitives shared by the kernels: denormal flushing and the dot product.

Subnormal (denormal) float64 numbers, below 2.2e-308, make every arithmetic
operation on them 65-80x slower on x86. A decaying filter state or FxLMS
weight drifts into that range after a signal stops, and the tick then
overruns. Numba offers no flush-to-zero mode, so the kernels flush by hand:
every value they *store* (delay lines, filter states, weights) whose
magnitude is below :data:`FLUSH_BELOW` is replaced by 0.0.

1e-200 is ~190 orders of magnitude below any physical quantity in this
package (SI: metres ~1e-6, coulombs ~1e-4, volts ~1e2) and far enough above
the subnormal range that a stored value times any sane coefficient
(|coef| > 1e-100) stays a normal number. NaN compares False and passes
through unchanged, so flushing never hides a fault.
"""

from numba import njit

FLUSH_BELOW = 1e-200


@njit(cache=True, nogil=True)
def flush(value):
    """Return ``value``, or 0.0 when ``|value| < FLUSH_BELOW`` (NaN passes through)."""
    if abs(value) < FLUSH_BELOW:
        return 0.0
    return value


@njit(cache=True, nogil=True)
def dot_window(taps, buffer, row, start):
    """``sum(taps[k] * buffer[row, start + k])`` over ``k < len(taps)``; buffer is 2-D.

    Four independent accumulators break the add-latency chain; without
    fastmath the compiler may not reorder a single running sum, so this is
    what keeps a 201-tap product near the machine's throughput. The result
    differs from a left-to-right sum only by rounding (~1e-16 relative).
    """
    n = taps.shape[0]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    k = 0
    while k + 4 <= n:
        a0 += taps[k] * buffer[row, start + k]
        a1 += taps[k + 1] * buffer[row, start + k + 1]
        a2 += taps[k + 2] * buffer[row, start + k + 2]
        a3 += taps[k + 3] * buffer[row, start + k + 3]
        k += 4
    while k < n:
        a0 += taps[k] * buffer[row, start + k]
        k += 1
    return (a0 + a1) + (a2 + a3)


@njit(cache=True, nogil=True)
def biquad_df2t(sos, section, state, channel, x):
    """One second-order section in transposed direct form II (as ``scipy.signal.sosfilt``).

    ``sos``: (S, 6) rows ``[b0, b1, b2, a0, a1, a2]`` with ``a0 == 1``;
    ``state``: (C, S, 2) float64, row ``[channel, section]`` updated in place;
    returns the output sample. Indices rather than row views: a view costs a
    reference-count round trip per call, which would dominate a biquad.
    """
    y = sos[section, 0] * x + state[channel, section, 0]
    state[channel, section, 0] = flush(
        sos[section, 1] * x - sos[section, 4] * y + state[channel, section, 1]
    )
    state[channel, section, 1] = flush(sos[section, 2] * x - sos[section, 5] * y)
    return y
