"""Numerical primitives shared by the kernels: denormal flushing, the transposed-form FIR, the biquad.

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

import numpy as np
from numba import njit

FLUSH_BELOW = 1e-200


@njit(cache=True, nogil=True)
def flush(value):
    """Return ``value``, or 0.0 when ``|value| < FLUSH_BELOW`` (NaN passes through)."""
    if abs(value) < FLUSH_BELOW:
        return 0.0
    return value


# ---------------------------------------------------------------------------
# FIR in transposed form
# ---------------------------------------------------------------------------
#
# y[n] = sum_k taps[k] x[n - k]. The direct form keeps the inputs and takes a dot
# product per sample: a reduction, which the compiler may not reorder (nor so
# vectorise) without fast-math, and fast-math would make the rounding depend on
# the CPU's vector width. The transposed form keeps the partial sums of the
# coming outputs instead: each new input is added into them, scaled by the
# taps (an elementwise update of contiguous memory, vectorised as it stands and
# rounded the same way on every CPU), and the oldest partial sum is complete:
# that is the output. Each output is summed from its oldest input to its newest.
#
# Layout: one circular row of L partial sums per filtered signal and a position
# p in [0, L): the partial sum of the output p + k lives at column (p + k) mod L.
# An update touches two contiguous stretches, [p, L) and [0, p); the output is
# column p, which is then cleared for the output L samples later.
#
# Flushing: the inputs are flushed (``flush``) before they enter, so every
# product is a multiple of ulp(FLUSH_BELOW |tap|) ~ 2e-16 FLUSH_BELOW |tap|,
# and so is every partial sum however they cancel: with |tap| > 1e-90 that
# is above the subnormal range (2.2e-308). Filter taps are nowhere near.
#
# Both helpers are inlined into their callers (``inline="always"``): a call
# per filter and sample costs a short filter more than its arithmetic.


@njit(cache=True, nogil=True, inline="always")
def accumulate(taps, tap_row, partial, row, position, value):
    """``partial[row, (position + k) mod L] += taps[tap_row, k] * value`` for every k < L = taps.shape[1]."""
    length = np.uint64(taps.shape[1])
    start = np.uint64(position)  # unsigned: no negative-index wraparound, so both stretches vectorise
    first = length - start
    for k in range(first):
        partial[row, start + k] += taps[tap_row, k] * value
    for k in range(first, length):
        partial[row, k - first] += taps[tap_row, k] * value


@njit(cache=True, nogil=True, inline="always")
def take_output(partial, row, position):
    """The complete output at ``position`` of ``partial[row]``; the slot is cleared for the output L samples on."""
    value = partial[row, position]
    partial[row, position] = 0.0
    return value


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
