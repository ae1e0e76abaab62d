"""``rt-diag``: unbalance magnitude, phase and location from two rt-loop recordings.

    rt-diag CASE.h5 --reference REF.h5 [--method ls|wls] [--candidates rings|nodes]
            [--sensors virtual|true] [--json] [--plot residual.png]

Both recordings should visit the same stationary speeds (``rt-loop --steps-rpm
...``), the reference without the test unbalance, as in the thesis. From each,
1X phasors over whole revolutions (virtual displacement compensated for the
self-sensing filter, or the true stack elongation), binned by speed; the
differences case - reference at the common speeds enter the estimation at
every candidate; the smallest relative residual is the location. Exit 0, or
2 with a one-line reason.
"""

import argparse
import json
import sys

import numpy as np

from diag.estimation import actuator_influence, closed_loop_correction
from diag.localize import localise
from diag.phasors import OperatingPoint, detect, operating_points, windows
from rt.build import chain_response, load_rotor
from rt.config import ACTUATORS, ConfigError, parse_config
from hil.plant import StackElectrics
from rt.safety import MODE_RUN

AMPLIFIER_HZ = StackElectrics().amplifier_bandwidth_hz


class DiagnosisInputError(ValueError):
    """A recording that cannot be diagnosed; the message says what is missing."""


def load_recording(path):
    import h5py

    try:
        with h5py.File(path, "r") as f:
            ticks = f["ticks"][:]
            columns = [c.decode() if isinstance(c, bytes) else str(c) for c in f["ticks"].attrs["columns"]]
            config = parse_config(json.loads(f.attrs["config"]))
    except (OSError, KeyError) as error:
        raise DiagnosisInputError(f"{path}: not an rt-loop recording ({error})") from None
    except ConfigError as error:
        raise DiagnosisInputError(f"{path}: its stored config is invalid: {error}") from None
    return ticks, columns, config


def phasor_points(path, sensors, revolutions, max_spread_rpm):
    """Operating points of a recording: phasors of the 4 displacement channels, then the 4 commanded voltages.

    The displacement is the virtual one compensated for the self-sensing filter, or the true one; the
    command is held over each sample period (zero-order hold, half a sample of delay) and passes the
    amplifier's lag, which the voltage phasors are compensated for, so both share the encoder's time
    reference. Returns (points, windows dropped, config).
    """
    ticks, columns, config = load_recording(path)
    running = ticks[:, columns.index("safety_mode")] == MODE_RUN
    ticks = ticks[running]
    if ticks.shape[0] == 0:
        raise DiagnosisInputError(f"{path}: no tick ran normally (faulted from the start?)")
    channels = [columns.index(f"{sensors}_{a}_m") for a in ACTUATORS] + \
               [columns.index(f"command_{a}_v") for a in ACTUATORS]
    rate = config.loop.rate_hz

    def compensation(freq_hz):
        displacement = chain_response(config, [freq_hz])[0] if sensors == "virtual" else 1.0
        held = np.exp(-1j * np.pi * freq_hz / rate) / (1.0 + 1j * freq_hz / AMPLIFIER_HZ)
        return np.array([displacement] * 4 + [held] * 4)

    found = windows(ticks[:, 0], ticks[:, 1], ticks[:, 2], ticks[:, 3], ticks[:, channels], revolutions, compensation)
    points, dropped = operating_points(found, bin_rpm=100.0, max_spread_rpm=max_spread_rpm)
    return points, dropped, config


def diagnose(case_path, reference_path, method="wls", candidates="rings", sensors="virtual", revolutions=16,
             max_spread_rpm=10.0, closed_loop=False):
    case, dropped_case, config = phasor_points(case_path, sensors, revolutions, max_spread_rpm)
    reference, dropped_ref, _ = phasor_points(reference_path, sensors, revolutions, max_spread_rpm)
    by_speed = {round(p.speed_rpm, -2): p for p in reference}
    pairs = [(p, by_speed[round(p.speed_rpm, -2)]) for p in case if round(p.speed_rpm, -2) in by_speed]
    if any(p.speed_rpm < 60.0 for p, _ in pairs):
        raise DiagnosisInputError("a standstill operating point excites no unbalance response; record at speed")
    if len(pairs) < 2:
        raise DiagnosisInputError(
            f"need at least two operating points at speeds common to case and reference, found {len(pairs)} "
            f"(case: {[round(p.speed_rpm) for p in case]} rpm, reference: {[round(p.speed_rpm) for p in reference]} rpm)")
    speeds = [p.speed_rpm for p, _ in pairs]
    y = np.concatenate([p.phasors[:4] - r.phasors[:4] for p, r in pairs])
    rotor = load_rotor(config.sim.spec)
    sensor_names = [f"stack:{a}" for a in ACTUATORS]
    if closed_loop:  # eq. 5.36: take out the response to the actuators' own voltages
        voltages = np.array([p.phasors[4:] - r.phasors[4:] for p, r in pairs])
        y = closed_loop_correction(y, voltages, actuator_influence(rotor, speeds, sensor_names))
    result = localise(rotor, y, speeds, sensor_names, kind=candidates, method=method)
    event, crossed, _ = detect([_displacement(p) for p, _ in pairs], [_displacement(r) for _, r in pairs])
    best = result.best
    positions = rotor.spec.node_positions_m
    return {
        "detected": event,
        "bins_crossed_rpm": crossed,
        "location": result.location,
        "magnitude_gmm": best.magnitude_gmm,
        "phase_deg": best.phase_deg,
        "margin": result.margin,
        "method": method,
        "iterations": best.iterations,
        "converged": best.converged,
        "operating_points": [{"speed_rpm": s, "windows": p.windows} for s, (p, _) in zip(speeds, pairs)],
        "windows_dropped": dropped_case + dropped_ref,
        "sensors": sensors,
        "closed_loop": closed_loop,
        "relative_residual": {name: e.relative_residual for name, e in zip(result.names, result.estimates)},
        "candidates": [{"name": name, "node": e.node, "position_m": positions[e.node],
                        "magnitude_gmm": e.magnitude_gmm, "phase_deg": e.phase_deg,
                        "relative_residual": e.relative_residual} for name, e in zip(result.names, result.estimates)],
    }


def _displacement(point):
    return OperatingPoint(point.speed_rpm, point.phasors[:4], point.windows)


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [c["position_m"] for c in result["candidates"]]
    r = [c["relative_residual"] for c in result["candidates"]]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(x, r, "o-")
    for c in result["candidates"]:
        if not c["name"].startswith("node:"):
            ax.annotate(c["name"], (c["position_m"], c["relative_residual"]), textcoords="offset points", xytext=(0, 6),
                        ha="center", fontsize=8)
    ax.set_xlabel("axial position (m)")
    ax.set_ylabel("relative residual")
    ax.set_title(f"location {result['location']}: {result['magnitude_gmm']:.1f} g mm at {result['phase_deg']:.1f} deg "
                 f"({result['method']})")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(prog="rt-diag", description=__doc__.splitlines()[0])
    p.add_argument("case", help="recording with the unbalance to find (rt-loop --record)")
    p.add_argument("--reference", required=True, help="recording of the same speeds without it")
    p.add_argument("--method", choices=("ls", "wls"), default="wls")
    p.add_argument("--candidates", choices=("rings", "nodes"), default="rings")
    p.add_argument("--sensors", choices=("virtual", "true"), default="virtual",
                   help="self-sensed displacement (default) or the true stack elongation")
    p.add_argument("--revolutions", type=int, default=16, help="whole revolutions per phasor window (default 16)")
    p.add_argument("--closed-loop", action="store_true",
                   help="the controller ran: subtract the response to the recorded actuator voltages (eq. 5.36)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", help="draw the relative residual along the shaft to this PNG")
    args = p.parse_args(argv)
    try:
        result = diagnose(args.case, args.reference, args.method, args.candidates, args.sensors, args.revolutions,
                          closed_loop=args.closed_loop)
    except (DiagnosisInputError, ValueError) as error:
        print(f"rt-diag: {error}", file=sys.stderr)
        return 2
    if args.plot:
        plot(result, args.plot)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{'detected' if result['detected'] else 'no deviation above threshold'}; location {result['location']} "
          f"(margin {result['margin']:.2f}): {result['magnitude_gmm']:.2f} g mm at {result['phase_deg']:.2f} deg, "
          f"{result['method']}, {result['iterations']} iterations, "
          f"{len(result['operating_points'])} operating points, {result['windows_dropped']} windows dropped")
    for c in result["candidates"]:
        print(f"  {c['name']:>8} at {c['position_m']:.3f} m: relative residual {c['relative_residual']:.4f}, "
              f"{c['magnitude_gmm']:8.2f} g mm at {c['phase_deg']:7.2f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
