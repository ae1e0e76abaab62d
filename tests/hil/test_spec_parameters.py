"""The connection and body parameters of hil.spec_parameters on the HP rotor (a family spec with include).

References: the assembled matrices of the unscaled spec (the scaled connection damping is exactly twice
the unscaled one, the scaled bodies' masses exactly 1.2 x theirs), and the SFD's short-bearing damping,
proportional to the oil's viscosity (pi mu R L^3 / c^3), so scaling the viscosity scales the coefficient.
"""

import numpy as np
import pytest

from hil.presets import preset_path
from hil.rotor import RotorModel
from hil.spec import parse_spec, read_document
from hil.spec_parameters import PARAMETERS, SpecParameterError, scale_spec_document


@pytest.fixture(scope="module")
def document():
    return read_document(preset_path("hp_rotor"))


def scaled_rotor(document, **factors):
    return RotorModel(parse_spec(scale_spec_document(document, factors)))


def test_connection_damping_scales_every_connections_damping_sfds_from_their_geometry_too(document):
    plain = RotorModel(parse_spec(document))
    doubled = scaled_rotor(document, connection_damping=2.0)
    assert np.abs(plain.connection_damping).max() > 0
    np.testing.assert_allclose(doubled.connection_damping, 2.0 * plain.connection_damping, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(doubled.K, plain.K)  # damping only
    front_sfd = next(c for c in document["connections"] if c.get("name") == "front SFD")
    assert "viscosity_pa_s" in front_sfd and "damping_n_s_per_m" not in front_sfd  # from its geometry


COEFFICIENTS = ("kyy", "kzz", "kyz", "kzy", "cyy", "czz", "cyz", "czy")


@pytest.mark.parametrize("preset", ["hp_rotor", "hp_rotor_suspension"])
@pytest.mark.parametrize("name, scaled", [("connection_stiffness", ("kyy", "kzz", "kyz", "kzy")),
                                          ("connection_damping", ("cyy", "czz", "cyz", "czy"))])
def test_every_connections_coefficients_scale_and_nothing_else(preset, name, scaled):
    """Each parsed connection (spring-dampers and bearings, SFDs with their centring spring and their damping
    from the geometry, struts along their line: the suspension's four struts and four links) has exactly 1.5 x
    its unscaled coefficients of the group and the same others; the stack connections do not move."""
    from hil.spec import parse_spec

    document = read_document(preset_path(preset))
    plain, scaled_spec = parse_spec(document), parse_spec(scale_spec_document(document, {name: 1.5}))
    kinds = set()
    for before, after in zip(plain.connections, scaled_spec.connections, strict=True):
        kinds.add(before.kind)
        for key in COEFFICIENTS:
            expected = 1.5 * getattr(before, key) if key in scaled else getattr(before, key)
            assert getattr(after, key) == pytest.approx(expected, rel=1e-12, abs=0.0), (before.name, key)
    assert scaled_spec.stack_connections == plain.stack_connections
    assert {"spring_damper", "sfd"} <= kinds and ("strut" in kinds) == (preset == "hp_rotor_suspension")


def test_connection_stiffness_moves_the_assembled_stiffness_where_the_connections_are(document):
    plain = RotorModel(parse_spec(document))
    stiffer = scaled_rotor(document, connection_stiffness=1.5)
    difference = stiffer.K - plain.K
    # the rear roller bearing: rotor node 20 to the rear housing, kyy 3e8 -> 4.5e8 on its y block
    y_rotor, y_housing = plain.dof(20, "y"), plain.dof(0, "y", "rear_housing")
    assert difference[y_rotor, y_rotor] == pytest.approx(0.5 * 3.0e8, rel=1e-12)
    assert difference[y_rotor, y_housing] == pytest.approx(-0.5 * 3.0e8, rel=1e-12)
    # the shaft's own elements are untouched: its bending stiffness between two inner nodes
    assert difference[plain.dof(10, "y"), plain.dof(11, "y")] == 0.0
    np.testing.assert_array_equal(stiffer.M, plain.M)


def test_body_mass_scales_point_masses_and_a_beam_bodys_lumped_masses(document):
    plain = RotorModel(parse_spec(document))
    heavier = scaled_rotor(document, body_mass=1.2)
    housing = plain.dof(0, "y", "front_housing")
    assert heavier.M[housing, housing] == pytest.approx(1.2 * 3.0, rel=1e-12)  # the 3 kg housing
    casing_front = plain.dof(0, "y", "casing")  # 25 kg of gearbox lumped there, on the casing's own beam mass
    lumped = 25.0
    assert heavier.M[casing_front, casing_front] - plain.M[casing_front, casing_front] == pytest.approx(
        0.2 * lumped, rel=1e-9)
    assert heavier.M[plain.dof(5, "y"), plain.dof(5, "y")] == plain.M[plain.dof(5, "y"), plain.dof(5, "y")]


def test_stack_and_contact_stiffness_reach_the_actuator_connections(document):
    for name, key in (("stack_stiffness", "stack_stiffness_n_per_m"), ("contact_stiffness", "contact_stiffness_n_per_m")):
        scaled = scale_spec_document(document, {name: 1.1})
        stacks = [c for c in scaled["connections"] if c.get("kind") == "actuator"]
        original = [c for c in document["connections"] if c.get("kind") == "actuator"]
        assert len(stacks) == 2 and all(s[key] == pytest.approx(1.1 * o[key]) for s, o in zip(stacks, original))


def test_a_spec_without_connections_is_told_so():
    ims = read_document(preset_path())
    for name in ("connection_stiffness", "connection_damping", "body_mass"):
        assert name in PARAMETERS
        with pytest.raises(SpecParameterError, match=f"{name}: the spec has no such field .*: nothing to scale"):
            scale_spec_document(ims, {name: 1.1})


@pytest.mark.parametrize("preset", ["ims_testbench", "hp_rotor", "hp_rotor_suspension"])
def test_mass_scales_the_mass_and_gyroscopic_matrices_as_a_whole_and_nothing_else(preset):
    # the reference: the unscaled spec's own matrices times the factor; a mass field the parameter missed
    # would leave part of M (or G) unscaled and fail this
    document = read_document(preset_path(preset))
    plain = RotorModel(parse_spec(document))
    lighter = scaled_rotor(document, mass=0.98)
    np.testing.assert_allclose(lighter.M, 0.98 * plain.M, rtol=1e-12, atol=1e-12 * np.abs(plain.M).max())
    np.testing.assert_allclose(lighter.G0, 0.98 * plain.G0, rtol=1e-12, atol=1e-12 * np.abs(plain.G0).max())
    np.testing.assert_array_equal(lighter.K, plain.K)
    np.testing.assert_array_equal(lighter.connection_damping, plain.connection_damping)


def test_density_scales_the_shaft_mass_but_not_a_disk_given_by_its_mass():
    # the reference: a beam element's consistent mass matrix carries its whole mass rho A L in the sum of its
    # translational entries, so the shaft's y-translations of M sum to the disks' masses plus rho A L summed;
    # scaling the density by 1.1 adds 0.1 x the latter, the disk (given by mass_kg) unchanged
    document = read_document(preset_path("ims_testbench"))
    plain = RotorModel(parse_spec(document))
    denser = scaled_rotor(document, density=1.1)
    shaft_kg = sum(e.length_m * np.pi / 4 * (e.outer_diameter_m ** 2 - e.inner_diameter_m ** 2)
                   * e.material.density_kg_m3 for e in plain.spec.elements)
    y = [plain.dof(node, "y") for node in range(plain.shaft_nodes)]
    assert np.sum(plain.M[np.ix_(y, y)]) == pytest.approx(shaft_kg + sum(d.mass_kg for d in plain.spec.disks),
                                                         rel=1e-12)
    assert np.sum(denser.M[np.ix_(y, y)]) - np.sum(plain.M[np.ix_(y, y)]) == pytest.approx(0.1 * shaft_kg, rel=1e-9)
