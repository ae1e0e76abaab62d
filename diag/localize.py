"""Localisation: estimate at every candidate node, the smallest relative residual wins (thesis 5.2.4).

One unbalance: at each candidate p, y ~ a_p u (see :mod:`diag.estimation`).
Two simultaneous unbalances (option): at each pair (p, q) of candidates,
y ~ a_p u_p + a_q u_q, two complex unknowns. A pair always explains the data
at least as well as either of its members alone (the models are nested), so
compare its residual with the best single one before believing it; pairs
whose model rows are nearly parallel (|a_p^H a_q| / |a_p| |a_q| above
``separability``) are not told apart by the data and are skipped, counted.
"""

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from diag.estimation import Estimate, InfluenceCache, _checked, _huber_irls, _huber_irls_multi
from dsp._checks import require
from hil.rotor import GMM_TO_KGM

SEPARABILITY = 0.99


@dataclass(frozen=True)
class Localisation:
    estimates: tuple  # one Estimate per candidate, in candidate order
    names: tuple      # candidate names (plane names or "node:N")

    @property
    def best(self):
        return min(self.estimates, key=lambda e: e.relative_residual)

    @property
    def location(self):
        return self.names[self.estimates.index(self.best)]

    @property
    def margin(self):
        """Second-smallest over smallest relative residual (>= 1; larger = surer)."""
        return _margin([e.relative_residual for e in self.estimates])


@dataclass(frozen=True)
class PairEstimate:
    """Two unbalances (kg m, complex) at two candidates, their joint relative residual and how it was found."""

    names: tuple
    nodes: tuple
    unbalances: tuple
    relative_residual: float
    iterations: int
    converged: bool

    @property
    def magnitudes_gmm(self):
        return tuple(abs(u) / GMM_TO_KGM for u in self.unbalances)

    @property
    def phases_deg(self):
        return tuple(float(np.degrees(np.angle(u))) for u in self.unbalances)


@dataclass(frozen=True)
class PairLocalisation:
    estimates: tuple  # PairEstimate per separable pair, in candidate order
    skipped: int      # pairs whose rows are too nearly parallel to be told apart

    @property
    def best(self):
        return min(self.estimates, key=lambda e: e.relative_residual)

    @property
    def margin(self):
        return _margin([e.relative_residual for e in self.estimates])


CANDIDATE_KINDS = ("planes", "nodes")  # and "rings": earlier versions' name for "planes", still read


def candidates(rotor, kind="planes"):
    """(names, nodes): the spec's unbalance planes (``"planes"``; ``"rings"`` reads as it), or every shaft node."""
    require(kind in CANDIDATE_KINDS + ("rings",), f"candidates must be planes or nodes, got {kind!r}")
    if kind in ("planes", "rings"):
        planes = rotor.spec.unbalance_planes
        require(len(planes) >= 1, "the spec defines no unbalance planes; use candidates='nodes'")
        return tuple(p.name for p in planes), tuple(p.node for p in planes)
    return tuple(f"node:{n}" for n in range(rotor.shaft_nodes)), tuple(range(rotor.shaft_nodes))


def localise(rotor, y, speeds_rpm, sensors, kind="planes", method="ls", influence_cache=None, tolerance=1e-4,
             max_iterations=50, scale=None):
    """Estimate the unbalance at every candidate and rank them by relative residual.

    ``y``: stacked phasors (speeds x sensors,), m (or N for a force sensor); ``sensors``: the model outputs
    (hil.rotor.RotorModel.output_row names); ``scale``: None, or (sensors,) multipliers already applied to
    ``y`` that the model rows get too (diag.sensor_set.weights); ``influence_cache``: an
    :class:`InfluenceCache` of this rotor, reused across calls (the model rows are the expensive part).
    """
    names, nodes, rows, y = _prepared(rotor, y, speeds_rpm, sensors, kind, method, influence_cache, scale)
    results = []
    if method == "ls":
        power = np.sum(np.abs(rows) ** 2, axis=1)
        u = (np.conj(rows) @ y) / power
        relative = np.linalg.norm(y[None, :] - rows * u[:, None], axis=1) / np.linalg.norm(y)
        for node, un, rel in zip(nodes, u, relative):
            results.append(Estimate(int(node), complex(un), float(rel), "ls", 1, True, np.ones(y.size)))
    else:
        for node, a in zip(nodes, rows):
            weights = np.ones(y.size)
            u, rel, iterations, converged = _huber_irls(a, y, tolerance, int(max_iterations), 1.345, weights)
            results.append(Estimate(int(node), complex(u), float(rel), "wls", int(iterations), bool(converged),
                                    weights))
    return Localisation(tuple(results), names)


def localise_pairs(rotor, y, speeds_rpm, sensors, kind="planes", method="ls", influence_cache=None,
                   separability=SEPARABILITY, tolerance=1e-4, max_iterations=50, scale=None):
    """Two simultaneous unbalances: the joint estimate at every separable pair of candidates.

    WLS starts from the pair's least-squares solution (a pair has no
    single-observation estimates to take a median of), so it resists fewer
    outliers than the single-unbalance WLS.
    """
    require(0.0 < separability < 1.0, f"separability must lie in (0, 1), got {separability}")
    names, nodes, rows, y = _prepared(rotor, y, speeds_rpm, sensors, kind, method, influence_cache, scale)
    require(len(nodes) >= 2, "two unbalances need at least two candidates")
    require(y.size >= 4, f"two complex unknowns need at least 4 observations, got {y.size}")
    norms = np.linalg.norm(rows, axis=1)
    gram = np.conj(rows) @ rows.T
    results, skipped = [], 0
    for p, q in combinations(range(len(nodes)), 2):
        if abs(gram[p, q]) / (norms[p] * norms[q]) > separability:
            skipped += 1
            continue
        a = np.ascontiguousarray(rows[[p, q]].T)
        u = np.linalg.solve(gram[np.ix_([p, q], [p, q])], np.conj(a.T) @ y)
        iterations, converged = 1, True
        if method == "wls":
            weights = np.ones(y.size)
            u, iterations, converged = _huber_irls_multi(a, y, u.astype(np.complex128), tolerance,
                                                          int(max_iterations), 1.345, weights)
            residual = np.sqrt(np.sum(weights * np.abs(y - a @ u) ** 2) / np.sum(weights * np.abs(y) ** 2))
        else:
            residual = np.linalg.norm(y - a @ u) / np.linalg.norm(y)
        results.append(PairEstimate((names[p], names[q]), (int(nodes[p]), int(nodes[q])),
                                    (complex(u[0]), complex(u[1])), float(residual), int(iterations),
                                    bool(converged)))
    require(len(results) >= 1, f"every pair of candidates is inseparable at separability {separability}")
    return PairLocalisation(tuple(results), skipped)


def _prepared(rotor, y, speeds_rpm, sensors, kind, method, influence_cache, scale=None):
    require(method in ("ls", "wls"), f"method must be ls or wls, got {method!r}")
    require(len(speeds_rpm) >= 2, f"diagnosis needs at least two operating points, got {len(speeds_rpm)}")
    require(min(speeds_rpm) > 0, "a standstill rotor excites no unbalance response (no persistent excitation)")
    names, nodes = candidates(rotor, kind)
    cache = influence_cache if influence_cache is not None else InfluenceCache(rotor)
    require(cache.rotor is rotor, "influence_cache belongs to another rotor model")
    rows = cache.rows(nodes, speeds_rpm, sensors)
    if scale is not None:
        require(np.shape(scale) == (len(sensors),), f"scale must hold one multiplier per sensor ({len(sensors)})")
        rows = rows * np.tile(np.asarray(scale, dtype=float), len(speeds_rpm))
    y = np.asarray(y, dtype=complex).ravel()
    require(y.size == rows.shape[1], f"y must hold speeds x sensors = {rows.shape[1]} phasors, got {y.size}")
    _checked(rows.ravel(), np.tile(y, len(nodes)))
    silent = [int(n) for n, a in zip(nodes, rows) if not np.any(a)]
    require(not silent, f"nodes {silent} do not reach the sensors")
    return names, nodes, np.ascontiguousarray(rows), y


def _margin(residuals):
    ordered = sorted(residuals)
    if len(ordered) < 2:
        return float("inf")
    return ordered[1] / max(ordered[0], 1e-300)
