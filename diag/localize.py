"""Localisation: estimate at every candidate node, the smallest relative residual wins (thesis 5.2.4)."""

from dataclasses import dataclass


from diag.estimation import estimate, influence
from dsp._checks import require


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
        residuals = sorted(e.relative_residual for e in self.estimates)
        if len(residuals) < 2:
            return float("inf")
        return residuals[1] / max(residuals[0], 1e-300)


def candidates(rotor, kind="rings"):
    """(names, nodes): the spec's unbalance planes, or every shaft node."""
    require(kind in ("rings", "nodes"), f"candidates must be rings or nodes, got {kind!r}")
    if kind == "rings":
        planes = rotor.spec.unbalance_planes
        require(len(planes) >= 1, "the spec defines no unbalance planes; use candidates='nodes'")
        return tuple(p.name for p in planes), tuple(p.node for p in planes)
    return tuple(f"node:{n}" for n in range(rotor.shaft_nodes)), tuple(range(rotor.shaft_nodes))


def localise(rotor, y, speeds_rpm, sensors, kind="rings", method="ls", influence_cache=None, **kwargs):
    """Estimate the unbalance at every candidate and rank them by relative residual.

    ``y``: stacked phasors (speeds x sensors,), m; ``influence_cache``: dict
    node -> model rows, reused across calls (the model rows per speed are the
    expensive part).
    """
    require(len(speeds_rpm) >= 2, f"diagnosis needs at least two operating points, got {len(speeds_rpm)}")
    require(min(speeds_rpm) > 0, "a standstill rotor excites no unbalance response (no persistent excitation)")
    names, nodes = candidates(rotor, kind)
    cache = {} if influence_cache is None else influence_cache
    results = []
    for node in nodes:
        key = (node, tuple(speeds_rpm), tuple(sensors))
        if key not in cache:
            cache[key] = influence(rotor, node, speeds_rpm, sensors)
        results.append(estimate(cache[key], y, node, method, **kwargs))
    return Localisation(tuple(results), names)
