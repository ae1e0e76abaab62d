"""The FxLMS secondary-path table from stepped sines at the operating speed (thesis appendix B).

One run per actuator m (``rt-loop --speed-rpm N --excite stepped_sine
--excite-actuators m``): a sine at each frequency of the grid in turn. The
table's entry S[m, n](f) is the complex ratio of the virtual displacement at
actuator n to actuator m's command at f, as the loop sees them (command
column and virtual column of the same tick: the transport delay, the
amplifier and the chain's filter are in it, as FxLMS needs them).

Per step, after ``SETTLE_S`` (the structure's transient: the lightly damped
stack mode near 108 Hz decays in about 75 ms), both signals are fitted by
least squares with a sinusoid at the step's frequency and a constant. At
speed the unbalance response is there too, at the 1X and its harmonics,
phase-locked to the encoder: its phasors are estimated from the quiet
lead-in before the excitation starts (``[excitation].start_s``; at least 40
revolutions) and subtracted from every step, so a step next to the 1X is
not swamped by it. The fit's quality per step, ``coherence`` = power of the
fitted sine / (that + the residual's power), plays the role of the
coherence (1: all of the signal is the step's response).
"""

from dataclasses import dataclass

import numpy as np

from diag.recording import DiagnosisInputError, excited_actuators, load_recording
from dsp import selfsense
from dsp.fxlms import SecondaryPathTable
from hil import layout as names
from hil.rig import command_path
from dsp.excitation import TAPER_S, excitation_steps
from dsp.safety import MODE_RUN

SETTLE_S = 0.25
HARMONICS = 3  # 1X, 2X and 3X of the unbalance response are removed
MIN_LEAD_REVOLUTIONS = 40


@dataclass(frozen=True)
class IdentifiedPath:
    """``table`` (FxLMS lookup table), ``coherence`` (F, M, N), the actuators, sensors and speed it holds."""

    table: SecondaryPathTable
    coherence: np.ndarray
    actuators: tuple
    sensors: tuple
    speed_rpm: float

    def save(self, path):
        np.savez(path, format="rotorsense-secondary-path-1", freq_hz=self.table.freq_hz, response=self.table.response,
                 coherence=self.coherence, actuators=list(self.actuators), sensors=list(self.sensors),
                 speed_rpm=self.speed_rpm)


def load_secondary_path(path):
    """An :class:`IdentifiedPath` from a file :meth:`IdentifiedPath.save` wrote (ValueError naming the problem)."""
    try:
        with np.load(path) as data:
            if str(data["format"]) != "rotorsense-secondary-path-1":
                raise ValueError("format")
            return IdentifiedPath(SecondaryPathTable(data["freq_hz"], data["response"]), data["coherence"],
                                  tuple(str(a) for a in data["actuators"]), tuple(str(s) for s in data["sensors"]),
                                  float(data["speed_rpm"]))
    except (OSError, KeyError, ValueError) as error:
        raise ValueError(f"{path}: not a secondary-path table written by rt-identify secondary-path ({error})") from None


def _harmonic_basis(angle_rad):
    columns = []
    for k in range(1, HARMONICS + 1):
        columns += [np.cos(k * angle_rad), np.sin(k * angle_rad)]
    return np.column_stack(columns)


def _phasor(signal, time_s, freq_hz):
    """(complex amplitude, fit quality) of the sinusoid at ``freq_hz`` in ``signal`` (with a constant)."""
    omega = 2 * np.pi * freq_hz * time_s
    basis = np.column_stack([np.cos(omega), np.sin(omega), np.ones_like(time_s)])
    coefficients, *_ = np.linalg.lstsq(basis, signal, rcond=None)
    fitted = basis[:, :2] @ coefficients[:2]
    residual = signal - basis @ coefficients
    power = np.mean(fitted ** 2)
    quality = power / (power + np.mean(residual ** 2)) if power > 0 else 0.0
    return complex(coefficients[0], -coefficients[1]), float(quality)


def _one_run(path, sensors):
    ticks, columns, config = load_recording(path)
    exc = config.excitation
    actuators = excited_actuators(config)
    if exc.kind != "stepped_sine" or len(actuators) != 1:
        raise DiagnosisInputError(f"{path}: the secondary path needs stepped-sine runs exciting one actuator each "
                                  f"(rt-loop --excite stepped_sine --excite-actuators NAME); this run: {exc.kind} on "
                                  f"{', '.join(actuators)}")
    actuator = actuators[0]
    missing = [s for s in sensors if names.displacement("virtual", s) not in columns]
    if missing:
        raise DiagnosisInputError(f"{path}: sensor {missing[0]!r} is not an actuator of this recording's rig")
    rate = config.loop.rate_hz
    if np.any(ticks[:, columns.index("safety_mode")][: int((exc.start_s + len(exc.freqs_hz) * exc.dwell_s) * rate)]
              != MODE_RUN):
        raise DiagnosisInputError(f"{path}: the run had a fault during the excitation")
    time_s = ticks[:, columns.index("time_s")]
    angle = ticks[:, columns.index("angle_rad")]
    speed = float(np.median(ticks[:, columns.index("speed_rpm")]))
    command = ticks[:, columns.index(names.command(actuator))] - config.safety.offset_v
    outputs = [ticks[:, columns.index(names.displacement("virtual", s))] for s in sensors]
    start = int(round(exc.start_s * rate))
    lead = slice(int(0.2 * rate), start)  # after the filters' start-up, before the excitation
    revolutions = speed / 60.0 * (start - lead.start) / rate
    harmonics = None
    if speed > 0:
        if revolutions < MIN_LEAD_REVOLUTIONS:
            raise DiagnosisInputError(f"{path}: the lead-in before the excitation holds {revolutions:.0f} revolutions; "
                                      f"the unbalance response needs {MIN_LEAD_REVOLUTIONS} to be subtracted: raise "
                                      "[excitation].start_s")
        basis = _harmonic_basis(angle[lead])
        harmonics = [np.linalg.lstsq(np.column_stack([basis, np.ones(basis.shape[0])]), y[lead], rcond=None)[0][:-1]
                     for y in outputs]
    settle, taper = int(SETTLE_S * rate), int(TAPER_S * rate)
    response = np.zeros((len(exc.freqs_hz), len(sensors)), dtype=complex)
    quality = np.zeros((len(exc.freqs_hz), len(sensors)))
    for k, step in enumerate(excitation_steps(exc, rate)):
        window = slice(step.first_tick + settle, step.stop_tick - taper)
        if window.stop > ticks.shape[0] or window.stop - window.start < int(2 * rate / step.freq_hz):
            raise DiagnosisInputError(f"{path}: the {step.freq_hz:g} Hz step is too short after {SETTLE_S:g} s of "
                                      "settling (or the run ended before it): raise [excitation].dwell_s")
        t = time_s[window]
        u, _ = _phasor(command[window], t, step.freq_hz)
        for n, y in enumerate(outputs):
            y = y[window]
            if harmonics is not None:
                y = y - _harmonic_basis(angle[window]) @ harmonics[n]
            x, quality[k, n] = _phasor(y, t, step.freq_hz)
            response[k, n] = x / u
    return actuator, np.asarray(exc.freqs_hz, dtype=float), speed, response, quality


def identify_secondary_path(paths, sensors):
    """:class:`IdentifiedPath` from one stepped-sine recording per actuator (the same grid and speed in all);
    ``sensors``: the FxLMS error sensors by actuator name (their virtual displacements)."""
    if not paths:
        raise DiagnosisInputError("the secondary path needs one stepped-sine run per actuator")
    if not sensors:
        raise DiagnosisInputError("the secondary path needs at least one sensor")
    runs = [_one_run(p, sensors) for p in paths]
    actuators = [r[0] for r in runs]
    if len(set(actuators)) != len(actuators):
        raise DiagnosisInputError(f"two runs excite the same actuator ({', '.join(actuators)}): one run per actuator")
    grid, speed = runs[0][1], runs[0][2]
    for path, run in zip(paths, runs):
        if run[1].shape != grid.shape or not np.allclose(run[1], grid):
            raise DiagnosisInputError(f"{path}: its frequencies differ from {paths[0]}'s: one grid for all runs")
        if abs(run[2] - speed) > max(1.0, 0.005 * speed):
            raise DiagnosisInputError(f"{path}: recorded at {run[2]:.0f} rpm, {paths[0]} at {speed:.0f} rpm")
    order = np.argsort(grid)
    response = np.stack([r[3] for r in runs], axis=1)[order]
    coherence = np.stack([r[4] for r in runs], axis=1)[order]
    return IdentifiedPath(SecondaryPathTable(grid[order], response), coherence, tuple(actuators), tuple(sensors), speed)


def model_secondary_path(rotor, chain, actuators, sensors, grid_hz, speed_rpm, rate_hz, delay_ticks=1):
    """S[m, n](f) from the model: voltage of actuator m -> virtual displacement at actuator n, as the loop sees it.

    The FE model's FRF to the stack elongation, through the self-sensing
    chain's filter and the command path (hil.rig.command_path: the transport
    and the first-order lag of actuator m's amplifier, its nominal
    ``amplifier_bandwidth_hz`` in the model spec). The
    command acts ``delay_ticks`` samples after the sample it answers (sim:
    one, command -> plant step -> next frame; over a link: one block) and is
    held over that step (zero-order hold), so the response of the sampled
    sequence lags by ``delay_ticks - 0.5`` samples: the hold's equivalent
    e^(-j w T / 2) times the one-step index shift it already contains is
    e^(+j w T / 2) away from a plain ``delay_ticks`` (measured in the HIL by
    rt-identify secondary-path: a plain one-tick model lagged 5.8 deg at 320 Hz).
    """
    response = np.zeros((grid_hz.size, len(actuators), len(sensors)), dtype=complex)
    filt = selfsense.chain_response(chain, grid_hz)
    for m, actuator in enumerate(actuators):
        delay, lag = command_path(grid_hz, rate_hz, delay_ticks,
                                  rotor.spec.actuator(actuator).electrics.amplifier_bandwidth_hz)
        for n, sensor in enumerate(sensors):
            frf = rotor.frf(f"voltage:{actuator}", f"stack:{sensor}", grid_hz, speed_rpm)
            response[:, m, n] = frf * filt * delay * lag
    return SecondaryPathTable(grid_hz, response)
