"""Test signals for identification runs: chirp, stepped sine, one sine at several amplitudes.

The loop adds ``signal[tick - start_tick]`` (V, per actuator) to the
controllers' command before the safety layer, so an excitation is limited
by the same window, clamp and slew as any command. Steps start and end with
a 10 ms raised-cosine taper (a step in voltage would excite everything and
draw a current spike); :attr:`Excitation.steps` says where each step's
steady part lies, which is what identification cuts.

Chirp: linear in frequency from ``f0_hz`` to ``f1_hz`` over ``duration_s``
(the thesis's identification signal: 0.1-600 Hz, 100 V, 20 s).
"""

from dataclasses import dataclass

import numpy as np

TAPER_S = 0.01


@dataclass(frozen=True)
class Step:
    """One step: its frequency and amplitude, and its [first, stop) ticks from the run's start."""

    freq_hz: float
    amplitude_v: float
    first_tick: int
    stop_tick: int


@dataclass(frozen=True)
class Excitation:
    """``signal`` (ticks, actuators) V from ``start_tick`` on; ``steps`` for stepped and multi-amplitude sines."""

    signal: np.ndarray
    start_tick: int
    steps: tuple

    @property
    def stop_tick(self):
        return self.start_tick + self.signal.shape[0]


def _taper(n, rate_hz):
    """(n,) window rising and falling over TAPER_S."""
    window = np.ones(n)
    edge = min(int(TAPER_S * rate_hz), n // 2)
    if edge:
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(edge) / edge)
        window[:edge] = ramp
        window[n - edge:] = ramp[::-1]
    return window


def build_excitation(section, rate_hz, layout):
    """The :class:`Excitation` of an ``[excitation]`` section (empty signal for kind "none").

    ``layout``: the rig's :class:`hil.layout.RigLayout`; ``section.actuators`` empty = its first actuator
    (ValueError naming an unknown one).
    """
    columns = layout.indices(excited_actuators(section, layout), "[excitation].actuators")
    wave, start, steps = _waveform(section, rate_hz)
    signal = np.zeros((wave.size, layout.n_actuators))
    signal[:, columns] = wave[:, None]
    return Excitation(np.ascontiguousarray(signal), start, steps)


def excited_actuators(section, layout):
    """The names of the actuators an ``[excitation]`` drives (empty: the rig's first)."""
    return tuple(section.actuators) or layout.actuators[:1]


def excitation_steps(section, rate_hz):
    """The :class:`Step` tuple of an ``[excitation]`` (where each step lies; identification cuts by it)."""
    return _waveform(section, rate_hz)[2]


def _waveform(section, rate_hz):
    """(wave (ticks,) V, start tick, steps) of an ``[excitation]`` section."""
    start = int(round(section.start_s * rate_hz))
    if section.kind == "none":
        return np.zeros(0), start, ()
    if section.kind == "chirp":
        from scipy.signal import chirp  # here, not at import (dsp.fir says why)

        n = int(round(section.duration_s * rate_hz))
        t = np.arange(n) / rate_hz
        wave = section.amplitude_v * chirp(t, section.f0_hz, section.duration_s, section.f1_hz, method="linear",
                                           phi=-90.0) * _taper(n, rate_hz)
        steps = (Step(float("nan"), section.amplitude_v, start, start + n),)
    else:
        if section.kind == "stepped_sine":
            plan = [(float(f), section.amplitude_v) for f in section.freqs_hz]
        else:
            plan = [(float(section.freqs_hz[0]), float(a)) for a in section.amplitudes_v]
        n_step = int(round(section.dwell_s * rate_hz))
        t = np.arange(n_step) / rate_hz
        pieces, steps = [], []
        for k, (freq, amplitude) in enumerate(plan):
            pieces.append(amplitude * np.sin(2 * np.pi * freq * t) * _taper(n_step, rate_hz))
            steps.append(Step(freq, amplitude, start + k * n_step, start + (k + 1) * n_step))
        wave = np.concatenate(pieces)
        steps = tuple(steps)
    return wave, start, steps


def check_against_safety(excitation, rate_hz, slew_v_per_s, window_v):
    """ValueError naming the fix when the safety layer would distort the signal (slew limit or window)."""
    if excitation.signal.shape[0] < 2:
        return
    peak = float(np.max(np.abs(excitation.signal)))
    if peak > window_v:
        raise ValueError(f"the excitation reaches {peak:.4g} V, [safety].window_v allows +-{window_v:.4g} V: "
                         "lower its amplitude")
    rate = float(np.max(np.abs(np.diff(excitation.signal, axis=0)))) * rate_hz
    if rate > slew_v_per_s:
        raise ValueError(f"the excitation needs {rate:.3g} V/s, [safety].slew_v_per_s allows {slew_v_per_s:.3g}: "
                         f"the safety layer would distort it; scale the amplitude or the top frequency by "
                         f"{slew_v_per_s / rate:.2f}, or raise slew_v_per_s if the stacks allow")


def excitation_end_s(section):
    """Loop time at which the excitation of ``section`` ends (its start for kind "none")."""
    if section.kind == "none":
        return section.start_s
    if section.kind == "chirp":
        return section.start_s + section.duration_s
    count = len(section.freqs_hz) if section.kind == "stepped_sine" else len(section.amplitudes_v)
    return section.start_s + count * section.dwell_s
