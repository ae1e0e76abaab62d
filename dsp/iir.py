"""Low-latency IIR high-pass for control paths, as second-order sections.

The 201-tap FIR band-pass of :mod:`dsp.fir` delays by 10 ms, i.e. 360 deg at
100 Hz and 1080 deg at 300 Hz: fine for phasor diagnosis (the delay is known
and compensated) but fatal inside a feedback loop such as PPF. A Butterworth
high-pass at the same corner costs a few degrees of phase lead in the band
instead (docs/filters.md compares both).

Kernels: cascade of biquads in transposed direct form II, the same recursion
as ``scipy.signal.sosfilt``, one state row per channel and section.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from dsp import _sos
from dsp._checks import frequency_below_nyquist, positive_number, require
from dsp._numerics import biquad_df2t, flush

make_state = _sos.make_state
reset = _sos.reset


@dataclass(frozen=True)
class HighpassSpec:
    """Butterworth high-pass: ``corner_hz`` is the -3 dB frequency, ``order`` 1..12."""

    rate_hz: float = 10_000.0
    corner_hz: float = 40.0
    order: int = 2

    def __post_init__(self):
        rate_hz = positive_number(self.rate_hz, "rate_hz")
        frequency_below_nyquist(self.corner_hz, "corner_hz", rate_hz)
        require(
            isinstance(self.order, (int, np.integer)) and not isinstance(self.order, bool)
            and 1 <= self.order <= 12,
            f"order must be an integer in [1, 12], got {self.order!r}",
        )

    def design(self):
        import scipy.signal  # here, not at import (dsp.fir says why)

        sos = scipy.signal.butter(
            self.order, self.corner_hz, btype="highpass", fs=self.rate_hz, output="sos"
        )
        return _sos.checked_sos(sos)


def design_highpass(rate_hz=10_000, corner_hz=40.0, order=2):
    """Butterworth high-pass as sos, shape (ceil(order/2), 6). See :class:`HighpassSpec`."""
    return HighpassSpec(rate_hz, corner_hz, order).design()


def response(sos, freq_hz, rate_hz):
    """Complex response of a cascade ``sos`` at ``freq_hz``."""
    import scipy.signal

    freq_hz = np.atleast_1d(np.asarray(freq_hz, dtype=np.float64))
    _, h = scipy.signal.sosfreqz(_sos.checked_sos(sos), worN=freq_hz, fs=rate_hz)
    return h


@njit(cache=True, nogil=True)
def sos_step(sos, state, x, out):
    """One sample of a biquad cascade for every channel.

    sos (S, 6) with a0 == 1, state (C, S, 2), x (C,), out (C,).
    """
    for channel in range(x.shape[0]):
        value = flush(x[channel])
        for section in range(sos.shape[0]):
            value = biquad_df2t(sos, section, state, channel, value)
        out[channel] = value


@njit(cache=True, nogil=True)
def sos_run(sos, state, x, y):
    """``sos_step`` over every row of x (n, C) into y (n, C), without per-row views."""
    for n in range(x.shape[0]):
        for channel in range(x.shape[1]):
            value = flush(x[n, channel])
            for section in range(sos.shape[0]):
                value = biquad_df2t(sos, section, state, channel, value)
            y[n, channel] = value


def filter_samples(sos, x, state=None):
    """Filter ``x`` (n,) or (n, channels) through the cascade ``sos``; same shape out.

    Without ``state`` the filter starts from rest (``scipy.signal.sosfilt``);
    pass one from :func:`make_state` to carry it across chunks.
    """
    return _sos.run_over(sos_run, sos, x, state)
