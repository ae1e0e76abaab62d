"""Frequency response estimation from an input and an output record (thesis eqs. 3.13-3.18).

With Welch auto and cross spectra (``scipy.signal.csd``, Hann windows,
50 % overlap) of input p and output x:

    H1 = S_px / S_pp                      (eq. 3.15; unbiased by output noise)
    H2 = S_xx / S_xp                      (eq. 3.16; unbiased by input noise, best at resonances)
    H3 = (H1 + H2) / 2                    (eq. 3.17)
    kappa = |H3| / max |H3|               (eq. 3.14, read as a magnitude: a weight in [0, 1])
    H4 = (1 - kappa) H1 + kappa H2        (eq. 3.13: H2 near the resonances, H1 elsewhere)
    C = |S_px|^2 / (S_pp S_xx)            (eq. 3.18, in [0, 1])

``S_px`` is scipy's ``csd(p, x)`` (conj(P) X), so H1 is the response of x
to p. Frequencies where the coherence is below ``min_coherence`` are
masked (NaN), never silently used: a record with no excitation at a
frequency has coherence near 0 there.
"""

from dataclasses import dataclass

import numpy as np
from scipy.signal import csd, welch

ESTIMATORS = ("h1", "h2", "h3", "h4")


class FrfInputError(ValueError):
    """Records an FRF cannot be estimated from; the message says why."""


@dataclass(frozen=True)
class Frf:
    """One input -> output FRF on ``freq_hz`` (k,): the four estimators (k,) complex and the coherence (k,)."""

    freq_hz: np.ndarray
    h1: np.ndarray
    h2: np.ndarray
    h3: np.ndarray
    h4: np.ndarray
    coherence: np.ndarray
    input_name: str = "input"
    output_name: str = "output"
    segments: int = 0

    def estimator(self, name):
        if name not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, got {name!r}")
        return getattr(self, name)

    def masked(self, name="h1", min_coherence=0.0):
        """The estimator with NaN where the coherence is below ``min_coherence``."""
        if not 0.0 <= min_coherence <= 1.0:
            raise ValueError(f"min_coherence must lie in [0, 1], got {min_coherence!r}")
        values = self.estimator(name).copy()
        values[self.coherence < min_coherence] = np.nan
        return values

    def band(self, lo_hz, hi_hz):
        """Boolean (k,) of the bins in [lo_hz, hi_hz]."""
        return (self.freq_hz >= lo_hz) & (self.freq_hz <= hi_hz)


def _check_record(values, name):
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1:
        raise FrfInputError(f"{name} must be one record (n,), got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        bad = int(np.count_nonzero(~np.isfinite(values)))
        raise FrfInputError(f"{name} has {bad} non-finite samples (lost samples or a fault): cut them out first")
    return values


def estimate_frf(inputs, outputs, fs, nperseg=None, input_name="input", output_name="output", detrend="constant"):
    """:class:`Frf` of ``outputs`` (n,) against ``inputs`` (n,), both sampled at ``fs`` Hz.

    ``nperseg``: Welch segment length (default: fs, 1 Hz resolution, at most n // 8 so at least
    15 half-overlapping segments average the noise out).
    """
    if not (np.isscalar(fs) and np.isfinite(fs) and fs > 0):
        raise FrfInputError(f"fs must be a finite sample rate > 0 Hz, got {fs!r}")
    p = _check_record(inputs, input_name)
    x = _check_record(outputs, output_name)
    if p.size != x.size:
        raise FrfInputError(f"{input_name} and {output_name} must have the same length, got {p.size} and {x.size}")
    if nperseg is None:
        nperseg = int(min(fs, p.size // 8))
    nperseg = int(nperseg)
    if nperseg < 16 or p.size < 2 * nperseg:
        raise FrfInputError(f"records of {p.size} samples are too short for segments of {nperseg} "
                            f"(need at least two segments of 16 samples or more)")
    if np.ptp(p) == 0.0:
        raise FrfInputError(f"{input_name} is constant: nothing excited the system")
    kwargs = dict(fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2, detrend=detrend)
    freq, s_pp = welch(p, **kwargs)
    _, s_xx = welch(x, **kwargs)
    _, s_px = csd(p, x, **kwargs)
    with np.errstate(divide="ignore", invalid="ignore"):
        h1 = s_px / s_pp
        h2 = s_xx / np.conj(s_px)
        coherence = np.abs(s_px) ** 2 / (s_pp * s_xx)
    h3 = 0.5 * (h1 + h2)
    finite = np.isfinite(h3)
    peak = np.max(np.abs(h3[finite])) if finite.any() else np.nan
    kappa = np.where(finite, np.abs(h3) / peak, np.nan)
    h4 = (1.0 - kappa) * h1 + kappa * h2
    coherence = np.where(np.isfinite(coherence), np.clip(coherence, 0.0, 1.0), 0.0)
    segments = 1 + (p.size - nperseg) // (nperseg - nperseg // 2)
    return Frf(freq, h1, h2, h3, h4, coherence, input_name, output_name, segments)


def refined_extremum_hz(freq_hz, values, i):
    """The frequency of the extremum at bin ``i`` of ``values`` (a local minimum or maximum, e.g. of log |H|),
    refined by the parabola through the bin and its two neighbours (uniform bins; unrefined at an edge)."""
    if i <= 0 or i >= len(values) - 1:
        return float(freq_hz[i])
    a, b, c = values[i - 1], values[i], values[i + 1]
    curvature = a - 2 * b + c
    if curvature == 0:
        return float(freq_hz[i])
    return float(freq_hz[i] + 0.5 * (a - c) / curvature * (freq_hz[i + 1] - freq_hz[i]))


def coherent_fraction(frf, lo_hz, hi_hz, min_coherence):
    """Fraction of the bins in [lo_hz, hi_hz] with coherence >= ``min_coherence``."""
    band = frf.band(lo_hz, hi_hz)
    if not band.any():
        raise FrfInputError(f"no frequency bin in [{lo_hz:g}, {hi_hz:g}] Hz")
    return float(np.mean(frf.coherence[band] >= min_coherence))


def plot_frf(frfs, path, estimator="h1", min_coherence=0.0, title=None, freq_range=None, marks_hz=()):
    """PNG of magnitude (log), phase (deg) and coherence of one or more :class:`Frf`; masked bins are gaps.

    ``freq_range``: (lo, hi) Hz shown (default: all); ``marks_hz``: frequencies drawn as vertical lines.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frfs = list(frfs) if isinstance(frfs, (list, tuple)) else [frfs]
    figure, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for frf in frfs:
        values = frf.masked(estimator, min_coherence)
        label = f"{frf.input_name} -> {frf.output_name} ({estimator.upper()})"
        axes[0].semilogy(frf.freq_hz, np.abs(values), label=label)
        axes[1].plot(frf.freq_hz, np.degrees(np.angle(values)))
        axes[2].plot(frf.freq_hz, frf.coherence)
    if min_coherence > 0:
        axes[2].axhline(min_coherence, color="k", linestyle=":", label=f"min coherence {min_coherence:g}")
        axes[2].legend(loc="lower right")
    axes[0].set_ylabel("magnitude")
    axes[0].legend(loc="best", fontsize="small")
    axes[1].set_ylabel("phase (deg)")
    axes[2].set_ylabel("coherence")
    axes[2].set_ylim(0, 1.05)
    axes[2].set_xlabel("frequency (Hz)")
    if freq_range is not None:
        axes[2].set_xlim(*freq_range)
        for frf in frfs:
            shown = frf.band(*freq_range) & np.isfinite(frf.masked(estimator, min_coherence))
            if shown.any():
                values = np.abs(frf.estimator(estimator)[shown])
                axes[0].set_ylim(values.min() / 1.5, values.max() * 1.5)
    for mark in marks_hz:
        for axis in axes:
            axis.axvline(mark, color="r", linestyle="--", linewidth=0.8)
    if title:
        axes[0].set_title(title)
    for axis in axes:
        axis.grid(True, alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
