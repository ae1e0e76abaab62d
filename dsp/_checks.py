"""Up-front validation helpers: every failure is a ValueError that names the rule broken."""

import math

import numpy as np


def require(condition, rule):
    """Raise ``ValueError(rule)`` unless ``condition`` holds."""
    if not condition:
        raise ValueError(rule)


def finite_number(value, name):
    """``value`` as a float, or ValueError if it is not a finite real number."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    require(math.isfinite(number), f"{name} must be finite, got {value!r}")
    return number


def positive_number(value, name):
    number = finite_number(value, name)
    require(number > 0.0, f"{name} must be > 0, got {value!r}")
    return number


def frequency_below_nyquist(value, name, rate_hz):
    number = finite_number(value, name)
    require(
        0.0 < number < rate_hz / 2.0,
        f"{name} must lie in (0, rate_hz/2) = (0, {rate_hz / 2.0:g}) Hz, got {value!r}",
    )
    return number


def real_array(values, name, ndim=None, min_length=1, finite=True):
    """``values`` as a C-contiguous float64 array, checked for dimension, length and finiteness."""
    array = np.asarray(values)
    require(
        array.dtype.kind in "biuf",
        f"{name} must be a real numeric array, got dtype {array.dtype}",
    )
    array = np.ascontiguousarray(array, dtype=np.float64)
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        require(
            array.ndim in allowed,
            f"{name} must have {' or '.join(str(d) for d in allowed)} dimension(s), "
            f"got shape {array.shape}",
        )
    require(
        array.ndim > 0 and array.shape[0] >= min_length,
        f"{name} must hold at least {min_length} sample(s) along axis 0, got shape {array.shape}",
    )
    if finite:
        require(bool(np.all(np.isfinite(array))), f"{name} must be finite (no NaN or Inf)")
    return array


def signal_2d(samples, name="x"):
    """A signal of shape (n,) or (n, channels) as (n, channels) float64, plus whether it was 1-D.

    Non-finite samples are allowed: the kernels propagate them, as scipy does,
    and ``reset`` cleans the state afterwards.
    """
    array = real_array(samples, name, ndim=(1, 2), min_length=1, finite=False)
    was_1d = array.ndim == 1
    if was_1d:
        array = array[:, None]
    require(array.shape[1] >= 1, f"{name} must have at least one channel, got shape {array.shape}")
    return np.ascontiguousarray(array), was_1d
