"""How close the HIL plant's reduced model is to the full FE model, per rig: the FRF table of docs/rotor-model.md.

Usage: `python tools/reduction_table.py [SPEC ...] [--max-mode-hz SPEC=HZ ...]`; prints one markdown row
per spec and reduction (the plant's default, [sim] truncated_modes = "auto", and the other beside it).
SPEC is a preset name or a rotor spec's TOML path (default: the three HP-rotor variants and the IMS
preset).

What is compared: :meth:`hil.reduced.ReducedModel.frf` (the model the plant steps; tests/hil/test_reduced_model.py
holds the plant's kernel arrays to it) against dense solves of the full dynamic stiffness, at every output
(every sensor and every stack's elongation):
- from every stack's voltage over 5-400 Hz at rest, at half and at the top of the spec's speed range;
- from an unbalance at every plane, the synchronous response over 10-100 % of the top speed (40 speeds).
Each cell is the worst over its paths of |H_reduced - H_full| / |H_full| where |H_full| is at least 10 % of
that path's largest value over the sweep (a relative error means nothing at an anti-resonance's zero), and
in brackets the worst |H_reduced - H_full| / that largest value anywhere in the sweep.
"""

import argparse
import sys
import time

import numpy as np

from hil.plant import STABLE_MODE_FRACTION, default_max_mode_hz
from hil.presets import resolve_spec
from hil.reduced import ReducedModel
from hil.rotor import load_spec

DEFAULT_SPECS = ("hp_rotor", "hp_rotor_parallel", "hp_rotor_suspension", "ims_testbench")
BAND_HZ = np.arange(5.0, 401.0, 5.0)
SPEED_FRACTIONS = np.linspace(0.1, 1.0, 40)
FLOOR = 0.1  # of a path's largest value: where the relative error is read
RATE_HZ = 10_000.0  # the loop rate the table is for (the default)


def path_errors(reduced, full):
    """(worst relative where |full| >= FLOOR x its path's peak, worst relative to the peak) over (points, o, k)."""
    peak = np.abs(full).max(axis=0)
    moving = peak > 0  # a path that is zero all through (y to z at rest) has nothing to be off from
    difference = np.abs(reduced - full)
    read = (np.abs(full) >= FLOOR * peak) & moving
    relative = np.where(read, difference / np.where(read, np.abs(full), 1.0), 0.0).max()
    of_peak = (difference.max(axis=0)[moving] / peak[moving]).max()
    return relative, of_peak


def voltage_errors(rotor, reduced, speed_rpm):
    inputs = np.column_stack([rotor.actuator_input(a) for a in rotor.actuator_names])
    full = np.array([reduced.outputs @ np.linalg.solve(rotor.dynamic_stiffness(speed_rpm, f), inputs) for f in BAND_HZ])
    return path_errors(reduced.frf(inputs, BAND_HZ, speed_rpm), full)


def unbalance_errors(rotor, reduced, top_rpm):
    planes = [p.name for p in rotor.spec.unbalance_planes]
    approx, full = [], []
    for speed in SPEED_FRACTIONS * top_rpm:
        forces = np.column_stack([rotor.unbalance_force(plane, 1.0, 0.0, speed) for plane in planes])
        full.append(reduced.outputs @ np.linalg.solve(rotor.dynamic_stiffness(speed), forces))
        # the reduced model is real: a complex force is its real and imaginary parts' responses
        parts = reduced.frf(np.hstack([forces.real, forces.imag]), [speed / 60.0], speed)[0]
        approx.append(parts[:, :len(planes)] + 1j * parts[:, len(planes):])
    return path_errors(np.array(approx), np.array(full))


def cell(errors):
    relative, of_peak = errors
    return f"{100 * relative:.2f} % ({100 * of_peak:.2f} %)"


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/reduction_table.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; 2 bad flags or a spec that does not load.")
    parser.add_argument("specs", nargs="*", metavar="SPEC", help=f"preset names or TOML paths (default: "
                                                                 f"{' '.join(DEFAULT_SPECS)})")
    parser.add_argument("--max-mode-hz", action="append", default=[], metavar="SPEC=HZ",
                        help="the modes a spec's plant keeps (as [sim] max_mode_hz at 10 kHz: 0 or unset is "
                             "2500 Hz, at most 4000 Hz); repeat per spec")
    args = parser.parse_args(argv)
    limits = {}
    highest_hz = STABLE_MODE_FRACTION * RATE_HZ
    for item in args.max_mode_hz:
        name, _, value = item.partition("=")
        try:
            limits[name] = float(value)
        except ValueError:
            parser.error(f"--max-mode-hz wants SPEC=HZ, got {item!r}")
        if not 0.0 <= limits[name] <= highest_hz:  # NaN fails too
            parser.error(f"--max-mode-hz {item!r}: HZ must lie in 0..{highest_hz:g} (0: the default; above, the "
                         f"plant's RK4 step at {RATE_HZ:g} Hz is unstable)")
    specs = args.specs or list(DEFAULT_SPECS)
    unknown = sorted(set(limits) - set(specs))
    if unknown:
        parser.error(f"--max-mode-hz names {unknown[0]!r}, which is not among the specs ({', '.join(specs)})")
    rotors = {}
    for name in specs:  # every spec loads, and reduces, before the table starts
        try:
            rotors[name] = load_spec(resolve_spec(name))
            ReducedModel(rotors[name], limits.get(name) or default_max_mode_hz(RATE_HZ))
        except (OSError, ValueError) as error:
            print(f"reduction_table: {name}: {error}", file=sys.stderr)
            return 2
    print("| spec | modes kept | reduction | voltages at rest | at half speed | at top speed | unbalances, synchronous |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, rotor in rotors.items():
        top_rpm = rotor.spec.limits.speed_range_rpm(rotor.spec.adc)[1]
        max_mode_hz = limits.get(name) or default_max_mode_hz(RATE_HZ)
        started = time.monotonic()
        default_coupled = ReducedModel(rotor, max_mode_hz).coupled
        for mode in ("auto", "static" if default_coupled else "coupled"):  # the default, and the other beside it
            reduced = ReducedModel(rotor, max_mode_hz, truncated_modes=mode)
            label = f"{'coupled' if reduced.coupled else 'static'}{' (default)' if mode == 'auto' else ''}"
            cells = [cell(voltage_errors(rotor, reduced, s)) for s in (0.0, 0.5 * top_rpm, top_rpm)]
            cells.append(cell(unbalance_errors(rotor, reduced, top_rpm)))
            print(f"| {name} | {reduced.modes_kept} (<= {max_mode_hz:g} Hz) | {label} | " + " | ".join(cells) + " |",
                  flush=True)
        print(f"reduction_table: {name} in {time.monotonic() - started:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
