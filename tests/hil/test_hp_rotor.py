"""The open HP-rotor presets (hp_rotor_base and its three actuator variants): proportions, critical speeds,
and FxLMS on each variant's stacks in the 10 kHz sim.

References: the centre of gravity summed by hand from the spec's disks and shaft sections; each critical
speed checked against the damped modes at that speed (a mode at the 1X there); the open-loop 1X of the
same run for the FxLMS reduction.
"""

import json

import numpy as np
import pytest

from hil.presets import preset_path
from hil.rotor import load_spec
from hil.spec import read_document


@pytest.fixture(scope="module")
def rotor():
    return load_spec(preset_path("hp_rotor"))


def test_ten_compressor_stages_and_two_turbines_with_the_centre_of_gravity_near_stage_6(rotor):
    spec = rotor.spec
    assert [p.name for p in spec.unbalance_planes] == [f"stage{i}" for i in range(1, 11)] + ["turbine1", "turbine2"]
    document = read_document(preset_path("hp_rotor"))
    moment = mass = 0.0
    x = 0.0
    for section in document["shaft"]:
        density = document["materials"][section["material"]]["density_kg_m3"]
        m = density * np.pi / 4 * (section["outer_diameter_m"] ** 2 - section["inner_diameter_m"] ** 2) * section["length_m"]
        moment += m * (x + section["length_m"] / 2)
        mass += m
        x += section["length_m"]
    for disk in document["disks"]:
        moment += disk["mass_kg"] * 0.05 * disk["node"]
        mass += disk["mass_kg"]
    centre = moment / mass
    stage = {p.name: spec.node_positions_m[p.node] for p in spec.unbalance_planes}
    assert stage["stage6"] < centre < stage["stage7"]
    assert rotor.total_mass_kg() == pytest.approx(mass, rel=1e-9)
    assert spec.limits.speed_max_rpm == 14500.0 and [u.as_dict() for u in spec.test_unbalances] == [
        {"plane": "stage6", "gmm": 1000.0, "deg": 0.0}]


def test_each_critical_speed_has_a_mode_at_its_1x(rotor):
    found = rotor.critical_speeds(np.linspace(0.0, 14500.0, 61), 10)
    assert len(found) >= 4 and all(0 < speed < 14500 for speed, _, _ in found)
    for speed, frequency, whirl in found:
        modes = rotor.modes(speed)[:10]
        nearest = min(modes, key=lambda m: abs(m.frequency_hz - frequency))
        assert nearest.frequency_hz == pytest.approx(frequency, rel=5e-3), (speed, whirl)
    forward = [speed for speed, _, whirl in found if whirl == "forward"]
    assert any(8400 <= speed <= 14400 for speed in forward)  # one in the operating range, as an engine's


def run(tmp_path, preset, name, *flags):
    from rt.cli import main

    config = tmp_path / "hp.toml"
    config.write_text(f'[model]\nspec = "{preset}"\n')
    summary = tmp_path / f"{name}.json"
    assert main(["--config", str(config), "--pace", "fast", "--speed-rpm", "9000", "--quiet", "--seed", "3",
                 "--summary-json", str(summary), *flags]) == 0
    return json.loads(summary.read_text())


@pytest.mark.parametrize("preset, stacks", [
    ("hp_rotor", ("F_y", "F_z")),  # in series with the front SFD
    ("hp_rotor_parallel", ("P_y", "P_z")),  # beside it
    ("hp_rotor_suspension", ("S45", "S135")),  # the front struts (FxLMS's default: the first stacks' node)
])
def test_fxlms_on_each_variant_s_stacks_takes_90_percent_of_the_1x_out(tmp_path, preset, stacks):
    """1000 g mm at stage 6 at 9000 rpm: the true 1X elongation of each FxLMS stack (its defaults: the stacks
    pushing the first stack connection's node, the model's secondary path) after 8 s is below 10 % of the open
    loop's, with no fault."""
    off = run(tmp_path, preset, "off", "--duration", "2")
    on = run(tmp_path, preset, "on", "--duration", "8", "--controller", "fxlms")
    assert on["faults"] == []
    for name in stacks:
        assert on["one_x"]["true"][name]["amplitude_um"] < 0.1 * off["one_x"]["true"][name]["amplitude_um"], name
        assert off["one_x"]["true"][name]["amplitude_um"] > 0.05  # the open loop elongates each stack by 0.1-0.6 um


def test_the_suspension_s_rear_links_are_inclined_and_off_the_bearing_plane():
    spec = load_spec(preset_path("hp_rotor_suspension")).spec
    links = [c for c in spec.stack_connections if c.name.startswith("L")]
    rear_bearing_x = spec.node_positions_m[20]
    for link in links:
        assert np.hypot(*link.line) == pytest.approx(np.cos(np.radians(30.0)), rel=1e-12)
        (_, _), (body, node) = link.ends
        assert body == "casing" and 0.1 * (node - 1) == pytest.approx(rear_bearing_x - 0.1)
