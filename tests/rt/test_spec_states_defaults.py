"""No IMS number in the core: the test unbalance and the hysteresis fit frequency are the spec's.

A rig whose unbalance planes are called ``stage1``..``stage4`` takes an unbalance from the command line
by its plane's name, carries the ``[[test_unbalances]]`` its spec states (none where it states none), and
fits its stacks' ellipse tables at the frequency its ``[stack_electrics]`` states, or at the 1X of the
middle of its speed range.
"""

import json
import math
import tomllib

import numpy as np
import pytest

from hil.config import ConfigError, RigConfig, parse_config
from hil.recording_file import open_recording
from hil.presets import preset_path
from hil.spec import SpecError, parse_spec, read_spec
from rt.build import stated_hysteresis
from rt.cli import main
from tests.rigs import write_spec


def ims_spec():
    """The IMS preset as a spec dict (the TOML structure)."""
    return tomllib.loads(preset_path().read_text())


def staged_rig(test_unbalances=None):
    """The IMS rig with its rings renamed stage1..stage4 and, unless given, no [[test_unbalances]]."""
    spec = ims_spec()
    spec["rotor"] = {"name": "staged rig"}
    for index, plane in enumerate(spec["unbalance_planes"]):
        plane["name"] = f"stage{index + 1}"
    spec.pop("test_unbalances")
    if test_unbalances is not None:
        spec["test_unbalances"] = test_unbalances
    return spec


def run_summary(tmp_path, spec, *flags, name="run"):
    spec_path = write_spec(spec, tmp_path / f"{name}_spec.toml")
    config = tmp_path / f"{name}.toml"
    config.write_text(f'[model]\nspec = "{spec_path}"\n')
    summary = tmp_path / f"{name}.json"
    assert main(["--config", str(config), "--driver", "sim", "--pace", "fast", "--duration", "0.2", "--quiet",
                 "--seed", "4", "--summary-json", str(summary), *flags]) == 0
    return json.loads(summary.read_text())


def test_an_unbalance_on_any_plane_of_the_spec_by_its_name(tmp_path, capsys):
    summary = run_summary(tmp_path, staged_rig(), "--unbalance", "plane=stage3,gmm=80,deg=40")
    assert summary["sim_unbalances"]["test"] == [{"plane": "stage3", "gmm": 80.0, "deg": 40.0}]
    assert not summary["sim_unbalances"]["from_spec"]
    assert "sim test unbalances: stage3 80 g mm at 40 deg;" in capsys.readouterr().out


def test_a_spec_that_states_no_test_unbalance_carries_none(tmp_path, capsys):
    summary = run_summary(tmp_path, staged_rig())
    assert summary["sim_unbalances"]["test"] == [] and summary["sim_unbalances"]["from_spec"]
    assert "sim test unbalances: none;" in capsys.readouterr().out


def test_the_stated_test_unbalance_is_what_the_plant_carries(tmp_path, capsys):
    """The spec's default and the same unbalance given on the command line give the same run, bit for bit."""
    stated = run_summary(tmp_path, staged_rig([{"plane": "stage4", "gmm": 50.0, "deg": 90.0}]),
                         "--record", str(tmp_path / "stated.h5"), name="stated")
    said = capsys.readouterr().out
    given = run_summary(tmp_path, staged_rig(), "--unbalance", "plane=stage4,gmm=50,deg=90", name="given")
    none = run_summary(tmp_path, staged_rig(), name="none")
    assert stated["sim_unbalances"]["from_spec"] and not given["sim_unbalances"]["from_spec"]
    assert stated["sim_unbalances"]["test"] == given["sim_unbalances"]["test"]
    assert stated["actuators"] == given["actuators"] != none["actuators"]
    assert ("stage4 50 g mm at 90 deg (the spec's default [[test_unbalances]]: a reference run needs --unbalance "
            "plane=stage4,gmm=0)") in said
    # the recording states what the run carried, not "the spec's default": read later against an edited spec,
    # it still says what was simulated
    recorded = open_recording(tmp_path / "stated.h5").config["sim"]["unbalances"]
    assert recorded == [{"plane": "stage4", "gmm": 50.0, "deg": 90.0}]


@pytest.mark.parametrize("unbalances, message", [
    ([{"ring": "ring3", "gmm": 5}], None),
    ([{"ring": 3, "gmm": 5}], None),  # as rt-loop's --unbalance ring=3
    ([{"plane": "ring3", "gmm": 5, "deg": -30}], None),
    ([{"plane": "ring3", "ring": "ring3", "gmm": 5}], "[sim].unbalances[0] must be {plane = NAME, gmm = G, deg = P}"),
    ([{"plane": "ring3"}], "[sim].unbalances[0] must be {plane = NAME, gmm = G, deg = P}"),
    ([{"plane": 3, "gmm": 5}], "[sim].unbalances[0] must be {plane = NAME, gmm = G, deg = P}"),
    ([{"plane": "ring3", "gmm": -5}], "[sim].unbalances[0].gmm must be >= 0, got -5"),
    ([{"plane": "ring3", "gmm": "5"}], "[sim].unbalances[0].gmm must be a finite number, got '5'"),
    ([{"plane": "ring3", "gmm": 5, "deg": math.inf}], "[sim].unbalances[0].deg must be a finite number, got inf"),
    (5, "[sim].unbalances must be an array of {plane = NAME, gmm = G, deg = P}, got 5"),
])
def test_config_unbalances_are_keyed_by_plane(unbalances, message):
    """Earlier configs' ``ring`` key reads as ``plane``; everything else wrong is named."""
    if message is None:
        config = parse_config({"sim": {"unbalances": unbalances}})
        assert config.sim.unbalances[0]["plane"] == "ring3" and "ring" not in config.sim.unbalances[0]
        return
    with pytest.raises(ConfigError) as caught:
        parse_config({"sim": {"unbalances": unbalances}})
    assert message in str(caught.value)


def test_the_default_config_names_no_unbalance():
    """The IMS numbers live in the IMS preset, not in the config's defaults."""
    assert RigConfig().sim.unbalances is None


@pytest.mark.parametrize("stated, message", [
    ([{"plane": "ring9", "gmm": 1.0}], "test_unbalances[0].plane 'ring9' is not an unbalance plane of the spec "
                                       "(planes: ring1, ring2, ring3, ring4)"),
    ([{"plane": "ring2", "gmm": -1.0}], "test_unbalances[0].gmm must be >= 0, got -1"),
    ([{"plane": "ring2"}], "test_unbalances[0].gmm is missing"),
    ([{"plane": "ring2", "gmm": 1.0, "phase": 3}], "test_unbalances[0]: unknown field 'phase'"),
    ([{"plane": "ring2", "gmm": 1.0}, {"plane": "ring2", "gmm": 2.0}],
     "test_unbalances[1].plane 'ring2' has a test unbalance already: state one per plane"),
])
def test_bad_test_unbalances_are_named(stated, message):
    spec = ims_spec()
    spec["test_unbalances"] = stated
    with pytest.raises(SpecError) as caught:
        parse_spec(spec)
    assert str(caught.value) == message


def _linear_electrics(spec, **extra):
    """Stacks with no play operators: a capacitance and a leak, whose ellipse has a closed form."""
    spec["stack_electrics"] = {"capacitance_f": 1.62e-6, "play_radii_v": [], "play_weights_f": [],
                               "leak_conductance_s": 2.0e-5, "amplifier_bandwidth_hz": 5000.0, **extra}
    return spec


def loss_tangent(electrics, rate_hz=10_000.0):
    return np.tan(stated_hysteresis(electrics, "ellipse", rate_hz).loss_angle_rad)


@pytest.mark.parametrize("fit_hz", [40.0, 110.0, 400.0])
def test_the_ellipse_is_fitted_at_the_stated_frequency(fit_hz):
    """A capacitance C with a leak G in parallel: q = C u + G int u dt, whose loop's loss tangent at f is
    G / (2 pi f C) at every amplitude; the fit must find it at the frequency the spec states (1 %: the
    trapezoidal leak integral's phase error at 10 kHz is below 0.1 % there)."""
    spec = parse_spec(_linear_electrics(staged_rig(), fit_frequency_hz=fit_hz))
    electrics = spec.actuators[0].electrics
    assert electrics.fit_frequency_hz == fit_hz
    expected = 2.0e-5 / (2 * np.pi * fit_hz * 1.62e-6)
    np.testing.assert_allclose(loss_tangent(electrics), expected, rtol=0.01)


def test_an_actuator_may_state_its_own_fit_frequency():
    spec = _linear_electrics(staged_rig(), fit_frequency_hz=110.0)
    spec["active_bearings"][0]["actuators"][1]["electrics"] = {"fit_frequency_hz": 300.0}
    fits = [a.electrics.fit_frequency_hz for a in parse_spec(spec).actuators]
    assert fits == [110.0, 300.0, 110.0, 110.0]


@pytest.mark.parametrize("limits, expected_hz", [
    ({"speed_min_rpm": 1200.0, "speed_max_rpm": 4800.0}, 3000.0 / 60.0),  # the 1X at 3000 rpm
    # no stated range: the speed channel's coding, 0 .. 32767.25 rpm (16384 +- 32768 x 0.5, short of full scale)
    ({}, 0.5 * (0.0 + 16384.0 + 32766.5 * 0.5) / 60.0),
])
def test_an_unstated_fit_frequency_is_the_1x_in_the_middle_of_the_speed_range(limits, expected_hz):
    spec = _linear_electrics(staged_rig())
    spec["limits"] = limits
    assert [a.electrics.fit_frequency_hz for a in parse_spec(spec).actuators] == pytest.approx([expected_hz] * 4,
                                                                                                rel=1e-12)


@pytest.mark.parametrize("value, message", [
    (0.0, "fit_frequency_hz must be > 0, got 0.0"),
    ("110", "fit_frequency_hz must be a number, got '110'"),
    (math.nan, "fit_frequency_hz must be > 0, got nan"),
])
def test_a_bad_fit_frequency_is_named(value, message):
    with pytest.raises(SpecError) as caught:
        parse_spec(_linear_electrics(staged_rig(), fit_frequency_hz=value))
    assert message in str(caught.value) and "actuators[0].electrics" in str(caught.value)


def test_the_ims_preset_states_its_numbers():
    """The IMS preset states today's 100 g mm at ring2 and 110 Hz: no IMS number moved out of the results."""
    spec = read_spec(preset_path())
    assert [u.as_dict() for u in spec.test_unbalances] == [{"plane": "ring2", "gmm": 100.0, "deg": 0.0}]
    assert {a.electrics.fit_frequency_hz for a in spec.actuators} == {110.0}


@pytest.mark.parametrize("limits, expected_hz", [
    ({"speed_min_rpm": 0.0, "speed_max_rpm": 2000.0}, 1000.0 / 60.0),  # a slow rig: 16.7 Hz, 8 periods = 0.48 s
    ({"speed_min_rpm": -3000.0, "speed_max_rpm": 6000.0}, 3000.0 / 60.0),  # the coding stops at 0: 0..6000 rpm
])
def test_a_low_default_fit_frequency_is_fitted_over_enough_periods(limits, expected_hz):
    """Below 80 Hz the fit's window grows to 8 periods, so the loss tangent G / (2 pi f C) is still found."""
    spec = _linear_electrics(staged_rig())
    spec["limits"] = limits
    electrics = parse_spec(spec).actuators[0].electrics
    assert electrics.fit_frequency_hz == pytest.approx(expected_hz, rel=1e-12) and not electrics.fit_frequency_stated
    np.testing.assert_allclose(loss_tangent(electrics), 2.0e-5 / (2 * np.pi * expected_hz * 1.62e-6), rtol=0.01)


def test_a_fit_frequency_the_loop_rate_cannot_carry_is_refused_naming_the_field():
    electrics = parse_spec(_linear_electrics(staged_rig(), fit_frequency_hz=3000.0)).actuators[0].electrics
    with pytest.raises(ValueError) as caught:
        stated_hysteresis(electrics, "ellipse", 10_000.0)
    assert str(caught.value).startswith("[stack_electrics].fit_frequency_hz 3000 Hz is above 0.25 x the loop rate "
                                        "(2500 Hz)")
