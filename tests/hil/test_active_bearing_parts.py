"""An active bearing is a composition of general parts (hil.active_bearing), and a rigid body is one of them.

References: the IMS preset's [[active_bearings]] written out by hand as a rigid cage body, spring-damper
connections and actuator connections (the matrices summed in another order: equal to rounding); a rigid
body on two springs, whose bounce and tilt frequencies are closed forms; the point displacement of a rigid
body, y + (x - centre) slope, by hand.
"""

import copy
import tomllib

import numpy as np
import pytest

from hil.active_bearing import cage_name
from hil.presets import preset_path
from hil.rotor import RotorModel
from hil.spec import SpecError, parse_spec
from hil.spec_parameters import scale_spec_document as scaled_spec_document

STEEL = {"steel": {"youngs_modulus_pa": 2.1e11, "density_kg_m3": 7850.0}}


def ims_written_out():
    """The IMS preset with its [[active_bearings]] replaced by what it is shorthand for, in TOML terms."""
    document = tomllib.loads(preset_path().read_text())
    bearing = document.pop("active_bearings")[0]
    rotor = RotorModel(parse_spec(tomllib.loads(preset_path().read_text())))
    positions = rotor.spec.node_positions_m
    document["bodies"] = [{"name": "cage", "mass_kg": bearing["cage_mass_kg"],
                           "transverse_inertia_kgm2": bearing["cage_inertia_kgm2"],
                           "points_m": [positions[node] for node in bearing["nodes"]]}]
    connections = []
    for point, node in enumerate(bearing["nodes"]):
        ball, disc = bearing["ball_bearing_stiffness_n_per_m"], bearing["disc_spring_stiffness_n_per_m"]
        connections.append({"name": f"ball{point}", "from": f"rotor:{node}", "to": f"cage:{point}",
                            "kyy": ball, "kzz": ball})
        connections.append({"name": f"disc{point}", "from": f"cage:{point}", "to": "ground", "kyy": disc, "kzz": disc})
    stack = {key: bearing[key] for key in ("stack_stiffness_n_per_m", "stack_mass_kg", "contact_stiffness_n_per_m",
                                           "n_d33_m_per_v", "offset_v")}
    for actuator in bearing["actuators"]:
        point = bearing["nodes"].index(actuator["node"])
        connections.append({"kind": "actuator", "name": actuator["name"], "from": f"cage:{point}", "to": "ground",
                            "direction": actuator["direction"], **stack})
    document["connections"] = connections
    return document


def test_the_ims_active_bearing_is_a_cage_body_springs_and_stacks():
    """The same DOF order (shaft, cage, stacks), the same matrices to rounding (the written-out parts are
    summed connections first, stacks after), the same actuation, actuators and electrics."""
    sugar = RotorModel(parse_spec(tomllib.loads(preset_path().read_text())))
    parts = RotorModel(parse_spec(ims_written_out()))
    assert parts.n_dof == sugar.n_dof == 4 * sugar.shaft_nodes + 4 + 4
    assert parts.actuator_names == sugar.actuator_names
    assert parts.body_base("cage") == sugar.body_base(cage_name("double bearing")) == 4 * sugar.shaft_nodes
    for name in sugar.actuator_names:
        assert parts.stack_dof(name) == sugar.stack_dof(name)
        assert parts.spec.actuator(name).electrics == sugar.spec.actuator(name).electrics
        np.testing.assert_array_equal(parts.cage_point(name), sugar.cage_point(name))
        np.testing.assert_array_equal(parts.elongation_row(name), sugar.elongation_row(name))
    for a, b in ((parts.M, sugar.M), (parts.K, sugar.K), (parts.D, sugar.D), (parts.G0, sugar.G0)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15 * np.abs(b).max())
    np.testing.assert_array_equal(parts._actuation, sugar._actuation)


def test_the_active_bearing_s_cage_displaces_as_a_rigid_body():
    """The cage's point at shaft node 54 moves y + (x54 - x_centre) slope, x_centre the middle of 50 and 54."""
    rotor = RotorModel(parse_spec(tomllib.loads(preset_path().read_text())))
    positions = rotor.spec.node_positions_m
    base = rotor.cage_base("double bearing")
    lever = positions[54] - 0.5 * (positions[50] + positions[54])
    expected = np.zeros(rotor.n_dof)
    expected[base + 2], expected[base + 3] = 1.0, lever
    np.testing.assert_allclose(rotor.point_vector(1, "z", cage_name("double bearing")), expected, rtol=1e-15)
    np.testing.assert_allclose(rotor.output_row("node:double bearing.cage:1:z"), expected, rtol=1e-15)
    with pytest.raises(ValueError, match="unknown active bearing 'single'"):
        rotor.cage_base("single")


def rigid_on_springs(points_m, k_n_per_m=2.0e5, mass_kg=3.0, inertia_kgm2=0.02, to="ground"):
    """A rigid body on one spring-damper per point to ``to``, beside a shaft on its own bearings."""
    return {"materials": STEEL, "shaft": [{"length_m": 0.5, "outer_diameter_m": 0.05, "elements": 4}],
            "bearings": [{"name": "a", "node": 0, "kyy": 1e7, "kzz": 1e7},
                         {"name": "b", "node": 4, "kyy": 1e7, "kzz": 1e7}],
            "bodies": [{"name": "housing", "mass_kg": mass_kg, "transverse_inertia_kgm2": inertia_kgm2,
                        "points_m": points_m}],
            "connections": [{"name": f"mount{i}", "from": f"housing:{i}", "to": to, "kyy": k_n_per_m,
                             "kzz": k_n_per_m} for i in range(len(points_m))]}


def test_a_rigid_body_on_two_springs_bounces_and_tilts_as_the_closed_forms():
    """Springs k at x = 0.1 and 0.5 m (centre 0.3, arms 0.2): bounce sqrt(2 k / m), tilt sqrt(2 k a^2 / I), each
    in y and z; the shaft's own modes lie far above (its 1e7 N/m bearings)."""
    k, m, inertia, arm = 2.0e5, 3.0, 0.02, 0.2
    rotor = RotorModel(parse_spec(rigid_on_springs([0.1, 0.5], k, m, inertia)))
    found = rotor.natural_frequencies_hz(0.0, 4)
    bounce = np.sqrt(2 * k / m) / (2 * np.pi)
    tilt = np.sqrt(2 * k * arm**2 / inertia) / (2 * np.pi)
    np.testing.assert_allclose(found, sorted([bounce, bounce, tilt, tilt]), rtol=1e-9)


def test_a_force_at_a_rigid_body_s_point_moves_it_as_statics_says():
    """A static 1 N in y at point 1 (x = 0.5) of the body on two springs: the force and moment balance give
    each spring's share, F (a + d) / (2 a) at point 1 and F (a - d) / (2 a) at point 0, d = 0.2 m the force's
    arm from the centre and a = 0.2 m the springs': the point moves 1 / k, the other 0."""
    k = 2.0e5
    rotor = RotorModel(parse_spec(rigid_on_springs([0.1, 0.5], k)))
    near = rotor.frf("force:housing:1:y", "node:housing:1:y", [1e-6])[0]
    far = rotor.frf("force:housing:1:y", "node:housing:0:y", [1e-6])[0]
    assert near.real == pytest.approx(1.0 / k, rel=1e-9)
    assert abs(far) <= 1e-9 / k


@pytest.mark.parametrize("change, message", [
    (lambda b: b.update(points_m=[0.2]), "bodies[0].points_m must be two or more finite axial positions (m), got "
                                         "[0.2] (a body at one point is a point mass: mass_kg alone)"),
    (lambda b: b.update(points_m=[0.2, 0.2]), "bodies[0].points_m must be different positions, got [0.2, 0.2]"),
    (lambda b: b.update(points_m=[0.2, float("nan")]), "bodies[0].points_m must be two or more finite"),
    (lambda b: b.update(points_m="0.2"), "bodies[0].points_m must be two or more finite"),
    (lambda b: b.pop("transverse_inertia_kgm2"), "bodies[0].transverse_inertia_kgm2 is missing: a rigid body "
                                                  "(points_m) tilts, give its transverse inertia about its centre"),
    (lambda b: b.update(transverse_inertia_kgm2=0.0), "bodies[0].transverse_inertia_kgm2 must be > 0"),
    (lambda b: b.update(masses=[{"node": 0, "mass_kg": 1.0}]),
     "bodies[0].masses: a rigid body's mass is mass_kg and transverse_inertia_kgm2"),
    (lambda b: b.pop("points_m"), "bodies[0].transverse_inertia_kgm2 is for a rigid body: give it points_m"),
])
def test_a_bad_rigid_body_is_named(change, message):
    document = rigid_on_springs([0.1, 0.5])
    change(document["bodies"][0])
    with pytest.raises(SpecError) as caught:
        parse_spec(document)
    assert message in str(caught.value)


def test_an_end_beyond_a_rigid_body_s_points_is_refused():
    document = rigid_on_springs([0.1, 0.5])
    document["connections"].append({"name": "extra", "from": "housing:2", "to": "ground", "kyy": 1.0, "kzz": 1.0})
    with pytest.raises(SpecError, match=r"connections\[2\].from: node 2 is out of range 0..1 of 'housing'"):
        parse_spec(document)


def test_the_mass_parameter_scales_a_rigid_body_s_inertia_as_the_shorthand_s():
    """Thesis Table 6.3's global mass error on the IMS written out: every mass, the rigid cage's inertia
    included, times 0.98 (a field the parameter missed would leave part of M unscaled)."""
    document = ims_written_out()
    plain = RotorModel(parse_spec(document))
    lighter = RotorModel(parse_spec(scaled_spec_document(copy.deepcopy(document), {"mass": 0.98})))
    np.testing.assert_allclose(lighter.M, 0.98 * plain.M, rtol=1e-12, atol=1e-12 * np.abs(plain.M).max())


def test_a_rigid_body_s_weight_acts_at_its_centre():
    """Springs k at x = 0.1 and 0.4 m, the centre 0.25 m between them: each carries m g / 2, both points sink
    m g / (2 k); springs at 0.1 and 0.5 m with the weight of a body whose points are 0.1, 0.3 and 0.5 m: the
    same (the centre is the middle of the outer points)."""
    k, m = 2.0e5, 3.0
    for points in ([0.1, 0.4], [0.1, 0.3, 0.5]):
        document = rigid_on_springs(points, k, m)
        document["connections"] = [c for c in document["connections"] if c["from"] != "housing:1" or len(points) == 2]
        rotor = RotorModel(parse_spec(document))
        deflection = rotor.static_deflection("z")
        for point in range(len(points)):
            assert rotor.output_row(f"node:housing:{point}:z") @ deflection == pytest.approx(
                -m * 9.80665 / (2 * k), rel=1e-9)


def test_a_spec_naming_an_active_bearing_s_cage_is_told_to_write_the_bearing_out():
    document = tomllib.loads(preset_path().read_text())
    document["sensors"].append({"name": "cage_y", "kind": "displacement", "body": "double bearing.cage", "node": 0,
                                "direction": "y"})
    with pytest.raises(SpecError, match=r"unknown body 'double bearing.cage' \(bodies: rotor\); an active bearing's "
                                        r"cage exists only in the model .* write the bearing out as a rigid body"):
        parse_spec(document)


def test_a_rigid_body_s_point_refuses_a_direction_other_than_y_or_z():
    rotor = RotorModel(parse_spec(rigid_on_springs([0.1, 0.5])))
    for bad in ("x", "Z", "q"):
        with pytest.raises(ValueError, match=f"direction must be y or z, got '{bad}'"):
            rotor.point_vector(1, bad, "housing")
        with pytest.raises(ValueError, match="must look like node:N:y"):
            rotor.output_row(f"node:housing:1:{bad}")
