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

Parameters (:data:`PARAMETERS`) scale groups of spec fields: all disks'
masses, their inertias, the passive bearings' stiffnesses, the stack
stiffness, the disc springs, the ball bearings of the active bearing, the
shafts' Young's modulus, and the Rayleigh damping constants.
"""

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.optimize import differential_evolution
from scipy.signal import find_peaks

from hil.rotor import RotorModel


class UpdatingInputError(ValueError):
    """A parameter, bound or measurement the updating cannot use; the message names it."""


def _scale_disks(spec, value, fields):
    base = spec.disks
    return dataclasses.replace(spec, disks=tuple(dataclasses.replace(d, **{f: value * getattr(d, f) for f in fields})
                                                 for d in base))


def _get_disks(spec, field):
    return getattr(spec.disks[0], field) if spec.disks else float("nan")


# name -> (getter(spec) -> its value (the first of a group), setter(spec, factor) -> spec scaled by factor)
PARAMETERS = {
    "disk_mass": (lambda s: _get_disks(s, "mass_kg"), lambda s, k: _scale_disks(s, k, ("mass_kg",))),
    "disk_inertia": (lambda s: _get_disks(s, "transverse_inertia_kgm2"),
                     lambda s, k: _scale_disks(s, k, ("polar_inertia_kgm2", "transverse_inertia_kgm2"))),
    "bearing_stiffness": (lambda s: s.bearings[0].kyy, lambda s, k: dataclasses.replace(
        s, bearings=tuple(dataclasses.replace(b, kyy=k * b.kyy, kzz=k * b.kzz, kyz=k * b.kyz, kzy=k * b.kzy)
                          for b in s.bearings))),
    "stack_stiffness": (lambda s: s.active_bearing.stack_stiffness_n_per_m, lambda s, k: dataclasses.replace(
        s, active_bearing=dataclasses.replace(s.active_bearing,
                                              stack_stiffness_n_per_m=k * s.active_bearing.stack_stiffness_n_per_m))),
    "disc_spring_stiffness": (lambda s: s.active_bearing.disc_spring_stiffness_n_per_m, lambda s, k: dataclasses.replace(
        s, active_bearing=dataclasses.replace(
            s.active_bearing, disc_spring_stiffness_n_per_m=k * s.active_bearing.disc_spring_stiffness_n_per_m))),
    "ball_bearing_stiffness": (lambda s: s.active_bearing.ball_bearing_stiffness_n_per_m,
                               lambda s, k: dataclasses.replace(s, active_bearing=dataclasses.replace(
                                   s.active_bearing,
                                   ball_bearing_stiffness_n_per_m=k * s.active_bearing.ball_bearing_stiffness_n_per_m))),
    "youngs_modulus": (lambda s: s.elements[0].material.youngs_modulus_pa, lambda s, k: dataclasses.replace(
        s, elements=tuple(dataclasses.replace(e, material=dataclasses.replace(
            e.material, youngs_modulus_pa=k * e.material.youngs_modulus_pa)) for e in s.elements))),
    "damping_alpha": (lambda s: s.alpha_per_s, lambda s, k: dataclasses.replace(s, alpha_per_s=k * s.alpha_per_s)),
    "damping_beta": (lambda s: s.beta_s, lambda s, k: dataclasses.replace(s, beta_s=k * s.beta_s)),
}


def scaled_spec(spec, factors):
    """``spec`` with each named parameter group scaled by its factor."""
    for name, factor in factors.items():
        if name not in PARAMETERS:
            raise UpdatingInputError(f"unknown parameter {name!r} (parameters: {', '.join(PARAMETERS)})")
        spec = PARAMETERS[name][1](spec, float(factor))
    return spec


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
    peaks = []
    for i in found:
        if coherence[i] < min_coherence or i == 0 or i == magnitude.size - 1:
            continue
        a, b, c = magnitude[i - 1], magnitude[i], magnitude[i + 1]
        shift = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c < 0 else 0.0
        peaks.append(float(freq_hz[i] + shift * (freq_hz[i + 1] - freq_hz[i])))
    return tuple(peaks)


def measured_resonances(frfs, max_count=6):
    """Resonance frequencies (Hz) of the measured FRFs (their ``peaks_hz``), merged within 2 %."""
    peaks = [f for frf in frfs for f in frf.peaks_hz]
    merged = []
    for f in sorted(peaks):
        if not merged or f > merged[-1] * 1.02:
            merged.append(f)
    return np.array(merged[:max_count])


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
    i = found[np.argmin(np.abs(freq[found] - near_hz))]
    a, b, c = magnitude[i - 1], magnitude[i], magnitude[i + 1]
    shift = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c < 0 else 0.0
    return float(freq[i] + shift * (freq[1] - freq[0]))


def natural_frequencies(rotor, count):
    """The ``count`` lowest undamped natural frequencies (Hz), each once (the y/z pairs merged)."""
    values = scipy.linalg.eigh(rotor.K, rotor.M, eigvals_only=True, subset_by_index=[0, 2 * count + 1])
    freqs = np.sqrt(np.abs(values)) / (2 * np.pi)
    distinct = []
    for f in freqs:
        if not distinct or f > distinct[-1] * 1.001:
            distinct.append(f)
    return np.array(distinct[:count])


@dataclass(frozen=True)
class Objective:
    """V(factors) of eq. 3.19 for a start spec and measured FRFs."""

    spec: object
    names: tuple
    frfs: tuple
    resonances_hz: np.ndarray
    weight_frf: float = 0.5

    def weights(self, frf):
        ramp = 1.0 + (frf.freq_hz - frf.freq_hz[0]) / max(frf.freq_hz[-1] - frf.freq_hz[0], 1e-9)
        return frf.coherence * ramp

    def parts(self, factors):
        rotor = RotorModel(scaled_spec(self.spec, dict(zip(self.names, factors))))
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
    spec: object  # the updated RotorSpec


def check_bounds(spec, bounds):
    """Factor bounds (lo, hi) per parameter from absolute ``bounds`` {name: (lo, hi)}; the start must lie inside."""
    factors = []
    for name, (lo, hi) in bounds.items():
        if name not in PARAMETERS:
            raise UpdatingInputError(f"unknown parameter {name!r} (parameters: {', '.join(PARAMETERS)})")
        start = PARAMETERS[name][0](spec)
        if not (np.isfinite(start) and start != 0):
            raise UpdatingInputError(f"{name}: the spec's value is {start!r}: nothing to scale")
        if not lo < hi:
            raise UpdatingInputError(f"{name}: bounds must be LO < HI, got {lo:g}:{hi:g}")
        if not lo <= start <= hi:
            raise UpdatingInputError(f"{name}: the bounds [{lo:g}, {hi:g}] exclude the start value {start:g} of the "
                                     "spec: widen them or start from another spec")
        factors.append((lo / start, hi / start) if start > 0 else (hi / start, lo / start))
    return factors


def update_model(spec, frfs, bounds, weight_frf=0.5, seed=0, popsize=8, maxiter=20, progress=None):
    """:class:`UpdateResult` of tuning ``bounds`` {parameter: (lo, hi) absolute} to match ``frfs``."""
    if not frfs:
        raise UpdatingInputError("model updating needs at least one measured FRF")
    names = tuple(bounds)
    factor_bounds = check_bounds(spec, bounds)
    objective = Objective(spec, names, tuple(frfs), measured_resonances(frfs), weight_frf)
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
    values = tuple(float(PARAMETERS[n][0](spec) * k) for n, k in zip(names, result.x))
    return UpdateResult(names, tuple(float(PARAMETERS[n][0](spec)) for n in names), values, tuple(map(float, result.x)),
                        (objective.weight_frf * before[0] + (1 - weight_frf) * before[1], *before),
                        (float(result.fun), *after), int(result.nfev),
                        scaled_spec(spec, dict(zip(names, result.x))))


# Where each parameter lives in a spec TOML document ("*": every item of a list or table)
SPEC_KEYS = {
    "disk_mass": [("disks", "*", "mass_kg")],
    "disk_inertia": [("disks", "*", "polar_inertia_kgm2"), ("disks", "*", "transverse_inertia_kgm2")],
    "bearing_stiffness": [("bearings", "*", key) for key in ("kyy", "kzz", "kyz", "kzy")],
    "stack_stiffness": [("active_bearing", "stack_stiffness_n_per_m")],
    "disc_spring_stiffness": [("active_bearing", "disc_spring_stiffness_n_per_m")],
    "ball_bearing_stiffness": [("active_bearing", "ball_bearing_stiffness_n_per_m")],
    "youngs_modulus": [("materials", "*", "youngs_modulus_pa")],
    "damping_alpha": [("damping", "alpha_per_s")],
    "damping_beta": [("damping", "beta_s")],
}


def scale_spec_document(document, factors):
    """A deep copy of a spec TOML document (dict) with the parameters' fields scaled: what write_spec saves."""
    import copy

    document = copy.deepcopy(document)

    def walk(node, path, factor):
        if not path:
            return
        head, rest = path[0], path[1:]
        if head == "*":
            items = node if isinstance(node, list) else list(node.values()) if isinstance(node, dict) else []
            for item in items:
                walk(item, rest, factor)
        elif isinstance(node, dict) and head in node:
            if rest:
                walk(node[head], rest, factor)
            else:
                node[head] = float(node[head]) * factor

    for name, factor in factors.items():
        if name not in SPEC_KEYS:
            raise UpdatingInputError(f"unknown parameter {name!r} (parameters: {', '.join(SPEC_KEYS)})")
        for path in SPEC_KEYS[name]:
            walk(document, path, float(factor))
    return document


def measured_from_npz(path, band, step_hz, min_coherence):
    """A :class:`MeasuredFrf` from an ``rt-identify chirp`` file: H1 where coherent, in ``band``, every ``step_hz``."""
    import re

    try:
        with np.load(path) as data:
            freq, h1, coherence = data["freq_hz"], data["h1"], data["coherence"]
            columns = (str(data["input"]), str(data["output"]))
    except (OSError, KeyError, ValueError) as error:
        raise UpdatingInputError(f"{path}: not an FRF written by rt-identify chirp ({error})") from None
    source, target = (re.fullmatch(r"voltage_(\w\w)_v", columns[0]), re.fullmatch(r"true_(\w\w)_m", columns[1]))
    if not (source and target):
        raise UpdatingInputError(f"{path}: an FRF {columns[0]} -> {columns[1]}; model updating compares stack "
                                 "voltage (voltage_XX_v) to stack elongation (true_XX_m)")
    spacing = freq[1] - freq[0]
    take = max(int(round(step_hz / spacing)), 1)
    keep = np.flatnonzero((freq >= band[0]) & (freq <= band[1]) & (coherence >= min_coherence))[::take]
    if keep.size < 5:
        raise UpdatingInputError(f"{path}: fewer than 5 coherent bins in {band[0]:g}-{band[1]:g} Hz")
    inside = (freq >= band[0]) & (freq <= band[1])
    peaks = resonance_peaks(freq[inside], h1[inside], coherence[inside], min_coherence)
    return MeasuredFrf(f"voltage:{source.group(1)}", f"stack:{target.group(1)}", freq[keep], h1[keep], coherence[keep],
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
