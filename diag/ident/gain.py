"""The f1^-1 gain: mechanical charge to displacement, from a run-up and the reference sensor (thesis section 4.3.4).

With the permittivity table known, the mechanical charge of a stack is the
measured charge minus the table's electrical charge, and the self-sensed
displacement is ``gain * q_mech``. This step fits ``gain`` (m/C) by least
squares against the reference displacement (the strain gauge) over a
run-up, where the rotor's response sweeps through amplitudes and phases:

- voltage, charge (integrated current) and reference through one zero-phase
  band-pass (the self-sensing chain's band, ``[selfsense].pass_lo_hz`` to
  ``pass_hi_hz``), so offsets and drift drop out and no phase is shifted;
- ``q_elec`` from the table, with the voltage's quadrature (Hilbert);
- ``gain = <dl, q_mech> / <q_mech, q_mech>``, the residual as the rms of
  ``dl - gain q_mech`` relative to the rms of ``dl``;
- linearity: the same fit in ``LINEARITY_BINS`` bins of the reference's
  amplitude (its analytic envelope); the spread of those gains says whether
  one scalar holds over the range.
"""

from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, hilbert, sosfiltfilt

from diag.ident.documents import read_document, write_document
from diag.recording import DiagnosisInputError, load_recording, require_actuator
from dsp.hysteresis import HysteresisTable
from hil import layout
from hil.config import selfsense_pass_hi_hz
from dsp.safety import MODE_RUN

LINEARITY_BINS = 4
MAX_SPREAD = 0.05  # gains of the amplitude bins further apart than this (relative) fail the linearity check
EDGE_S = 0.5  # cut at both ends after filtering


@dataclass(frozen=True)
class GainFit:
    actuator: str
    gain_m_per_c: float
    residual: float  # rms(dl - gain q_mech) / rms(dl)
    bin_amplitudes_m: tuple  # centre of each amplitude bin of the reference, m
    bin_gains_m_per_c: tuple
    spread: float  # (max - min) / mean of the bin gains
    samples: int

    @property
    def linear(self):
        return self.spread <= MAX_SPREAD

    def describe(self):
        verdict = "linear over the range" if self.linear else f"NOT linear (spread above {100 * MAX_SPREAD:g} %)"
        bins = ", ".join(f"{g:.5g} at {a * 1e6:.2f} um" for a, g in zip(self.bin_amplitudes_m, self.bin_gains_m_per_c))
        return (f"{self.actuator}: f1^-1 gain {self.gain_m_per_c:.6g} m/C, residual {100 * self.residual:.2f} % of the "
                f"reference, over {self.samples} samples; per amplitude bin: {bins}; spread {100 * self.spread:.2f} %: "
                f"{verdict}")


GAIN_FORMAT = "rotorsense-gain-1"


def save_gain(fit, permittivity_path, recording, path):
    """Write a :class:`GainFit` as the file rt-identify config reads."""
    write_document(path, GAIN_FORMAT, {
        "actuator": fit.actuator, "gain_m_per_c": fit.gain_m_per_c, "residual": fit.residual,
        "bin_amplitudes_m": fit.bin_amplitudes_m, "bin_gains_m_per_c": fit.bin_gains_m_per_c, "spread": fit.spread,
        "linear": fit.linear, "permittivity": str(permittivity_path), "recording": str(recording)})


def load_gain(path):
    """The dict of a gain file."""
    return read_document(path, GAIN_FORMAT)


def identify_gain(path, actuator, table):
    """:class:`GainFit` of ``actuator`` from the run-up recorded at ``path`` and a :class:`HysteresisTable`."""
    if not isinstance(table, HysteresisTable):
        raise TypeError("table must be a dsp.hysteresis.HysteresisTable")
    ticks, columns, config = load_recording(path)
    require_actuator(columns, actuator, path)
    rate = config.loop.rate_hz
    reference_column = layout.displacement("true", actuator)
    reference = ticks[:, columns.index(reference_column)]
    if not np.all(np.isfinite(reference)):
        raise DiagnosisInputError(f"{path}: no reference displacement for {actuator} ({reference_column} is not "
                                  "measured everywhere): the gain needs the strain gauge")
    if np.any(ticks[:, columns.index("safety_mode")] != MODE_RUN):
        running = ticks[:, columns.index("safety_mode")] == MODE_RUN
        ticks, reference = ticks[running], reference[running]  # the stop ramp at the end
    index = np.round(ticks[:, columns.index("time_s")] * rate).astype(np.int64)
    if not np.array_equal(np.diff(index), np.ones(index.size - 1, dtype=np.int64)):
        raise DiagnosisInputError(f"{path}: the recording has gaps or faults inside: identify from a complete run")
    edge = int(EDGE_S * rate)
    if ticks.shape[0] < 4 * edge + LINEARITY_BINS * 100:
        raise DiagnosisInputError(f"{path}: {ticks.shape[0]} samples are too few for the gain")
    sos = butter(2, [config.selfsense.pass_lo_hz, min(selfsense_pass_hi_hz(config), 0.45 * rate)], "bandpass",
                 fs=rate, output="sos")
    band = lambda values: sosfiltfilt(sos, values)[edge:-edge]  # noqa: E731
    u = band(ticks[:, columns.index(layout.voltage(actuator))])
    q = band(np.cumsum(ticks[:, columns.index(layout.current(actuator))]) / rate)
    dl = band(reference)
    q_mech = q - table.electrical_charge_c(u, np.imag(hilbert(u)))
    gain = float(np.dot(dl, q_mech) / np.dot(q_mech, q_mech))
    residual = float(np.sqrt(np.mean((dl - gain * q_mech) ** 2) / np.mean(dl ** 2)))
    envelope = np.abs(hilbert(dl))
    edges = np.quantile(envelope, np.linspace(0, 1, LINEARITY_BINS + 1))
    centres, gains = [], []
    for k in range(LINEARITY_BINS):
        inside = (envelope >= edges[k]) & (envelope <= edges[k + 1])
        centres.append(float(np.median(envelope[inside])))
        gains.append(float(np.dot(dl[inside], q_mech[inside]) / np.dot(q_mech[inside], q_mech[inside])))
    spread = float((max(gains) - min(gains)) / np.mean(gains))
    return GainFit(actuator, gain, residual, tuple(centres), tuple(gains), spread, int(dl.size))
