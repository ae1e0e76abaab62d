"""Permittivity of a stack: ellipse fits of charge against voltage at its anti-resonance (thesis section 4.3.3).

The run: a sine at the actuator's anti-resonance at several amplitudes
(``rt-loop --excite sine``, ``[excitation] freqs_hz = [f_anti]``,
``amplitudes_v = [...]``). Per amplitude, the steady part of the step
(after ``SETTLE_S``, before its taper) is taken; the charge is the running
integral of the measured current; voltage and charge go through the same
zero-phase high-pass (removing the offset, the current sensor's offset and
drift, and the integration constant without shifting either signal's phase).

The thesis assumes the anti-resonance decouples completely, so that the
charge is electrical only. Where it does not (the IMS model's 2H notch is
6 dB deep: the stack still moves half as much as beside it, and the
mechanical charge makes an ellipse fit read about 25 % high), a reference
displacement of the stack (the strain gauge) removes it: per amplitude the
charge is regressed on voltage, its quadrature (Hilbert transform) and the
reference, ``q = C'u + C' tan(delta) u_q + g dl``, and the ellipse is fitted
to ``q - g dl``. Both fits are reported; :func:`identify_permittivity` uses
the decoupled one when the reference exists. ``g`` (C/m) is the inverse of
the f1 gain (section 4.3.4), a first estimate for :mod:`diag.ident.gain`.
"""

from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, hilbert, sosfiltfilt

from diag.ident.documents import read_document, write_document
from diag.recording import DiagnosisInputError, excited_actuators, load_recording, require_actuator
from dsp.hysteresis import HysteresisTable, fit_ellipse
from hil import layout
from dsp.excitation import excitation_steps
from dsp.safety import MODE_RUN

SETTLE_S = 0.15  # after a step starts: the structure's transient dies out
HIGHPASS_HZ = 20.0
PAD_S = 0.2  # filtered beyond the used stretch on both sides, so the filter's edges fall outside


@dataclass(frozen=True)
class AmplitudeFit:
    """One amplitude: the ellipse fits of the raw and of the decoupled charge, and the regression's g (C/m)."""

    amplitude_v: float
    freq_hz: float
    raw: object  # dsp.hysteresis.EllipseFit of the measured charge
    decoupled: object  # EllipseFit of the charge minus g * reference (None without a reference)
    mechanical_c_per_m: float  # g of the regression (nan without a reference)
    voltage_v: np.ndarray  # the filtered stretch, for plots
    charge_c: np.ndarray
    electrical_charge_c: np.ndarray


@dataclass(frozen=True)
class Permittivity:
    actuator: str
    fits: tuple
    table: HysteresisTable
    decoupled: bool

    def describe(self):
        lines = [f"{self.actuator}: permittivity at {self.fits[0].freq_hz:.2f} Hz"
                 + (" (mechanical charge removed with the reference displacement)" if self.decoupled else
                    " (anti-resonance decoupling only)")]
        for fit in self.fits:
            used = fit.decoupled if self.decoupled else fit.raw
            line = (f"  {fit.amplitude_v:6.1f} V: C' {used.capacitance_f * 1e6:.4f} uF, loss {np.degrees(used.loss_angle_rad):.2f} deg, "
                    f"residual {used.residual_rms_c / used.amplitude_charge_c * 100:.2f} % of the charge amplitude")
            if self.decoupled:
                line += (f"; without decoupling C' would read {fit.raw.capacitance_f / used.capacitance_f * 100 - 100:+.1f} %"
                         f", g = {fit.mechanical_c_per_m:.4g} C/m")
            lines.append(line)
        return "\n".join(lines)


PERMITTIVITY_FORMAT = "rotorsense-permittivity-1"


def save_permittivity(found, actuator, recording, path):
    """Write a :class:`Permittivity` as the table file rt-identify gain and config read."""
    table = found.table
    write_document(path, PERMITTIVITY_FORMAT, {
        "actuator": actuator, "freq_hz": found.fits[0].freq_hz, "decoupled_with_reference": found.decoupled,
        "amplitude_v": table.amplitude_v.tolist(), "capacitance_f": table.capacitance_f.tolist(),
        "loss_angle_rad": table.loss_angle_rad.tolist(),
        "mechanical_c_per_m": [f.mechanical_c_per_m for f in found.fits], "recording": str(recording)})


def load_permittivity(path):
    """(HysteresisTable, the file's dict) of a permittivity file."""
    document = read_document(path, PERMITTIVITY_FORMAT)
    table = HysteresisTable(np.array(document["amplitude_v"]), np.array(document["capacitance_f"]),
                            np.array(document["loss_angle_rad"]))
    return table, document


def _filtered(values, rate_hz):
    sos = butter(2, HIGHPASS_HZ, "highpass", fs=rate_hz, output="sos")
    return sosfiltfilt(sos, values)


def identify_permittivity(path, actuator, reference=True):
    """:class:`Permittivity` of ``actuator`` from a sine run at several amplitudes recorded at ``path``."""
    ticks, columns, config = load_recording(path)
    exc = config.excitation
    excited = excited_actuators(config)
    if exc.kind != "sine" or excited != (actuator,):
        raise DiagnosisInputError(f"{path}: the permittivity needs a sine run at several amplitudes exciting {actuator} "
                                  f"alone (rt-loop --excite sine --excite-actuators {actuator}); this run: "
                                  f"{exc.kind} on {', '.join(excited)}")
    if len(exc.amplitudes_v) < 1:
        raise DiagnosisInputError(f"{path}: the sine run has no amplitudes")
    rate = config.loop.rate_hz
    pad, settle = int(PAD_S * rate), int(SETTLE_S * rate)
    taper = int(0.01 * rate)
    require_actuator(columns, actuator, path)
    reference_column = layout.displacement("true", actuator)
    index = np.round(ticks[:, columns.index("time_s")] * rate).astype(np.int64)
    if not np.array_equal(np.diff(index), np.ones(index.size - 1, dtype=np.int64)):
        raise DiagnosisInputError(f"{path}: the recording has gaps (/gaps): identify from a complete run")
    voltage = ticks[:, columns.index(layout.voltage(actuator))]
    current = ticks[:, columns.index(layout.current(actuator))]
    moved = ticks[:, columns.index(reference_column)]
    use_reference = reference and bool(np.all(np.isfinite(moved)))
    fits = []
    for step in excitation_steps(exc, rate):
        first, stop = step.first_tick - index[0] + settle, step.stop_tick - index[0] - taper
        if first - pad < 0 or stop + pad > ticks.shape[0]:
            raise DiagnosisInputError(f"{path}: the run ended before the {step.amplitude_v:g} V step was over")
        span = slice(first - pad, stop + pad)
        if np.any(ticks[span, columns.index("safety_mode")] != MODE_RUN):
            raise DiagnosisInputError(f"{path}: the {step.amplitude_v:g} V step ran in a fault")
        charge = np.cumsum(current[span]) / rate
        u = _filtered(voltage[span], rate)[pad:-pad]
        q = _filtered(charge, rate)[pad:-pad]
        raw = fit_ellipse(u, q)
        decoupled, g, q_elec = None, float("nan"), q
        if use_reference:
            dl = _filtered(moved[span], rate)[pad:-pad]
            regressors = np.column_stack([u, np.imag(hilbert(u)), dl])
            coefficients, *_ = np.linalg.lstsq(regressors, q, rcond=None)
            g = float(coefficients[2])
            q_elec = q - g * dl
            decoupled = fit_ellipse(u, q_elec)
        fits.append(AmplitudeFit(step.amplitude_v, step.freq_hz, raw, decoupled, g, u, q, q_elec))
    chosen = [f.decoupled if use_reference else f.raw for f in fits]
    return Permittivity(actuator, tuple(fits), HysteresisTable.from_fits(chosen), use_reference)


def plot_loops(permittivity, path):
    """Measured charge against voltage per amplitude with the fitted ellipses (thesis Fig 4.7 style)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (axis, opened) = plt.subplots(1, 2, figsize=(12, 5.5))
    theta = np.linspace(0, 2 * np.pi, 400)
    for fit in permittivity.fits:
        used = fit.decoupled if permittivity.decoupled else fit.raw
        u_model = used.amplitude_voltage_v * np.cos(theta)
        q_model = used.capacitance_f * used.amplitude_voltage_v * (np.cos(theta) + used.loss_tangent * np.sin(theta))
        axis.plot(fit.voltage_v, fit.electrical_charge_c * 1e6, ".", markersize=1, label=f"measured {fit.amplitude_v:g} V")
        axis.plot(u_model, q_model * 1e6, "k-", linewidth=0.8)
        # the loop's opening: what is left after the capacitive line, where hysteresis shows
        opened.plot(fit.voltage_v, (fit.electrical_charge_c - used.capacitance_f * fit.voltage_v) * 1e6, ".",
                    markersize=1)
        opened.plot(u_model, (q_model - used.capacitance_f * u_model) * 1e6, "k-", linewidth=0.8)
    axis.set_xlabel("voltage deviation (V)")
    axis.set_ylabel("electrical charge (uC)")
    axis.set_title(f"{permittivity.actuator}: loops and ellipse fits at {permittivity.fits[0].freq_hz:.1f} Hz")
    axis.legend(fontsize="small", markerscale=8)
    opened.set_xlabel("voltage deviation (V)")
    opened.set_ylabel("charge minus C' u (uC): the loop's opening")
    opened.set_title("measured (dots) and ellipse (line), per amplitude")
    for a in (axis, opened):
        a.grid(True, alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
