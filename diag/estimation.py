"""Unbalance estimation at one candidate node: least squares and Huber-weighted least squares (IRLS).

Observation model (thesis eqs 5.24-5.30): at speed Omega_k the phasor of
sensor s responds to an unbalance u (complex, kg m, angle from the encoder
zero mark in the direction of rotation) at node p as

    y[k, s] = a_p[k, s] u,   a_p = rows of K_dyn(Omega_k)^-1 at the sensors
                                   times the unbalance force pattern (eq. 5.25)

stacked over speeds and sensors into y (m,) and a (m,). Least squares gives
u = a^H y / a^H a (eq. 5.30); the relative residual |y - a u| / |y| (eq. 5.31)
says how well node p explains the data. Huber IRLS (eqs 5.41-5.49) reweights
the observations with Huber weights, scale sigma = median |e - T(e)| (T the
Tukey halfspace median of the complex residuals), until the relative change
of u falls below ``tolerance`` (eq. 5.49) or ``max_iterations`` is reached.

Closed loop (eq. 5.36): with the controller running, the measured phasors
contain the response to the actuator forces; subtracting
H_act(Omega) U_act (the model's response to the measured voltage phasors)
leaves the response to the unbalance alone.
"""

import numbers
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from numba import njit

from diag.robust import HUBER_TUNING, _residual_scale, _tukey_median, _weights
from dsp._checks import require
from hil.rig import hold_images
from hil.rotor import GMM_TO_KGM


@dataclass(frozen=True)
class Estimate:
    """An unbalance estimate at one node: magnitude g mm, phase deg, relative residual, method, iterations."""

    node: int
    unbalance: complex  # kg m
    relative_residual: float
    method: str
    iterations: int
    converged: bool
    weights: np.ndarray

    @property
    def magnitude_gmm(self):
        return abs(self.unbalance) / GMM_TO_KGM

    @property
    def phase_deg(self):
        return float(np.degrees(np.angle(self.unbalance)))


class InfluenceCache:
    """A model's influence rows, kept for the diagnoses that reuse them (a live diagnosis, every update).

    Unbalance rows per (speed, sensors) for every shaft node, least recently used dropped beyond ``size``:
    one factorisation of K_dyn per speed serves all nodes, rows[node, sensor] = sensor phasor per 1 kg m of
    unbalance at phase 0 on that node. And the hold images' part of :func:`actuator_influence` per (sensors,
    actuators, whole rpm, rate, amplifiers), HOLD_IMAGES_KEPT at most: 40 solves a speed.
    """

    def __init__(self, rotor, size=256):
        self.rotor = rotor
        self.size = int(size)
        self._blocks = OrderedDict()
        self._images = OrderedDict()

    def block(self, speed_rpm, sensors):
        key = (float(speed_rpm), tuple(sensors))
        if key in self._blocks:
            self._blocks.move_to_end(key)
            return self._blocks[key]
        rotor = self.rotor
        rows = np.array([rotor.output_row(name) for name in sensors])
        forces = np.column_stack([rotor.unbalance_force(n, 1.0 / GMM_TO_KGM, 0.0, speed_rpm)
                                  for n in range(rotor.shaft_nodes)])
        block = (rows @ np.linalg.solve(rotor.dynamic_stiffness(speed_rpm), forces)).T  # (nodes, sensors)
        self._blocks[key] = block
        if len(self._blocks) > self.size:
            self._blocks.popitem(last=False)
        return block

    def rows(self, nodes, speeds_rpm, sensors):
        """(candidates, speeds x sensors): each candidate's model rows stacked by speed (sensors fastest)."""
        return np.hstack([self.block(s, sensors)[list(nodes)] for s in speeds_rpm])

    def hold_images_part(self, sensors, actuators, speed_rpm, held_at_hz, amplifiers_hz, rows, inputs):
        """(sensors, actuators), read-only: the hold images' part of :func:`actuator_influence` at ``speed_rpm``
        (a whole rpm: the images are kHz away, so a speed within 0.5 rpm moves them by 1e-5 of themselves), the
        1X's own left out; ``rows`` (sensors, dof) and ``inputs`` (dof, actuators) the model's, for a miss."""
        key = (tuple(sensors), tuple(actuators), float(speed_rpm), float(held_at_hz), tuple(amplifiers_hz))
        if key in self._images:
            self._images.move_to_end(key)
            return self._images[key]
        freqs, weights = hold_images(speed_rpm / 60.0, held_at_hz, amplifiers_hz)
        block = np.zeros((rows.shape[0], len(actuators)), dtype=complex)
        for k, (f, weight) in enumerate(zip(freqs, weights)):
            if k == len(freqs) // 2:
                continue
            response = rows @ self.rotor.solve_dynamic(speed_rpm, abs(f), inputs)
            block += (response if f >= 0 else np.conj(response)) * weight[None, :]
        block.setflags(write=False)
        self._images[key] = block
        while len(self._images) > HOLD_IMAGES_KEPT:
            self._images.popitem(last=False)
        return block


HOLD_IMAGES_KEPT = 256  # image blocks an InfluenceCache keeps (speeds x sensor sets x rates); the oldest go first


def influence(rotor, node, speeds_rpm, sensors):
    """a (speeds x sensors,): sensor phasors per 1 kg m of unbalance at phase 0 on ``node``, stacked by speed."""
    return InfluenceCache(rotor).rows([int(node)], speeds_rpm, sensors)[0]


def actuator_influence(rotor, speeds_rpm, sensors, actuators=None, held_at_hz=None, cache=None):
    """H (speeds x sensors, actuators): sensor phasors per volt of each actuator (default: all of the rotor's,
    in spec order) at the 1X frequency. ``held_at_hz``: the loop rate of a DAQ that held each command over a
    sample and sampled at the end of the hold (hil.config.DAQ_SAMPLINGS "held"): then each sensor's response
    sums the hold's images aliased onto the 1X (hil.rig.hold_images), per volt of the voltage's fundamental
    as hil.rig.command_path models it; a stack's own elongation follows the held voltage within a sample and
    reads 9 deg behind its FRF at 2 kHz, 0.14 deg at 10 kHz on the IMS rig. None: the FRF itself. The images
    other than the 1X's own are solved once per whole rpm and kept in ``cache`` (an :class:`InfluenceCache`
    of ``rotor``; None: one for this call), which a live diagnosis passes so as not to repeat 40 solves a
    speed at every update."""
    actuators = rotor.actuator_names if actuators is None else actuators
    cache = InfluenceCache(rotor) if cache is None else cache
    require(isinstance(cache, InfluenceCache) and cache.rotor is rotor, "cache must be an InfluenceCache of this rotor")
    rows = np.array([rotor.output_row(name) for name in sensors])
    inputs = np.column_stack([rotor.actuator_input(a) for a in actuators]).astype(complex)
    amplifiers_hz = tuple(rotor.spec.actuator(a).electrics.amplifier_bandwidth_hz for a in actuators)
    if held_at_hz is not None:
        fastest_hz = max(speeds_rpm) / 60.0
        require(isinstance(held_at_hz, numbers.Real) and not isinstance(held_at_hz, (bool, np.bool_))
                and np.isfinite(held_at_hz) and held_at_hz > 2.0 * fastest_hz,
                f"held_at_hz must be a loop rate above twice the fastest 1X ({2.0 * fastest_hz:g} Hz), got "
                f"{held_at_hz!r}")
    blocks = []
    for speed in speeds_rpm:
        plain = rows @ rotor.solve_dynamic(speed, None, inputs)
        if held_at_hz is None:
            blocks.append(plain)
            continue
        _, weights = hold_images(speed / 60.0, held_at_hz, amplifiers_hz)
        images = cache.hold_images_part(sensors, actuators, round(speed), held_at_hz, amplifiers_hz, rows, inputs)
        blocks.append(plain * weights[len(weights) // 2][None, :] + images)
    return np.vstack(blocks)


def least_squares(a, y):
    """(u, relative residual) of the one-unknown complex least squares y ~ a u."""
    a, y = _checked(a, y)
    u = complex(np.vdot(a, y) / np.vdot(a, a).real)
    return u, float(np.linalg.norm(y - a * u) / np.linalg.norm(y))


def huber_irls(a, y, tolerance=1e-4, max_iterations=50, tuning=HUBER_TUNING):
    """(u, weighted relative residual, weights, iterations, converged) of Huber-weighted IRLS for y ~ a u.

    Two choices beyond the thesis, both for operating points whose response
    differs by orders of magnitude across speed: the residuals are weighed
    relative to their model row (e_i / |a_i|, in units of unbalance), so an
    operating point near resonance does not dominate the scale; and the
    iteration starts from the Tukey median of the single-observation
    estimates y_i / a_i, a start that up to half of the observations cannot
    move, rather than from least squares, which two corrupted operating
    points out of five already drag into the wrong basin. Compiled: ~50 us
    for 20 observations.
    """
    a, y = _checked(a, y)
    weights = np.ones(y.size)
    u, relative, iterations, converged = _huber_irls(a, y, tolerance, int(max_iterations), tuning, weights)
    return complex(u), float(relative), weights, int(iterations), bool(converged)


def irls(a, y, start, scale=None, tolerance=1e-4, max_iterations=50, tuning=HUBER_TUNING):
    """The IRLS loop: Huber weights on e_i / |a_i|, weighted LS update, until the relative change < tolerance.

    ``scale=None`` re-estimates sigma = median |e - T(e)| every iteration (eq. 5.47);
    a number holds it fixed. Returns (u, weights, iterations, converged).
    """
    a, y = _checked(a, y)
    require(scale is None or (np.isfinite(scale) and scale > 0), f"scale must be None or > 0, got {scale}")
    weights = np.ones(y.size)
    u, iterations, converged = _irls(a, y, complex(start), -1.0 if scale is None else float(scale), tolerance,
                                     int(max_iterations), tuning, weights)
    return complex(u), weights, int(iterations), bool(converged)


@njit(cache=True, nogil=True)
def _huber_irls(a, y, tolerance, max_iterations, tuning, weights):
    """Compiled :func:`huber_irls`: Tukey-median start, IRLS, weighted relative residual; fills ``weights``."""
    peak = np.abs(a).max()
    ratios = np.empty(a.shape[0], dtype=np.complex128)
    m = 0
    for i in range(a.shape[0]):
        if abs(a[i]) > 1e-12 * peak:
            ratios[m] = y[i] / a[i]
            m += 1
    if m >= 3:
        start = _tukey_median(ratios[:m])
    else:
        start = np.vdot(a, y) / np.vdot(a, a).real
    u, iterations, converged = _irls(a, y, start, -1.0, tolerance, max_iterations, tuning, weights)
    explained = 0.0
    total = 0.0
    for i in range(a.shape[0]):
        explained += weights[i] * abs(y[i] - a[i] * u) ** 2
        total += weights[i] * abs(y[i]) ** 2
    return u, np.sqrt(explained / total), iterations, converged


@njit(cache=True, nogil=True)
def _irls(a, y, start, scale, tolerance, max_iterations, tuning, weights):
    """Compiled IRLS loop; ``scale`` < 0 re-estimates it every iteration. Returns (u, iterations, converged)."""
    n = a.shape[0]
    peak = np.abs(a).max()
    normalised = np.zeros(n, dtype=np.complex128)
    usable = np.empty(n, dtype=np.complex128)
    u = start
    converged = False
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        m = 0
        for i in range(n):
            if abs(a[i]) > 1e-12 * peak:
                normalised[i] = (y[i] - a[i] * u) / abs(a[i])
                usable[m] = normalised[i]
                m += 1
            else:
                normalised[i] = 0.0
        _weights(normalised, _residual_scale(usable[:m]) if scale < 0.0 else scale, abs(u), tuning, weights)
        numerator = 0j
        denominator = 0.0
        for i in range(n):
            numerator += weights[i] * np.conj(a[i]) * y[i]
            denominator += weights[i] * abs(a[i]) ** 2
        new = numerator / denominator
        change = abs(new - u) / max(abs(new), 1e-300)
        u = new
        if change < tolerance:
            converged = True
            break
    return u, iterations, converged


@njit(cache=True, nogil=True)
def _huber_irls_multi(a, y, start, tolerance, max_iterations, tuning, weights):
    """Huber IRLS for several unknowns, y (m,) ~ a (m, k) @ u (k,), from ``start``.

    Residuals are weighed relative to their row's norm (the one-unknown rule), the scale is
    median |e - T(e)| each iteration; the update solves a^H W a u = a^H W y. Returns (u, iterations, converged).
    """
    m, k = a.shape
    row_norm = np.sqrt(np.sum(np.abs(a) ** 2, axis=1))
    peak = row_norm.max()
    normalised = np.zeros(m, dtype=np.complex128)
    usable = np.empty(m, dtype=np.complex128)
    u = start.copy()
    converged = False
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        fitted = a @ u
        count = 0
        for i in range(m):
            if row_norm[i] > 1e-12 * peak:
                normalised[i] = (y[i] - fitted[i]) / row_norm[i]
                usable[count] = normalised[i]
                count += 1
            else:
                normalised[i] = 0.0
        _weights(normalised, _residual_scale(usable[:count]), np.sqrt(np.sum(np.abs(u) ** 2)), tuning, weights)
        weighted = np.conj(a.T) * weights
        new = np.linalg.solve(weighted @ a, weighted @ y)
        change = np.sqrt(np.sum(np.abs(new - u) ** 2) / max(np.sum(np.abs(new) ** 2), 1e-300))
        u = new
        if change < tolerance:
            converged = True
            break
    return u, iterations, converged


def estimate(a, y, node, method="ls", **kwargs):
    """An :class:`Estimate` by ``method`` 'ls' or 'wls' (Huber IRLS)."""
    require(method in ("ls", "wls"), f"method must be ls or wls, got {method!r}")
    if method == "ls":
        u, relative = least_squares(a, y)
        return Estimate(int(node), u, relative, "ls", 1, True, np.ones(np.size(y)))
    u, relative, weights, iterations, converged = huber_irls(a, y, **kwargs)
    return Estimate(int(node), u, relative, "wls", iterations, converged, weights)


def closed_loop_correction(y, voltage_phasors, actuator_matrix):
    """Eq. 5.36: the measured phasors minus the model's response to the measured actuator voltages.

    y (m,), voltage_phasors (speeds, actuators) in V, actuator_matrix (m, actuators)
    from :func:`actuator_influence`; the sensors vary fastest within a speed block.
    """
    voltages = np.asarray(voltage_phasors, dtype=complex)
    per_speed = actuator_matrix.shape[0] // voltages.shape[0]
    require(per_speed * voltages.shape[0] == actuator_matrix.shape[0],
            "voltage_phasors must have one row per speed of the actuator matrix")
    response = np.concatenate([actuator_matrix[k * per_speed:(k + 1) * per_speed] @ voltages[k]
                               for k in range(voltages.shape[0])])
    return np.asarray(y, dtype=complex) - response


def _checked(a, y):
    a = np.asarray(a, dtype=complex).ravel()
    y = np.asarray(y, dtype=complex).ravel()
    require(a.shape == y.shape, f"a and y must have the same length, got {a.size} and {y.size}")
    require(a.size >= 1, "estimation needs at least one observation")
    require(bool(np.all(np.isfinite(a)) and np.all(np.isfinite(y))), "observations must be finite (drop NaN phasors first)")
    require(np.linalg.norm(a) > 0, "the model rows are all zero: this node does not reach the sensors (standstill?)")
    require(np.linalg.norm(y) > 0, "the observations are all zero: no unbalance response to estimate from")
    return a, y



def warm_kernels():
    """Compile (or load) the estimators' kernels on a toy problem, before a run whose live diagnosis will
    call them (see :func:`diag.phasors.warm_kernels`: a compile mid-run stalls the link's threads)."""
    a = np.array([1.0 + 0.5j, 0.8 - 0.2j, 1.3 + 0.1j, 0.9 + 0.9j, 1.1 - 0.4j])
    y = a * (0.3 - 0.2j) + np.array([1e-3, -2e-3, 1e-3j, 0.0, 2e-3j])
    huber_irls(a, y)
    irls(a, y, start=0.3 - 0.2j)
    pair = np.ascontiguousarray(np.stack([a, a[::-1]], axis=1))
    _huber_irls_multi(pair, y, np.array([0.3 - 0.2j, 0.0j]), 1e-4, 50, HUBER_TUNING, np.ones(y.size))
