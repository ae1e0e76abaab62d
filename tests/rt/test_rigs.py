"""Rigs other than the IMS bench, described only by their specs: a 2-actuator and a 6-actuator rig in the sim
with PPF, FxLMS on any subset of actuators, and the live diagnosis."""

import copy

import numpy as np
import pytest

from diag.live import LiveDiagnosis
from dsp import safety
from rt import loop
from rt.build import build
from hil.config import ConfigError, RigConfig, steps_duration_s
from rt.diagnosis_worker import DiagnosisWorker
from dsp.realtime import loop_cpu
from rt.runner import LoopRun
from tests.rigs import eight_actuator_rig, one_actuator_rig, six_actuator_rig, two_actuator_rig, write_spec
from rt.links import one_x_amplitude as one_x

RIGS = {"two": two_actuator_rig, "six": six_actuator_rig}
SPEED_RPM = 8000.0


@pytest.fixture(scope="module", params=sorted(RIGS))
def rig(request, tmp_path_factory):
    """(name, spec dict, spec path)."""
    spec = RIGS[request.param]()
    return request.param, spec, write_spec(spec, tmp_path_factory.mktemp("rig") / f"{request.param}.toml")


def config_for(path, **sections):
    cfg = RigConfig().replace("model", spec=path).replace("loop", pace="fast", duration_s=3.0, ring_seconds=3.5)
    for section, changes in sections.items():
        cfg = cfg.replace(section, **changes)
    return cfg


def run(cfg):
    setup = build(cfg)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    assert lost == 0
    return setup, rows


def test_every_layout_follows_the_spec(rig):
    name, spec, path = rig
    setup = build(config_for(path))
    actuators = [a["name"] for bearing in spec["active_bearings"] for a in bearing["actuators"]]
    sensors = [s["name"] for s in spec["sensors"]]
    n = len(actuators)
    assert setup.layout.actuators == tuple(actuators)
    assert setup.driver.channels == (("time_s", "speed_rpm", "angle_rad", "zero_mark")
                                     + tuple(f"voltage_{a}_v" for a in actuators)
                                     + tuple(f"current_{a}_a" for a in actuators) + tuple(sensors)
                                     + tuple(f"true_stack_{a}_m" for a in actuators))
    assert tuple(setup.ring.columns[4:4 + n]) == tuple(f"virtual_{a}_m" for a in actuators)
    assert len(setup.ring.columns) == 4 + 6 * n + 2 + len(sensors) and setup.ring.columns[4 + 6 * n + 2:] == sensors
    assert setup.sums.shape == (1 + 3 * n,) and setup.sf.state.shape == (safety.OUTPUTS + n,)


def test_adding_a_sensor_is_a_change_to_the_spec_only(rig, tmp_path):
    name, spec, path = rig
    more = copy.deepcopy(spec)
    more["sensors"].append({"name": "new_probe_z", "kind": "eddy_current", "node": 20, "direction": "z"})
    setup, rows = run(config_for(write_spec(more, tmp_path / "more.toml"), loop={"duration_s": 0.2}))
    column = setup.driver.channels.index("new_probe_z")
    assert column == setup.lay.frame.true - 1  # the last spec sensor, before the stack elongations
    assert setup.lay.frame.width == build(config_for(path)).lay.frame.width + 1
    assert np.isfinite(rows[:, setup.layout.ring.virtual]).all()


def test_ppf_on_every_actuator_damps_the_bearing_displacement(rig):
    name, _, path = rig
    _, passive = run(config_for(path))
    setup, active = run(config_for(path, controller={"mode": "ppf"}))
    ri = setup.layout.ring
    window = slice(-20000, -300)  # the last 2 s before the stop ramp
    before = passive[window, ri.true:ri.true + ri.actuators].std(axis=0)
    after = active[window, ri.true:ri.true + ri.actuators].std(axis=0)
    assert np.all(1 - after / before >= 0.15), (name, 1 - after / before)  # measured 20-27 %
    assert np.all(active[window, ri.command:ri.command + ri.actuators].std(axis=0) > 0)


@pytest.mark.parametrize("subset", ["default", "named"])
def test_fxlms_on_a_subset_of_actuators_cancels_the_1x_at_its_sensors(rig, subset):
    name, spec, path = rig
    actuators = [a["name"] for bearing in spec["active_bearings"] for a in bearing["actuators"]]
    # default: the first plane's actuators; named: the spec's last actuator alone, its own sensor (1 x 1)
    chosen = {} if subset == "default" else {"fxlms_actuators": (actuators[-1],), "fxlms_sensors": (actuators[-1],)}
    cfg = dict(sim={"speed_rpm": SPEED_RPM})
    _, passive = run(config_for(path, **cfg))
    setup, active = run(config_for(path, controller={"mode": "fxlms", "fxlms_on_s": 0.5, **chosen}, **cfg))
    ri = setup.layout.ring
    sensors = setup.fx.sensors
    assert len(sensors) == (2 if subset == "default" else 1)
    window = slice(-10300, -300)  # the last second before the stop ramp, 1.5 s after switch-on
    for a in sensors:
        reduction = 1 - one_x(active[window], ri.true + a, SPEED_RPM) / one_x(passive[window], ri.true + a, SPEED_RPM)
        assert reduction >= 0.9, (name, setup.layout.actuators[a], reduction)  # measured 96-97 %
    others = [a for a in range(ri.actuators) if a not in setup.fx.actuators]
    assert others or (name, subset) == ("two", "default")  # the default drives both stacks of the two-stack rig
    running = active[:, ri.safety_mode] == safety.MODE_RUN  # before the stop ramp
    assert np.all(active[running][:, ri.command + np.array(others, dtype=int)] == 500.0)  # the others untouched


def test_an_actuator_the_rig_does_not_have_is_refused_with_the_rigs_names(rig):
    name, _, path = rig
    with pytest.raises(ConfigError, match=r"\[controller\].fxlms_actuators: unknown actuator '2H' \(actuators: "):
        build(config_for(path, controller={"mode": "fxlms", "fxlms_actuators": ("2H",)}))


def diagnosed(cfg, reference=None):
    """Run ``cfg`` with the live diagnosis as rt-loop does; (LiveDiagnosis, its latest result)."""
    setup = build(cfg)
    live = LiveDiagnosis(cfg, setup.rotor, setup.ring.columns, reference)
    setup.timing[loop.T_BACKPRESSURE] = 1  # a fast run waits for the diagnosis thread: no row lost
    worker = DiagnosisWorker(setup.ring, setup.layout.ring, loop_cpu(), period_s=0.05, live=live,
                             tracks_consumption=True).start()
    LoopRun(setup, realtime=False, diagnosis=worker).start().wait()
    worker.stop()
    return live, live.update()


@pytest.mark.parametrize("controller", ["off", "fxlms"])
def test_the_live_diagnosis_locates_and_sizes_the_unbalance(rig, controller):
    name, _, path = rig
    base = RigConfig().replace("model", spec=path).replace("sim", steps_rpm=(6000.0, 8000.0, 10000.0), dwell_s=1.5)
    base = base.replace("loop", pace="fast", duration_s=steps_duration_s(base.sim))
    reference, _ = diagnosed(base.replace("sim", unbalances=()))
    points = reference.bins.points(base.diagnosis.min_windows)
    assert [round(p.speed_rpm) for p in points] == [6000, 8000, 10000]
    case = base.replace("sim", unbalances=({"ring": "ring2", "gmm": 100.0, "deg": 30.0},), seed=5)
    _, result = diagnosed(case.replace("controller", mode=controller), points)
    assert result["status"] == "estimated" and result["location"] == "ring2" and result["detected"]
    assert result["closed_loop"] is (controller != "off")
    # open loop the model is the plant: exact but for noise (measured 100.0 g mm, 30.0 deg); with FxLMS
    # running, the closed-loop correction (eq. 5.36) through the model (measured 103-105 g mm, 36 deg)
    tolerance = (0.02, 2.0) if controller == "off" else (0.1, 10.0)
    assert result["magnitude_gmm"] == pytest.approx(100.0, rel=tolerance[0])
    assert abs(result["phase_deg"] - 30.0) <= tolerance[1]


@pytest.mark.parametrize("make, count", [(one_actuator_rig, 1), (eight_actuator_rig, 8)])
def test_one_and_eight_actuators_run_with_ppf_and_fxlms(make, count, tmp_path):
    path = write_spec(make(), tmp_path / "rig.toml")
    cfg = dict(sim={"speed_rpm": SPEED_RPM})
    _, passive = run(config_for(path, **cfg))
    setup, active = run(config_for(path, controller={"mode": "ppf+fxlms", "fxlms_on_s": 0.5}, **cfg))
    ri = setup.layout.ring
    assert ri.actuators == count and setup.sf.state.shape == (safety.OUTPUTS + count,)
    assert safety.fault_info(setup.sf.state)[0] is False
    window = slice(-10300, -300)
    for a in setup.fx.sensors:  # one rig: 'solo'; eight: the first plane's z and y stacks, in spec order
        reduction = 1 - one_x(active[window], ri.true + a, SPEED_RPM) / one_x(passive[window], ri.true + a, SPEED_RPM)
        assert reduction >= 0.9, (setup.layout.actuators[a], reduction)
    assert setup.layout.actuators[:2] == (("solo",) if count == 1 else ("p20_z", "p20_y"))
