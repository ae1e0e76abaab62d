"""Sums for rotation-synchronous (1X) least-squares fits over consecutive windows, in one pass (numba).

For windows ``k`` of rows ``bounds[k] .. bounds[k + 1] - 1`` and the model
``x ~ c + a cos(theta) + b sin(theta)`` per channel, the normal equations
need, per window, the basis sums (rows, sum cos, sum sin, sum cos^2,
sum cos sin, sum sin^2) and, per channel, sum x, sum x cos, sum x sin and
sum x^2 for the variance. :func:`window_sums` gathers them in one pass over
the rows; non-finite samples are left out and counted, so a caller can
refuse that channel's fit in that window. diag.phasors solves the systems.
"""

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def window_sums(theta_rad, signals, centre, bounds, basis, moments, nonfinite):
    """Fill the per-window sums of consecutive windows.

    ``theta_rad`` (n,) the shaft angle (wrapped or not); ``signals`` (n, channels), taken about
    ``centre`` (channels,), best each channel's level (the sum of x^2 then does not cancel an offset),
    so x = signal - centre below; ``bounds`` (windows + 1,) int64 row
    indices, increasing, the last at most n; outputs, overwritten: ``basis`` (windows, 6) float64
    [rows, sum cos, sum sin, sum cos^2, sum cos sin, sum sin^2], ``moments`` (windows, 4, channels)
    [sum x, sum x cos, sum x sin, sum x^2] over the finite samples, ``nonfinite`` (windows, channels)
    int64 samples left out (a row whose angle is not finite counts in every channel).
    """
    channels = signals.shape[1]
    for k in range(bounds.shape[0] - 1):
        for j in range(6):
            basis[k, j] = 0.0
        for m in range(4):
            for ch in range(channels):
                moments[k, m, ch] = 0.0
        for ch in range(channels):
            nonfinite[k, ch] = 0
        for row in range(bounds[k], bounds[k + 1]):
            if not np.isfinite(theta_rad[row]):  # no angle, no basis: the row is left out, in every channel
                for ch in range(channels):
                    nonfinite[k, ch] += 1
                continue
            c = math.cos(theta_rad[row])
            s = math.sin(theta_rad[row])
            basis[k, 0] += 1.0
            basis[k, 1] += c
            basis[k, 2] += s
            basis[k, 3] += c * c
            basis[k, 4] += c * s
            basis[k, 5] += s * s
            for ch in range(channels):
                x = signals[row, ch] - centre[ch]
                if np.isfinite(x):
                    moments[k, 0, ch] += x
                    moments[k, 1, ch] += x * c
                    moments[k, 2, ch] += x * s
                    moments[k, 3, ch] += x * x
                else:
                    nonfinite[k, ch] += 1
