"""Rotation-synchronous (1X) phasors from recorded ticks, over whole revolutions, and detection (eq. 6.1).

A window spans a whole number of revolutions between two encoder zero
marks. The 1X phasor of a channel x over the window is the least-squares fit

    x[k] ~ c + Re(X exp(i theta[k]))

with theta the *measured* shaft angle (only its cosine and sine enter, so
wrapped or unwrapped alike): the reference follows the encoder, so a
changing speed (a run-up) is tracked in the angle domain, order tracking
without resampling. One pass gathers every window's sums
(dsp.synchronous.window_sums); the 3 x 3 normal equations are solved per
window. Fitting the offset c alongside keeps an
offset from leaking even though the window's ends fall up to one sample
after the zero marks (a plain average of x exp(-i theta) leaked 0.5 % of a
2.5x larger offset). Channels seen through a
filter (the self-sensing chain) are divided by that filter's response at
the window's mean 1X frequency, so displacement and voltage phasors share
one time reference (phase relative to the encoder zero mark, in the
direction of rotation; x(t) = Re(X e^{i theta(t)})).
"""

import warnings
from dataclasses import dataclass

import numpy as np

from dsp._checks import require
from dsp.synchronous import window_sums
from hil.stack_stroke import STACK_FORCES


@dataclass(frozen=True)
class PhasorWindow:
    """One window: mean speed (rpm), its spread (max - min, rpm), revolutions, phasors (channels,), quality (0..1);
    ``held_at_hz`` and ``stack_force`` as in :class:`OperatingPoint` (diag.recording.phasor_windows sets them
    from the run's config)."""

    speed_rpm: float
    speed_spread_rpm: float
    revolutions: int
    phasors: np.ndarray
    quality: np.ndarray
    held_at_hz: float | None = None
    stack_force: str = "voltage"

    def __post_init__(self):
        if self.held_at_hz is not None:  # one type, so a run's windows compare alike (SpeedBins)
            object.__setattr__(self, "held_at_hz", float(self.held_at_hz))
        _check_stack_force(self.stack_force)


def windows(time_s, speed_rpm, angle_rad, zero_mark, signals, revolutions=8, compensation=None):
    """Split a recording into windows of ``revolutions`` whole revolutions and take each 1X phasor.

    signals (n, channels); compensation: callable freq_hz -> complex (channels,)
    response to divide by (None: no filter). A channel's phasor is NaN in a
    window holding a non-finite sample of it, a non-finite angle, or hardly
    any distinct angles (a shaft at rest): such a window is dropped, never
    averaged in. ``quality`` per channel: the part
    of the window's variance the 1X component explains (1 = a pure tone).
    Returns a list of :class:`PhasorWindow`.
    """
    signals = np.asarray(signals, dtype=float)
    require(signals.ndim == 2 and signals.shape[0] == len(time_s), "signals must have shape (ticks, channels)")
    require(int(revolutions) >= 1, f"revolutions must be >= 1, got {revolutions}")
    revolutions = int(revolutions)
    marks = np.flatnonzero(np.asarray(zero_mark) > 0.5)
    count = len(range(0, marks.size - revolutions, revolutions))
    if count == 0:
        return []
    bounds = marks[:count * revolutions + 1:revolutions].astype(np.int64)  # window k: bounds[k] .. bounds[k+1]-1
    starts, stop = bounds[:-1], bounds[-1]
    theta = np.asarray(angle_rad, dtype=float)[:stop]  # wrapped or not: the fit takes its cos and sin only
    x = signals[:stop]
    # each channel about its level (the median of a sample of rows), so the sum of x^2 does not cancel an
    # offset (a 500 V command)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN channel: centred on 0
        centre = np.nan_to_num(np.nanmedian(x[::97], axis=0))
    basis = np.empty((count, 6))
    moments = np.empty((count, 4, x.shape[1]))
    nonfinite = np.empty((count, x.shape[1]), dtype=np.int64)
    window_sums(theta, x, centre, bounds, basis, moments, nonfinite)
    rows, c1, s1, cc, cs, ss = basis.T
    # the normal equations of x ~ c + a cos + b sin, one 3 x 3 system per window, all channels at once
    normal = np.stack([np.stack([rows, c1, s1], -1), np.stack([c1, cc, cs], -1), np.stack([s1, cs, ss], -1)], 1)
    # a window of hardly any distinct angles (a shaft resting on its mark) has no 1X: its phasors stay NaN
    with np.errstate(invalid="ignore", divide="ignore"):
        conditioned = np.linalg.cond(normal) < 1e8  # the basis' own condition number below 1e4
    coeffs = np.full((count, 3, x.shape[1]), np.nan)
    coeffs[conditioned] = np.linalg.solve(normal[conditioned], moments[conditioned, :3])
    whole = (nonfinite == 0) & conditioned[:, None]  # (windows, channels): a 1X fit of finite samples
    coeffs = np.where(whole[:, None, :], coeffs, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):  # a window without a finite angle: dropped below
        mean = moments[:, 0] / rows[:, None]
        variance = np.maximum(moments[:, 3] / rows[:, None] - mean * mean, 0.0)
        quality = np.where(variance > 0, 0.5 * (coeffs[:, 1] ** 2 + coeffs[:, 2] ** 2) / variance, 0.0)
    quality = np.clip(np.where(whole, quality, 0.0), 0.0, 1.0)
    phasors = coeffs[:, 1] - 1j * coeffs[:, 2]
    speed = np.asarray(speed_rpm, dtype=float)[:stop]
    speed_mean = np.add.reduceat(speed, starts) / np.diff(bounds)
    spread = np.maximum.reduceat(speed, starts) - np.minimum.reduceat(speed, starts)
    out = []
    for k in range(count):
        window = phasors[k]
        if compensation is not None:
            window = window / np.asarray(compensation(speed_mean[k] / 60.0))
        out.append(PhasorWindow(float(speed_mean[k]), float(spread[k]), revolutions, window, quality[k]))
    return out


@dataclass(frozen=True)
class OperatingPoint:
    """Mean phasors (channels,) of the windows in one speed bin, and how many windows were averaged.
    ``held_at_hz``: the loop rate where the run's DAQ held each command over a sample and sampled at the end of
    the hold ([driver] sampling "held"; its windows' own, diag.recording.phasor_windows), for the closed-loop
    correction's hold images (diag.estimation.actuator_influence); None: taken as ideal samples.
    ``stack_force``: what drove the run's stacks' force (hil.stack_stroke.STACK_FORCES), how the closed-loop
    correction takes its voltage phasors (diag.pipeline)."""

    speed_rpm: float
    phasors: np.ndarray
    windows: int
    dropped: int = 0
    held_at_hz: float | None = None
    stack_force: str = "voltage"

    def __post_init__(self):
        if self.held_at_hz is not None:
            object.__setattr__(self, "held_at_hz", float(self.held_at_hz))
        _check_stack_force(self.stack_force)


def _check_stack_force(stack_force):
    require(stack_force in STACK_FORCES, f"stack_force must be one of {', '.join(STACK_FORCES)}, got {stack_force!r}")


_NO_WINDOW = object()


class SpeedBins:
    """Running averages of phasor windows per speed bin; the live form of :func:`operating_points`.

    ``add`` keeps a window, or drops and counts it when a phasor is NaN (never
    averaged in) or, with ``max_spread_rpm``, when its speed varied more (a
    speed step inside the window). Memory stays one sum per bin however long
    the run.
    """

    def __init__(self, bin_rpm=100.0, max_spread_rpm=None):
        require(bin_rpm > 0, f"bin_rpm must be > 0, got {bin_rpm}")
        require(max_spread_rpm is None or max_spread_rpm > 0, f"max_spread_rpm must be > 0, got {max_spread_rpm}")
        self.bin_rpm = float(bin_rpm)
        self.max_spread_rpm = max_spread_rpm
        self.dropped = 0
        self._sums = {}  # bin -> [speed sum, phasor sum, count]
        self._held_at_hz = _NO_WINDOW  # until a window came: then the one held_at_hz of every window
        self._stack_force = _NO_WINDOW  # and the one stack_force

    def add(self, window):
        """Returns True when the window was kept. ValueError for a window sampled otherwise than those before, or
        of stacks driven otherwise."""
        if self._held_at_hz is _NO_WINDOW:
            self._held_at_hz, self._stack_force = window.held_at_hz, window.stack_force
        require(window.held_at_hz == self._held_at_hz, f"a window held at {window.held_at_hz!r} Hz among windows "
                f"held at {self._held_at_hz!r} Hz: one run's windows are sampled alike")
        require(window.stack_force == self._stack_force, f"a window of a {window.stack_force}-driven stack force among "
                f"windows of a {self._stack_force}-driven one: one run's stacks are driven alike")
        if not np.all(np.isfinite(window.phasors)) or (
                self.max_spread_rpm is not None and window.speed_spread_rpm > self.max_spread_rpm):
            self.dropped += 1
            return False
        entry = self._sums.setdefault(round(window.speed_rpm / self.bin_rpm), [0.0, 0.0, 0])
        entry[0] += window.speed_rpm
        entry[1] = entry[1] + np.asarray(window.phasors)
        entry[2] += 1
        return True

    def points(self, min_windows=1):
        """Operating points of the bins holding at least ``min_windows`` windows, by speed."""
        held = None if self._held_at_hz is _NO_WINDOW else self._held_at_hz
        force = "voltage" if self._stack_force is _NO_WINDOW else self._stack_force
        return [OperatingPoint(speed / count, phasors / count, count, 0, held, force)
                for _, (speed, phasors, count) in sorted(self._sums.items()) if count >= min_windows]


def operating_points(phasor_windows, bin_rpm=100.0, max_spread_rpm=None):
    """Bin windows by speed (bins of ``bin_rpm`` centred on multiples of it) and average their phasors.

    Windows with a NaN phasor are dropped and counted, never averaged in;
    with ``max_spread_rpm`` windows whose speed varied more (a speed step
    inside the window) are dropped too. Returns (points, windows dropped).
    """
    bins = SpeedBins(bin_rpm, max_spread_rpm)
    for window in phasor_windows:
        bins.add(window)
    return bins.points(), bins.dropped


def pair_points(case, reference, bin_rpm=100.0):
    """[(case point, reference point)] at the speed bins both visited, in case order."""
    by_bin = {round(p.speed_rpm / bin_rpm): p for p in reference}
    return [(p, by_bin[round(p.speed_rpm / bin_rpm)]) for p in case if round(p.speed_rpm / bin_rpm) in by_bin]


def relative_deviation(case, reference, bin_rpm=100.0, channels=slice(None)):
    """dz = |z - z0| / |z0| per common speed bin (keyed by its centre, rpm) and channel (eq. 6.1)."""
    return {round(p.speed_rpm / bin_rpm) * bin_rpm: np.abs(p.phasors[channels] - r.phasors[channels])
            / np.abs(r.phasors[channels]) for p, r in pair_points(case, reference, bin_rpm)}


def detect(case, reference, threshold=1.0, bin_rpm=100.0, channels=slice(None)):
    """(event, bins that crossed, dz per bin): an event when any of ``channels``' dz exceeds ``threshold``."""
    deviation = relative_deviation(case, reference, bin_rpm, channels)
    require(len(deviation) >= 1, "no operating point of the case matches a reference speed")
    crossed = sorted(speed for speed, dz in deviation.items() if np.nanmax(dz) > threshold)
    return bool(crossed), crossed, deviation


def warm_kernels():
    """Compile (or load from the cache) the kernel :func:`phasors` runs, on a toy input, before a run whose
    diagnosis thread will call it: a first call compiles while holding the GIL, and mid-run that stalls
    a link driver's I/O threads past the link watchdog."""
    theta = np.linspace(0.0, 4.0 * np.pi, 8)
    rows = np.stack([theta, np.cos(theta), np.sin(theta)], axis=1)
    # the three layouts it meets: contiguous rows, rt-diag's columns, and the live diagnosis's columns taken
    # out of ring rows (theta one column of them, the signals others: strided views, numba's layout 'A')
    for angle, signals in ((theta, np.ascontiguousarray(rows[:, 1:])), (theta, np.asfortranarray(rows[:, 1:])),
                           (rows[:, 0], rows[:, 1:])):
        window_sums(angle, signals, np.zeros(2), np.array([0, 4, 8], dtype=np.int64), np.empty((2, 6)),
                    np.empty((2, 4, 2)), np.empty((2, 2), dtype=np.int64))
