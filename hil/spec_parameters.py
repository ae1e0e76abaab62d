"""The tunable parameters of a rotor spec (thesis table 3.3 style) and scaling them in its TOML document.

Each parameter names a group of fields of a spec's TOML document (all disks' masses, the passive
bearings' stiffnesses, ...). Model updating (``diag.ident.updating``) scales these fields and parses the
document again, so the spec it evaluates and the spec it writes cannot differ; ``rt-model --scale``
writes a scaled copy of a spec (a perturbed start for an updating study, a stiffer variant of a rig).
"""

import copy
import math

from hil.spec import parse_spec


class SpecParameterError(ValueError):
    """An unknown parameter, a factor that is not a finite number > 0, or a spec without the parameter's fields."""


# Where each parameter lives in a spec TOML document ("*": every item of a list or table). The one
# description of the parameters: the optimiser scales these fields and parses the document again, so the
# spec it evaluates and the spec it writes cannot differ.
PARAMETERS = {
    "disk_mass": [("disks", "*", "mass_kg")],
    "disk_inertia": [("disks", "*", "polar_inertia_kgm2"), ("disks", "*", "transverse_inertia_kgm2")],
    "bearing_stiffness": [("bearings", "*", key) for key in ("kyy", "kzz", "kyz", "kzy")],
    # every piezo stack's: an active bearing's and an actuator connection's
    "stack_stiffness": [("active_bearings", "*", "stack_stiffness_n_per_m"),
                        ("connections", "*", "stack_stiffness_n_per_m")],
    "disc_spring_stiffness": [("active_bearings", "*", "disc_spring_stiffness_n_per_m")],
    "ball_bearing_stiffness": [("active_bearings", "*", "ball_bearing_stiffness_n_per_m")],
    "youngs_modulus": [("materials", "*", "youngs_modulus_pa")],
    "damping_alpha": [("damping", "alpha_per_s")],
    "damping_beta": [("damping", "beta_s")],
    # [[connections]] (docs/rotor-model.md, "Bodies and connections"): a spring-damper's or bearing's
    # coefficients, a strut's stiffness, an SFD's centring spring; the damping of each, an SFD's given or
    # (through the oil's viscosity, to which short-bearing theory makes it proportional) from its geometry
    "connection_stiffness": [("connections", "*", key) for key in
                             ("kyy", "kzz", "kyz", "kzy", "stiffness_n_per_m", "centring_stiffness_n_per_m")],
    "connection_damping": [("connections", "*", key) for key in
                           ("cyy", "czz", "cyz", "czy", "damping_n_s_per_m", "viscosity_pa_s")],
    "contact_stiffness": [("active_bearings", "*", "contact_stiffness_n_per_m"),
                          ("connections", "*", "contact_stiffness_n_per_m")],
    "body_mass": [("bodies", "*", "mass_kg"), ("bodies", "*", "masses", "*", "mass_kg")],
    # the shaft's and every beam body's material density (and a disk given by its geometry)
    "density": [("materials", "*", "density_kg_m3")],
    # every mass and inertia of the spec at once, so the mass and gyroscopic matrices scale as a whole: the
    # global mass error of thesis Table 6.3 (-2 % M), which no single group above can represent
    "mass": [("materials", "*", "density_kg_m3"), ("disks", "*", "mass_kg"), ("disks", "*", "polar_inertia_kgm2"),
             ("disks", "*", "transverse_inertia_kgm2"), ("active_bearings", "*", "cage_mass_kg"),
             ("active_bearings", "*", "cage_inertia_kgm2"), ("active_bearings", "*", "stack_mass_kg"),
             ("connections", "*", "stack_mass_kg"), ("bodies", "*", "mass_kg"), ("bodies", "*", "transverse_inertia_kgm2"),
             ("bodies", "*", "masses", "*", "mass_kg"), ("bodies", "*", "masses", "*", "transverse_inertia_kgm2")],
}


def _fields(node, path):
    """(container, key) of every field ``path`` names in ``node``."""
    if not path:
        return []
    head, rest = path[0], path[1:]
    if head == "*":
        items = node if isinstance(node, list) else list(node.values()) if isinstance(node, dict) else []
        return [found for item in items for found in _fields(item, rest)]
    if not isinstance(node, dict) or head not in node:
        return []
    return [(node, head)] if not rest else _fields(node[head], rest)


def _parameter(name):
    if name not in PARAMETERS:
        raise SpecParameterError(f"unknown parameter {name!r} (parameters: {', '.join(PARAMETERS)})")
    return PARAMETERS[name]


def start_value(document, name):
    """The spec's value of a parameter (its first field), for bounds and reports."""
    found = [f for path in _parameter(name) for f in _fields(document, path)]
    if not found:
        raise SpecParameterError(f"{name}: the spec has no such field ({', '.join('.'.join(p) for p in PARAMETERS[name])})")
    container, key = found[0]
    return float(container[key])


def scale_spec_document(document, factors):
    """A deep copy of a spec TOML document (dict) with each parameter's fields scaled by its factor
    (``{name: factor}``, each factor a finite number > 0)."""
    for name, factor in factors.items():
        _parameter(name)
        if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor > 0):
            raise SpecParameterError(f"{name}: a scale factor must be a finite number > 0, got {factor!r}")
    document = copy.deepcopy(document)
    for name, factor in factors.items():
        found = [f for path in _parameter(name) for f in _fields(document, path)]
        if not found:
            raise SpecParameterError(f"{name}: the spec has no such field "
                                     f"({', '.join('.'.join(p) for p in PARAMETERS[name])}): nothing to scale")
        for container, key in found:
            container[key] = float(container[key]) * float(factor)
    return document


def scaled_spec(document, factors, source="<updated spec>"):
    """The :class:`hil.spec.RotorSpec` of the scaled document."""
    return parse_spec(scale_spec_document(document, factors), source)
