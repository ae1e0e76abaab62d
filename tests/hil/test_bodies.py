"""Bodies besides the rotor and connections between their nodes: closed forms, a hand-reduced model, errors,
and a sensor on a body read through the real-time plant.

References: the two-mass chain's dynamic stiffness solved by hand (series), the sum of springs and dampers
(parallel), the bounce and tilt frequencies of a rigid rotor on a casing mass by a hand-reduced 2 x 2 model,
and the full FE model's unbalance response at a sensor on a pedestal.
"""

import tomllib

import numpy as np
import pytest

from hil.plant import Plant, PlantConfig, SensorNoise, SpeedProfile, Unbalance
from hil.presets import preset_path
from hil.rotor import RotorModel
from hil.spec import SpecError, parse_spec

STEEL = {"steel": {"youngs_modulus_pa": 2.1e11, "density_kg_m3": 7850.0}}


def two_mass_spec(connections):
    """A short shaft on its own bearings (not connected to the masses) and two point masses m1 = 2 kg,
    m2 = 0.5 kg joined by ``connections``."""
    return {"materials": STEEL, "shaft": [{"length_m": 0.5, "outer_diameter_m": 0.05, "elements": 4}],
            "bearings": [{"name": "a", "node": 0, "kyy": 1e7, "kzz": 1e7}, {"name": "b", "node": 4, "kyy": 1e7,
                                                                              "kzz": 1e7}],
            "bodies": [{"name": "m1", "mass_kg": 2.0}, {"name": "m2", "mass_kg": 0.5}],
            "connections": connections}


FREQ_HZ = np.array([5.0, 20.0, 31.0, 45.0, 80.0, 150.0])


@pytest.mark.parametrize("direction, k1", [("y", 1.0e5), ("z", 2.0e5)])
def test_two_masses_in_series(direction, k1):
    """ground -k1,c1- m1 -k2,c2- m2, force on m2: X2 / F = Z11 / (Z11 Z22 - Z12^2) with Z11 = k1 + k2 - m1 w^2
    + i w (c1 + c2), Z22 = k2 - m2 w^2 + i w c2, Z12 = -(k2 + i w c2); y and z each with their own k1."""
    rotor = RotorModel(parse_spec(two_mass_spec([
        {"name": "k1", "from": "m1:0", "to": "ground", "kyy": 1.0e5, "kzz": 2.0e5, "cyy": 20.0, "czz": 20.0},
        {"name": "k2", "from": "m2:0", "to": "m1:0", "kyy": 4.0e4, "kzz": 4.0e4, "cyy": 5.0, "czz": 5.0}])))
    w = 2 * np.pi * FREQ_HZ
    m1, m2, k2, c1, c2 = 2.0, 0.5, 4.0e4, 20.0, 5.0
    z11 = k1 + k2 - m1 * w**2 + 1j * w * (c1 + c2)
    z22 = k2 - m2 * w**2 + 1j * w * c2
    z12 = -(k2 + 1j * w * c2)
    np.testing.assert_allclose(rotor.frf(f"force:m2:0:{direction}", f"node:m2:0:{direction}", FREQ_HZ),
                               z11 / (z11 * z22 - z12**2), rtol=1e-10)
    np.testing.assert_allclose(rotor.frf(f"force:m2:0:{direction}", f"node:m1:0:{direction}", FREQ_HZ),
                               -z12 / (z11 * z22 - z12**2), rtol=1e-10)
    other = "z" if direction == "y" else "y"
    assert np.all(rotor.frf(f"force:m2:0:{direction}", f"node:m2:0:{other}", FREQ_HZ) == 0)


def test_two_connections_in_parallel_add():
    """m1 on two spring-dampers to ground side by side: 1 / (k1 + k2 - m1 w^2 + i w (c1 + c2))."""
    rotor = RotorModel(parse_spec(two_mass_spec([
        {"name": "spring", "from": "m1:0", "to": "ground", "kyy": 1.0e5, "kzz": 1.0e5},
        {"name": "damper", "from": "m1:0", "to": "ground", "kyy": 3.0e4, "kzz": 3.0e4, "cyy": 80.0, "czz": 80.0},
        {"name": "m2 mount", "from": "m2:0", "to": "ground", "kyy": 1.0e4, "kzz": 1.0e4}])))
    w = 2 * np.pi * FREQ_HZ
    np.testing.assert_allclose(rotor.frf("force:m1:0:z", "node:m1:0:z", FREQ_HZ),
                               1 / (1.3e5 - 2.0 * w**2 + 1j * w * 80.0), rtol=1e-10)


def test_cross_coupled_connection_couples_y_and_z():
    """kyz = kzy = k_c on one mass to ground: the static flexibility is the inverse of [[kyy, kc], [kc, kzz]]."""
    rotor = RotorModel(parse_spec(two_mass_spec([
        {"name": "k1", "from": "m1:0", "to": "ground", "kyy": 1.0e5, "kzz": 2.0e5, "kyz": 3.0e4, "kzy": 3.0e4},
        {"name": "m2 mount", "from": "m2:0", "to": "ground", "kyy": 1.0e4, "kzz": 1.0e4}])))
    flexibility = np.linalg.inv([[1.0e5, 3.0e4], [3.0e4, 2.0e5]])
    at_rest = np.array([[rotor.frf(f"force:m1:0:{i}", f"node:m1:0:{o}", [1e-6])[0].real for i in "yz"] for o in "yz"])
    np.testing.assert_allclose(at_rest, flexibility, rtol=1e-9)


def test_a_rigid_rotor_on_a_flexible_casing_is_the_hand_reduced_model():
    """A short, stiff rotor (E 100 x steel's) on two bearings kb to a casing point mass m_c, the casing on
    mounts k_m to ground, undamped and at rest. Bounce: [[m_r, 0], [0, m_c]] and [[2 kb, -2 kb], [-2 kb, 2 kb
    + k_m]]; tilt (the casing mass does not tilt): 2 kb (L / 2)^2 against the rotor's m (L^2 / 12 + d^2 / 16).
    The three lowest pairs within 1e-4 (the shaft's own flexibility, 1e-5 of the bearings')."""
    length, diameter, kb, km, mc = 0.4, 0.1, 1.0e6, 3.0e6, 50.0
    spec = {"materials": {"rigid": {"youngs_modulus_pa": 2.1e13, "density_kg_m3": 7850.0}},
            "shaft": [{"length_m": length, "outer_diameter_m": diameter, "elements": 8}],
            "bodies": [{"name": "casing", "mass_kg": mc}],
            "connections": [{"name": "front", "from": "rotor:0", "to": "casing:0", "kyy": kb, "kzz": kb},
                            {"name": "rear", "from": "rotor:8", "to": "casing:0", "kyy": kb, "kzz": kb},
                            {"name": "mounts", "from": "casing:0", "to": "ground", "kyy": km, "kzz": km}]}
    rotor = RotorModel(parse_spec(spec))
    mr = 7850.0 * np.pi * diameter**2 / 4 * length
    bounce = np.sqrt(np.linalg.eigvals(np.linalg.solve(np.diag([mr, mc]), [[2 * kb, -2 * kb], [-2 * kb, 2 * kb + km]])))
    tilt = np.sqrt(2 * kb * (length / 2) ** 2 / (mr * (length**2 / 12 + diameter**2 / 16)))
    expected = np.sort(np.concatenate([bounce, [tilt]])) / (2 * np.pi)
    found = rotor.natural_frequencies_hz(0.0)[:6]
    np.testing.assert_allclose(found[0::2], expected, rtol=1e-4)
    np.testing.assert_allclose(found[1::2], expected, rtol=1e-4)
    assert rotor.total_mass_kg(rotating_only=False) == pytest.approx(mr + mc, rel=1e-12)


def ims_on_pedestal(supports):
    """The IMS preset with its passive bearing on a 30 kg pedestal (a point mass) held by ``supports``
    ([[connections]] entries from pedestal:0) instead of standing on ground."""
    document = tomllib.loads(preset_path().read_text())
    bearing = document.pop("bearings")[0]
    document["bodies"] = [{"name": "pedestal", "mass_kg": 30.0}]
    document["connections"] = [{"name": "passive ball bearing", "from": f"rotor:{bearing['node']}",
                                "to": "pedestal:0", "kyy": bearing["kyy"], "kzz": bearing["kzz"]}, *supports]
    return document


def casing_on_pedestal_spec():
    """The pedestal on mounts to ground, and an eddy-current probe on it."""
    document = ims_on_pedestal([{"name": "pedestal mounts", "from": "pedestal:0", "to": "ground", "kyy": 2.0e7,
                                 "kzz": 2.0e7, "cyy": 2.0e3, "czz": 2.0e3}])
    document["sensors"].append({"name": "pedestal_y", "kind": "eddy_current", "body": "pedestal", "node": 0,
                                "direction": "y"})
    return document


def test_a_sensor_on_a_body_reads_the_full_model_s_response_through_the_plant():
    """100 g mm at ring2 at 6000 rpm: the plant's pedestal_y 1X (its frame, no noise, 1.5 s settled) within 1 %
    and 1 deg of the full FE model's unbalance response at that sensor."""
    rotor = RotorModel(parse_spec(casing_on_pedestal_spec()))
    expected = rotor.unbalance_response("ring2", 100.0, 0.0, 6000.0)["pedestal_y"]
    plant = Plant(PlantConfig(rotor, speed=SpeedProfile.constant(6000.0), unbalances=(Unbalance("ring2", 100.0),),
                              noise=SensorNoise.none()))
    frames = plant.run(np.zeros((25_000, len(rotor.actuator_names))))[15_000:]  # the last second of 2.5 s
    time_s = frames[:, plant.channels.index("time_s")] if "time_s" in plant.channels else frames[:, 0]
    signal = frames[:, plant.channels.index("pedestal_y")]
    phasor = 2 * np.mean(signal * np.exp(-1j * 2 * np.pi * 100.0 * time_s))
    assert abs(phasor) == pytest.approx(abs(expected), rel=0.01)
    assert abs(np.degrees(np.angle(phasor / expected))) <= 1.0


@pytest.mark.parametrize("change, message", [
    (lambda d: d["bodies"].append({"name": "rotor", "mass_kg": 1.0}), "bodies[2].name 'rotor' is the rotor's"),
    (lambda d: d["bodies"].append({"name": "spool", "mass_kg": 1.0, "rotating": True}),
     "bodies[2].rotating: only the rotor ([[shaft]]) turns"),
    (lambda d: d["bodies"].append({"name": "both", "mass_kg": 1.0, "sections": [{"length_m": 1.0,
                                                                                   "outer_diameter_m": 0.1}]}),
     "bodies[2]: give either [[bodies.sections]] (a beam body) or mass_kg (a point mass, or with points_m a "
     "rigid body), not both or neither"),
    (lambda d: d["bodies"].append({"name": "neither"}), "bodies[2]: give either"),
    (lambda d: d["bodies"].append({"name": "m1", "mass_kg": 1.0}), "bodies: duplicate name 'm1'"),
    (lambda d: d["bodies"].append({"name": "bad name", "mass_kg": 1.0}), "bodies[2].name must be letters"),
    (lambda d: d["connections"].append({"from": "m1:0", "to": "m1:0", "kyy": 1.0, "kzz": 1.0}),
     "connections[2]: from and to are the same node"),
    (lambda d: d["connections"].append({"from": "ground", "to": "m1:0", "kyy": 1.0, "kzz": 1.0}),
     "connections[2].from: ground is only an end for 'to'"),
    (lambda d: d["connections"].append({"from": "m3:0", "to": "ground", "kyy": 1.0, "kzz": 1.0}),
     "connections[2].from: unknown body 'm3' (bodies: rotor, m1, m2)"),
    (lambda d: d["connections"].append({"from": "m1:1", "to": "ground", "kyy": 1.0, "kzz": 1.0}),
     "connections[2].from: node 1 is out of range 0..0 of 'm1'"),
    (lambda d: d["connections"].append({"from": "rotor:9", "to": "ground", "kyy": 1.0, "kzz": 1.0}),
     "connections[2].from: node 9 is out of range 0..4 of 'rotor'"),
    (lambda d: d["connections"].append({"from": "m1", "to": "ground", "kyy": 1.0, "kzz": 1.0}),
     "connections[2].from must be BODY:NODE (e.g. rotor:12, casing:0) or ground, got 'm1'"),
    (lambda d: d["connections"].append({"from": "m1:0", "to": "ground", "kyy": -1.0, "kzz": 1.0}),
     "connections[2].kyy must be >= 0, got -1"),
    (lambda d: d["connections"].append({"from": "m1:0", "to": "ground", "kyy": 1.0, "kzz": 1.0, "kind": "stack"}),
     "connections[2].kind must be one of spring_damper, sfd, strut, actuator, got 'stack'"),
    (lambda d: d["bodies"].append({"name": "ground", "mass_kg": 1.0}), "bodies[2].name 'ground' is the fixed frame's"),
    (lambda d: d["bodies"].append({"name": "loose", "mass_kg": 1.0}),
     "bodies[2] 'loose' is connected to nothing: give it [[connections]] to the rotor, another body or ground"),
    (lambda d: d.setdefault("sensors", []).append({"name": "s", "kind": "displacement", "body": "m1",
                                                   "position_m": 0.0, "direction": "y"}),
     "sensors[0].position_m is for the rotor's sensors: a sensor on body 'm1' takes node"),
    (lambda d: d.setdefault("sensors", []).append({"name": "s", "kind": "displacement", "body": "m9", "node": 0,
                                                   "direction": "y"}),
     "sensors[0].body: unknown body 'm9' (bodies: rotor, m1, m2)"),
    (lambda d: d.setdefault("sensors", []).append({"name": "s", "kind": "displacement", "body": "m1", "node": 2,
                                                   "direction": "y"}),
     "sensors[0].node 2 is out of range 0..0 of 'm1'"),
])
def test_bad_bodies_and_connections_are_named(change, message):
    document = two_mass_spec([{"name": "m1 mount", "from": "m1:0", "to": "ground", "kyy": 1.0, "kzz": 1.0},
                              {"name": "m2 mount", "from": "m2:0", "to": "ground", "kyy": 1.0, "kzz": 1.0}])
    change(document)
    with pytest.raises(SpecError) as caught:
        parse_spec(document)
    assert message in str(caught.value)


def test_outputs_and_inputs_name_the_body():
    rotor = RotorModel(parse_spec(two_mass_spec([{"from": "m1:0", "to": "ground", "kyy": 1.0, "kzz": 1.0},
                                                  {"from": "m2:0", "to": "m1:0", "kyy": 1.0, "kzz": 1.0}])))
    assert rotor.output_row("node:m2:0:z").argmax() == rotor.dof(0, "z", "m2") == rotor.n_dof - 1
    assert rotor.output_row("node:3:y").argmax() == rotor.dof(3, "y") == 12
    for bad, message in (("node:m1:0:x", "output 'node:m1:0:x' must look like node:N:y, node:N:z or "
                                          "node:BODY:N:y|z (bodies: rotor, m1, m2)"),
                         ("node:m1:y", "must look like node:N:y"), ("node:m1:0:Z", "must look like node:N:y"),
                         ("node:m9:0:y", "output 'node:m9:0:y': unknown body 'm9' (bodies: rotor, m1, m2)"),
                         ("node:m1:1:y", "output 'node:m1:1:y': node 1 is out of range 0..0 of body 'm1'"),
                         ("node:99:y", "output 'node:99:y': node 99 is out of range 0..4")):
        with pytest.raises(ValueError) as caught:
            rotor.output_row(bad)
        assert message in str(caught.value)
    with pytest.raises(ValueError, match="input 'force:m9:0:y': unknown body 'm9'"):
        rotor.input_vector("force:m9:0:y")
    with pytest.raises(ValueError, match="must look like force:N:y, force:N:z or force:BODY:N:y"):
        rotor.input_vector("force:m1:0:x")


def short_bearing_damping_numerically(viscosity, radius, length, clearance, film, points=401):
    """The damping of a centred open-ended SFD by finite differences: d^2p/dz^2 = 12 mu h' / c^3 with p = 0 at
    +-L/2 solved on a grid for a unit radial velocity (h' = -cos theta), the pressure cut at 0 where the film
    is cavitated (half film), and its resultant integrated over theta and z (trapezoid)."""
    z = np.linspace(-length / 2, length / 2, points)
    step = z[1] - z[0]
    inner = points - 2
    laplacian = (np.diag(-2.0 * np.ones(inner)) + np.diag(np.ones(inner - 1), 1) + np.diag(np.ones(inner - 1), -1)) / step**2
    unit = np.zeros(points)
    unit[1:-1] = np.linalg.solve(laplacian, np.full(inner, -12 * viscosity / clearance**3))  # p per cos(theta)
    theta = np.linspace(0.0, 2 * np.pi, 2001)
    pressure = np.outer(np.cos(theta), unit)  # (theta, z), for e' = 1 toward theta = 0
    if film == "half":
        pressure = np.maximum(pressure, 0.0)
    force = -np.trapezoid(np.trapezoid(pressure, z, axis=1) * np.cos(theta), theta) * radius
    return -force


@pytest.mark.parametrize("film", ["full", "half"])
def test_an_sfd_s_damping_is_the_short_bearing_solution(film):
    """A centred SFD (mu 0.01 Pa s, R 60 mm, L 20 mm, c 0.15 mm) between a pedestal and ground: its damping
    equals the finite-difference solution of the short-bearing Reynolds equation within 1e-4, and a point mass
    on it answers as m s^2 + C s + k_centring."""
    geometry = {"viscosity_pa_s": 0.01, "journal_radius_m": 0.06, "land_length_m": 0.02, "radial_clearance_m": 1.5e-4}
    rotor = RotorModel(parse_spec(two_mass_spec([
        {"name": "damper", "kind": "sfd", "from": "m1:0", "to": "ground", "centring_stiffness_n_per_m": 5.0e5,
         "film": film, **geometry},
        {"name": "m2 mount", "from": "m2:0", "to": "ground", "kyy": 1.0e4, "kzz": 1.0e4}])))
    connection = rotor.spec.connections[0]
    expected = short_bearing_damping_numerically(0.01, 0.06, 0.02, 1.5e-4, film)
    assert connection.cyy == connection.czz == pytest.approx(expected, rel=1e-4)
    assert (connection.kyy, connection.kzz, connection.kyz, connection.cyz) == (5.0e5, 5.0e5, 0.0, 0.0)
    w = 2 * np.pi * FREQ_HZ
    np.testing.assert_allclose(rotor.frf("force:m1:0:y", "node:m1:0:y", FREQ_HZ),
                               1 / (5.0e5 - 2.0 * w**2 + 1j * w * connection.cyy), rtol=1e-10)


@pytest.mark.parametrize("fields, message", [
    ({}, "an sfd states damping_n_s_per_m or its geometry (viscosity_pa_s, journal_radius_m, land_length_m, "
         "radial_clearance_m; film full or half), neither is given"),
    ({"damping_n_s_per_m": 100.0, "viscosity_pa_s": 0.01}, "not both"),
    ({"viscosity_pa_s": 0.01, "journal_radius_m": 0.06, "land_length_m": 0.02},
     "connections[0].radial_clearance_m is missing"),
    ({"viscosity_pa_s": 0.01, "journal_radius_m": 0.06, "land_length_m": 0.02, "radial_clearance_m": 0.0},
     "connections[0].radial_clearance_m must be > 0"),
    ({"damping_n_s_per_m": 100.0, "film": "full"}, "connections[0]: unknown field 'film'"),
    ({"viscosity_pa_s": 0.01, "journal_radius_m": 0.06, "land_length_m": 0.02, "radial_clearance_m": 1e-4,
      "film": "quarter"}, "connections[0].film must be one of full, half, got 'quarter'"),
    ({"damping_n_s_per_m": 100.0, "kyy": 1.0}, "connections[0]: unknown field 'kyy'"),
])
def test_bad_sfds_are_named(fields, message):
    document = two_mass_spec([{"kind": "sfd", "from": "m1:0", "to": "ground", **fields}])
    with pytest.raises(SpecError) as caught:
        parse_spec(document)
    assert message in str(caught.value)


def test_a_given_sfd_damping_is_taken_as_stated():
    rotor = RotorModel(parse_spec(two_mass_spec([{"kind": "sfd", "from": "m1:0", "to": "ground",
                                                   "damping_n_s_per_m": 2.5e3},
                                                  {"from": "m2:0", "to": "ground", "kyy": 1.0, "kzz": 1.0}])))
    connection = rotor.spec.connections[0]
    assert (connection.cyy, connection.czz, connection.kyy) == (2.5e3, 2.5e3, 0.0)
