"""From operating points of a case and a reference to detection, location, magnitude and phase.

The one function both ``rt-diag`` (recordings) and the loop's diagnosis
thread (live ring rows) call: pair the case's operating points with the
reference's by speed bin, take the differences z - z0 of the displacement
phasors (and of the voltage phasors for the closed-loop correction, eq.
5.36), detect (eq. 6.1), localise over the candidates (LS or Huber WLS), and
optionally estimate two simultaneous unbalances. The location is reported
as located only when the noise of the phasors could not have made another
candidate look as good (diag.separation).
"""

import numpy as np

from diag.estimation import InfluenceCache, actuator_influence, closed_loop_correction
from diag.localize import candidates as candidate_nodes, localise, localise_pairs
from diag.phasors import detect, pair_points
from diag.recording import DiagnosisInputError, diagnosis_channels
from diag.sensor_set import weighing, weights as sensor_weights
from diag.separation import FALSE_LOCATION_RATE, separation
from hil.stack_stroke import STACK_FORCES, stroke_gain

MIN_SPEED_RPM = 60.0


def stack_sensors(rotor):
    """The model outputs the displacement phasors are: every actuator's stack elongation, in spec order."""
    return tuple(f"stack:{a}" for a in rotor.actuator_names)


def _finite(value):
    """``value``, or None where it is not finite (JSON has no NaN or infinity): a z of None is a difference no
    noise reaches (a noise-free fit), a threshold of None a test that could not run."""
    return value if value is not None and np.isfinite(value) else None


def _sampled_at(points, which):
    """The one held_at_hz of a run's points (diag.phasors.OperatingPoint); DiagnosisInputError if they differ or
    the rate cannot have sampled their 1X (at most twice it)."""
    rates = {p.held_at_hz for p in points}
    if len(rates) > 1:
        raise DiagnosisInputError(f"the {which}'s operating points were sampled differently: held_at_hz "
                                  f"{sorted(rates, key=str)}")
    rate = rates.pop()
    fastest_hz = max(p.speed_rpm for p in points) / 60.0
    if rate is not None and not (np.isfinite(rate) and rate > 2.0 * fastest_hz):
        raise DiagnosisInputError(f"the {which} was sampled at {rate:g} Hz (held_at_hz), which cannot carry its "
                                  f"1X at {fastest_hz:g} Hz (twice it at least)")
    return rate


def check_stack_force(stack_force):
    """DiagnosisInputError unless ``stack_force`` is None (each run's own) or one of STACK_FORCES."""
    if stack_force is not None and stack_force not in STACK_FORCES:
        raise DiagnosisInputError(f"stack_force must be one of {', '.join(STACK_FORCES)} or None, got "
                                  f"{stack_force!r}")


def _driving(rotor, phasors, stack_force):
    """A point's voltage phasors (actuators,) as the voltages whose linear force the stacks exert: themselves for
    a force that follows the voltage; for one that follows the charge, each times its stroke's describing
    function at its own amplitude (hil.stack_stroke.stroke_gain, the model spec's [stack_electrics])."""
    if stack_force == "voltage":
        return phasors
    return np.array([stroke_gain(actuator.electrics, abs(v)) * v for actuator, v in zip(rotor.spec.actuators, phasors)])


def _driven_by(points, which, given):
    """The one stack_force of a run's points (diag.phasors.OperatingPoint), or ``given`` where not None (both runs
    read so); DiagnosisInputError if they differ."""
    if given is not None:
        return given
    forces = {p.stack_force for p in points}
    if len(forces) > 1:
        raise DiagnosisInputError(f"the {which}'s operating points come from stacks driven differently: stack_force "
                                  f"{sorted(forces)}")
    return forces.pop()


def _without_voltage_response(rotor, pairs, speeds, outputs, y, n, stack_force, cache):
    """Eq. 5.36 on the case-minus-reference phasors y: less each run's response to its actuators' voltages (the
    last phasors of each point, from the n-th), each with the hold images of its own sampling, through its own
    stacks' stroke (its points' ``stack_force``, or ``stack_force`` for both where not None); ``cache`` the
    InfluenceCache that keeps the hold images. Returns (y, {"case": stack_force, "reference": stack_force})."""
    runs = ("case", "reference")
    held = {which: _sampled_at([pair[k] for pair in pairs], which) for k, which in enumerate(runs)}
    force = {which: _driven_by([pair[k] for pair in pairs], which, stack_force) for k, which in enumerate(runs)}
    if held["case"] == held["reference"]:  # one influence for both: the voltages' difference
        voltages = np.array([_driving(rotor, p.phasors[n:], force["case"])
                             - _driving(rotor, r.phasors[n:], force["reference"]) for p, r in pairs])
        return closed_loop_correction(y, voltages, actuator_influence(rotor, speeds, outputs,
                                                                      held_at_hz=held["case"], cache=cache)), force
    for k, (which, sign) in enumerate((("case", 1.0), ("reference", -1.0))):
        voltages = np.array([sign * _driving(rotor, pair[k].phasors[n:], force[which]) for pair in pairs])
        y = closed_loop_correction(y, voltages, actuator_influence(rotor, speeds, outputs, held_at_hz=held[which],
                                                                   cache=cache))
    return y, force


def diagnose_points(rotor, case, reference, method="wls", candidates="planes", closed_loop=False,
                    two_unbalances=False, threshold=1.0, bin_rpm=100.0, influence_cache=None, sensors="virtual",
                    stack_force=None):
    """The diagnosis result (a JSON-ready dict) of case against reference operating points.

    Points hold the measured channels of the selection ``sensors`` (diag.sensor_set; default a displacement
    (m) per actuator), then a voltage (V) per actuator, see :mod:`diag.recording`. Channels of different
    units or noise are weighed by their stated noise (diag.sensor_set.weights) before the estimate.
    ``stack_force`` (STACK_FORCES): what drove the stacks' force, for the closed-loop correction ("charge":
    each voltage through its stroke's describing function, :mod:`hil.stack_stroke`), for both runs; None: each
    run's own, its points' ``stack_force``. Raises
    :class:`DiagnosisInputError` with what is missing: fewer than two common speeds, a standstill point.
    """
    check_stack_force(stack_force)
    pairs = pair_points(case, reference, bin_rpm)
    if any(p.speed_rpm < MIN_SPEED_RPM for p, _ in pairs):
        raise DiagnosisInputError("a standstill operating point excites no unbalance response; record at speed")
    if len(pairs) < 2:
        raise DiagnosisInputError(
            f"need at least two operating points at speeds common to case and reference, found {len(pairs)} "
            f"(case: {[round(p.speed_rpm) for p in case]} rpm, reference: {[round(p.speed_rpm) for p in reference]} rpm)")
    speeds = [p.speed_rpm for p, _ in pairs]
    channels = diagnosis_channels(sensors, rotor.actuator_names, rotor.spec.sensors)
    outputs = tuple(c.output for c in channels)
    n = len(channels)
    width = n + len(rotor.actuator_names)
    if any(np.shape(p.phasors) != (width,) for pair in pairs for p in pair):
        raise DiagnosisInputError(f"every operating point must hold {width} phasors for sensors {sensors!r}: "
                                  f"{n} measured channels, then a voltage per actuator")
    y = np.concatenate([p.phasors[:n] - r.phasors[:n] for p, r in pairs])
    cache = influence_cache if influence_cache is not None else InfluenceCache(rotor)
    force = {"case": None, "reference": None}  # what the correction took each run's stacks to follow (None: none)
    if closed_loop:  # eq. 5.36: take out the response to the actuators' own voltages
        y, force = _without_voltage_response(rotor, pairs, speeds, outputs, y, n, stack_force, cache)
    event, crossed, _ = detect(case, reference, threshold, bin_rpm, channels=slice(0, n))  # measured channels only
    scale = sensor_weights(channels)
    if scale is not None:  # every channel on one scale: its stated noise
        y = y * np.tile(scale, len(pairs))
    result = localise(rotor, y, speeds, outputs, kind=candidates, method=method, influence_cache=cache, scale=scale)
    best = result.best
    # each observation is a difference of two means of windows: its noise scales as 1/n_case + 1/n_ref
    windows_factor = np.repeat([1.0 / p.windows + 1.0 / r.windows for p, r in pairs], n)
    rows = cache.rows(candidate_nodes(rotor, candidates)[1], speeds, outputs)
    told = separation(rows if scale is None else rows * np.tile(scale, len(pairs)), y, result.estimates,
                      windows_factor, len(pairs))
    positions = rotor.spec.node_positions_m
    out = {
        "detected": event,
        "threshold": threshold,
        "bins_crossed_rpm": crossed,
        "location": result.location,
        "magnitude_gmm": best.magnitude_gmm,
        "phase_deg": best.phase_deg,
        "margin": _finite(result.margin),
        "located": told.located,
        "separation": {"runner_up": result.names[told.runner_up], "z": _finite(told.runner_up_z),
                       "threshold": _finite(told.threshold), "false_location_rate": FALSE_LOCATION_RATE,
                       "noise_relative": _finite(told.noise_relative), "correlation": told.correlation,
                       "degrees_of_freedom": _finite(told.freedom)},
        "method": method,
        "iterations": best.iterations,
        "converged": best.converged,
        "closed_loop": bool(closed_loop),
        "stack_force": force["case"],
        "reference_stack_force": force["reference"],
        "channels": [c.column for c in channels],
        "sensors_weighed": weighing(channels),
        "operating_points": [{"speed_rpm": p.speed_rpm, "windows": p.windows, "reference_windows": r.windows}
                             for p, r in pairs],
        "relative_residual": {name: e.relative_residual for name, e in zip(result.names, result.estimates)},
        "candidates": [{"name": name, "node": e.node, "position_m": positions[e.node],
                        "magnitude_gmm": e.magnitude_gmm, "phase_deg": e.phase_deg,
                        "relative_residual": e.relative_residual, "separation_z": _finite(z)}
                       for name, e, z in zip(result.names, result.estimates, told.z)],
    }
    if two_unbalances:
        paired = localise_pairs(rotor, y, speeds, outputs, kind=candidates, method=method, influence_cache=cache,
                                scale=scale)
        top = paired.best
        out["two_unbalances"] = {
            "location": list(top.names),
            "magnitude_gmm": list(top.magnitudes_gmm),
            "phase_deg": list(top.phases_deg),
            "relative_residual": top.relative_residual,
            "single_relative_residual": best.relative_residual,
            "margin": paired.margin,
            "pairs_skipped_inseparable": paired.skipped,
            "iterations": top.iterations,
            "converged": top.converged,
        }
    return out
