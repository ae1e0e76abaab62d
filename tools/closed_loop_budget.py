"""The closed-loop diagnosis's error budget: a grid of cases with FxLMS running, each diagnosed with one idealisation
at a time, so each percent and degree has an owner.

The grid: 24 cases, an unbalance at each of the four rings, three magnitudes and phases (57 g mm at -45 deg,
74 g mm at 120 deg, 103 g mm at 30 deg), two noise seeds; FxLMS on the first bearing's actuators (the
defaults), two stationary speeds (8000 and 10000 rpm, 6 s each), one reference run without a test unbalance
(FxLMS on too). Every case is diagnosed through rt-diag's function with --closed-loop (eq. 5.36) and LS:

* "virtual, command": the self-sensed displacements, the voltage phasors from the commands through the
  modelled command path (hold, delay, amplifier lag);
* "true, command": the true stack elongations instead (the self-sensing's share);
* "virtual, measured" (rt-diag's default) and "true, measured": the stack voltages the driver measured
  instead of the modelled command path;
* "eddy, measured": the eddy-current probes at the shaft, which the actuators reach only through the
  structure.

--noise off runs the grid without measurement noise (the noise's share). Prints a markdown table of the worst
magnitude and phase errors over the grid per column and how many cases were located at their ring; about a
minute on a 2-core VM.
"""

import argparse
import sys
import tempfile
from pathlib import Path

from diag.api import diagnose
from hil.config import RigConfig, overlay
from rt.session import run

SPEEDS = (8000.0, 10000.0)
UNBALANCES = ((57.0, -45.0), (74.0, 120.0), (103.0, 30.0))
SEEDS = (31, 32)
REFERENCE_SEED = 30
COLUMNS = {"virtual, command": ("virtual", "command"), "true, command": ("true", "command"),
           "virtual, measured": ("virtual", "measured"), "true, measured": ("true", "measured"),
           "eddy, measured": ("eddy_current", "measured")}


def cases():
    """(ring, g mm, deg, seed) of the 24 cases."""
    return [(ring, gmm, deg, seed) for ring in (1, 2, 3, 4) for gmm, deg in UNBALANCES for seed in SEEDS]


def record(path, ring, gmm, deg, seed, noise):
    """One closed-loop run over SPEEDS (FxLMS on) with ``gmm`` at ``deg`` on ring ``ring`` (gmm 0: the reference)."""
    config = overlay(RigConfig().replace("sim", noise=noise), pace="fast", steps_rpm=SPEEDS, dwell_s=6.0, seed=seed,
                     controller="fxlms", unbalances=({"plane": f"ring{ring}", "gmm": gmm, "deg": deg},))
    assert run(config, record=path, overwrite=True).exit_status == 0  # the tool's own output folder


def phase_error(found, deg):
    return (found - deg + 180.0) % 360.0 - 180.0


def budget(folder, noise=True, progress=lambda line: None):
    """{column: [(ring, gmm, deg, seed, result), ...]} over the grid."""
    reference = folder / "reference.h5"
    record(reference, 1, 0.0, 0.0, REFERENCE_SEED, noise)
    found = {label: [] for label in COLUMNS}
    grid = cases()
    for k, (ring, gmm, deg, seed) in enumerate(grid, start=1):
        progress(f"case {k} of {len(grid)}: {gmm:g} g mm at {deg:g} deg on ring {ring}, seed {seed}")
        path = folder / f"ring{ring}_{gmm:g}_{seed}.h5"
        record(path, ring, gmm, deg, seed, noise)
        for label, (sensors, voltages) in COLUMNS.items():
            result = diagnose(path, reference, method="ls", sensors=sensors, closed_loop=True, voltages=voltages)
            found[label].append((ring, gmm, deg, seed, result))
    return found


def print_table(found, noise, out=sys.stdout):
    print(f"Closed loop, {len(cases())} cases, noise {'on' if noise else 'off'}: worst over the grid", file=out)
    print("| sensors, voltages | worst magnitude error | worst phase error | located at the ring |", file=out)
    print("| --- | --- | --- | --- |", file=out)
    for label, rows in found.items():
        magnitude = max(abs(r["magnitude_gmm"] / gmm - 1.0) for _, gmm, _, _, r in rows)
        phase = max(abs(phase_error(r["phase_deg"], deg)) for _, _, deg, _, r in rows)
        located = sum(bool(r["located"]) and r["location"] == f"ring{ring}" for ring, _, _, _, r in rows)
        print(f"| {label} | {100 * magnitude:.2f} % | {phase:.2f} deg | {located} of {len(rows)} |", file=out)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/closed_loop_budget.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; non-zero when a run or a diagnosis failed.")
    parser.add_argument("--out", type=Path, help="keep the recordings in this folder (default: a temporary one)")
    parser.add_argument("--noise", choices=("on", "off"), default="on",
                        help="the sim's measurement noise (default on)")
    args = parser.parse_args(argv)
    noise = args.noise == "on"
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.out or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        found = budget(folder, noise, lambda line: print(line, file=sys.stderr, flush=True))
    print_table(found, noise)
    return 0


if __name__ == "__main__":
    sys.exit(main())
