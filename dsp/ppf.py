"""Positive position feedback (thesis appendix A, eq. A.1), discretised for the 10 kHz loop.

Continuous filter, eq. A.1::

    G_ppf(s) = -g / (s^2 + 2 zeta_f w_f s + w_f^2)

with ``g`` the gain (output units times rad^2/s^2 per input unit, so the DC
gain is -g / w_f^2), ``zeta_f`` the damping and ``w_f = 2 pi freq_hz``. The
thesis tunes ``w_f`` to 1.1-1.4 times the resonance it damps.

Discretisation: bilinear (Tustin) transform with the frequency prewarped to
``freq_hz``. Tustin maps the stable s-plane into the unit disc (a stable PPF
stays stable at any rate) and, with prewarping, the discrete response equals
eq. A.1 *exactly* at ``freq_hz``, where the filter does its work; away from it
the frequency axis is compressed by tan(w T/2) (0.1 % at 100 Hz, 10 kHz).
Impulse invariance would alias the 1/s^2 roll-off, zero-order hold adds half
a sample of delay (1.8 deg at 100 Hz) in a feedback loop.

A bank of several PPF filters runs in *parallel* on the same input, the
outputs summed (one filter per targeted mode). A bank is an sos array of
shape (filters, 6) whose rows are independent filters, not a cascade.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from dsp import _sos
from dsp._checks import finite_number, frequency_below_nyquist, positive_number, require
from dsp._numerics import biquad_df2t, flush

make_state = _sos.make_state
reset = _sos.reset


@dataclass(frozen=True)
class PpfSpec:
    """One PPF filter of eq. A.1: ``freq_hz`` (f_f), ``damping`` (zeta_f > 0), ``gain`` (g)."""

    freq_hz: float
    damping: float
    gain: float
    rate_hz: float = 10_000.0

    def __post_init__(self):
        rate_hz = positive_number(self.rate_hz, "rate_hz")
        frequency_below_nyquist(self.freq_hz, "freq_hz", rate_hz)
        damping = positive_number(self.damping, "damping")
        require(damping < 10.0, f"damping must be < 10, got {damping!r}")
        finite_number(self.gain, "gain")

    def continuous_response(self, freq_hz):
        """Eq. A.1 evaluated at ``freq_hz`` (array), complex."""
        s = 2j * np.pi * np.asarray(freq_hz, dtype=np.float64)
        w = 2.0 * np.pi * self.freq_hz
        return -self.gain / (s * s + 2.0 * self.damping * w * s + w * w)

    def design(self):
        """The discrete filter as one sos row, shape (1, 6)."""
        w = 2.0 * np.pi * self.freq_hz
        # Tustin s = c (1 - z^-1) / (1 + z^-1), c chosen so that s(e^{jwT}) = j w.
        c = w / np.tan(w / (2.0 * self.rate_hz))
        a0 = c * c + 2.0 * self.damping * w * c + w * w
        a1 = 2.0 * (w * w - c * c)
        a2 = c * c - 2.0 * self.damping * w * c + w * w
        b = -self.gain
        return np.array([[b / a0, 2.0 * b / a0, b / a0, 1.0, a1 / a0, a2 / a0]])


def design_ppf(freq_hz, damping, gain, rate_hz=10_000):
    """One discrete PPF filter (eq. A.1, prewarped Tustin) as sos, shape (1, 6)."""
    return PpfSpec(freq_hz, damping, gain, rate_hz).design()


SENSOR_HIGHPASS_HZ = 1.0  # the corner of the high-pass a sensor-fed PPF input passes (a gauge's, a probe's)


def design_dc_block(corner_hz, rate_hz=10_000):
    """A first-order high-pass s / (s + w_c) by the bilinear transform (unwarped), as ``(b0, a1)`` of
    ``y[k] = b0 (x[k] - x[k-1]) - a1 y[k-1]``: a sensor's static offset (a gauge's preload, a probe's gap) kept
    off a PPF filter, whose DC gain would turn it into a standing command."""
    rate_hz = positive_number(rate_hz, "rate_hz")
    frequency_below_nyquist(corner_hz, "corner_hz", rate_hz)
    c, w = 2.0 * rate_hz, 2.0 * np.pi * float(corner_hz)
    return c / (c + w), -(c - w) / (c + w)


def design_ppf_bank(filters, rate_hz=10_000):
    """Parallel PPF bank from ``[(freq_hz, damping, gain), ...]``: sos of shape (filters, 6)."""
    filters = list(filters)
    require(len(filters) >= 1, "a PPF bank needs at least one (freq_hz, damping, gain) filter")
    rows = []
    for index, item in enumerate(filters):
        require(
            len(item) == 3,
            f"PPF bank entry {index} must be (freq_hz, damping, gain), got {item!r}",
        )
        rows.append(design_ppf(*item, rate_hz=rate_hz))
    return np.ascontiguousarray(np.vstack(rows))


def response(bank, freq_hz, rate_hz):
    """Complex response of a parallel bank at ``freq_hz``: the sum of its rows' responses."""
    bank = _sos.checked_sos(bank)
    z = np.exp(2j * np.pi * np.asarray(freq_hz, dtype=np.float64) / rate_hz)
    total = np.zeros(z.shape, dtype=complex)
    for b0, b1, b2, _, a1, a2 in bank:
        total += (b0 + b1 / z + b2 / z**2) / (1.0 + a1 / z + a2 / z**2)
    return total


@njit(cache=True, nogil=True)
def bank_step(bank, state, x, out):
    """One sample of a parallel bank: ``out[c] = sum over rows of row(x[c])``.

    bank (F, 6) with a0 == 1, state (C, F, 2), x (C,), out (C,).
    """
    for channel in range(x.shape[0]):
        value = flush(x[channel])
        total = 0.0
        for row in range(bank.shape[0]):
            total += biquad_df2t(bank, row, state, channel, value)
        out[channel] = total


@njit(cache=True, nogil=True)
def bank_run(bank, state, x, y):
    """``bank_step`` over every row of x (n, C) into y (n, C), without per-row views."""
    for n in range(x.shape[0]):
        for channel in range(x.shape[1]):
            value = flush(x[n, channel])
            total = 0.0
            for row in range(bank.shape[0]):
                total += biquad_df2t(bank, row, state, channel, value)
            y[n, channel] = total


def filter_samples(bank, x, state=None):
    """Run the parallel PPF bank over ``x`` (n,) or (n, channels); same shape out."""
    return _sos.run_over(bank_run, bank, x, state, name="bank")
