"""diag.sensor_set: which channels a selection names, the model output of each, and how a mix is weighed;
[[sensors]]' stated noise in the spec and in the simulator."""

import copy

import numpy as np
import pytest

from diag.sensor_set import SensorSelectionError, select, weighing, weights
from hil.presets import preset_path
from diag.recording import DiagnosisInputError
from hil.spec import SpecError, parse_spec, read_spec
from tests.hil._specs import uniform_shaft

IMS = ("2H", "2V", "3H", "3V")


@pytest.fixture(scope="module")
def ims():
    return read_spec(preset_path())


def test_stack_kinds_give_one_channel_per_actuator_in_spec_order(ims):
    virtual = select("virtual", IMS, ims.sensors)
    assert [c.column for c in virtual] == [f"virtual_{a}_m" for a in IMS]
    assert [c.output for c in virtual] == [f"stack:{a}" for a in IMS] and all(c.filtered for c in virtual)
    true = select("true", IMS, ims.sensors)
    assert [c.column for c in true] == [f"true_{a}_m" for a in IMS] and not any(c.filtered for c in true)


def test_kinds_and_names_give_the_spec_sensors_in_the_order_asked(ims):
    channels = select("force, eddy_b_z,strain_2V", IMS, ims.sensors)
    assert [c.column for c in channels] == [f"force_{a}" for a in IMS] + ["eddy_b_z", "strain_2V"]
    assert [c.output for c in channels] == [c.column for c in channels]  # the model's row of that sensor
    assert [c.unit for c in channels] == ["N"] * 4 + ["m", "m"]
    assert [c.noise for c in channels] == [0.2] * 4 + [1e-7, 2e-9]  # what the IMS preset states


@pytest.mark.parametrize("selection, message", [
    ("", r"a comma-separated list"),
    ("virtual,,true", r"a comma-separated list"),
    ("strain_9X", r"unknown 'strain_9X' \(choose virtual, true, a kind \(eddy_current, strain, force\) or a sensor "
                  r"\(eddy_a_y"),
    ("displacement", r"the rig has no displacement sensor"),
    ("strain,strain_2H", r"names strain_2H twice"),
    ("virtual,virtual", r"names virtual_2H_m, virtual_2V_m, virtual_3H_m, virtual_3V_m twice"),
    ("virtual,force", r"a mix of N and m needs every sensor's noise stated.*not stated: virtual_2H_m"),
])
def test_bad_selections_are_refused_naming_the_rule(ims, selection, message):
    with pytest.raises(SensorSelectionError, match=message):
        select(selection, IMS, ims.sensors)


def test_a_mix_is_weighed_by_one_over_the_stated_noise_and_a_single_kind_alike(ims):
    mix = select("strain_2H,force_2H,eddy_a_y", IMS, ims.sensors)
    np.testing.assert_array_equal(weights(mix), [1 / 2e-9, 1 / 0.2, 1 / 1e-7])
    assert weighing(mix) == "by their stated noise"
    assert weights(select("strain", IMS, ims.sensors)) is None  # one noise for all: the estimate is unchanged
    assert weights(select("virtual,strain", IMS, ims.sensors)) is None  # metres, not every noise stated
    assert weighing(select("virtual,strain", IMS, ims.sensors)) == "alike (not every sensor states its noise)"


BASE = uniform_shaft(1.0, 0.03, elements=10, sensors=[{"name": "s", "kind": "displacement", "node": 3,
                                                       "direction": "y"}])


def with_sensor(**fields):
    spec = copy.deepcopy(BASE)
    spec["sensors"][0].update(fields)
    return spec


def test_a_sensor_states_its_noise_in_its_own_unit():
    assert parse_spec(BASE).sensors[0].noise_rms is None
    assert parse_spec(with_sensor(noise_m=3e-8)).sensors[0].noise_rms == 3e-8
    with pytest.raises(SpecError, match=r"sensors\[0\].noise_n: a displacement sensor states its noise as noise_m"):
        parse_spec(with_sensor(noise_n=0.1))
    with pytest.raises(SpecError, match=r"sensors\[0\].noise_m must be >= 0, got -1e-08"):
        parse_spec(with_sensor(noise_m=-1e-8))


SPEEDS = [8000.0, 10000.0, 12000.0]
BASELINE = np.ones(12)  # set by the model fixture: each mix channel's largest response at 74 g mm


@pytest.fixture(scope="module")
def model():
    from hil.rotor import load_spec

    rotor = load_spec(preset_path())
    names = [c.output for c in select("strain,force,eddy_current", IMS, rotor.spec.sensors)]
    BASELINE[:] = np.abs(responses(rotor, names, 74.0, -45.0)).max(axis=0)
    return rotor


def responses(rotor, names, gmm, deg):
    """(speeds, channels) phasors: the model's response of each named output to gmm at deg on ring3."""
    rows = np.array([rotor.output_row(n) for n in names])
    return np.array([rows @ np.linalg.solve(rotor.dynamic_stiffness(s), rotor.unbalance_force("ring3", gmm, deg, s))
                     for s in SPEEDS])


def as_points(phasors, actuators=4):
    """Operating points of these phasors over a residual response the case and reference share (1 % of each
    channel's at 74 g mm: a reference of zeros would divide by zero in the detection)."""
    from diag.phasors import OperatingPoint

    baseline = 0.01 * np.abs(BASELINE[:phasors.shape[1]])
    return [OperatingPoint(s, np.concatenate([z + baseline, np.zeros(actuators)]), 5) for s, z in zip(SPEEDS, phasors)]


def test_a_mix_of_units_finds_the_model_case_exactly(model):
    from diag.pipeline import diagnose_points

    selection = "strain,force,eddy_current"
    names = [c.output for c in select(selection, IMS, model.spec.sensors)]
    case = as_points(responses(model, names, 74.0, -45.0))
    reference = as_points(np.zeros((len(SPEEDS), len(names))))
    result = diagnose_points(model, case, reference, method="wls", sensors=selection)
    assert result["location"] == "ring3" and result["channels"] == names
    assert result["magnitude_gmm"] == pytest.approx(74.0, rel=1e-6) and result["phase_deg"] == pytest.approx(-45.0)
    assert result["sensors_weighed"] == "by their stated noise"
    with pytest.raises(DiagnosisInputError, match=r"must hold 8 phasors for sensors 'strain': 4 measured"):
        diagnose_points(model, case, reference, sensors="strain")


def test_the_noise_weighted_mix_scatters_less_than_any_single_kind(model):
    """Monte Carlo at each sensor's stated noise (x 30, so the estimates scatter measurably): the weighted least
    squares of the mix is the best linear unbiased estimate, so its spread is below each kind's alone."""
    from diag.pipeline import diagnose_points

    rng = np.random.default_rng(11)
    kinds = ("strain", "force", "eddy_current")
    mix = select(",".join(kinds), IMS, model.spec.sensors)
    names = [c.output for c in mix]
    noise = 30.0 * np.array([c.noise for c in mix])
    exact = responses(model, names, 74.0, -45.0)
    reference = as_points(np.zeros_like(exact))
    spread = {k: [] for k in kinds + ("mix",)}
    for _ in range(100):
        noisy = exact + noise * (rng.standard_normal(exact.shape) + 1j * rng.standard_normal(exact.shape)) / np.sqrt(2)
        for kind in kinds + ("mix",):
            picked = [i for i, c in enumerate(mix) if kind == "mix" or c.column.startswith(kind.split("_")[0])]
            selection = ",".join(kinds) if kind == "mix" else kind
            case = as_points(noisy[:, picked])
            reference = as_points(np.zeros((len(SPEEDS), len(picked))))
            r = diagnose_points(model, case, reference, method="ls", sensors=selection)
            u = r["candidates"][2]["magnitude_gmm"] * np.exp(1j * np.radians(r["candidates"][2]["phase_deg"]))
            spread[kind].append(u)
    deviation = {k: np.sqrt(np.mean(np.abs(np.array(v) - 74.0 * np.exp(-1j * np.pi / 4)) ** 2))
                 for k, v in spread.items()}
    # closed form: least squares of y = a u + n with n_i of rms s_i, rows divided by s_i, has rms error
    # 1 / ||a / s|| (one complex unknown); the mix's a / s stacks the kinds', so its error is the smallest
    per_gmm = responses(model, names, 1.0, 0.0).T / noise[:, None]  # (channels, speeds): a_i / s_i per g mm
    power = {k: np.sum(np.abs(per_gmm[[i for i, c in enumerate(mix) if c.column.startswith(k.split("_")[0])]]) ** 2)
             for k in kinds}
    power["mix"] = np.sum(np.abs(per_gmm) ** 2)
    for k in deviation:  # 100 complex draws: an rms within about 7 % (1 / sqrt(2 x 100)), 20 % is three of those
        assert deviation[k] == pytest.approx(1.0 / np.sqrt(power[k]), rel=0.2), (k, deviation)
    assert deviation["mix"] < 0.9 * min(deviation[k] for k in kinds), deviation
    assert deviation["mix"] / min(deviation[k] for k in kinds) == pytest.approx(
        np.sqrt(max(power[k] for k in kinds) / power["mix"]), rel=0.1)  # the ratio: common draws, tighter


def test_a_recording_from_before_the_ring_carried_the_sensors_is_refused_saying_so(tmp_path):
    """The same run written as builds before this one wrote it (the stacks' 30 columns only): the spec sensors
    are named as missing for that reason, and the stacks' channels still diagnose."""
    import h5py

    from diag.recording import phasor_points
    from hil.config import RigConfig, overlay
    from hil.recording_file import RecordingWriter, open_recording
    from rt.session import run

    new = tmp_path / "new.h5"
    config = overlay(RigConfig(), pace="fast", steps_rpm=(8000.0, 10000.0), dwell_s=1.0)
    assert run(config, record=new, record_precision="full").exit_status == 0
    recording = open_recording(new)
    with h5py.File(new, "r") as handle:
        attrs = {k: handle.attrs[k] for k in ("config", "rig_description", "rate_hz", "selfsense_taps")}
    old = tmp_path / "old.h5"
    writer = RecordingWriter(old, recording.columns[:30], recording.units[:30], attrs)
    writer.append(recording.ticks()[:, :30])
    writer.finish()
    with pytest.raises(DiagnosisInputError, match=r"old.h5: the recording has no column 'strain_2H': recorded before "
                                                  r"the ring carried the spec sensors, it holds the stacks' channels"):
        phasor_points(old, "strain")
    assert len(phasor_points(old, "virtual")[0]) == 2


def test_a_saved_reference_is_matched_by_its_channels_not_the_spelling_of_its_selection(tmp_path):
    import json

    from diag.phasors import OperatingPoint
    from diag.recording import load_reference, reference_document
    from hil.config import ConfigError, RigConfig

    points = [OperatingPoint(s, np.ones(12, dtype=complex), 3) for s in (8000.0, 9000.0)]
    saved = RigConfig().replace("diagnosis", sensors="strain,force")
    path = tmp_path / "ref.json"
    path.write_text(json.dumps(reference_document(points, saved)))
    found, _ = load_reference(path, RigConfig().replace("diagnosis", sensors="strain_2H, strain_2V,strain_3H,"
                                                                         "strain_3V,force"))
    assert [p.speed_rpm for p in found] == [8000.0, 9000.0]
    with pytest.raises(DiagnosisInputError, match=r"taken with sensors = 'strain,force', this diagnosis uses "
                                                  r"'force,strain': other channels, or in another order$"):
        load_reference(path, RigConfig().replace("diagnosis", sensors="force,strain"))
    closed = saved.replace("diagnosis", closed_loop="on")
    assert len(load_reference(path, closed)[0]) == 2
    # one saved before the measured voltages were compensated for the DAQ's sampling: open loop reads it, closed
    # loop refuses it with the way out
    document = json.loads(path.read_text())
    assert document["sampling"] == "held" and document["rate_hz"] == 10_000.0
    assert {p.held_at_hz for p in load_reference(path, saved)[0]} == {10_000.0}  # its hold, for the images
    unsampled = path.with_name("unsampled.json")
    unsampled.write_text(json.dumps({k: v for k, v in document.items() if k != "sampling"}))
    # saved before the sampling was stated, by the sim or the fake DAQ, which hold
    assert {p.held_at_hz for p in load_reference(unsampled, saved)[0]} == {10_000.0}
    ideal = path.with_name("ideal.json")
    ideal.write_text(json.dumps(dict(document, sampling="ideal")))
    assert {p.held_at_hz for p in load_reference(ideal, saved)[0]} == {None}
    # what drove its stacks' force, kept (a real rig's [diagnosis] stack_force = "charge"); saved before: voltage
    assert document["stack_force"] == "voltage"
    charged = path.with_name("charged.json")
    charged.write_text(json.dumps(reference_document(points, saved.replace("diagnosis", stack_force="charge"))))
    assert {p.stack_force for p in load_reference(charged, saved)[0]} == {"charge"}
    unstated = path.with_name("unstated.json")
    unstated.write_text(json.dumps({k: v for k, v in document.items() if k != "stack_force"}))
    assert {p.stack_force for p in load_reference(unstated, saved)[0]} == {"voltage"}
    unstated.write_text(json.dumps(dict(document, stack_force="current")))
    with pytest.raises(DiagnosisInputError, match=r"unstated.json: stack_force must be one of voltage, charge, got "
                                                  r"'current'"):
        load_reference(unstated, saved)
    with pytest.raises(ConfigError, match=r"\[diagnosis\].stack_force must be voltage, charge or \"\" \(the \[sim\] "
                                          r"stack_force\), got 'Charge'"):
        saved.replace("diagnosis", stack_force="Charge")
    for bad in ({"sampling": "bogus"}, {"rate_hz": True}, {"rate_hz": 0.0}, {"rate_hz": None}):
        broken = path.with_name("broken.json")
        broken.write_text(json.dumps(dict(document, **bad)))
        with pytest.raises(DiagnosisInputError, match=r"broken.json: sampling must be one of held, ideal \(held with a "
                                                      r"rate_hz > 0\)"):
            load_reference(broken, saved)
    with pytest.raises(DiagnosisInputError, match=r"saved before the measured voltages were compensated for the "
                                                  r"DAQ's sampling .*give the reference recording itself"):
        load_reference(unsampled, closed)
    # its voltages are measured ones: a closed-loop diagnosis on commands is told which flag reads it
    with pytest.raises(DiagnosisInputError, match=r"taken with voltages = 'measured', this diagnosis uses 'command' "
                                                  r"\(to read its measured voltages: --voltages measured"):
        load_reference(path, closed.replace("diagnosis", voltages="command"))
    # one saved before the voltages were stated holds commands compensated the wrong way round: open loop reads
    # it (the voltages are not used), the closed-loop correction refuses it with the way out
    document = json.loads(path.read_text())
    del document["voltages"]
    document["channels"] = document["channels"][:8] + [f"command_{a}_v" for a in IMS]
    path.write_text(json.dumps(document))
    assert len(load_reference(path, saved)[0]) == 2
    with pytest.raises(DiagnosisInputError, match=r"saved before 2026-12-21, .* the wrong way round: unusable for the "
                                                  r"closed-loop correction; give the reference recording itself"):
        load_reference(path, closed.replace("diagnosis", voltages="command"))


@pytest.mark.parametrize("driver, sensors, message", [
    ({}, "virtual,force", r"\[diagnosis\].sensors: a mix of N and m needs every sensor's noise stated"),
    ({}, "torque", r"\[diagnosis\].sensors: unknown 'torque'"),
    ({"name": "can"}, "force", r"\[diagnosis\].sensors: force_2H, force_2V, force_3H, force_3V: the can driver's "
                               r"blocks do not carry them"),
])
def test_the_live_diagnosis_sensors_are_refused_before_the_run(driver, sensors, message):
    """Checked when the loop is built: a run is not made and recorded for a diagnosis that cannot read its data."""
    from hil.config import ConfigError, RigConfig
    from rt.build import build

    config = RigConfig().replace("diagnosis", sensors=sensors)
    if driver:
        config = config.replace("driver", **driver)
    with pytest.raises(ConfigError, match=message):
        build(config)


@pytest.mark.parametrize("field, value, message", [
    ("voltages", "amplifier", r"\[diagnosis\].voltages must be command or measured, got 'amplifier'"),
    ("sensors", "virtual;true", r"\[diagnosis\].sensors must be a comma-separated list"),
])
def test_a_bad_diagnosis_setting_is_refused_when_the_config_is_read(field, value, message):
    from hil.config import ConfigError, RigConfig

    with pytest.raises(ConfigError, match=message):
        RigConfig().replace("diagnosis", **{field: value})


def test_operating_points_with_an_unknown_voltage_source_are_refused(model):
    from diag.api import diagnose

    points = as_points(np.ones((len(SPEEDS), 4)))
    with pytest.raises(DiagnosisInputError, match=r"voltages must be one of command, measured, got 'amplifier'"):
        diagnose(points, points, model=model, voltages="amplifier")
