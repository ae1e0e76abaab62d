"""Model updating: tune rotor-spec parameters so the model's FRFs and eigenfrequencies match measured ones
(thesis section 3.4.2, eqs. 3.19-3.22, table 3.3).

Objective (eq. 3.19) ``V = a V_H + (1 - a) V_f``:

- ``V_H`` (eq. 3.20): for every measured FRF i, the coherence- and
  frequency-weighted squared deviation of the model's FRF from it,
  ``sum_f W_f |H_e - H_a|^2 / sum_f W_f |H_e|^2`` (normalised, so FRFs of
  different units weigh alike), averaged over the FRFs; ``W_f = C(f) s(f)``
  (eq. 3.22) with the coherence C and ``s`` rising linearly from 1 to 2 over
  the band, so the high frequencies are not drowned by the large low ones;
- ``V_f`` (eq. 3.21): the mean squared relative deviation of the resonances,
  each measured one (a peak of a measured FRF, refined by a parabola) against
  the peak of the model's FRF on the same path near it: both sides defined
  alike, since a peak of a voltage-to-elongation FRF sits up to 2 % from the
  natural frequency beside it (the FRF's zeros pull it).

The optimiser is ``scipy.optimize.differential_evolution`` (a population-based
global search, the family of the thesis's genetic algorithm) over the
parameters' bounds, started from the spec's own values (they are part of the
first population), then polished by L-BFGS-B.

Parameters (:data:`hil.spec_parameters.PARAMETERS`) scale groups of fields of the spec's TOML
document: all disks' masses, their inertias, the passive bearings'
stiffnesses, the stack stiffness, the disc springs, the ball bearings of the
active bearing, the materials' Young's modulus, and the Rayleigh damping
constants.
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import differential_evolution
from scipy.signal import find_peaks

from diag.ident.frf import refined_extremum_hz
from hil.layout import actuator_column
from hil.rotor import RotorModel
from hil.spec import parse_spec
from hil.spec_parameters import PARAMETERS, SpecParameterError, scale_spec_document, scaled_spec, start_value


class UpdatingInputError(SpecParameterError):
    """A parameter, bound or measurement the updating cannot use; the message names it."""


@dataclass(frozen=True)
class MeasuredFrf:
    """One measured FRF: the model's input and output names, (k,) frequencies, response and coherence, and the
    resonances (Hz) found on it at full resolution (``peaks_hz``; the points compared may be a subset)."""

    input_name: str
    output_name: str
    freq_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    peaks_hz: tuple = ()


def resonance_peaks(freq_hz, response, coherence, min_coherence=0.8, prominence=0.3):
    """Prominent peaks of log |H| where coherent, each refined by a parabola through its bin and neighbours."""
    magnitude = np.log(np.abs(response))
    found, _ = find_peaks(magnitude, prominence=prominence)
    return tuple(refined_extremum_hz(freq_hz, magnitude, i) for i in found if coherence[i] >= min_coherence)


def coupled_dofs(rotor, vector):
    """The DOFs the input ``vector`` reaches through M, D and K (standstill: the y and z planes apart)."""
    linked = (np.abs(rotor.K) + np.abs(rotor.M) + np.abs(rotor.D)) > 0
    reached = np.abs(vector) > 0
    while True:
        grown = reached | linked[reached].any(axis=0)
        if np.array_equal(grown, reached):
            return np.flatnonzero(reached)
        reached = grown


def model_frf(rotor, frf):
    """The model's FRF at the measured frequencies, at standstill (batched solves over the coupled DOFs only)."""
    w = 2 * np.pi * frf.freq_hz
    vector = rotor.input_vector(frf.input_name)
    keep = coupled_dofs(rotor, vector)
    k, d, m = (a[np.ix_(keep, keep)] for a in (rotor.K, rotor.D, rotor.M))
    stiffness = k[None] + 1j * w[:, None, None] * d[None] - (w ** 2)[:, None, None] * m[None]
    rhs = np.broadcast_to(vector[keep], (w.size, keep.size))[..., None]
    displacement = np.linalg.solve(stiffness, rhs)[..., 0]
    return displacement @ rotor.output_row(frf.output_name)[keep]


PEAK_SEARCH = 0.05  # a model peak is looked for within +-5 % of the measured one
PEAK_POINTS = 21


def model_peak(rotor, frf, near_hz):
    """The model FRF's peak nearest ``near_hz`` on the same path (a resonance as the measurement defines it)."""
    freq = np.linspace(near_hz * (1 - PEAK_SEARCH), near_hz * (1 + PEAK_SEARCH), PEAK_POINTS)
    probe = MeasuredFrf(frf.input_name, frf.output_name, freq, np.zeros(freq.size, complex), np.ones(freq.size))
    magnitude = np.log(np.abs(model_frf(rotor, probe)))
    found, _ = find_peaks(magnitude)
    if not found.size:
        return float(freq[np.argmax(magnitude)])  # the peak left the window: the deviation says so
    return refined_extremum_hz(freq, magnitude, found[np.argmin(np.abs(freq[found] - near_hz))])


@dataclass(frozen=True)
class Objective:
    """V(factors) of eq. 3.19 for a start spec (its TOML document) and measured FRFs."""

    document: dict
    names: tuple
    frfs: tuple
    weight_frf: float = 0.5

    def weights(self, frf):
        ramp = 1.0 + (frf.freq_hz - frf.freq_hz[0]) / max(frf.freq_hz[-1] - frf.freq_hz[0], 1e-9)
        return frf.coherence * ramp

    def parts(self, factors):
        rotor = RotorModel(scaled_spec(self.document, dict(zip(self.names, factors))))
        v_h = 0.0
        for frf in self.frfs:
            w = self.weights(frf)
            v_h += np.sum(w * np.abs(frf.response - model_frf(rotor, frf)) ** 2) / np.sum(w * np.abs(frf.response) ** 2)
        v_h /= len(self.frfs)
        deviations = []
        for frf in self.frfs:
            for peak in frf.peaks_hz:
                model = model_peak(rotor, frf, peak)
                deviations.append(((model - peak) / peak) ** 2)
        v_f = float(np.mean(deviations)) if deviations else 0.0
        return float(v_h), v_f

    def __call__(self, factors):
        v_h, v_f = self.parts(factors)
        return self.weight_frf * v_h + (1 - self.weight_frf) * v_f


@dataclass(frozen=True)
class UpdateResult:
    names: tuple
    start_values: tuple
    values: tuple
    factors: tuple
    before: tuple  # (V, V_H, V_f) of the start spec
    after: tuple
    evaluations: int
    document: dict  # the updated spec's TOML document
    spec: object  # the updated RotorSpec


def check_bounds(document, bounds):
    """Factor bounds (lo, hi) per parameter from absolute ``bounds`` {name: (lo, hi)}; the start must lie inside."""
    factors = []
    for name, (lo, hi) in bounds.items():
        start = start_value(document, name)
        if not (np.isfinite(start) and start != 0):
            raise UpdatingInputError(f"{name}: the spec's value is {start!r}: nothing to scale")
        if not lo < hi:
            raise UpdatingInputError(f"{name}: bounds must be LO < HI, got {lo:g}:{hi:g}")
        if not lo <= start <= hi:
            raise UpdatingInputError(f"{name}: the bounds [{lo:g}, {hi:g}] exclude the start value {start:g} of the "
                                     "spec: widen them or start from another spec")
        factors.append((lo / start, hi / start) if start > 0 else (hi / start, lo / start))
    return factors


def update_model(document, frfs, bounds, weight_frf=0.5, seed=0, popsize=8, maxiter=20, progress=None):
    """:class:`UpdateResult` of tuning ``bounds`` {parameter: (lo, hi) absolute} of the spec ``document`` (its
    TOML as a dict) to match ``frfs``."""
    if not frfs:
        raise UpdatingInputError("model updating needs at least one measured FRF")
    names = tuple(bounds)
    factor_bounds = check_bounds(document, bounds)
    objective = Objective(document, names, tuple(frfs), weight_frf)
    start = np.ones(len(names))
    before = objective.parts(start)
    generation = [0]

    def report(xk, convergence):
        generation[0] += 1
        if progress is not None:
            progress(generation[0], maxiter, float(objective(xk)))
        return False

    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # many small solves: BLAS threads cost more than they give
        result = differential_evolution(objective, factor_bounds, x0=start, seed=seed, popsize=popsize,
                                        maxiter=maxiter, tol=1e-8, polish=True, callback=report, init="latinhypercube")
    after = objective.parts(result.x)
    starts = tuple(start_value(document, n) for n in names)
    factors = dict(zip(names, map(float, result.x)))
    return UpdateResult(names, starts, tuple(v * factors[n] for n, v in zip(names, starts)), tuple(factors.values()),
                        (weight_frf * before[0] + (1 - weight_frf) * before[1], *before), (float(result.fun), *after),
                        int(result.nfev), scale_spec_document(document, factors), scaled_spec(document, factors))


def measured_from_npz(path, band, step_hz, min_coherence):
    """A :class:`MeasuredFrf` from an ``rt-identify chirp`` file: H1 where coherent, in ``band``, every ``step_hz``."""
    try:
        with np.load(path) as data:
            freq, h1, coherence = data["freq_hz"], data["h1"], data["coherence"]
            columns = (str(data["input"]), str(data["output"]))
    except (OSError, KeyError, ValueError) as error:
        raise UpdatingInputError(f"{path}: not an FRF written by rt-identify chirp ({error})") from None
    source, target = actuator_column(columns[0]), actuator_column(columns[1])
    if not (source and target and source[0] == "voltage" and target[0] == "true"):
        raise UpdatingInputError(f"{path}: an FRF {columns[0]} -> {columns[1]}; model updating compares stack "
                                 "voltage (voltage_NAME_v) to stack elongation (true_NAME_m)")
    spacing = freq[1] - freq[0]
    take = max(int(round(step_hz / spacing)), 1)
    keep = np.flatnonzero((freq >= band[0]) & (freq <= band[1]) & (coherence >= min_coherence))[::take]
    if keep.size < 5:
        raise UpdatingInputError(f"{path}: fewer than 5 coherent bins in {band[0]:g}-{band[1]:g} Hz")
    inside = (freq >= band[0]) & (freq <= band[1])
    peaks = resonance_peaks(freq[inside], h1[inside], coherence[inside], min_coherence)
    return MeasuredFrf(f"voltage:{source[1]}", f"stack:{target[1]}", freq[keep], h1[keep], coherence[keep],
                       peaks)


def plot_update(spec_before, spec_after, frfs, path):
    """Measured FRFs (dots) against the model before and after updating (thesis Fig 3.15 style)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before, after = RotorModel(spec_before), RotorModel(spec_after)
    figure, axes = plt.subplots(len(frfs), 1, figsize=(8, 3.2 * len(frfs)), squeeze=False)
    for axis, frf in zip(axes[:, 0], frfs):
        fine = MeasuredFrf(frf.input_name, frf.output_name, np.linspace(frf.freq_hz[0], frf.freq_hz[-1], 600),
                           np.zeros(600, complex), np.ones(600))
        axis.semilogy(frf.freq_hz, np.abs(frf.response), "k.", markersize=4, label="measured")
        axis.semilogy(fine.freq_hz, np.abs(model_frf(before, fine)), "r--", linewidth=1, label="model before")
        axis.semilogy(fine.freq_hz, np.abs(model_frf(after, fine)), "b-", linewidth=1, label="model after")
        axis.set_title(f"{frf.input_name} -> {frf.output_name}")
        axis.set_ylabel("|H| (m/V)")
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize="small")
    axes[-1, 0].set_xlabel("frequency (Hz)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
