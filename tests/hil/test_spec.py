"""Rotor spec files: a bad spec fails with one line naming the field and the rule."""

import copy

import pytest

from hil.rotor import load_spec
from hil.spec import SpecError, parse_spec, read_spec
from tests.hil._specs import uniform_shaft

BASE = uniform_shaft(
    1.0, 0.03, elements=10,
    disks=[{"name": "d", "node": 5, "mass_kg": 2.0, "polar_inertia_kgm2": 0.01, "transverse_inertia_kgm2": 0.005}],
    sensors=[{"name": "s", "kind": "displacement", "node": 3, "direction": "y"}],
    unbalance_planes=[{"name": "ring", "position_m": 0.5}],
)


def broken(path, value):
    spec = copy.deepcopy(BASE)
    target = spec
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return spec


@pytest.mark.parametrize(
    "path, value, message",
    [
        (("shaft", 0, "length_m"), -0.1, r"shaft\[0\].length_m must be > 0, got -0.1"),
        (("shaft", 0, "outer_diameter_m"), "wide", r"shaft\[0\].outer_diameter_m must be a number"),
        (("shaft", 0, "inner_diameter_m"), 0.05, r"shaft\[0\].inner_diameter_m must be < outer_diameter_m"),
        (("shaft", 0, "material"), "alu", r"shaft\[0\].material 'alu' is not defined in \[materials\]"),
        (("shaft", 0, "elements"), 0, r"shaft\[0\].elements must be >= 1"),
        (("shaft", 0, "lenght_m"), 1.0, r"shaft\[0\]: unknown field 'lenght_m'"),
        (("disks", 0, "node"), 11, r"disks\[0\].node 11 is out of range 0..10"),
        (("disks", 0, "mass_kg"), float("nan"), r"disks\[0\].mass_kg must be finite"),
        (("bearings", 1, "kyy"), -5.0, r"bearings\[1\].kyy must be >= 0"),
        (("bearings", 1, "kzz"), KeyError, r"bearings\[1\].kzz is missing"),
        (("materials", "steel", "poisson"), 0.7, r"materials.steel.poisson must lie in \[0, 0.5\)"),
        (("materials",), {}, "materials is missing"),
        (("sensors", 0, "direction"), "x", r"sensors\[0\].direction must be one of y, z"),
        (("sensors", 0, "kind"), "strain", r"sensors\[0\]: a strain sensor needs an actuator \(\[\[active_bearings\]\], "
                                           r"or a \[\[connections\]\] of kind actuator\)"),
        (("unbalance_planes", 0, "position_m"), 0.52, r"position_m 0.52 is not on a shaft node \(nearest node 5"),
        (("colour",), "red", "unknown section 'colour'"),
        (("adc",), {"voltage_resolution_v": 0.0}, r"adc.voltage_resolution_v must be > 0, got 0"),
        (("adc",), {"speed_centre_rpm": float("inf")}, r"adc.speed_centre_rpm must be finite"),
        (("adc",), {"bits": 12}, r"adc: unknown field 'bits'"),
    ],
)
def test_bad_spec_names_field_and_rule(path, value, message):
    with pytest.raises(SpecError, match=message):
        parse_spec(broken(path, value))


def test_duplicate_names_are_refused():
    spec = copy.deepcopy(BASE)
    spec["sensors"].append(dict(spec["sensors"][0]))
    with pytest.raises(SpecError, match="sensors: duplicate name 's'"):
        parse_spec(spec)


def test_two_materials_need_an_explicit_material_per_section():
    spec = copy.deepcopy(BASE)
    spec["materials"]["alu"] = {"youngs_modulus_pa": 7e10, "density_kg_m3": 2700.0}
    with pytest.raises(SpecError, match=r"shaft\[0\].material is missing"):
        parse_spec(spec)


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[rotor\nname = 1")
    with pytest.raises(SpecError, match="bad.toml: not valid TOML"):
        read_spec(bad)
    with pytest.raises(SpecError, match="missing.toml: cannot read"):
        load_spec(tmp_path / "missing.toml")
    bad.write_text("[materials.steel]\nyoungs_modulus_pa = 2e11\ndensity_kg_m3 = 7850\n[[shaft]]\nlength_m = -1\nouter_diameter_m = 0.03\n")
    with pytest.raises(SpecError, match=r"bad.toml: shaft\[0\].length_m must be > 0"):
        read_spec(bad)


def test_subdivision_and_positions():
    spec = parse_spec(BASE)
    assert spec.node_count == 11
    assert spec.node_positions_m[-1] == pytest.approx(1.0)
    assert spec.unbalance_planes[0].node == 5


def test_the_adc_model_defaults_to_the_ims_daq_and_a_spec_may_state_its_own():
    from hil.spec import AdcModel

    spec = parse_spec(BASE)
    assert spec.adc == AdcModel() and spec.adc.voltage_resolution_v == 0.05
    own = parse_spec({**copy.deepcopy(BASE), "adc": {"current_resolution_a": 1e-5}})
    assert own.adc.current_resolution_a == 1e-5 and own.adc.voltage_resolution_v == 0.05
