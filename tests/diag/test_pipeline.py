"""diagnose_points on operating points made from the model: exact answers, detection, and what it refuses."""

import numpy as np
import pytest

from diag.phasors import OperatingPoint
from diag.phasors import pair_points
from diag.pipeline import diagnose_points, stack_sensors
from diag.recording import DiagnosisInputError
from hil.presets import preset_path
from hil.rotor import load_spec

SPEEDS = [8000.0, 9000.0, 10000.0, 11000.0, 12000.0]


@pytest.fixture(scope="module")
def rotor():
    return load_spec(preset_path())


def points(rotor, gmm, deg, speeds=SPEEDS, offset=0.0, reported_rpm=0.0):
    """Operating points whose displacement phasors are the model's response (+ a common baseline)."""
    out = []
    rows = np.array([rotor.output_row(n) for n in stack_sensors(rotor)])
    for s in speeds:
        response = np.zeros(4, dtype=complex)
        if gmm and s > 0:
            response = rows @ np.linalg.solve(rotor.dynamic_stiffness(s), rotor.unbalance_force("ring3", gmm, deg, s))
        z = np.concatenate([response, np.zeros(4)]) + offset
        out.append(OperatingPoint(s + reported_rpm, z, 5))
    return out


def test_the_model_case_is_found_exactly_and_detected(rotor):
    baseline = 1e-8 * (1 + 1j)  # a residual unbalance far smaller than the test one
    reference = points(rotor, 0, 0, offset=baseline, reported_rpm=0.3)  # its bins' mean speeds differ a little
    result = diagnose_points(rotor, points(rotor, 74.0, -45.0, offset=baseline), reference, method="wls",
                             two_unbalances=True)
    assert result["location"] == "ring3" and result["detected"] and result["converged"]
    assert result["magnitude_gmm"] == pytest.approx(74.0, rel=1e-6) and result["phase_deg"] == pytest.approx(-45.0)
    assert result["bins_crossed_rpm"] and result["two_unbalances"]["relative_residual"] < 1e-6


def test_no_change_is_no_event(rotor):
    reference = points(rotor, 100.0, 10.0)
    case = [OperatingPoint(p.speed_rpm, p.phasors * 1.01, p.windows) for p in reference]
    result = diagnose_points(rotor, case, reference, method="ls")
    assert not result["detected"] and result["bins_crossed_rpm"] == []


def test_refuses_a_standstill_point_and_speeds_the_reference_did_not_visit(rotor):
    with pytest.raises(DiagnosisInputError, match="standstill"):
        diagnose_points(rotor, points(rotor, 50.0, 0.0, speeds=[0.0, 8000.0]), points(rotor, 0, 0, speeds=[0.0, 8000.0]))
    with pytest.raises(DiagnosisInputError, match=r"found 1 .*reference: \[8000, 12000\]"):
        diagnose_points(rotor, points(rotor, 50.0, 0.0, speeds=[8000.0, 9000.0]),
                        points(rotor, 0, 0, speeds=[8000.0, 12000.0]))


def test_pairing_by_speed_bin():
    a = [OperatingPoint(s, np.zeros(8), 1) for s in (7990.0, 9040.0, 10000.0)]
    b = [OperatingPoint(s, np.zeros(8), 1) for s in (8020.0, 10049.0, 11000.0)]
    assert [(p.speed_rpm, r.speed_rpm) for p, r in pair_points(a, b)] == [(7990.0, 8020.0), (10000.0, 10049.0)]


@pytest.mark.parametrize("case_hz, reference_hz", [(10_000.0, 10_000.0), (10_000.0, None), (None, 2_000.0),
                                                   (2_000.0, 5_000.0)])
def test_closed_loop_takes_out_each_runs_voltage_response_with_its_own_hold(rotor, case_hz, reference_hz):
    """Case and reference each carry the response to their own voltages as their own DAQ sampled it (the hold's
    images, diag.estimation.actuator_influence): eq. 5.36 recovers the unbalance exactly whichever their rates."""
    from diag.estimation import actuator_influence

    speeds = [8000.0, 10000.0]
    sensors = stack_sensors(rotor)
    rng = np.random.default_rng(7)
    voltages = {name: rng.normal(size=(2, 4)) + 1j * rng.normal(size=(2, 4)) for name in ("case", "reference")}
    made = {}
    for name, held, unbalance in (("case", case_hz, points(rotor, 74.0, 120.0, speeds)),
                                  ("reference", reference_hz, points(rotor, 0.0, 0.0, speeds))):
        h = actuator_influence(rotor, speeds, sensors, held_at_hz=held).reshape(2, 4, 4)
        made[name] = [OperatingPoint(p.speed_rpm, np.concatenate([p.phasors[:4] + h[k] @ voltages[name][k],
                                                                   voltages[name][k]]), 5, held_at_hz=held)
                      for k, p in enumerate(unbalance)]
    result = diagnose_points(rotor, made["case"], made["reference"], method="ls", closed_loop=True)
    assert result["location"] == "ring3"
    assert result["magnitude_gmm"] == pytest.approx(74.0, rel=1e-6) and result["phase_deg"] == pytest.approx(120.0,
                                                                                                       abs=1e-5)


def test_a_runs_points_sampled_differently_are_refused(rotor):
    case = points(rotor, 74.0, 120.0, [8000.0, 10000.0])
    case = [OperatingPoint(p.speed_rpm, p.phasors, 5, held_at_hz=h) for p, h in zip(case, (10_000.0, None))]
    with pytest.raises(DiagnosisInputError, match=r"the case's operating points were sampled differently"):
        diagnose_points(rotor, case, points(rotor, 0.0, 0.0, [8000.0, 10000.0]), method="ls", closed_loop=True)


def test_a_rate_that_cannot_carry_the_1x_is_refused_by_name(rotor):
    """A saved reference may state any rate_hz: one at or below twice its 1X is refused as input, not as a crash
    of the live diagnosis thread (which stops on anything but DiagnosisInputError)."""
    speeds = [8000.0, 10000.0]
    case = [OperatingPoint(p.speed_rpm, p.phasors, 5, held_at_hz=300.0) for p in points(rotor, 74.0, 120.0, speeds)]
    with pytest.raises(DiagnosisInputError, match=r"the case was sampled at 300 Hz \(held_at_hz\), which cannot carry "
                                                  r"its 1X at 166.667 Hz"):
        diagnose_points(rotor, case, points(rotor, 0.0, 0.0, speeds), method="ls", closed_loop=True)


def test_a_numpy_rate_on_the_windows_is_one_rate():
    from diag.phasors import PhasorWindow, SpeedBins

    bins = SpeedBins(100.0)
    for rate in (np.float64(1e4), 1e4, np.int64(10_000)):
        assert bins.add(PhasorWindow(8000.0, 1.0, 16, np.ones(2, dtype=complex), np.ones(2), held_at_hz=rate))
    assert [p.held_at_hz for p in bins.points()] == [1e4]


@pytest.mark.parametrize("case_force, reference_force", [("charge", "voltage"), ("voltage", "charge"),
                                                         ("charge", "charge")])
def test_closed_loop_takes_each_runs_voltages_through_its_own_stacks_stroke(rotor, case_force, reference_force):
    """A charge-driven run's stacks exert the linear force of D(|V|) V (hil.stack_stroke); eq. 5.36 through each run's
    own stroke recovers the unbalance exactly, whichever drove each run; taking both as the voltage's does not.
    The voltages of 4-30 V move the IMS stacks' plays (from 5 V) by up to 10 % of the stroke."""
    from diag.estimation import actuator_influence
    from hil.stack_stroke import stroke_gain

    speeds = [8000.0, 10000.0]
    sensors = stack_sensors(rotor)
    rng = np.random.default_rng(11)
    h = actuator_influence(rotor, speeds, sensors, held_at_hz=10_000.0).reshape(2, 4, 4)
    electrics = [a.electrics for a in rotor.spec.actuators]
    made = {}
    for name, force, unbalance in (("case", case_force, points(rotor, 74.0, 120.0, speeds)),
                                   ("reference", reference_force, points(rotor, 0.0, 0.0, speeds))):
        voltages = rng.uniform(4.0, 30.0, size=(2, 4)) * np.exp(1j * rng.uniform(-np.pi, np.pi, size=(2, 4)))
        driving = voltages if force == "voltage" else np.array(
            [[complex(stroke_gain(e, abs(v))) * v for e, v in zip(electrics, row)] for row in voltages])
        made[name] = [OperatingPoint(p.speed_rpm, np.concatenate([p.phasors[:4] + h[k] @ driving[k], voltages[k]]), 5,
                                     held_at_hz=10_000.0, stack_force=force) for k, p in enumerate(unbalance)]
    result = diagnose_points(rotor, made["case"], made["reference"], method="ls", closed_loop=True)
    assert result["location"] == "ring3" and result["stack_force"] == case_force
    assert result["reference_stack_force"] == reference_force
    assert result["magnitude_gmm"] == pytest.approx(74.0, rel=1e-6) and result["phase_deg"] == pytest.approx(120.0,
                                                                                                       abs=1e-5)
    linear = diagnose_points(rotor, made["case"], made["reference"], method="ls", closed_loop=True,
                             stack_force="voltage")
    assert linear["stack_force"] == "voltage"
    assert abs(linear["magnitude_gmm"] / 74.0 - 1.0) > 1e-3 or abs(linear["phase_deg"] - 120.0) > 0.05
    assert diagnose_points(rotor, made["case"], made["reference"], method="ls")["stack_force"] is None  # open loop


def test_a_runs_points_of_stacks_driven_differently_are_refused(rotor):
    from diag.phasors import PhasorWindow, SpeedBins

    case = [OperatingPoint(p.speed_rpm, p.phasors, 5, stack_force=f)
            for p, f in zip(points(rotor, 74.0, 120.0, [8000.0, 10000.0]), ("charge", "voltage"))]
    with pytest.raises(DiagnosisInputError, match=r"the case's operating points come from stacks driven differently"):
        diagnose_points(rotor, case, points(rotor, 0.0, 0.0, [8000.0, 10000.0]), method="ls", closed_loop=True)
    with pytest.raises(DiagnosisInputError, match=r"stack_force must be one of voltage, charge or None, got 'Charge'"):
        diagnose_points(rotor, case, case, stack_force="Charge")
    for bogus in ("Charge", None, "current"):  # a point's own value, checked where it is made
        with pytest.raises(ValueError, match=r"stack_force must be one of voltage, charge, got "):
            OperatingPoint(8000.0, np.ones(8, dtype=complex), 5, stack_force=bogus)
        with pytest.raises(ValueError, match=r"stack_force must be one of voltage, charge, got "):
            PhasorWindow(8000.0, 1.0, 16, np.ones(2, dtype=complex), np.ones(2), stack_force=bogus)
    bins = SpeedBins(100.0)
    assert bins.add(PhasorWindow(8000.0, 1.0, 16, np.ones(2, dtype=complex), np.ones(2), stack_force="charge"))
    with pytest.raises(ValueError, match="a window of a voltage-driven stack force among windows of a charge-driven"):
        bins.add(PhasorWindow(8000.0, 1.0, 16, np.ones(2, dtype=complex), np.ones(2)))
    assert [p.stack_force for p in bins.points()] == ["charge"]
