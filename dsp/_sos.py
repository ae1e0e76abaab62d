"""Shared handling of second-order-section arrays for :mod:`dsp.iir` and :mod:`dsp.ppf`.

An ``sos`` array has shape (sections, 6), rows ``[b0, b1, b2, a0, a1, a2]``
as in ``scipy.signal``; rows are normalised here to ``a0 == 1``.
The state of C channels is ``zi`` of shape (C, sections, 2), the transposed
direct form II state that ``scipy.signal.sosfilt`` uses.
"""

import numpy as np

from dsp._checks import real_array, require, signal_2d


def checked_sos(sos, name="sos"):
    """``sos`` as a C-contiguous (sections, 6) float64 array with a0 == 1."""
    array = real_array(sos, name, ndim=(1, 2))
    if array.ndim == 1:
        array = array[None, :]
    require(array.shape[1] == 6, f"{name} must have shape (sections, 6), got {array.shape}")
    a0 = array[:, 3]
    require(bool(np.all(a0 != 0.0)), f"{name}[:, 3] (a0) must be non-zero in every section")
    return np.ascontiguousarray(array / a0[:, None])


def make_state(sos, channels=1):
    """Zeroed state (channels, sections, 2) for ``sos``."""
    sos = checked_sos(sos)
    require(int(channels) >= 1, f"channels must be >= 1, got {channels}")
    return np.zeros((int(channels), sos.shape[0], 2))


def reset(state):
    """Clear an sos state in place."""
    state[:] = 0.0


def check_state(state, sos, channels):
    require(
        isinstance(state, np.ndarray) and state.shape == (channels, sos.shape[0], 2),
        f"state must have shape (channels, sections, 2) = ({channels}, {sos.shape[0]}, 2), "
        f"got {getattr(state, 'shape', None)}",
    )
    require(state.dtype == np.float64 and state.flags.c_contiguous, "state must be C-contiguous float64")


def run_over(run_kernel, sos, x, state, name="sos"):
    """Validate, make or check the state, and run ``run_kernel(sos, state, x2d, y2d)``.

    ``x`` (n,) or (n, channels); returns y of the same shape.
    """
    sos = checked_sos(sos, name)
    samples, was_1d = signal_2d(x)
    if state is None:
        state = make_state(sos, samples.shape[1])
    check_state(state, sos, samples.shape[1])
    out = np.empty_like(samples)
    run_kernel(sos, state, samples, out)
    return out[:, 0] if was_1d else out
