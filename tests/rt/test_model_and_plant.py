"""The model the loop believes ([model].spec) apart from the plant the simulator runs ([sim].spec)."""

import tomllib

import numpy as np
import pytest

from diag.pipeline import diagnose_points
from dsp import selfsense
from hil.plant import ST_CAPACITANCE
from hil.presets import preset_path
from hil.rotor import RotorModel
from hil.spec import parse_spec
from diag.ident.secondary_path import model_secondary_path
from hil.rig import load_rotor
from rt.build import build, stated_hysteresis
from hil.config import ConfigError, RigConfig, steps_duration_s
from tests.rigs import two_actuator_rig, write_spec
from tests.rt.test_rigs import diagnosed, run

CAPACITANCE_SCALE = 1.10  # the plant's stacks have 10 % more capacitance than their nominal model
DISC_SPRING_SCALE = 1.25


@pytest.fixture(scope="module")
def perturbed(tmp_path_factory):
    """The IMS preset with stiffer disc springs and larger stack capacitances: a plant the model misjudges."""
    spec = tomllib.loads(preset_path().read_text())
    spec["rotor"]["name"] = "IMS bench, as built"
    spec["stack_electrics"]["capacitance_f"] *= CAPACITANCE_SCALE
    spec["active_bearings"][0]["disc_spring_stiffness_n_per_m"] *= DISC_SPRING_SCALE
    return write_spec(spec, tmp_path_factory.mktemp("plant") / "as_built.toml")


def test_the_loop_designs_from_the_model_and_the_sim_runs_the_plant(perturbed):
    config = RigConfig().replace("sim", spec=perturbed).replace("model", spec="ims_testbench")
    setup = build(config)
    nominal = load_rotor("ims_testbench")
    plant = setup.driver.plant_config.rotor
    assert setup.rotor.spec.name == "IMS rotor test bench" and plant.spec.name == "IMS bench, as built"
    nominal_table = stated_hysteresis(nominal.spec.actuators[0].electrics, "ellipse", config.loop.rate_hz)
    plant_table = stated_hysteresis(plant.spec.actuators[0].electrics, "ellipse", config.loop.rate_hz)
    assert np.array_equal(setup.ss.tables[0], nominal_table.kernel_table())
    assert not np.allclose(setup.ss.tables[0], plant_table.kernel_table(), rtol=0.05)
    grid = setup.fx.grid
    model_path = model_secondary_path(nominal, setup.chain, ("2H", "2V"), ("2H", "2V"), grid, 8000.0, 10_000.0)
    scale = np.max(np.abs(model_path.response))  # one BLAS thread in build, several here: rounding differs
    assert np.max(np.abs(setup.fx.path_re + 1j * setup.fx.path_im - model_path.response)) <= 1e-9 * scale
    # the plant's own electrics are what the sim's currents come from
    assert setup.driver.plant.kernel.stacks[0, ST_CAPACITANCE] == pytest.approx(
        nominal.spec.actuators[0].electrics.capacitance_f * CAPACITANCE_SCALE)


def test_a_model_that_misjudges_the_stacks_self_senses_worse(perturbed):
    """The electrical charge the chain subtracts is the nominal stack's: 10 % too little for the as-built one, so
    under a 200 Hz, 50 V sine on 2H at standstill the virtual displacement departs from the true one."""
    freq = 200.0

    def error(model):
        config = (RigConfig().replace("sim", spec=perturbed, speed_rpm=0.0).replace("model", spec=model)
                  .replace("loop", duration_s=1.2, pace="fast")
                  .replace("excitation", kind="sine", freqs_hz=(freq,), amplitudes_v=(50.0,), dwell_s=1.0,
                           start_s=0.1, actuators=("2H",)))
        setup, rows = run(config)
        ri = setup.layout.ring
        window = slice(4000, 10000)
        t = rows[window, ri.time]
        basis = np.exp(-2j * np.pi * freq * t)
        virtual = np.mean(rows[window, ri.virtual] * basis) / selfsense.chain_response(setup.chain, [freq])[0]
        true = np.mean(rows[window, ri.true] * basis)
        return abs(virtual / true - 1)

    same, apart = error(perturbed), error("ims_testbench")
    print(f"virtual vs true at {freq:g} Hz: {100 * same:.2f} % with the right model, {100 * apart:.2f} % with the nominal")
    assert apart > 5 * same and apart > 0.05, (same, apart)


def test_the_live_diagnosis_estimates_with_the_model(perturbed):
    """Recorded on the as-built plant, diagnosed with the nominal model: exactly what that model says."""
    base = (RigConfig().replace("sim", spec=perturbed, steps_rpm=(8000.0, 10000.0), dwell_s=1.5)
            .replace("model", spec="ims_testbench"))
    base = base.replace("loop", pace="fast", duration_s=steps_duration_s(base.sim))
    reference, _ = diagnosed(base.replace("sim", unbalances=()))
    points = reference.bins.points(base.diagnosis.min_windows)
    live, result = diagnosed(base.replace("sim", unbalances=({"ring": "ring3", "gmm": 80.0, "deg": -60.0},)), points)
    case = live.bins.points(base.diagnosis.min_windows)
    nominal = load_rotor("ims_testbench")
    as_built = RotorModel(parse_spec(tomllib.loads(open(perturbed).read())))
    with_model = diagnose_points(nominal, case, points)
    with_plant = diagnose_points(as_built, case, points)
    assert result["magnitude_gmm"] == with_model["magnitude_gmm"] and result["phase_deg"] == with_model["phase_deg"]
    # the live result carries the model's error: the as-built model would find the 80 g mm (measured 79.9),
    # the nominal one the bench misjudges finds 75.5 g mm
    assert with_plant["magnitude_gmm"] == pytest.approx(80.0, rel=0.01)
    assert abs(with_model["magnitude_gmm"] - 80.0) > 3.0
    assert result["location"] == "ring3"


def test_only_a_sim_spec_is_both_model_and_plant():
    config = RigConfig().replace("sim", spec="ims_testbench")
    assert config.model_spec == config.plant_spec == "ims_testbench"
    assert RigConfig().model_spec == RigConfig().plant_spec == "ims_testbench"


def test_a_plant_with_other_channels_than_the_model_is_refused(tmp_path):
    other = write_spec(two_actuator_rig(), tmp_path / "two.toml")
    with pytest.raises(ConfigError, match=r"\[sim\].spec .* has other actuators or sensors than the model .* "
                                          r"\(plant: left, up; model: 2H, 2V, 3H, 3V\)"):
        build(RigConfig().replace("sim", spec=other).replace("model", spec="ims_testbench"))


def test_a_model_without_actuators_is_refused(tmp_path):
    spec = tomllib.loads(preset_path().read_text())
    spec.pop("active_bearings")
    spec["sensors"] = [s for s in spec["sensors"] if s["kind"] == "eddy_current"]
    path = write_spec(spec, tmp_path / "passive.toml")
    with pytest.raises(ConfigError, match=r"the rig has no actuators"):
        build(RigConfig().replace("model", spec=path))


def test_an_operating_point_that_is_not_the_safety_layers_is_refused(tmp_path):
    spec = tomllib.loads(preset_path().read_text())
    spec["active_bearings"][0]["offset_v"] = 300.0
    path = write_spec(spec, tmp_path / "low.toml")
    with pytest.raises(ConfigError, match=r"\[safety\].offset_v is 500 V, active bearing 'double bearing' of the "
                                          r"model operates at offset_v 300 V: set them equal"):
        build(RigConfig().replace("model", spec=path))
    with pytest.raises(ConfigError, match=r"actuator '2H' operates at offset_v 300 V, the model at 500 V"):
        build(RigConfig().replace("sim", spec=path).replace("model", spec="ims_testbench"))
    build(RigConfig().replace("model", spec=path).replace("safety", offset_v=300.0))  # equal: fine


def test_the_plants_modes_and_reduction_are_run_settings():
    """[sim] max_mode_hz (0: min(2500 Hz, 0.4 x rate)) and truncated_modes (auto | static | coupled) reach the
    plant; a wrong value is refused naming the field and the rule."""
    from hil.plant import Plant
    from hil.rig import plant_config
    from hil.rotor import load_spec

    rotor = load_spec(preset_path("hp_rotor_suspension"))
    default = plant_config(RigConfig(), rotor)
    assert (default.max_mode_hz, default.truncated_modes) == (2500.0, "auto")
    stated = plant_config(RigConfig().replace("sim", max_mode_hz=3000.0, truncated_modes="static"), rotor)
    assert (stated.max_mode_hz, stated.truncated_modes) == (3000.0, "static")
    plant = Plant(stated)
    assert not plant.reduced.coupled and plant.mode_frequencies_hz.max() > 2500.0
    with pytest.raises(ConfigError, match=r"\[sim\].max_mode_hz must be >= 0 Hz \(0: from the loop rate\), got -1"):
        RigConfig().replace("sim", max_mode_hz=-1.0)
    with pytest.raises(ConfigError, match=r"\[sim\].truncated_modes must be auto, static or coupled, got 'dynamic'"):
        RigConfig().replace("sim", truncated_modes="dynamic")
    with pytest.raises(ConfigError, match=r"\[sim\].max_mode_hz must be <= 0.4 x \[loop\].rate_hz = 4000 Hz"):
        plant_config(RigConfig().replace("sim", max_mode_hz=5000.0), rotor)
