"""The lowest modes of a large shaft, sparse against dense: time, peak memory and agreement.

Usage:

    python tools/bench_sparse_modes.py [--elements 5000] [--dense-elements 1000] [--gyroscopic-dense-elements 200]
                                       [--modes 20] [--speeds-rpm 0,10000] [--limit-kb 6000000]

The shipped long_shaft preset (a 2 m steel shaft on two bearings) with its [[shaft]] subdivided
into --elements beam elements: each case runs in a child process of its own, so its peak resident
memory (ru_maxrss) is its own, and the sparse case under an address-space limit of --limit-kb
(ulimit -v). The child builds the model and solves the lowest --modes modes at each speed; the wall
time is the child's, imports excluded. Against dense LAPACK: at --dense-elements the undamped,
non-spinning shaft (sparse shift-invert against eigh of K and M), and at --gyroscopic-dense-elements
the damped shaft at every speed (against eig of the whole first-order pencil, whose cost grows with the
cube of the size: 69 s at 200 elements on a 2-core EPYC, BENCHMARKS.md); the largest relative difference of
the frequencies printed. Prints a Markdown table; nothing is written.
"""

import argparse
import json
import resource
import subprocess
import sys

import numpy as np
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, resource, sys, time, tomllib
import numpy as np
import scipy.linalg
from hil.presets import preset_path
from hil.rotor import RotorModel
from hil.spec import parse_spec

elements, modes, speeds, how = json.loads(sys.argv[1])
document = tomllib.loads(preset_path("long_shaft").read_text())
document["shaft"][0]["elements"] = elements
document["bearings"][1]["node"] = elements
if how.startswith("undamped"):  # the symmetric problem K - w^2 M: no damping, no spin
    document["damping"] = {"alpha_per_s": 0.0, "beta_s": 0.0}
    for bearing in document["bearings"]:
        bearing["cyy"] = bearing["czz"] = 0.0
    speeds = [0.0]
began = time.perf_counter()
rotor = RotorModel(parse_spec(document))
if how == "dense":
    rows = [[m.frequency_hz for m in rotor.modes(s)[:modes]] for s in speeds]
elif how == "undamped dense":
    values = scipy.linalg.eigh(rotor.K, rotor.M, eigvals_only=True, subset_by_index=[0, modes - 1])
    rows = [list(np.sqrt(values) / (2 * np.pi))]
else:
    rows = [[m.frequency_hz for m in rotor._sparse_modes(s * 2 * np.pi / 60, modes)] for s in speeds]
print(json.dumps({"seconds": time.perf_counter() - began, "dof": rotor.n_dof, "frequencies_hz": rows,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""


def child(elements, modes, speeds, how, limit_kb=None):
    """Run one case in a child process; returns its JSON result (seconds, dof, frequencies_hz
    per speed, peak_mb: the child's own ru_maxrss)."""
    def limit():
        if limit_kb:
            resource.setrlimit(resource.RLIMIT_AS, (limit_kb * 1024, limit_kb * 1024))
    done = subprocess.run([sys.executable, "-c", CHILD, json.dumps([elements, modes, speeds, how])],
                          capture_output=True, cwd=ROOT, preexec_fn=limit, text=True)
    if done.returncode != 0:
        print(f"the {how} case at {elements} elements failed: {done.stderr.strip()[-500:]}",
              file=sys.stderr)
        raise SystemExit(1)
    return json.loads(done.stdout)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/bench_sparse_modes.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 measured; 2 bad flags; 1 a case failed.")
    parser.add_argument("--elements", type=int, default=5000, help="the large shaft (default: %(default)s)")
    parser.add_argument("--dense-elements", type=int, default=1000,
                        help="where sparse and dense are compared (default: %(default)s; 0: not compared)")
    parser.add_argument("--gyroscopic-dense-elements", type=int, default=200,
                        help="where the damped, spinning pencil is compared with LAPACK's dense eig at every speed "
                             "(default: %(default)s: 69 s on a 2-core EPYC, growing with the cube; 0: not compared)")
    parser.add_argument("--modes", type=int, default=20, help="lowest modes per speed (default: %(default)s)")
    parser.add_argument("--speeds-rpm", default="0,10000", help="comma-separated speeds (default: %(default)s)")
    parser.add_argument("--limit-kb", type=int, default=6_000_000,
                        help="address-space limit of the sparse large case, kB (default: %(default)s; 0: none)")
    args = parser.parse_args(argv)
    try:
        speeds = [float(v) for v in args.speeds_rpm.split(",")]
    except ValueError:
        parser.error(f"--speeds-rpm must be comma-separated numbers, got {args.speeds_rpm!r}")
    if args.elements < 1 or min(args.dense_elements, args.gyroscopic_dense_elements, args.limit_kb) < 0 or args.modes < 1:
        parser.error("--elements and --modes must be >= 1; --dense-elements, --gyroscopic-dense-elements and "
                     "--limit-kb >= 0")
    print("| case | elements | DOF | modes x speeds | wall (s) | peak RSS (MB) |")
    print("| --- | --- | --- | --- | --- | --- |")
    compared = []

    def compare(elements, sparse_how, dense_how, label):
        runs = [child(elements, args.modes, speeds, how) for how in (sparse_how, dense_how)]
        for name, run in zip((sparse_how, label), runs):
            print(f"| {name} | {elements} | {run['dof']} | {args.modes} x {len(run['frequencies_hz'])} | "
                  f"{run['seconds']:.2f} | {run['peak_mb']:.0f} |", flush=True)
        a, b = (np.array(run["frequencies_hz"]) for run in runs)
        compared.append((label, elements, float(np.max(np.abs(a - b) / b))))
    if args.dense_elements:
        compare(args.dense_elements, "undamped sparse", "undamped dense", "undamped dense (LAPACK eigh of K, M)")
    if args.gyroscopic_dense_elements:
        compare(args.gyroscopic_dense_elements, "sparse", "dense", "dense (LAPACK eig of the whole pencil)")
    large = child(args.elements, args.modes, speeds, "sparse", limit_kb=args.limit_kb or None)
    limit = f", ulimit -v {args.limit_kb}" if args.limit_kb else ""
    print(f"| sparse{limit} | {args.elements} | {large['dof']} | {args.modes} x {len(speeds)} | "
          f"{large['seconds']:.2f} | {large['peak_mb']:.0f} |")
    for label, elements, difference in compared:
        print(f"\nlargest relative difference of the frequencies, sparse against {label} at {elements} elements: "
              f"{difference:.2e}")
    print(f"lowest frequencies at {args.elements} elements, {speeds[0]:g} rpm (Hz): "
          + ", ".join(f"{f:.3f}" for f in large["frequencies_hz"][0][:6]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
