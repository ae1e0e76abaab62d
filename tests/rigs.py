"""Rig descriptions the tests write themselves: the IMS shaft, disk and rings with other active bearings.

Each is a spec dict (the TOML structure) built from the IMS preset's rotor, with its own
``[[active_bearings]]``, actuator names and sensors, so that a test can show that adding an actuator or a
sensor is a change to the spec only. ``write_spec`` puts one into a TOML file a rig config can name.
"""

import copy
import tomllib

from hil.presets import preset_path
from hil.config import dump_toml

MECHANICS = {  # the IMS stacks, disc springs and ball bearings (hil/presets/ims_testbench.toml)
    "ball_bearing_stiffness_n_per_m": 4.80e8, "disc_spring_stiffness_n_per_m": 4.35e7,
    "stack_stiffness_n_per_m": 1.17e8, "stack_mass_kg": 0.06, "contact_stiffness_n_per_m": 1.0e8,
    "n_d33_m_per_v": 1.2e-7, "offset_v": 500.0,
}


def _ims_rotor():
    spec = tomllib.loads(preset_path().read_text())
    for key in ("active_bearings", "sensors"):
        spec.pop(key)
    return spec


def _bearing(name, nodes, actuators, cage_mass_kg=4.0, **extra):
    bearing = {"name": name, "nodes": list(nodes), "cage_mass_kg": cage_mass_kg, **MECHANICS, **extra}
    bearing["actuators"] = [{"name": n, "node": node, "direction": d} for n, node, d in actuators]
    return bearing


def _strain_gauges(names):
    return [{"name": f"gauge_{n}", "kind": "strain", "actuator": n} for n in names]


def two_actuator_rig():
    """One active bearing, one plane (node 52), a horizontal and a vertical stack: 'left' and 'up'."""
    spec = _ims_rotor()
    spec["rotor"] = {"name": "two-stack rig"}
    spec["active_bearings"] = [_bearing("single bearing", [52], [("left", 52, "y"), ("up", 52, "z")],
                                        cage_mass_kg=7.97)]
    spec["sensors"] = _strain_gauges(["left", "up"]) + [
        {"name": "probe_y", "kind": "eddy_current", "node": 30, "direction": "y"}]
    return spec


def six_actuator_rig():
    """Three active bearing planes: a double bearing on one cage (nodes 50, 54) and a single one at node 30,
    each plane with a y and a z stack; the actuators are listed with the single bearing first."""
    spec = _ims_rotor()
    spec["rotor"] = {"name": "six-stack rig"}
    spec["active_bearings"] = [
        _bearing("mid-span bearing", [30], [("M_y", 30, "y"), ("M_z", 30, "z")]),
        _bearing("double bearing", [50, 54], [("A_y", 50, "y"), ("A_z", 50, "z"), ("B_y", 54, "y"), ("B_z", 54, "z")],
                 cage_mass_kg=7.97, cage_inertia_kgm2=0.004),
    ]
    spec["sensors"] = _strain_gauges(["M_y", "M_z", "A_y", "A_z", "B_y", "B_z"]) + [
        {"name": "force_A_y", "kind": "force", "actuator": "A_y"}]
    return spec


def one_actuator_rig():
    """One active bearing plane (node 52) with a single horizontal stack, 'solo'; vertically only its springs."""
    spec = _ims_rotor()
    spec["rotor"] = {"name": "one-stack rig"}
    spec["active_bearings"] = [_bearing("single bearing", [52], [("solo", 52, "y")], cage_mass_kg=7.97)]
    spec["sensors"] = _strain_gauges(["solo"])
    return spec


def eight_actuator_rig():
    """Four one-plane active bearings (nodes 20, 30, 50, 54), a y and a z stack each, listed z first."""
    spec = _ims_rotor()
    spec["rotor"] = {"name": "eight-stack rig"}
    spec["active_bearings"] = [_bearing(f"plane {node}", [node], [(f"p{node}_z", node, "z"), (f"p{node}_y", node, "y")])
                               for node in (20, 30, 50, 54)]
    spec["sensors"] = []
    return spec


def write_spec(spec, path):
    """Write a spec dict as TOML to ``path``; returns the path as a string (for [model].spec)."""
    path.write_text(dump_toml(copy.deepcopy(spec), "a rig description written by the tests"))
    return str(path)
