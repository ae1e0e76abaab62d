"""Linear-phase FIR band-pass for the self-sensing chain (thesis section 4.3.3).

Design (off-line, scipy.signal) and the compiled per-sample kernel that the
10 kHz loop runs. The trade-off behind the default design is documented in
``docs/filters.md`` (reproduce its table with ``python tools/filter_report.py``).

Why equiripple by default: at 10 kHz a 201-tap FIR resolves about
fs/N = 50 Hz, so the transition from stop to pass band is ~100 Hz wide
whatever the method. The thesis names its filter "40-1000 Hz" and wants
"flat from 50 Hz", which 201 taps cannot give. What matters downstream is
that the diagnosis and control band 100-300 Hz is flat (<= 1 %) and that the
drift below 10 Hz is suppressed. A Parks-McClellan design with the lower
transition band 5-100 Hz meets the first with 0.4 % ripple, and because every
design here is forced to an exactly zero DC gain (a symmetric zero-sum FIR has
a *double* zero at DC) the suppression grows as f^2 below the stop edge:
|H| = 0.008 at 5 Hz, 3e-4 at 1 Hz. The Hamming window design with the same
nominal corner is 4 % low at 100 Hz.

The delay is the price: order/2 samples (10 ms for order 200 at 10 kHz, i.e.
360 deg at 100 Hz). Control paths that cannot afford it use :mod:`dsp.iir`.
"""

from dataclasses import dataclass

import numpy as np
from numba import njit

from dsp._checks import frequency_below_nyquist, positive_number, real_array, require, signal_2d
from dsp._numerics import accumulate, flush, take_output

METHODS = ("equiripple", "least_squares", "window")


@dataclass(frozen=True)
class BandpassSpec:
    """A linear-phase FIR band-pass, described by its nominal corners.

    ``pass_lo_hz`` and ``pass_hi_hz`` are the nominal band edges, as the thesis
    names its filter. ``method``:

    - ``"equiripple"`` (default): Parks-McClellan (``scipy.signal.remez``),
      lower transition band from ``pass_lo_hz/8`` to ``2.5*pass_lo_hz``
      (5-100 Hz for the default 40 Hz), upper from ``pass_hi_hz`` to
      ``1.1*pass_hi_hz``; pass band weighted 10x against the stop bands.
    - ``"least_squares"``: ``scipy.signal.firls`` on the same bands and weights.
    - ``"window"``: ``scipy.signal.firwin`` (Hamming) with the corners as its
      half-amplitude cutoffs.

    Every method's taps are then corrected to an exactly zero sum (DC gain 0)
    by subtracting a Hann-shaped bump, so that a constant or linearly drifting
    input is removed exactly once the delay line is full.
    """

    rate_hz: float = 10_000.0
    order: int = 200
    pass_lo_hz: float = 40.0
    pass_hi_hz: float = 1000.0
    method: str = "equiripple"

    def __post_init__(self):
        rate_hz = positive_number(self.rate_hz, "rate_hz")
        require(
            isinstance(self.order, (int, np.integer)) and not isinstance(self.order, bool),
            f"order must be an integer, got {self.order!r}",
        )
        require(4 <= self.order <= 20_000, f"order must lie in [4, 20000], got {self.order}")
        require(
            self.order % 2 == 0,
            f"order must be even (odd tap count: linear phase with a whole-sample delay "
            f"and a double zero at DC), got {self.order}",
        )
        lo = frequency_below_nyquist(self.pass_lo_hz, "pass_lo_hz", rate_hz)
        hi = frequency_below_nyquist(self.pass_hi_hz, "pass_hi_hz", rate_hz)
        require(lo < hi, f"pass_lo_hz must be < pass_hi_hz, got {lo:g} >= {hi:g}")
        require(self.method in METHODS, f"method must be one of {METHODS}, got {self.method!r}")
        if self.method != "window":
            stop_lo, flat_lo, flat_hi, stop_hi = self.band_edges_hz()
            require(
                flat_lo < flat_hi,
                f"the pass band 2.5*pass_lo_hz..pass_hi_hz = {flat_lo:g}..{flat_hi:g} Hz is empty: "
                f"pass_hi_hz must exceed 2.5*pass_lo_hz",
            )
            require(
                stop_hi < rate_hz / 2.0,
                f"the upper stop edge 1.1*pass_hi_hz = {stop_hi:g} Hz must lie below "
                f"rate_hz/2 = {rate_hz / 2:g} Hz",
            )

    @property
    def taps_count(self):
        return self.order + 1

    @property
    def group_delay_s(self):
        """The constant group delay of the linear-phase design, order/2 samples, in s."""
        return self.order / 2.0 / self.rate_hz

    def band_edges_hz(self):
        """(stop_lo, flat_lo, flat_hi, stop_hi) of the equiripple / least-squares designs, Hz."""
        return (
            self.pass_lo_hz / 8.0,
            2.5 * self.pass_lo_hz,
            float(self.pass_hi_hz),
            1.1 * self.pass_hi_hz,
        )

    def design(self):
        """The taps, shape (order + 1,), float64, symmetric, summing to zero."""
        import scipy.signal  # here, not at import: it costs a second, and a reader of recordings never designs

        n = self.taps_count
        if self.method == "window":
            taps = scipy.signal.firwin(
                n, [self.pass_lo_hz, self.pass_hi_hz], pass_zero=False, fs=self.rate_hz
            )
        else:
            stop_lo, flat_lo, flat_hi, stop_hi = self.band_edges_hz()
            bands = [0.0, stop_lo, flat_lo, flat_hi, stop_hi, self.rate_hz / 2.0]
            if self.method == "equiripple":
                taps = scipy.signal.remez(
                    n, bands, [0.0, 1.0, 0.0], weight=[1.0, 10.0, 1.0], fs=self.rate_hz, maxiter=100
                )
            else:
                taps = scipy.signal.firls(
                    n, bands, [0.0, 0.0, 1.0, 1.0, 0.0, 0.0], weight=[1.0, 10.0, 1.0], fs=self.rate_hz
                )
        return _zero_dc(np.asarray(taps, dtype=np.float64))


def _zero_dc(taps):
    bump = np.hanning(taps.shape[0] + 2)[1:-1]
    corrected = taps - taps.sum() * bump / bump.sum()
    return np.ascontiguousarray(corrected)


def design_bandpass(rate_hz=10_000, order=200, pass_lo_hz=40.0, pass_hi_hz=1000.0, method="equiripple"):
    """Design the linear-phase band-pass; returns taps of shape (order + 1,).

    See :class:`BandpassSpec` for the meaning of the arguments and the rules
    they must satisfy (each violation raises a ``ValueError`` naming it).
    """
    return BandpassSpec(rate_hz, order, pass_lo_hz, pass_hi_hz, method).design()


def quadrature_taps(taps):
    """The FIR whose output is the Hilbert transform (90 deg lag) of what ``taps`` outputs.

    ``taps`` must be symmetric with odd length n (type I, delay D = n // 2).
    Returns the antisymmetric (type III) taps of the same length and delay
    whose response best matches ``-j sign(w) A(w)``, A being the zero-phase
    amplitude of ``taps``: a weighted least-squares fit on a dense grid, the
    pass band (A >= 0.5) weighted 100x, the last 2 % below Nyquist ignored
    (a type III filter is forced to zero there). Both outputs then share one
    time reference, so ``u + j*u_quadrature`` is the analytic signal of the
    filtered voltage sample by sample.

    A same-length antisymmetric filter cannot follow the steep lower
    transition exactly: for the default band-pass the quadrature's gain is
    within 1.3 % of the band-pass over 100-300 Hz and 3.9 % over 50-300 Hz
    (docs/filters.md). Shape (n,) -> (n,).
    """
    taps = real_array(taps, "taps", ndim=1, min_length=3)
    n = taps.shape[0]
    require(n % 2 == 1, f"taps must have an odd length (whole-sample delay), got {n}")
    require(
        np.allclose(taps, taps[::-1], rtol=0.0, atol=1e-12 * np.abs(taps).max()),
        "taps must be symmetric (linear phase) to have a same-delay quadrature",
    )
    delay = n // 2
    omega = np.linspace(0.0, np.pi, 8 * n)
    lags = np.arange(1, delay + 1)
    amplitude = taps[delay] + 2.0 * np.cos(np.outer(omega, lags)) @ taps[delay + 1 :]
    weight = np.where(amplitude >= 0.5, 100.0, 1.0)
    weight[omega > 0.98 * np.pi] = 0.0
    root = np.sqrt(weight)
    basis = 2.0 * np.sin(np.outer(omega, lags))
    coeffs, *_ = np.linalg.lstsq(basis * root[:, None], amplitude * root, rcond=None)
    out = np.zeros(n)
    out[delay + 1 :] = coeffs
    out[:delay] = -coeffs[::-1]
    return np.ascontiguousarray(out)


def response(taps, freq_hz, rate_hz):
    """Complex frequency response of ``taps`` at ``freq_hz`` (array), delay included."""
    import scipy.signal

    freq_hz = np.atleast_1d(np.asarray(freq_hz, dtype=np.float64))
    _, h = scipy.signal.freqz(taps, worN=freq_hz, fs=rate_hz)
    return h


# ---------------------------------------------------------------------------
# Compiled kernel
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FirState:
    """State of a multichannel FIR in transposed form (``dsp._numerics``).

    ``partial``: (channels, taps) float64, the partial sums of the coming
    outputs (a circular row each), the next one at column ``cursor[0]``;
    ``cursor``: (1,) int64, the position in [0, taps).
    """

    partial: np.ndarray
    cursor: np.ndarray

    @property
    def channels(self):
        return self.partial.shape[0]


def make_state(taps, channels=1):
    """A zeroed :class:`FirState` for ``taps`` and ``channels`` channels."""
    taps = real_array(taps, "taps", ndim=1)
    require(int(channels) >= 1, f"channels must be >= 1, got {channels}")
    return FirState(
        partial=np.zeros((int(channels), taps.shape[0])),
        cursor=np.zeros(1, dtype=np.int64),
    )


def reset(state):
    """Clear a :class:`FirState` in place (after a NaN, or between runs)."""
    state.partial[:] = 0.0
    state.cursor[0] = 0


@njit(cache=True, nogil=True)
def fir_step(taps, partial, cursor, x, out):
    """One sample of every channel: ``out[c] = sum_k taps[k] x_c[n - k]``.

    taps (L,) contiguous, partial (C, L), cursor (1,) int64, x (C,), out (C,).
    """
    length = taps.shape[0]
    rows = taps.reshape((1, length))
    position = cursor[0]
    for channel in range(x.shape[0]):
        accumulate(rows, 0, partial, channel, position, flush(x[channel]))
        out[channel] = take_output(partial, channel, position)
    cursor[0] = (position + 1) % length


@njit(cache=True, nogil=True)
def fir_run(taps, partial, cursor, x, y):
    """``fir_step`` over every row of x (n, C) into y (n, C); taps (L,) contiguous."""
    length = taps.shape[0]
    rows = taps.reshape((1, length))
    position = cursor[0]
    for n in range(x.shape[0]):
        # fir_step written out: row views of x and y per sample would cost a
        # reference-count round trip each.
        for channel in range(x.shape[1]):
            accumulate(rows, 0, partial, channel, position, flush(x[n, channel]))
            y[n, channel] = take_output(partial, channel, position)
        position = (position + 1) % length
    cursor[0] = position


def filter_samples(taps, x, state=None):
    """Filter ``x`` of shape (n,) or (n, channels) with the compiled kernel.

    Returns y of the same shape. Pass a :class:`FirState` from
    :func:`make_state` to carry the partial sums across calls (chunked
    processing); without one the filter starts from rest, like
    ``scipy.signal.lfilter(taps, 1.0, x, axis=0)``.
    """
    taps = real_array(taps, "taps", ndim=1)
    samples, was_1d = signal_2d(x)
    if state is None:
        state = make_state(taps, samples.shape[1])
    require(
        state.partial.shape == (samples.shape[1], taps.shape[0]),
        f"state was made for {state.partial.shape[0]} channel(s) and "
        f"{state.partial.shape[1]} taps, got {samples.shape[1]} channel(s) and {taps.shape[0]} taps",
    )
    require(0 <= int(state.cursor[0]) < taps.shape[0],
            f"state's cursor must lie in [0, {taps.shape[0]}), got {int(state.cursor[0])}")
    out = np.empty_like(samples)
    fir_run(np.ascontiguousarray(taps), state.partial, state.cursor, samples, out)
    return out[:, 0] if was_1d else out
