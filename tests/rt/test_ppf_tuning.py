"""PPF tuned from the rig, not the IMS's 130 Hz: the spec's [ppf], the config's overrides, the loop's
compression input, and the design of rt.ppf_design against independent checks and the sim.

The loop's PPF input is compared with scipy.signal.sosfilt over the ring's own virtual displacement and
band-passed voltage; the design's winding count with the eigenvalues of the sampled closed loop; the
design's predicted reduction of the HP rotor's first critical with a run-up in the 10 kHz sim.
"""

import copy
import tomllib

import numpy as np
import pytest
import scipy.signal

from dsp import ppf, safety
from hil.config import ConfigError, RigConfig
from hil.presets import preset_path
from hil.rig import model_rotor, ppf_source, ppf_tuning, sim_test_unbalances
from hil.spec import PpfTuning, SpecError, parse_spec, read_spec
from rt import loop
from rt.build import build, ppf_sensors_read, self_sensing_bank
from rt.links import can_setup
from rt.ppf_design import ROBUST_CASES, PpfDesignError, _Loop, design_ppf
from rt.ppf_runup import measure
from tests.rigs import write_spec


def ims_document():
    return tomllib.loads(preset_path().read_text())


@pytest.mark.parametrize("change, message", [
    ({"freq_hz": 0.0}, r"ppf.freq_hz must be > 0, got 0"),
    ({"damping": 12.0}, r"ppf.damping must be < 10, got 12"),
    ({"gain_v_rad2_per_s2_m": 0.0}, r"ppf.gain_v_rad2_per_s2_m must not be 0 \(leave PPF off instead\)"),
    ({"gain_v_rad2_per_s2_m": float("nan")}, r"ppf.gain_v_rad2_per_s2_m must be finite"),
    ({"input": "force"},
     r"ppf.input must be one of elongation, compression, gauge_elongation, gauge_compression, sensor, got 'force'"),
    ({"gain": 1.0}, r"ppf: unknown field 'gain'"),
    ({"input": "sensor"}, r"ppf.input = \"sensor\" reads the sensors ppf.sensors names \(actuator = \"sensor "
                          r"name\", ...\): it is missing"),
    ({"input": "sensor", "sensors": {"2H": ["eddy_a_y"]}}, r"ppf.sensors.2H must be a sensor's name, got \["),
    ({"input": "sensor", "sensors": {}}, r"ppf.sensors must be a table of actuator = \"sensor name\", got \{\}"),
    ({"input": "sensor", "sensors": {"4H": "eddy_a_y"}}, r"ppf.sensors.4H: no such actuator \(actuators: 2H, 2V, "),
    ({"input": "sensor", "sensors": {"2H": "eddy_x"}}, r"ppf.sensors.2H: no sensor 'eddy_x' in \[\[sensors\]\] "
                                                        r"\(eddy_a_y, "),
])
def test_a_bad_ppf_table_names_its_field_and_rule(change, message):
    document = ims_document()
    document["ppf"] = {**document["ppf"], **change}
    with pytest.raises(SpecError, match=message):
        parse_spec(document)


def test_a_missing_ppf_field_is_named():
    document = ims_document()
    del document["ppf"]["damping"]
    with pytest.raises(SpecError, match=r"ppf.damping is missing"):
        parse_spec(document)


def test_the_presets_state_their_tuning_and_the_ims_keeps_the_thesis_one():
    assert read_spec(preset_path("ims_testbench")).ppf == PpfTuning(130.0, 0.3, -2.0e12, "elongation")
    for name, fed in (("hp_rotor", "compression"), ("hp_rotor_parallel", "gauge_compression"),
                      ("hp_rotor_suspension", "sensor")):
        assert read_spec(preset_path(name)).ppf.input == fed, name
    stated = read_spec(preset_path("hp_rotor_suspension")).ppf
    assert stated.sensors == (("S45", "front_housing_45"), ("S135", "front_housing_135"),
                              ("L60", "rear_housing_60"), ("L120", "rear_housing_120"))
    document = ims_document()  # a mapping beside another input stands for an override; the input's own order
    document["ppf"] = {**document["ppf"], "sensors": {"2H": "eddy_a_y"}}
    assert parse_spec(document).ppf.sensors == (("2H", "eddy_a_y"),)
    document["ppf"] = {**document["ppf"], "input": "sensor", "sensors": {"3V": "eddy_b_z", "2H": "eddy_a_y"}}
    assert parse_spec(document).ppf.sensors == (("2H", "eddy_a_y"), ("3V", "eddy_b_z"))  # in actuator order
    assert read_spec(preset_path("long_shaft")).ppf is None


def test_config_fields_override_the_spec_one_by_one():
    spec = read_spec(preset_path("ims_testbench"))
    config = RigConfig().replace("controller", mode="ppf", ppf_gain=-1.0e12, ppf_input="compression")
    assert ppf_tuning(config, spec) == PpfTuning(130.0, 0.3, -1.0e12, "compression")
    assert ppf_tuning(RigConfig(), spec) == spec.ppf


def test_a_spec_without_a_tuning_runs_without_ppf_and_refuses_it(tmp_path):
    """No [ppf]: a zero filter (nothing to switch on), PPF refused naming the missing fields and both ways."""
    document = ims_document()
    del document["ppf"]
    path = write_spec(document, tmp_path / "untuned.toml")
    config = RigConfig().replace("model", spec=path).replace("loop", duration_s=0.05, pace="fast")
    setup = build(config)
    assert np.all(setup.pp.bank == [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    with pytest.raises(ConfigError, match=r"\[controller\].mode 'ppf' needs a PPF tuning: the model spec "
                                          r"'IMS.*' states no \[ppf\] and \[controller\] leaves ppf_freq_hz, "
                                          r"ppf_damping, ppf_gain at 0; derive one from the model with python "
                                          r"tools/ppf_design.py SPEC"):
        build(config.replace("controller", mode="ppf"))
    stated = config.replace("controller", mode="ppf", ppf_freq_hz=130.0, ppf_damping=0.3, ppf_gain=-2.0e12)
    assert ppf_tuning(stated, read_spec(path)) == PpfTuning(130.0, 0.3, -2.0e12, "elongation")
    with pytest.raises(ConfigError, match=r"and \[controller\] leaves ppf_damping at 0;"):
        ppf_tuning(stated.replace("controller", ppf_damping=0.0), read_spec(path))
    assert ppf_source(stated, read_spec(path)) == "[controller]"
    assert ppf_source(stated, read_spec(preset_path())) == "[controller] over the model spec's [ppf]"
    assert ppf_source(RigConfig(), read_spec(preset_path())) == "the model spec's [ppf]"


def test_a_run_without_ppf_builds_the_stated_filter_for_the_slots_and_never_refuses_on_it(tmp_path):
    """The slots can switch PPF on during a run (tests/rt/test_loop.py), so a run of another mode builds the
    stated filter; one that cannot be built at the run's rate (a spec's 6 kHz above 10 kHz's Nyquist) is a
    zero filter there, and refused only where PPF is the run's mode."""
    base = RigConfig().replace("loop", duration_s=0.05, pace="fast")
    assert np.array_equal(build(base).pp.bank, ppf.design_ppf(130.0, 0.3, -2.0e12, 10_000))
    document = ims_document()
    document["ppf"]["freq_hz"] = 6000.0
    fast = base.replace("model", spec=write_spec(document, tmp_path / "fast_ppf.toml"))
    with pytest.raises(ConfigError, match=r"PPF \(the model spec's \[ppf\]\): freq_hz"):
        build(fast.replace("controller", mode="ppf"))
    assert np.all(build(fast).pp.bank == [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]])


@pytest.mark.parametrize("field, value, message", [
    ("ppf_freq_hz", -1.0, r"\[controller\].ppf_freq_hz must be >= 0"),
    ("ppf_gain", float("inf"), r"\[controller\].ppf_gain must be a finite number"),
    ("ppf_input", "strain",
     r"\[controller\].ppf_input must be elongation, compression, gauge_elongation, gauge_compression or sensor "),
    ("ppf_damping", 10.0, r"\[controller\].ppf_damping must be < 10, got 10"),
])
def test_bad_controller_ppf_fields_are_refused(field, value, message):
    with pytest.raises(ConfigError, match=message):
        RigConfig().replace("controller", **{field: value}).check()


def test_the_compression_input_is_the_virtual_displacement_less_the_free_stroke_from_the_settle_tick():
    """The HP rotor's stated PPF (compression) at 2000 rpm: every command is the offset plus the stated filter
    (scipy.signal.sosfilt of the same sos) run over virtual - n d33 x the band-passed voltage, both as the
    ring recorded them, that input 0 before the settle tick (the FIRs still filling)."""
    config = (RigConfig().replace("model", spec="hp_rotor").replace("controller", mode="ppf")
              .replace("loop", duration_s=0.4, pace="fast").replace("sim", speed_rpm=2000.0))
    setup = build(config)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    assert lost == 0
    ri = setup.layout.ring
    running = rows[:, ri.safety_mode] == safety.MODE_RUN  # the stop ramp's rows carry its own commands
    tuning = read_spec(preset_path("hp_rotor")).ppf
    sos = ppf.design_ppf(tuning.freq_hz, tuning.damping, tuning.gain_v_rad2_per_s2_m, 10_000)
    settle = int(setup.timing[loop.T_SETTLE])
    assert 0 < settle < rows.shape[0] // 2
    for a, name in enumerate(setup.layout.actuators):
        fed = rows[:, ri.virtual + a] - 1.5e-7 * rows[:, ri.filtered + a]
        fed[:settle] = 0.0
        expected = 500.0 + scipy.signal.sosfilt(sos, fed)
        got = rows[:, ri.command + a]
        assert np.all(got[:settle] == 500.0), name
        scale = np.abs(expected[running] - 500.0).max()
        assert scale > 1.0, name  # a command that moves
        assert np.abs(got[running] - expected[running]).max() <= 1e-9 * scale, name


def run_stated_ppf(spec, speed_rpm):
    """(setup, ring rows) of 0.4 s of ``spec``'s stated PPF at ``speed_rpm`` in the sim, nothing lost."""
    config = (RigConfig().replace("model", spec=spec).replace("controller", mode="ppf")
              .replace("loop", duration_s=0.4, pace="fast").replace("sim", speed_rpm=speed_rpm))
    setup = build(config)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    assert lost == 0
    return setup, rows


def assert_commands_are_the_filter_over_the_high_passed(setup, rows, fed, least_v):
    """Every running row's command of each actuator is 500 V + scipy's sosfilt of the spec's stated [ppf] over
    scipy's bilinear 1 Hz high-pass (lfilter, from the first reading: its level enters as no step) of
    ``fed[k]`` (the signal the ring recorded), to 1e-9 of a swing of at least ``least_v``."""
    ri = setup.layout.ring
    running = rows[:, ri.safety_mode] == safety.MODE_RUN
    tuning = setup.rotor.spec.ppf
    sos = ppf.design_ppf(tuning.freq_hz, tuning.damping, tuning.gain_v_rad2_per_s2_m, 10_000)
    b, a = scipy.signal.bilinear([1.0, 0.0], [1.0, 2 * np.pi * 1.0], fs=10_000.0)
    for k, name in enumerate(setup.layout.actuators):
        expected = 500.0 + scipy.signal.sosfilt(sos, scipy.signal.lfilter(b, a, fed[k] - fed[k][0]))
        got = rows[:, ri.command + k]
        scale = np.abs(expected[running] - 500.0).max()
        assert scale > least_v, name  # a command that moves
        assert np.abs(got[running] - expected[running]).max() <= 1e-9 * scale, name


def test_the_gauge_input_is_the_gauge_less_the_free_stroke_of_the_measured_voltage_high_passed():
    """hp_rotor_parallel's stated PPF (gauge_compression) at 3000 rpm: every command is the offset plus the
    stated filter over the high-pass of the strain gauge less n d33 x the raw voltage's deviation from 500 V,
    all as the ring recorded them, from the first tick on (no settling: no FIR)."""
    setup, rows = run_stated_ppf("hp_rotor_parallel", 3000.0)
    columns, ri = setup.layout.ring_columns, setup.layout.ring
    fed = [rows[:, columns.index(f"strain_{name}")] - 1.5e-7 * (rows[:, ri.voltage + k] - 500.0)
           for k, name in enumerate(setup.layout.actuators)]
    assert_commands_are_the_filter_over_the_high_passed(setup, rows, fed, 1.0)


def test_a_sensor_input_feeds_each_stack_the_sensor_its_spec_names_high_passed():
    """hp_rotor_suspension's stated PPF (input sensor) at 2000 rpm: every stack's command is the offset plus the
    stated filter over the high-pass of the housing probe [ppf].sensors names for it, as the ring recorded it
    (no free stroke taken off)."""
    setup, rows = run_stated_ppf("hp_rotor_suspension", 2000.0)
    probes = ("front_housing_45", "front_housing_135", "rear_housing_60", "rear_housing_120")
    assert setup.sensors_read == probes
    fed = [rows[:, setup.layout.ring_columns.index(probe)] for probe in probes]
    assert_commands_are_the_filter_over_the_high_passed(setup, rows, fed, 0.5)


def test_a_sensor_ppf_reads_is_required_and_a_config_asking_for_one_the_spec_does_not_name_is_refused():
    config = (RigConfig().replace("model", spec="hp_rotor_suspension").replace("controller", mode="ppf")
              .replace("loop", duration_s=0.3, pace="fast").replace("sim", speed_rpm=2000.0))
    setup = build(config, inject_nan=(1000, "rear_housing_60"))
    loop.run_loop(*setup.kernel_args())
    rows, _ = setup.ring.reader().read()
    ri = setup.layout.ring
    assert np.all(rows[:1000, ri.safety_mode] == safety.MODE_RUN) and np.all(rows[1000:, ri.safety_mode] != safety.MODE_RUN)
    assert np.all(np.isfinite(setup.pp.state)) and np.all(np.isfinite(setup.pp.sensor_state[:, 0]))
    # the IMS spec names no sensors: PPF fed by one is refused where it runs, left out where it does not
    asked = RigConfig().replace("controller", mode="ppf", ppf_input="sensor")
    with pytest.raises(ConfigError, match=r"\[controller\].ppf_input \"sensor\" feeds each actuator the sensor the "
                                          r"model spec's \[ppf\].sensors names, and .* names none"):
        ppf_tuning(asked, read_spec(preset_path("ims_testbench")))
    assert ppf_tuning(asked.replace("controller", mode="fxlms"), read_spec(preset_path("ims_testbench"))) is None


def test_a_probe_along_a_line_reads_the_cosine_and_sine_of_its_angle():
    """A [[sensors]] item with direction = "line", angle_deg = a reads cos(a) y + sin(a) z of its node (the
    model's row by its DOF indices); angle_deg with direction y is refused."""
    rotor = model_rotor(RigConfig().replace("model", spec="hp_rotor_suspension"))
    row = rotor.output_row("rear_housing_120")
    y, z = rotor.dof(0, "y", "rear_housing"), rotor.dof(0, "z", "rear_housing")
    expected = np.zeros(rotor.n_dof)
    expected[y], expected[z] = np.cos(np.radians(120.0)), np.sin(np.radians(120.0))
    assert np.array_equal(row, expected)
    document = ims_document()
    document["sensors"][0] = {**document["sensors"][0], "angle_deg": 30.0}
    with pytest.raises(SpecError, match=r"sensors\[0\].angle_deg is for direction = \"line\" \(this sensor reads "
                                        r"along y\)"):
        parse_spec(document)
    document["sensors"][0] = {**document["sensors"][0], "direction": "line"}
    del document["sensors"][0]["angle_deg"]
    with pytest.raises(SpecError, match=r"sensors\[0\].angle_deg is missing"):
        parse_spec(document)


def test_the_sensor_design_for_hp_rotor_suspension_is_the_presets_stated_tuning():
    """python tools/ppf_design.py hp_rotor_suspension --sensing sensor (the spec's mapping) derives what the
    preset's [ppf] states (to its 4 digits): more than half the shaft's peak off within the budget."""
    config = RigConfig().replace("model", spec="hp_rotor_suspension")
    rotor = model_rotor(config)
    chains, _ = self_sensing_bank(config, rotor)
    stated = rotor.spec.ppf
    design = design_ppf(rotor, chains[0], 10_000.0, rotor.actuator_names,
                        sim_test_unbalances(config.sim, rotor.spec)[0], sensing="sensor", sensors=dict(stated.sensors))
    assert (design.input, design.damping, design.sensors) == (stated.input, stated.damping, stated.sensors)
    assert design.freq_hz == pytest.approx(stated.freq_hz, rel=5e-4)
    assert design.gain == pytest.approx(stated.gain_v_rad2_per_s2_m, rel=5e-4)
    assert design.reductions[1] >= 0.55 and design.max_command_v <= design.budget_v
    assert "sensors = {S45 = \"front_housing_45\", S135" in design.toml()
    test = sim_test_unbalances(config.sim, rotor.spec)[0]
    with pytest.raises(PpfDesignError, match=r"sensing sensor: no sensor named for L60, L120"):
        design_ppf(rotor, chains[0], 10_000.0, rotor.actuator_names, test, sensing="sensor",
                   sensors={"S45": "front_housing_45", "S135": "front_housing_135"})
    with pytest.raises(PpfDesignError, match=r"sensing sensor: S45's nowhere: no such sensor in the spec"):
        design_ppf(rotor, chains[0], 10_000.0, ("S45",), test, sensing="sensor", sensors={"S45": "nowhere"})
    with pytest.raises(PpfDesignError, match=r"sensing sensor: X9: no such actuator \(actuators: S45, S135, L60, "):
        design_ppf(rotor, chains[0], 10_000.0, ("S45",), test, sensing="sensor",
                   sensors={"X9": "front_housing_45", "S45": "front_housing_45"})


def test_a_bad_gauge_sample_latches_a_fault_and_never_reaches_ppf_and_a_clear_restarts_it():
    """hp_rotor_parallel's gauge-fed PPF at 3000 rpm: a NaN strain_P_y sample at tick 3000 latches a fault naming
    the gauge (a required channel once PPF reads it); cleared at 5000, the gauge input starts afresh: from
    there every command is the offset plus the filter over scipy's high-pass of the gauge input started at
    the clear tick, as at the run's start."""
    config = (RigConfig().replace("model", spec="hp_rotor_parallel").replace("controller", mode="ppf")
              .replace("loop", duration_s=0.8, pace="fast").replace("sim", speed_rpm=3000.0))
    setup = build(config, inject_nan=(3000, "strain_P_y"), clear_tick=5000)
    assert setup.sensors_read == ("strain_P_y", "strain_P_z")
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    assert lost == 0
    ri = setup.layout.ring
    assert np.all(rows[3000:5000, ri.safety_mode] != safety.MODE_RUN)
    assert np.all(rows[5000:7500, ri.safety_mode] == safety.MODE_RUN)
    assert np.all(np.isfinite(setup.pp.state)) and np.all(np.isfinite(rows[:, ri.command:ri.command + 2]))
    tuning = read_spec(preset_path("hp_rotor_parallel")).ppf
    sos = ppf.design_ppf(tuning.freq_hz, tuning.damping, tuning.gain_v_rad2_per_s2_m, 10_000)
    b, a = scipy.signal.bilinear([1.0, 0.0], [1.0, 2 * np.pi * 1.0], fs=10_000.0)
    for k, name in enumerate(setup.layout.actuators):
        fed = (rows[5000:7500, setup.layout.ring_columns.index(f"strain_{name}")]
               - 1.5e-7 * (rows[5000:7500, ri.voltage + k] - 500.0))
        expected = scipy.signal.sosfilt(sos, scipy.signal.lfilter(b, a, fed - fed[0]))
        got = rows[5000:7500, ri.command + k] - 500.0
        assert np.abs(expected).max() > 1.0, name
        assert np.abs(got - expected).max() <= 1e-9 * np.abs(expected).max(), name


def test_the_gauge_design_for_hp_rotor_parallel_is_the_presets_stated_tuning():
    """python tools/ppf_design.py hp_rotor_parallel --sensing gauge derives what hp_rotor_parallel.toml's
    [ppf] states (to its 4 digits), 27 % at the shaft within the budget."""
    config = RigConfig().replace("model", spec="hp_rotor_parallel")
    rotor = model_rotor(config)
    chains, _ = self_sensing_bank(config, rotor)
    design = design_ppf(rotor, chains[0], 10_000.0, rotor.actuator_names,
                        sim_test_unbalances(config.sim, rotor.spec)[0], sensing="gauge")
    stated = rotor.spec.ppf
    assert (design.input, design.damping, design.sensing) == (stated.input, stated.damping, "gauge")
    assert design.freq_hz == pytest.approx(stated.freq_hz, rel=5e-4)
    assert design.gain == pytest.approx(stated.gain_v_rad2_per_s2_m, rel=5e-4)
    assert design.reductions[1] >= 0.265 and design.max_command_v <= design.budget_v


def test_a_link_that_does_not_carry_the_ppf_gauges_is_refused_before_the_run():
    cfg = can_setup(model={"spec": "hp_rotor_parallel"}, controller={"mode": "ppf"}, driver={"watchdog_ms": 0.0})
    # the default DBC carries one reference, the first stack's gauge
    with pytest.raises(ConfigError, match=r"PPF's sensors: strain_P_z: the can driver's blocks do "
                                          r"not carry it \(PPF \(the model spec's \[ppf\]\) is fed "
                                          r"gauge_compression, from the stacks' strain gauges: a DAQ block carries "
                                          r"them by their wire names: rt-layout --references strain_P_y,strain_P_z "
                                          r"--dbc FILE writes such a DBC for \[driver\].dbc; or feed it through "
                                          r"the self-sensing chain with a tuning derived for it: python "
                                          r"tools/ppf_design.py SPEC prints one"):
        build(cfg)
    probes = can_setup(model={"spec": "hp_rotor_suspension"}, controller={"mode": "ppf"},
                       driver={"watchdog_ms": 0.0}, sim={"max_mode_hz": 3000.0})
    with pytest.raises(ConfigError, match=r"PPF's sensors: front_housing_45, front_housing_135, rear_housing_60, "
                                          r"rear_housing_120: the can driver's blocks do not carry them \(PPF \(the "
                                          r"model spec's \[ppf\]\) is fed sensor, from \[ppf\].sensors"):
        build(probes)
    suspension = model_rotor(probes)
    assert ppf_sensors_read(probes.replace("controller", ppf_input="compression"), suspension) == ()
    rotor = model_rotor(cfg)  # through the chain, or without PPF, the tick reads no gauge
    assert ppf_sensors_read(cfg.replace("controller", ppf_input="compression"), rotor) == ()
    assert ppf_sensors_read(cfg.replace("controller", mode="fxlms"), rotor) == ()
    assert ppf_sensors_read(cfg.replace("controller", ppf_actuators=("P_z",)), rotor) == ("strain_P_z",)


def test_a_gauge_input_needs_a_strain_gauge_on_every_ppf_actuator(tmp_path):
    document = tomllib.loads(preset_path("hp_rotor_parallel").read_text())
    document["include"] = [str(preset_path("hp_rotor_base"))]
    document["sensors"] = [x for x in document["sensors"] if x.get("actuator") != "P_z"]
    config = (RigConfig().replace("model", spec=write_spec(document, tmp_path / "no_gauge_on_pz.toml"))
              .replace("controller", mode="ppf"))
    with pytest.raises(ConfigError, match=r"PPF \(the model spec's \[ppf\]\) is fed gauge_compression, a sensor "
                                          r"per actuator: P_z has none in .*declare \[\[sensors\]\] kind "
                                          r"= \"strain\", actuator = NAME"):
        build(config)
    # a run without PPF builds (its slots refuse PPF there), and so does PPF on the other stack alone, and the
    # one without a gauge cannot be switched on
    assert list(build(config.replace("controller", mode="fxlms")).pp.sensor)[1] == loop.FED_NOTHING
    setup = build(config.replace("controller", ppf_actuators=("P_y",)))
    with pytest.raises(ValueError, match=r"ppf_on: P_z: PPF is fed a sensor per actuator and it has none"):
        setup.set_slots(ppf_on=(True, True))
    assert setup.slots[loop.S_SEQ] % 2 == 0 and list(setup.slots[loop.S_PPF:]) == [1.0, 0.0]
    with pytest.raises(PpfDesignError, match=r"sensing gauge: P_z has no strain gauge in the spec"):
        design_ppf(setup.rotor, setup.chain, 10_000.0, ("P_y", "P_z"), [{"plane": "stage6", "gmm": 1000.0,
                                                                           "deg": 0.0}], sensing="gauge")


@pytest.fixture(scope="module")
def hp_loop():
    rotor = model_rotor(RigConfig().replace("model", spec="hp_rotor"))
    chains, _ = self_sensing_bank(RigConfig().replace("model", spec="hp_rotor"), rotor)
    return _Loop(rotor, chains[0], 10_000.0, rotor.actuator_names)


def test_the_winding_count_agrees_with_the_sampled_closed_loops_eigenvalues(hp_loop):
    """Without the leak term (which the sampled loop does not carry), the winding count over the full
    model's modal FRF and the eigenvalues of the sampled closed loop (plant by zero-order hold, amplifiers,
    the FIR's delay line, the biquad) agree on stability on both sides of the boundary, for either input."""
    loop_ = copy.copy(hp_loop)
    loop_.leak_m_per_v_s = np.zeros_like(hp_loop.leak_m_per_v_s)
    grid, frf = loop_.open_loop_grid(2245.0, 2500.0)
    verdicts = []
    for compression, gains in ((True, (4e12, 3e13, 7e13, 1.5e14)), (False, (-1e11, -1e12, -1e13, -1e14))):
        for gain in gains:
            bank = ppf.design_ppf(23.57, 0.7, gain, 10_000)
            turns, _ = loop_.winding(grid, frf, bank, compression)
            stable = loop_.discrete_stable(bank, compression, 2245.0)
            assert (abs(turns) < 0.5) == stable, (compression, gain, turns)
            verdicts.append(stable)
    assert set(verdicts) == {True, False}  # the gains span the boundary: both verdicts occur


def test_a_gauge_fed_loops_winding_count_agrees_with_its_sampled_closed_loop(hp_loop):
    """A gauge-fed loop (no chain, the 1 Hz high-pass; its grid from 1e-4 Hz so that det(I - L) starts at 1):
    the winding count and the sampled closed loop's eigenvalues agree on both sides of the boundary."""
    gauged = copy.copy(hp_loop)
    gauged.sensing = "gauge"
    grid, frf = gauged.open_loop_grid(2245.0, 2500.0)
    verdicts = []
    for compression, gain in ((False, -1e11), (False, -1e12), (False, 1e12), (False, -1e13), (True, 4e12)):
        bank = ppf.design_ppf(23.57, 0.7, gain, 10_000)
        turns, _ = gauged.winding(grid, frf, bank, compression)
        stable = gauged.discrete_stable(bank, compression, 2245.0)
        assert np.isfinite(turns) and (abs(turns) < 0.5) == stable, (compression, gain, turns)
        verdicts.append(stable)
    assert set(verdicts) == {True, False}


def test_a_gauges_high_pass_is_scipys_bilinear_one_in_response_and_in_state_space(hp_loop):
    """A gauge's prefilter (rt.ppf_design, sensing "gauge"): s / (s + 2 pi 1 Hz) by the bilinear transform,
    the same as scipy.signal.bilinear's; its frequency response (the winding count's) and its one-state form
    (the sampled closed loop's) both equal scipy's filter of it."""
    gauged = copy.copy(hp_loop)
    gauged.sensing = "gauge"
    b, a = gauged.prefilter_ba()
    ref_b, ref_a = scipy.signal.bilinear([1.0, 0.0], [1.0, 2 * np.pi * 1.0], fs=10_000.0)
    assert np.allclose(b, ref_b, rtol=1e-13, atol=0) and np.allclose(a, ref_a, rtol=1e-13, atol=0)
    freqs = np.array([0.5, 1.0, 37.4, 400.0])
    unit = ppf.design_ppf(50.0, 0.3, 1.0, 10_000)
    got = gauged.controller(unit, freqs) / ppf.response(unit, freqs, 10_000.0)
    _, want = scipy.signal.freqz(ref_b, ref_a, worN=freqs, fs=10_000.0)
    assert np.allclose(got, want, rtol=1e-12, atol=0)
    assert abs(got[1]) == pytest.approx(2 ** -0.5, rel=1e-6)  # its corner: -3 dB at 1 Hz (no warp to speak of)
    A, B, C, D = gauged._prefilter_state_space()
    x = np.random.default_rng(3).normal(size=200)
    w, y = np.zeros(1), np.empty(200)
    for k, value in enumerate(x):
        y[k] = D * value + C @ w
        w = A @ w + B * value
    assert np.allclose(y, scipy.signal.lfilter(ref_b, ref_a, x), rtol=0, atol=1e-13)
    A, B, C, D = hp_loop._prefilter_state_space()  # the chain's: the FIR's delay line
    w, y = np.zeros(A.shape[0]), np.empty(200)
    for k, value in enumerate(x):
        y[k] = D * value + C @ w
        w = A @ w + B * value
    assert np.allclose(y, scipy.signal.lfilter(hp_loop.chain.voltage_taps, [1.0], x), rtol=0, atol=1e-14)


def test_a_design_names_a_sensing_it_does_not_know():
    with pytest.raises(PpfDesignError, match=r"sensing must be chain, gauge or sensor, got 'ideal'"):
        _Loop(None, None, 10_000.0, (), "ideal")
    with pytest.raises(PpfDesignError, match=r"sensing sensor needs sensors"):
        _Loop(None, None, 10_000.0, (), "sensor")


def test_the_design_for_hp_rotor_is_the_presets_stated_tuning():
    """python tools/ppf_design.py hp_rotor derives what hp_rotor.toml's [ppf] states (to its 4 digits)."""
    config = RigConfig().replace("model", spec="hp_rotor")
    rotor = model_rotor(config)
    chains, _ = self_sensing_bank(config, rotor)
    design = design_ppf(rotor, chains[0], 10_000.0, rotor.actuator_names,
                        sim_test_unbalances(config.sim, rotor.spec)[0])
    stated = rotor.spec.ppf
    assert (design.input, design.damping) == (stated.input, stated.damping)
    assert design.freq_hz == pytest.approx(stated.freq_hz, rel=5e-4)
    assert design.gain == pytest.approx(stated.gain_v_rad2_per_s2_m, rel=5e-4)
    assert design.reductions[1] >= 0.22 and design.reductions[0] >= 0.24 and design.max_command_v <= design.budget_v
    assert ROBUST_CASES[0] == (1.0, 1.0) and len(ROBUST_CASES) == 6 and design.speeds_checked_rpm[0] == 0.0


def test_ppf_takes_the_hp_rotors_first_critical_down_in_the_sim():
    """A run-up 1200 -> 3400 rpm in 18 s through the first critical (2245 rpm): the shaft's peak (any node)
    and the stacks' compression 24 % lower with the stated PPF (the issue asks 20 %; the design predicts
    22 % and 24 %); the replay that reads the shaft gives the run's stack elongations to rounding."""
    base = (RigConfig().replace("model", spec="hp_rotor")
            .replace("loop", duration_s=18.0, pace="fast", ring_seconds=19.0)
            .replace("sim", ramp_rpm=(1200.0, 3400.0, 18.0), seed=1))
    passive = measure(base, 18.0)
    active = measure(base.replace("controller", mode="ppf"), 18.0)
    assert 2100 < passive["at_rpm"] < 2400 and passive["command_v"] == 0.0
    assert 1 - active["shaft_um"] / passive["shaft_um"] >= 0.235
    assert 1 - active["compression_um"] / passive["compression_um"] >= 0.235
    assert 15.0 < active["command_v"] < 20.0  # 17.4 V
    assert passive["replay_m"] <= 1e-14 and active["replay_m"] <= 1e-14  # of about 1 um: rounding only


def test_the_summary_says_which_ppf_ran_and_where_it_came_from(tmp_path, capsys):
    import json

    from rt.cli import main

    summary = tmp_path / "s.json"
    config = tmp_path / "half.toml"
    config.write_text("[controller]\nppf_gain = -1.0e12\n")
    for extra, expected, source in (([], -2.0e12, True), (["--config", str(config)], -1.0e12, False)):
        assert main(["--pace", "fast", "--duration", "0.1", "--controller", "ppf", "--quiet",
                     "--summary-json", str(summary), *extra]) == 0
        ppf_run = json.loads(summary.read_text())["ppf"]
        assert ppf_run == {"actuators": ["2H", "2V", "3H", "3V"], "freq_hz": 130.0, "damping": 0.3,
                           "gain_v_rad2_per_s2_m": expected, "input": "elongation", "from_spec": source,
                           "source": "the model spec's [ppf]" if source else
                           "[controller] over the model spec's [ppf]"}
    out = capsys.readouterr().out
    assert ("PPF on 2H, 2V, 3H, 3V: 130 Hz, damping 0.3, g -2e+12 V rad^2/s^2 per m of the elongation (the model "
            "spec's [ppf])") in out
    assert "g -1e+12 V rad^2/s^2 per m of the elongation ([controller] over the model spec's [ppf])" in out
    assert main(["--pace", "fast", "--duration", "0.1", "--quiet", "--summary-json", str(summary)]) == 0
    assert json.loads(summary.read_text())["ppf"] is None


def test_a_cleared_fault_restarts_the_compression_input_after_the_chain_settles():
    """A NaN voltage sample latches a fault at tick 4000; cleared at 6000, the chain starts from rest: the
    compression-fed PPF holds the offset for the settle ticks after the clear (as after the start), then
    runs within twice what the undisturbed run commands (13 V there; 21 V here, PPF starting from rest on a
    vibrating rotor; without the restart's gate the FIRs' refill kicked it to the 400 V window)."""
    config = (RigConfig().replace("model", spec="hp_rotor").replace("controller", mode="ppf")
              .replace("loop", duration_s=1.2, pace="fast").replace("sim", speed_rpm=2000.0))
    rows = {}
    for name, faults in (("clean", {}), ("cleared", {"inject_nan": (4000, "voltage_F_y_v"), "clear_tick": 6000})):
        setup = build(config, **faults)
        loop.run_loop(*setup.kernel_args())
        rows[name], lost = setup.ring.reader().read()
        assert lost == 0
    ri = setup.layout.ring
    settle = int(setup.timing[loop.T_SETTLE])
    commands = {name: r[:, ri.command:ri.command + ri.actuators] - 500.0 for name, r in rows.items()}
    cleared = rows["cleared"]
    assert np.all(cleared[4000:6000, ri.safety_mode] != safety.MODE_RUN)
    assert np.all(cleared[6000:11000, ri.safety_mode] == safety.MODE_RUN)
    assert np.all(commands["cleared"][6000:6000 + settle] == 0.0)
    clean_peak = np.abs(commands["clean"][2000:11000]).max()
    assert 5.0 < clean_peak < 20.0
    assert np.abs(commands["cleared"][6000 + settle:11000]).max() <= 2.0 * clean_peak
