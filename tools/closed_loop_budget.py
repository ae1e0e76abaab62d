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

--noise off runs the grid without measurement noise (the noise's share). --fit-amplitudes states the sine
amplitudes the self-sensing's ellipse table is fitted at ([selfsense].fit_amplitudes_v; "closed-loop" for rows
down to 0.5 V, where FxLMS holds the driven stacks): the self-sensing's share, and its fix. --sampling
ideal reads every sample as the diagnosis did before 2026-12-21, with no hold between the commands and the samples
(the hold's share). --stack-force charge runs the plant with each stack's force following its polarisation
charge ([sim] stack_force; the play operators' hysteresis in the stroke, as a real stack's) instead of its
voltage, and adds each column diagnosed as if the force followed the voltage (rt-diag --stack-force voltage;
the others take the recording's, as rt-diag does). --controller off runs the same grid open loop (no controller, diagnosed without eq. 5.36; the
columns are then the sensors alone). Prints a markdown table of the worst magnitude and phase errors over the
grid per column and how many cases were located at their ring; one to two and a half minutes on a 2-core VM
(--stack-force charge diagnoses every case twice).

--link can (or serial) runs four of the grid's cases (one per ring) over the virtual CAN bus at 5 kHz (or a
pseudo-terminal at 2 kHz) instead, the fake DAQ running the plant in lockstep, against a reference over the
same link, and prints each case's estimate from the self-sensed displacements with both voltage sources;
about two minutes.
"""

import argparse
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from diag.api import diagnose
from diag.phasors import operating_points
from diag.recording import phasor_windows
from hil.config import CLOSED_LOOP_FIT_AMPLITUDES_V, FIT_AMPLITUDES_V, DAQ_SAMPLINGS, RigConfig, overlay
from rt.links import can_setup, fake_daq_for, run_against, serial_config
from hil.stack_stroke import STACK_FORCES
from rt.session import run

SPEEDS = (8000.0, 10000.0)
UNBALANCES = ((57.0, -45.0), (74.0, 120.0), (103.0, 30.0))
SEEDS = (31, 32)
REFERENCE_SEED = 30
COLUMNS = {"virtual, command": ("virtual", "command", None), "true, command": ("true", "command", None),
           "virtual, measured": ("virtual", "measured", None), "true, measured": ("true", "measured", None),
           "eddy, measured": ("eddy_current", "measured", None)}  # None: each recording's own stack force
OPEN_LOOP_COLUMNS = {"virtual": ("virtual", None, None), "true": ("true", None, None),
                     "eddy": ("eddy_current", None, None)}
CONTROLLERS = ("fxlms", "off")


@dataclass(frozen=True)
class Setting:
    """What every run of a budget shares: the sim's noise, the self-sensing table's fit amplitudes (V), the
    recording's [driver] sampling (how the diagnosis takes its samples; the run does not use it), what drives
    the plant's stack force, and the controller ("fxlms" or "off")."""

    noise: bool = True
    amplitudes: tuple = FIT_AMPLITUDES_V
    sampling: str = "held"
    stack_force: str = "voltage"
    controller: str = "fxlms"

    @property
    def closed_loop(self):
        return self.controller != "off"

    @property
    def columns(self):
        """{label: (sensors, voltages, the stack force the diagnosis takes)}."""
        if not self.closed_loop:
            return OPEN_LOOP_COLUMNS
        if self.stack_force == "voltage":
            return COLUMNS
        return {**COLUMNS, **{f"{label}, force taken as the voltage's": (sensors, voltages, "voltage")
                              for label, (sensors, voltages, _) in COLUMNS.items()}}


LINK_CASES = ((1, 57.0, -45.0, 31), (2, 74.0, 120.0, 32), (3, 103.0, 30.0, 31), (4, 57.0, -45.0, 32))
DWELL_S = 6.0


def cases():
    """(ring, g mm, deg, seed) of the 24 cases."""
    return [(ring, gmm, deg, seed) for ring in (1, 2, 3, 4) for gmm, deg in UNBALANCES for seed in SEEDS]


def record(path, ring, gmm, deg, seed, setting):
    """One run over SPEEDS (the ``setting``'s controller) with ``gmm`` at ``deg`` on ring ``ring`` (gmm 0: the
    reference)."""
    config = overlay(RigConfig().replace("sim", noise=setting.noise, stack_force=setting.stack_force)
                     .replace("selfsense", fit_amplitudes_v=setting.amplitudes)
                     .replace("driver", sampling=setting.sampling), pace="fast", steps_rpm=SPEEDS, dwell_s=DWELL_S,
                     seed=seed, controller=setting.controller,
                     unbalances=({"plane": f"ring{ring}", "gmm": gmm, "deg": deg},))
    assert run(config, record=path, overwrite=True).exit_status == 0  # the tool's own output folder


def link_points(link, ring, gmm, deg, seed, amplitudes, voltages, stack_force="voltage"):
    """(model, {voltages: operating points}) of one closed-loop run over ``link`` ("can": the virtual CAN bus at
    5 kHz; "serial": a pseudo-terminal at 2 kHz), the fake DAQ running the plant in lockstep."""
    seconds = len(SPEEDS) * DWELL_S
    sections = dict(loop={"duration_s": seconds + 1.0, "ring_seconds": seconds + 2.0}, controller={"mode": "fxlms"},
                    selfsense={"fit_amplitudes_v": tuple(amplitudes)},
                    sim={"steps_rpm": list(SPEEDS), "dwell_s": DWELL_S, "seed": seed, "stack_force": stack_force,
                         "unbalances": [{"plane": f"ring{ring}", "gmm": gmm, "deg": deg}]})
    if link == "can":
        cfg = can_setup(**sections)
        daq = fake_daq_for(cfg, pace="lockstep")
    else:  # the DAQ opens the pseudo-terminal the rig PC then names
        daq = fake_daq_for(serial_config("", **sections), pace="lockstep")
        cfg = serial_config(daq.device, **sections)
    setup, rows, summary, _ = run_against(cfg, daq)
    if summary["faults"] or summary["link"]["samples_lost"]:
        raise RuntimeError(f"the {link} run of ring {ring}, seed {seed} did not run clean: faults {summary['faults']}, "
                           f"{summary['link']['samples_lost']} samples lost")
    columns = list(setup.ring.columns)
    points = {source: operating_points(phasor_windows(rows, columns, setup.config, "virtual", 16, setup.rotor,
                                                      voltages=source), bin_rpm=100.0, max_spread_rpm=10.0)[0]
              for source in voltages}
    return setup.rotor, points


def link_budget(link, amplitudes, progress=lambda line: None, stack_force="voltage"):
    """[(ring, gmm, deg, seed, {voltages: result}), ...] of LINK_CASES over ``link``."""
    sources = ("measured", "command")
    progress(f"reference over {link}")
    _, reference = link_points(link, 1, 0.0, 0.0, REFERENCE_SEED, amplitudes, sources, stack_force)
    found = []
    for k, (ring, gmm, deg, seed) in enumerate(LINK_CASES, start=1):
        progress(f"{link} case {k} of {len(LINK_CASES)}: {gmm:g} g mm at {deg:g} deg on ring {ring}, seed {seed}")
        rotor, points = link_points(link, ring, gmm, deg, seed, amplitudes, sources, stack_force)
        found.append((ring, gmm, deg, seed, {
            source: diagnose(points[source], reference[source], model=rotor, method="ls", closed_loop=True)
            for source in sources}))
    return found


def print_link_table(link, found, amplitudes, out=sys.stdout, stack_force="voltage"):
    where = {"can": "the virtual CAN bus at 5 kHz", "serial": "the serial link at 2 kHz"}[link]
    print(f"Closed loop over {where}, self-sensed displacements, table fitted at "
          f"{', '.join(f'{a:g}' for a in amplitudes)} V{force_words(stack_force)}", file=out)
    print("| case | voltages | estimate | magnitude error | phase error | location |", file=out)
    print("| --- | --- | --- | --- | --- | --- |", file=out)
    for ring, gmm, deg, seed, results in found:
        for source, r in results.items():
            located = f"{r['location']}{'' if r['located'] else ' (not located)'}"
            print(f"| ring {ring}, {gmm:g} g mm at {deg:g} deg, seed {seed} | {source} | {r['magnitude_gmm']:.2f} g mm "
                  f"at {r['phase_deg']:.2f} deg | {100 * (r['magnitude_gmm'] / gmm - 1.0):+.2f} % | "
                  f"{phase_error(r['phase_deg'], deg):+.2f} deg | {located} |", file=out)


def phase_error(found, deg):
    return (found - deg + 180.0) % 360.0 - 180.0


def budget(folder, setting=Setting(), progress=lambda line: None):
    """{column: [(ring, gmm, deg, seed, result), ...]} over the grid."""
    reference = folder / "reference.h5"
    record(reference, 1, 0.0, 0.0, REFERENCE_SEED, setting)
    found = {label: [] for label in setting.columns}
    grid = cases()
    for k, (ring, gmm, deg, seed) in enumerate(grid, start=1):
        progress(f"case {k} of {len(grid)}: {gmm:g} g mm at {deg:g} deg on ring {ring}, seed {seed}")
        path = folder / f"ring{ring}_{gmm:g}_{seed}.h5"
        record(path, ring, gmm, deg, seed, setting)
        for label, (sensors, voltages, stack_force) in setting.columns.items():
            by_source = {"voltages": voltages} if setting.closed_loop else {}
            result = diagnose(path, reference, method="ls", sensors=sensors, closed_loop=setting.closed_loop,
                              stack_force=stack_force, **by_source)
            found[label].append((ring, gmm, deg, seed, result))
    return found


def force_words(stack_force):
    return ", stack force from the charge" if stack_force == "charge" else ""


def print_table(found, setting=Setting(), out=sys.stdout):
    loop = "Closed loop" if setting.closed_loop else "Open loop"
    print(f"{loop}, {len(cases())} cases, noise {'on' if setting.noise else 'off'}, self-sensing table fitted at "
          f"{', '.join(f'{a:g}' for a in setting.amplitudes)} V, DAQ sampling {setting.sampling}"
          f"{force_words(setting.stack_force)}: worst over the grid", file=out)
    print(f"| {'sensors, voltages' if setting.closed_loop else 'sensors'} | worst magnitude error | worst phase error "
          "| located at the ring |", file=out)
    print("| --- | --- | --- | --- |", file=out)
    for label, rows in found.items():
        magnitude = max(abs(r["magnitude_gmm"] / gmm - 1.0) for _, gmm, _, _, r in rows)
        phase = max(abs(phase_error(r["phase_deg"], deg)) for _, _, deg, _, r in rows)
        located = sum(bool(r["located"]) and r["location"] == f"ring{ring}" for ring, _, _, _, r in rows)
        print(f"| {label} | {100 * magnitude:.2f} % | {phase:.2f} deg | {located} of {len(rows)} |", file=out)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/closed_loop_budget.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; 2 a bad argument; another non-zero status when a "
                                            "run or a diagnosis failed.")
    parser.add_argument("--out", type=Path, help="keep the recordings in this folder (default: a temporary one)")
    parser.add_argument("--noise", choices=("on", "off"), default="on",
                        help="the sim's measurement noise (default on)")
    parser.add_argument("--fit-amplitudes", type=fit_amplitudes, default=FIT_AMPLITUDES_V, metavar="V,V,...",
                        help="the self-sensing table's fit amplitudes in V, strictly increasing, or closed-loop "
                             f"({', '.join(f'{a:g}' for a in CLOSED_LOOP_FIT_AMPLITUDES_V)}); default the loop's "
                             f"({', '.join(f'{a:g}' for a in FIT_AMPLITUDES_V)})")
    parser.add_argument("--sampling", choices=DAQ_SAMPLINGS, default="held",
                        help="how the diagnosis takes the DAQ's samples ([driver] sampling; default held, the "
                             "sim's: each command held over a sample, every channel sampled at the end of the "
                             "hold; ideal: every sample a continuous signal's, as before 2026-12-21)")
    parser.add_argument("--link", choices=("sim", "can", "serial"), default="sim",
                        help="sim: the grid through the sim driver (default); can, serial: four cases over the "
                             "virtual CAN bus at 5 kHz or a pseudo-terminal at 2 kHz")
    parser.add_argument("--stack-force", choices=STACK_FORCES, default="voltage",
                        help="what drives the plant's stack force ([sim] stack_force; default voltage; charge: the "
                             "stack's polarisation charge, with the play operators' hysteresis)")
    parser.add_argument("--controller", choices=CONTROLLERS, default="fxlms",
                        help="fxlms (default) or off: the grid open loop, diagnosed without eq. 5.36 (the sim only)")
    args = parser.parse_args(argv)
    setting = Setting(args.noise == "on", args.fit_amplitudes, args.sampling, args.stack_force, args.controller)
    progress = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    if args.link != "sim":
        given = [flag for flag, stated in (("--out", args.out), ("--noise off", not setting.noise),
                                           ("--sampling", args.sampling != "held"),
                                           ("--controller off", not setting.closed_loop)) if stated]
        if given:
            parser.error(f"--link {args.link} keeps no recordings and runs closed loop with noise and the fake DAQ's "
                         f"voltage samples: {', '.join(given)} {'is' if len(given) == 1 else 'are'} for the sim")
        print_link_table(args.link, link_budget(args.link, args.fit_amplitudes, progress, args.stack_force),
                         args.fit_amplitudes, stack_force=args.stack_force)
        return 0
    if args.out is not None and (args.out.exists() and not args.out.is_dir() or not args.out.parent.is_dir()):
        parser.error(f"--out {args.out}: " + ("is a file, not a folder" if args.out.exists()
                                              else f"its parent folder {args.out.parent} does not exist"))
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.out or Path(scratch)
        folder.mkdir(exist_ok=True)
        found = budget(folder, setting, progress)
    print_table(found, setting)
    return 0


def fit_amplitudes(text):
    """--fit-amplitudes: "closed-loop" or comma-separated voltages, each > 0, strictly increasing."""
    if text == "closed-loop":
        return CLOSED_LOOP_FIT_AMPLITUDES_V
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give closed-loop or voltages separated by commas") from None
    if not all(math.isfinite(v) and v > 0 for v in values) or any(b <= a for a, b in zip(values, values[1:])):
        raise argparse.ArgumentTypeError(f"{text!r}: the voltages must be finite, > 0 and strictly increasing")
    return values


if __name__ == "__main__":
    sys.exit(main())
