"""A piezo stack as a connection of its own (kind = "actuator"): in series with an SFD through an intermediate
mass, in parallel with it, between two bodies, and through the whole loop.

References: each system's dynamic stiffness written by hand (its DOFs: the masses and the stack mass; the
contact and stack springs; the free elongation's force k_act n d33 U on the stack mass and its reaction on
the far end), solved by numpy; the IMS matrices of the dense assembly (unchanged by the new kind).
"""

import json

import numpy as np
import pytest

from hil.rotor import RotorModel
from hil.spec import SpecError, parse_spec
from tests.hil.test_bodies import FREQ_HZ, ims_on_pedestal, two_mass_spec

ELECTRICS = {"capacitance_f": 1.62e-6, "play_radii_v": [], "play_weights_f": [], "leak_conductance_s": 0.0,
             "amplifier_bandwidth_hz": 5000.0}
KACT, MS, KC, ND33 = 1.17e8, 0.06, 1.0e8, 1.2e-7
STACK = {"stack_stiffness_n_per_m": KACT, "stack_mass_kg": MS, "contact_stiffness_n_per_m": KC, "n_d33_m_per_v": ND33}
C_SFD = 4.0e3  # N s/m, given


def rotor_of(connections):
    spec = two_mass_spec(connections)
    spec["stack_electrics"] = ELECTRICS
    return RotorModel(parse_spec(spec))


def solve(dynamic, force):
    return np.array([np.linalg.solve(z, force) for z in dynamic])


def test_a_stack_in_series_with_an_sfd_through_an_intermediate_mass():
    """m1 (2 kg) --SFD c-- m2 (0.5 kg, the intermediate mass) --contact kc-- stack mass --stack k_act-- ground.
    DOFs x1, x2, xs: the voltage's force k_act n d33 on xs; the response of m1 and m2 to U."""
    rotor = rotor_of([
        {"name": "sfd", "kind": "sfd", "from": "m1:0", "to": "m2:0", "damping_n_s_per_m": C_SFD,
         "centring_stiffness_n_per_m": 2.0e5},
        {"kind": "actuator", "name": "series", "from": "m2:0", "to": "ground", "direction": "y", **STACK},
        {"name": "m1 mount", "from": "m1:0", "to": "ground", "kyy": 1.0e6, "kzz": 1.0e6}])
    w = 2 * np.pi * FREQ_HZ
    ksfd = 2.0e5 + 1j * w * C_SFD
    dynamic = [np.array([[1.0e6 + k - 2.0 * x * x, -k, 0], [-k, k + KC - 0.5 * x * x, -KC],
                         [0, -KC, KC + KACT - MS * x * x]]) for x, k in zip(w, ksfd)]
    expected = solve(dynamic, np.array([0, 0, KACT * ND33]))
    np.testing.assert_allclose(rotor.frf("voltage:series", "node:m1:0:y", FREQ_HZ), expected[:, 0], rtol=1e-9)
    np.testing.assert_allclose(rotor.frf("voltage:series", "node:m2:0:y", FREQ_HZ), expected[:, 1], rtol=1e-9)
    np.testing.assert_allclose(rotor.frf("voltage:series", "stack:series", FREQ_HZ), expected[:, 2], rtol=1e-9)
    assert np.all(rotor.frf("voltage:series", "node:m1:0:z", FREQ_HZ) == 0)  # it acts in y only


def test_a_stack_in_parallel_with_an_sfd():
    """m1 on an SFD to ground and, beside it, on a stack (contact, stack mass, stack) to ground: a force on m1."""
    rotor = rotor_of([
        {"name": "sfd", "kind": "sfd", "from": "m1:0", "to": "ground", "damping_n_s_per_m": C_SFD,
         "centring_stiffness_n_per_m": 2.0e5},
        {"kind": "actuator", "name": "parallel", "from": "m1:0", "to": "ground", "direction": "z", **STACK},
        {"name": "m2 mount", "from": "m2:0", "to": "ground", "kyy": 1.0e4, "kzz": 1.0e4}])
    w = 2 * np.pi * FREQ_HZ
    dynamic = [np.array([[2.0e5 + 1j * x * C_SFD + KC - 2.0 * x * x, -KC], [-KC, KC + KACT - MS * x * x]]) for x in w]
    expected = solve(dynamic, np.array([1.0, 0.0]))
    np.testing.assert_allclose(rotor.frf("force:m1:0:z", "node:m1:0:z", FREQ_HZ), expected[:, 0], rtol=1e-9)
    by_voltage = solve(dynamic, np.array([0.0, KACT * ND33]))
    np.testing.assert_allclose(rotor.frf("voltage:parallel", "node:m1:0:z", FREQ_HZ), by_voltage[:, 0], rtol=1e-9)


def test_a_stack_between_two_bodies_pushes_both_apart():
    """m1 --stack-- m2, each on a spring to ground: the free elongation's force is internal (the actuation
    sums to zero), so statically k1 x1 + k2 x2 = 0, and the two move apart."""
    rotor = rotor_of([
        {"name": "k1", "from": "m1:0", "to": "ground", "kyy": 1.0e6, "kzz": 1.0e6},
        {"kind": "actuator", "name": "between", "from": "m1:0", "to": "m2:0", "direction": "y", **STACK},
        {"name": "k2", "from": "m2:0", "to": "ground", "kyy": 3.0e6, "kzz": 3.0e6}])
    force = rotor.actuator_input("between")
    assert force.sum() == 0.0 and force[rotor.stack_dof("between")] == pytest.approx(KACT * ND33, rel=1e-15)
    stiffness = np.array([[1.0e6 + KC, 0, -KC], [0, 3.0e6 + KACT, -KACT], [-KC, -KACT, KC + KACT]])
    x1, x2, xs = np.linalg.solve(stiffness, [0.0, -KACT * ND33, KACT * ND33])
    at_rest = [rotor.frf("voltage:between", out, [1e-6])[0].real
               for out in ("node:m1:0:y", "node:m2:0:y", "stack:between")]
    # the stack's elongation is its mass's displacement less its far end's, not the mass's alone
    np.testing.assert_allclose(at_rest, [x1, x2, xs - x2], rtol=1e-8)
    assert x1 > 0 > x2 and 1.0e6 * x1 == pytest.approx(-3.0e6 * x2, rel=1e-9)


def test_a_force_sensor_on_a_stack_connection_reads_its_contact_force():
    spec = two_mass_spec([
        {"kind": "actuator", "name": "push", "from": "m1:0", "to": "ground", "direction": "y", **STACK},
        {"name": "m2 mount", "from": "m2:0", "to": "ground", "kyy": 1.0e4, "kzz": 1.0e4}])
    spec["stack_electrics"] = ELECTRICS
    spec["sensors"] = [{"name": "force_push", "kind": "force", "actuator": "push"},
                       {"name": "strain_push", "kind": "strain", "actuator": "push"}]
    rotor = RotorModel(parse_spec(spec))
    row = rotor.output_row("force_push")
    assert row[rotor.stack_dof("push")] == KC and row[rotor.dof(0, "y", "m1")] == -KC
    assert np.count_nonzero(row) == 2
    assert rotor.output_row("strain_push").argmax() == rotor.stack_dof("push")


@pytest.mark.parametrize("change, message", [
    ({"direction": None}, "connections[0].direction is missing"),
    ({"direction": "x"}, "connections[0].direction must be one of y, z, line, got 'x'"),
    ({"name": "bad name"}, "connections[0].name must be letters, digits and underscores"),
    ({"stack_mass_kg": 0.0}, "connections[0].stack_mass_kg must be > 0, got 0"),
    ({"kyy": 1.0}, "connections[0]: unknown field 'kyy'"),
    ({"electrics": {"capacitance_f": -1.0}}, "connections[0].electrics.capacitance_f must be > 0"),
])
def test_bad_stack_connections_are_named(change, message):
    connection = {"kind": "actuator", "name": "push", "from": "m1:0", "to": "ground", "direction": "y", **STACK}
    connection.update(change)
    connection = {k: v for k, v in connection.items() if v is not None}
    spec = two_mass_spec([connection])
    spec["stack_electrics"] = ELECTRICS
    with pytest.raises(SpecError) as caught:
        parse_spec(spec)
    assert message in str(caught.value)


def test_an_actuator_name_is_unique_across_bearings_and_connections():
    import tomllib

    from hil.presets import preset_path

    document = tomllib.loads(preset_path().read_text())
    document["connections"] = [{"kind": "actuator", "name": "2H", "from": "rotor:6", "to": "ground",
                                "direction": "y", **STACK}]
    with pytest.raises(SpecError, match="actuators: duplicate name '2H'"):
        parse_spec(document)


def pedestal_rig():
    """The IMS preset with its passive bearing on a 30 kg pedestal held by a y and a z stack to ground (its
    actuators 5 and 6, after the active bearing's four), with strain gauges on them."""
    document = ims_on_pedestal([
        {"kind": "actuator", "name": "Py", "from": "pedestal:0", "to": "ground", "direction": "y", **STACK},
        {"kind": "actuator", "name": "Pz", "from": "pedestal:0", "to": "ground", "direction": "z", **STACK}])
    document["sensors"] += [{"name": "strain_Py", "kind": "strain", "actuator": "Py"},
                            {"name": "strain_Pz", "kind": "strain", "actuator": "Pz"}]
    return document


def test_stack_connections_run_in_the_loop_with_their_own_self_sensing(tmp_path):
    """rt-loop on the pedestal rig at 6000 rpm: six actuators in the summary, the pedestal stacks' virtual
    displacement (self-sensed from their own n d33 k_act and electrics) within 0.5 % rms of their true
    elongation (the chain's start-up excluded, as the summary's rms is; 0.2 % here). Controller off: this
    rig is the IMS spec with two stacks added and states the IMS's [ppf] (130 Hz, on every actuator), which
    drives it unstable, what the plausibility screen stops within 0.1 s (a stack current beyond its
    coding); tools/ppf_design.py derives a rig's own."""
    from hil.config import dump_toml
    from rt.cli import main

    spec = tmp_path / "pedestal.toml"
    spec.write_text(dump_toml(pedestal_rig()))
    config = tmp_path / "rig.toml"
    config.write_text(f'[model]\nspec = "{spec}"\n')
    summary = tmp_path / "s.json"
    assert main(["--config", str(config), "--pace", "fast", "--duration", "1.0", "--quiet", "--speed-rpm", "6000",
                 "--summary-json", str(summary)]) == 0
    actuators = json.loads(summary.read_text())["actuators"]
    assert list(actuators) == ["2H", "2V", "3H", "3V", "Py", "Pz"]
    for name in ("Py", "Pz"):
        rms = actuators[name]["displacement_rms_um"]
        assert rms["true"] > 0.1 and rms["virtual"] == pytest.approx(rms["true"], rel=0.005), name


def test_a_strut_acts_along_its_line_of_action_only():
    """m1 on a weak isotropic spring k0 and a strut k at 30 deg in the y-z plane, inclined 60 deg out of it
    (its ends at different axial positions: only cos^2(60) = 1/4 of k acts laterally): the static flexibility
    is 1 / (k0 + k / 4) along the line and 1 / k0 across it."""
    k0, k = 1.0e4, 4.0e6
    rotor = rotor_of([
        {"name": "weak", "from": "m1:0", "to": "ground", "kyy": k0, "kzz": k0},
        {"name": "link", "kind": "strut", "from": "m1:0", "to": "ground", "stiffness_n_per_m": k,
         "angle_deg": 30.0, "inclination_deg": 60.0},
        {"name": "m2 mount", "from": "m2:0", "to": "ground", "kyy": 1.0e4, "kzz": 1.0e4}])
    along = np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0))])
    across = np.array([-along[1], along[0]])
    expected = np.outer(along, along) / (k0 + k / 4) + np.outer(across, across) / k0
    at_rest = np.array([[rotor.frf(f"force:m1:0:{i}", f"node:m1:0:{o}", [1e-6])[0].real for i in "yz"] for o in "yz"])
    np.testing.assert_allclose(at_rest, expected, rtol=1e-8)


def test_two_struts_at_plus_and_minus_45_deg_are_isotropic():
    rotor = rotor_of([{"name": name, "kind": "strut", "from": "m1:0", "to": "ground", "stiffness_n_per_m": 2.0e6,
                       "angle_deg": angle} for name, angle in (("a", 45.0), ("b", -45.0))]
                     + [{"name": "m2 mount", "from": "m2:0", "to": "ground", "kyy": 1.0e4, "kzz": 1.0e4}])
    at_rest = np.array([[rotor.frf(f"force:m1:0:{i}", f"node:m1:0:{o}", [1e-6])[0].real for i in "yz"] for o in "yz"])
    np.testing.assert_allclose(at_rest, np.eye(2) / 2.0e6, rtol=1e-8, atol=1e-20)


def test_a_stack_along_a_line_of_action():
    """A stack at 30 deg, inclined 20 deg, from m1 (on springs k0 in y and z) to ground: the stack mass moves
    along the line, the contact acts on m1's displacement along it, l . x1 with l = cos(20) (cos 30, sin 30).
    DOFs x1y, x1z, s."""
    k0 = 1.0e6
    rotor = rotor_of([
        {"name": "k1", "from": "m1:0", "to": "ground", "kyy": k0, "kzz": k0},
        {"kind": "actuator", "name": "link", "from": "m1:0", "to": "ground", "direction": "line", "angle_deg": 30.0,
         "inclination_deg": 20.0, **STACK},
        {"name": "m2 mount", "from": "m2:0", "to": "ground", "kyy": 1.0e4, "kzz": 1.0e4}])
    line = np.cos(np.radians(20.0)) * np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0))])
    w = 2 * np.pi * FREQ_HZ
    dynamic = []
    for x in w:
        z = np.zeros((3, 3), dtype=complex)
        z[:2, :2] = (k0 - 2.0 * x * x) * np.eye(2) + KC * np.outer(line, line)
        z[:2, 2] = z[2, :2] = -KC * line
        z[2, 2] = KC + KACT - MS * x * x
        dynamic.append(z)
    expected = solve(dynamic, np.array([0, 0, KACT * ND33]))
    for index, direction in enumerate("yz"):
        np.testing.assert_allclose(rotor.frf("voltage:link", f"node:m1:0:{direction}", FREQ_HZ), expected[:, index],
                                   rtol=1e-9)
    assert rotor.spec.actuator("link").direction == "line"


@pytest.mark.parametrize("fields, message", [
    ({"angle_deg": 30.0, "inclination_deg": 90.0}, "connections[0].inclination_deg must lie in (-90, 90), got 90"),
    ({}, "connections[0].angle_deg is missing"),
    ({"angle_deg": 10.0, "kyy": 1.0}, "connections[0]: unknown field 'kyy'"),
])
def test_bad_struts_are_named(fields, message):
    spec = two_mass_spec([{"kind": "strut", "from": "m1:0", "to": "ground", "stiffness_n_per_m": 1.0, **fields}])
    with pytest.raises(SpecError) as caught:
        parse_spec(spec)
    assert message in str(caught.value)
