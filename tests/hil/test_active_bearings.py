"""Active bearings from the spec: any number, one or more planes, any actuators; checked against closed forms."""

import copy

import numpy as np
import pytest

from hil.rotor import RotorModel
from hil.spec import SpecError, parse_spec
from tests.hil._specs import RIGID, uniform_shaft

ELECTRICS = {"capacitance_f": 2e-6, "play_radii_v": [10.0], "play_weights_f": [1e-7], "leak_conductance_s": 0.0,
             "amplifier_bandwidth_hz": 4000.0}
K_BALL, K_DISC, K_CONTACT, K_STACK = 3.0e8, 4.0e7, 1.0e8, 1.2e8
ELEMENTS = 12


def bearing(nodes, actuators, name="ab", **extra):
    return {"name": name, "nodes": list(nodes), "cage_mass_kg": 2.0, "ball_bearing_stiffness_n_per_m": K_BALL,
            "disc_spring_stiffness_n_per_m": K_DISC, "stack_stiffness_n_per_m": K_STACK, "stack_mass_kg": 0.05,
            "contact_stiffness_n_per_m": K_CONTACT, "n_d33_m_per_v": 1.2e-7,
            "actuators": [{"name": n, "node": node, "direction": d} for n, node, d in actuators], **extra}


def shaft_with(active_bearings, **extra):
    """A 0.6 m shaft, rigidly supported at node 0, carried at its other end only by the active bearings."""
    spec = uniform_shaft(0.6, 0.03, elements=ELEMENTS, supports=False, stack_electrics=dict(ELECTRICS),
                         bearings=[{"name": "left", "node": 0, "kyy": RIGID, "kzz": RIGID}], **extra)
    spec["active_bearings"] = active_bearings
    return spec


def series(*stiffnesses):
    return 1.0 / sum(1.0 / k for k in stiffnesses)


def test_a_one_plane_bearing_is_statically_its_springs_in_series_and_parallel():
    """Static condensation by hand: with a stack in y, the rotor node sees the ball bearing in series with
    (disc spring parallel to contact-in-series-with-stack); in z, without a stack, ball bearing and disc spring
    in series. The model with the active bearing deflects under gravity as one with those passive springs."""
    active = RotorModel(parse_spec(shaft_with([bearing([ELEMENTS], [("only_y", ELEMENTS, "y")])])))
    k_y = series(K_BALL, K_DISC + series(K_CONTACT, K_STACK))
    k_z = series(K_BALL, K_DISC)
    passive_spec = shaft_with([])
    passive_spec.pop("active_bearings")
    passive_spec["bearings"].append({"name": "equivalent", "node": ELEMENTS, "kyy": k_y, "kzz": k_z})
    passive = RotorModel(parse_spec(passive_spec))
    shaft = active.shaft_dofs
    for direction in ("y", "z"):
        expected = passive.static_deflection(direction)
        found = active.static_deflection(direction)[:shaft]
        assert np.max(np.abs(found - expected)) <= 1e-9 * np.max(np.abs(expected)), direction


def test_dofs_are_counted_per_bearing_and_actuator_in_spec_order():
    spec = shaft_with([bearing([6], [("p", 6, "y"), ("q", 6, "z")], name="one"),
                       bearing([10, 12], [("r", 12, "z")], name="two", cage_inertia_kgm2=0.003)])
    rotor = RotorModel(parse_spec(spec))
    shaft = 4 * (ELEMENTS + 1)
    assert rotor.actuator_names == ("p", "q", "r")
    assert rotor.n_dof == shaft + 2 + 2 + 4 + 1  # one-plane cage (y, z), two stacks, tilting cage, one stack
    assert [rotor.stack_dof(a) for a in ("p", "q", "r")] == [shaft + 2, shaft + 3, shaft + 8]
    # eq. 3.9: each actuator pushes only its own stack mass, with k_act n d33 per volt
    for name in ("p", "q", "r"):
        force = rotor.actuator_input(name)
        assert np.flatnonzero(force).tolist() == [rotor.stack_dof(name)]
        assert force[rotor.stack_dof(name)] == pytest.approx(K_STACK * 1.2e-7)
    assert np.allclose(rotor.K, rotor.K.T) and np.allclose(rotor.M, rotor.M.T)
    assert np.all(np.linalg.eigvalsh(rotor.K) > 0)  # every cage and stack is held: no rigid-body mode


def test_an_actuator_has_its_own_electrics_or_the_specs_default():
    spec = shaft_with([bearing([ELEMENTS], [("a", ELEMENTS, "y"), ("b", ELEMENTS, "z")])])
    spec["active_bearings"][0]["actuators"][1]["electrics"] = {"capacitance_f": 3e-6}
    parsed = parse_spec(spec)
    assert parsed.actuator("a").electrics.capacitance_f == 2e-6
    assert parsed.actuator("b").electrics.capacitance_f == 3e-6
    assert parsed.actuator("b").electrics.amplifier_bandwidth_hz == 4000.0


def edit(change):
    spec = shaft_with([bearing([ELEMENTS], [("a", ELEMENTS, "y"), ("b", ELEMENTS, "z")])])
    change(spec)
    return spec


@pytest.mark.parametrize("change, message", [
    (lambda s: s["active_bearings"][0]["actuators"][0].update(node=3),
     r"actuators\[0\].node 3 is not a plane of this bearing \(nodes \[12\]\)"),
    (lambda s: s["active_bearings"][0]["actuators"][1].update(direction="y"),
     r"actuators\[1\]: a second actuator at node 12 direction y"),
    (lambda s: s["active_bearings"][0]["actuators"][1].update(direction="x"), r"direction must be one of y, z"),
    (lambda s: s["active_bearings"][0]["actuators"][1].update(name="a"), r"actuators: duplicate name 'a'"),
    (lambda s: s["active_bearings"][0].update(actuators=[]), r"actuators must list at least one actuator"),
    (lambda s: s["active_bearings"][0].update(nodes=[12, 12]), r"nodes must be different nodes"),
    (lambda s: s["active_bearings"][0].update(nodes=[11, 12]), r"cage_inertia_kgm2 is missing"),
    (lambda s: s["stack_electrics"].pop("capacitance_f"), r"electrics.capacitance_f is missing"),
    (lambda s: s["stack_electrics"].update(capacitance_f=-1.0), r"electrics.capacitance_f must be > 0"),
    (lambda s: s["stack_electrics"].update(colour="red"), r"electrics: unknown field 'colour'"),
    (lambda s: s.update(active_bearing={"nodes": [1, 2]}), r"\[active_bearing\] is the old form"),
    (lambda s: s.update(sensors=[{"name": "g", "kind": "strain", "actuator": "zz"}]),
     r"sensors\[0\].actuator must be one of a, b, got 'zz'"),
    (lambda s: s["active_bearings"][0]["actuators"][0].update(name="front left"),
     r"actuators\[0\].name must be letters, digits and underscores only .*, got 'front left'"),
    (lambda s: s.update(sensors=[{"name": "g,1", "kind": "strain", "actuator": "a"}]),
     r"sensors\[0\].name must be letters, digits and underscores only"),
])
def test_a_bad_active_bearing_names_the_field_and_the_rule(change, message):
    with pytest.raises(SpecError, match=message):
        parse_spec(edit(change))


def test_the_model_refuses_an_actuator_it_does_not_have():
    rotor = RotorModel(parse_spec(edit(lambda s: None)))
    with pytest.raises(ValueError, match=r"unknown actuator 'c' \(actuators: a, b\)"):
        rotor.stack_dof("c")
    with pytest.raises(ValueError, match=r"input 'voltage:c': actuator must be one of a, b"):
        rotor.input_vector("voltage:c")


def test_a_rotor_without_active_bearings_has_no_actuators():
    spec = copy.deepcopy(shaft_with([]))
    spec.pop("active_bearings")
    rotor = RotorModel(parse_spec(spec))
    assert rotor.actuator_names == () and rotor.n_dof == 4 * (ELEMENTS + 1)


def test_a_cage_of_three_planes_does_not_depend_on_the_order_its_planes_are_listed():
    """The cage tilts about the middle of its outer planes, wherever the list puts them."""
    def frequencies(nodes):
        spec = shaft_with([bearing(nodes, [("a", 8, "y"), ("b", 12, "z")], cage_inertia_kgm2=0.003)])
        return RotorModel(parse_spec(spec)).natural_frequencies_hz(0.0)[:8]

    # Listing the planes in another order assembles the same matrices in another order: the eigenvalues
    # then differ by LAPACK's rounding, which is CPU-dependent (1e-11 relative seen with OpenBLAS's
    # Haswell kernels); a real dependence on the order would move them by far more than 1e-10.
    assert np.allclose(frequencies([8, 10, 12]), frequencies([8, 12, 10]), rtol=1e-10)
    assert np.allclose(frequencies([8, 10, 12]), frequencies([12, 10, 8]), rtol=1e-10)
