"""How far this tree's recordings are from another tree's: the IMS regression runs in both, column by column.

Usage:

    git clone -q . /tmp/before && git -C /tmp/before checkout -q <commit>   # the build to compare with
    python tools/compare_recordings.py --baseline /tmp/before
    python tools/compare_recordings.py --baseline /tmp/before --write-reference ims_reference.npz

Runs the two fixed-seed runs of `tests/rt/test_ims_regression.py` (controller off for 1 s and
PPF + FxLMS for 2 s, seed 3, pace fast) in a fresh process per tree and prints, per run, whether the
rows are bit-identical and the largest difference of each column relative to that column's largest
magnitude (the worst six). `--write-reference PATH` also writes the baseline's rows in the form
that test reads (every 100th row, the stop ramp's rows, each column's largest magnitude); nothing
else is written but temporary files.
"""

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]
RUNS = {"off": 1.0, "ppf+fxlms": 2.0}
PROBE = r"""
import sys, numpy as np
from rt import loop
from rt.build import build
try:
    from hil.config import RigConfig
except ImportError:  # a tree from before the rig config moved to hil/
    from rt.config import RigConfig
out = {}
for controller, duration_s in ((c, float(d)) for c, d in (a.split("=") for a in sys.argv[2:])):
    config = (RigConfig().replace("loop", pace="fast", duration_s=duration_s, ring_seconds=duration_s + 1.0)
              .replace("sim", seed=3).replace("controller", mode=controller))
    setup = build(config)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    if lost:
        raise SystemExit(f"{controller}: the ring lost {lost} rows")
    out[controller] = rows
    out[controller + " columns"] = np.array(setup.layout.ring_columns)
np.savez(sys.argv[1], **out)
"""


def record(tree, path):
    done = subprocess.run([sys.executable, "-c", PROBE, str(path)] + [f"{c}={d}" for c, d in RUNS.items()],
                          capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(tree)}, cwd=tree)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
        raise SystemExit(f"compare_recordings: the runs failed in {tree}: {last}")
    with np.load(path) as recorded:
        return {key: recorded[key] for key in recorded.files}


STOP_RAMP_TICKS = 26  # the loop's stop ramp after the run's last tick
BASE_COLUMNS = 30  # the stacks' columns the regression reference holds (the spec sensors' come after them)


def write_reference(recorded, path):
    """The reference tests/rt/test_ims_regression.py reads, from one tree's recordings."""
    out = {"columns": recorded["off columns"][:BASE_COLUMNS]}
    for controller in RUNS:
        rows = recorded[controller][:, :BASE_COLUMNS]
        ticks = np.union1d(np.arange(0, rows.shape[0], 100), np.arange(rows.shape[0] - STOP_RAMP_TICKS, rows.shape[0]))
        name = controller.replace("+", "_")
        out[f"{name}_ticks"] = ticks
        out[f"{name}_rows"] = rows[ticks]
        out[f"{name}_column_max"] = np.nanmax(np.abs(rows), axis=0)
        out[f"{name}_shape"] = np.array(rows.shape)
    np.savez_compressed(path, **out)


def main():
    parser = argparse.ArgumentParser(prog="python tools/compare_recordings.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 compared; 1 the runs failed in a tree or a path is wrong (one line); 2 bad flags.")
    parser.add_argument("--baseline", type=Path, required=True, help="the source tree to compare with")
    parser.add_argument("--write-reference", type=Path, metavar="PATH",
                        help="also write the baseline's rows as the IMS regression test's reference (.npz)")
    args = parser.parse_args()
    if args.write_reference is not None and not args.write_reference.parent.is_dir():
        raise SystemExit(f"compare_recordings: {args.write_reference.parent} is not a folder")
    if not (args.baseline / "rt" / "loop.py").is_file():
        raise SystemExit(f"compare_recordings: {args.baseline} is not a rotorsense source tree (no rt/loop.py)")
    with tempfile.TemporaryDirectory() as folder:
        print("recording in the baseline tree, then in this one ...", file=sys.stderr, flush=True)
        baseline = record(args.baseline, Path(folder) / "baseline.npz")
        this = record(HERE, Path(folder) / "this.npz")
        if args.write_reference is not None:
            write_reference(baseline, args.write_reference)
            print(f"wrote {args.write_reference}", file=sys.stderr)
        for controller in RUNS:
            old, new = baseline[controller], this[controller]
            columns = [c for c in this[controller + " columns"] if c in list(baseline[controller + " columns"])]
            if old.shape[0] != new.shape[0] or not columns:
                print(f"{controller}: the recordings differ in rows or share no column ({old.shape} and {new.shape})")
                continue
            left_out = [c for c in this[controller + " columns"] if c not in columns]
            old = old[:, [list(baseline[controller + " columns"]).index(c) for c in columns]]
            new = new[:, [list(this[controller + " columns"]).index(c) for c in columns]]
            if left_out:  # columns one tree records and the other does not (the spec sensors, added later)
                print(f"{controller}: compared the {len(columns)} columns both record; only this tree records "
                      f"{', '.join(left_out)}")
            scale = np.nanmax(np.abs(old), axis=0)
            scale[scale == 0] = 1.0
            relative = np.nanmax(np.abs(new - old), axis=0) / scale
            worst = np.argsort(relative)[::-1][:6]
            verdict = "bit-identical" if np.array_equal(old, new, equal_nan=True) else "differ"
            print(f"{controller} ({old.shape[0]} rows): {verdict}; largest difference relative to the column's "
                  f"largest magnitude: " + ", ".join(f"{columns[i]} {relative[i]:.1e}" for i in worst))


if __name__ == "__main__":
    main()
