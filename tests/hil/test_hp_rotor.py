"""The open HP-rotor preset (variant 1: stacks in series with the front SFD): its proportions, its critical
speeds, and FxLMS on its stacks in the 10 kHz sim.

References: the centre of gravity summed by hand from the spec's disks and shaft sections; each critical
speed checked against the damped modes at that speed (a mode at the 1X there); the open-loop 1X of the
same run for the FxLMS reduction.
"""

import json
import tomllib

import numpy as np
import pytest

from hil.presets import preset_path
from hil.rotor import load_spec


@pytest.fixture(scope="module")
def rotor():
    return load_spec(preset_path("hp_rotor"))


def test_ten_compressor_stages_and_two_turbines_with_the_centre_of_gravity_near_stage_6(rotor):
    spec = rotor.spec
    assert [p.name for p in spec.unbalance_planes] == [f"stage{i}" for i in range(1, 11)] + ["turbine1", "turbine2"]
    document = tomllib.loads(preset_path("hp_rotor").read_text())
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
    assert stage["stage5"] < centre < stage["stage7"]
    assert rotor.total_mass_kg() == pytest.approx(mass, rel=1e-9)
    assert spec.limits.speed_max_rpm == 14500.0 and [u.as_dict() for u in spec.test_unbalances] == [
        {"plane": "stage6", "gmm": 1000.0, "deg": 0.0}]


def test_each_critical_speed_has_a_mode_at_its_1x(rotor):
    found = rotor.critical_speeds(np.linspace(0.0, 14500.0, 61), 10)
    assert len(found) >= 4 and all(0 < speed < 14500 for speed, _, _ in found)
    for speed, frequency, whirl in found:
        assert frequency == pytest.approx(speed / 60.0, rel=1e-12)
        modes = rotor.modes(speed)[:10]
        nearest = min(modes, key=lambda m: abs(m.frequency_hz - frequency))
        assert nearest.frequency_hz == pytest.approx(frequency, rel=5e-3), (speed, whirl)
    forward = [speed for speed, _, whirl in found if whirl == "forward"]
    assert any(8400 <= speed <= 14400 for speed in forward)  # one in the operating range, as an engine's


def run(tmp_path, name, *flags):
    from rt.cli import main

    config = tmp_path / "hp.toml"
    config.write_text('[model]\nspec = "hp_rotor"\n')
    summary = tmp_path / f"{name}.json"
    assert main(["--config", str(config), "--pace", "fast", "--speed-rpm", "9000", "--quiet", "--seed", "3",
                 "--summary-json", str(summary), *flags]) == 0
    return json.loads(summary.read_text())


def test_fxlms_on_its_stacks_takes_90_percent_of_the_1x_out(tmp_path):
    """1000 g mm at stage 6 at 9000 rpm: the true 1X elongation of each stack with FxLMS on (its defaults: the
    stacks at the first stack connection's node, the model's secondary path) after 8 s is below 10 % of the
    open loop's."""
    off = run(tmp_path, "off", "--duration", "2")["one_x"]
    on = run(tmp_path, "on", "--duration", "8", "--controller", "fxlms")["one_x"]
    for name in ("F_y", "F_z"):
        assert on["true"][name]["amplitude_um"] < 0.1 * off["true"][name]["amplitude_um"], name
    assert off["true"]["F_y"]["amplitude_um"] > 1.0  # the open loop moves the stacks by microns
