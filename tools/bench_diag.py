"""rt-diag on a 178 s run-up against its reference, this tree beside another (BENCHMARKS.md, "Recording").

    python tools/bench_diag.py --baseline /tmp/before --work /tmp/bench_diag [--rounds 5]

Each tree records the documented pair into its own folder under `--work` (once: kept for later calls),
then `python -m diag.cli case.h5 --reference ref.h5` of each tree runs in turn, `--rounds` times after
one warm-up each (the warm-up compiles or loads the numba cache), and the wall times' medians and their
ratio are printed with the result lines, which must agree. `--baseline`: a checkout of another commit
(`git clone -q . /tmp/before && git -C /tmp/before checkout -q COMMIT`), run with this interpreter.
"""

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
RUN_UP = ["--driver", "sim", "--pace", "fast", "--ramp-rpm", "3000:9000:178", "--duration", "178", "--quiet"]
PAIR = {"case.h5": ["--unbalance", "plane=ring3,gmm=80,deg=40", "--seed", "4"],
        "ref.h5": ["--unbalance", "plane=ring3,gmm=0", "--seed", "5"]}


def in_tree(tree, module, *args, cwd):
    env = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          check=False)


def record(tree, folder):
    folder.mkdir(parents=True, exist_ok=True)
    for name, options in PAIR.items():
        if not (folder / name).exists():
            print(f"recording {folder / name} with {tree} ...", file=sys.stderr, flush=True)
            done = in_tree(tree, "rt.cli", *RUN_UP, *options, "--record", name, cwd=folder)
            if done.returncode != 0:
                raise SystemExit(f"bench_diag: recording {name} in {tree} failed: {done.stderr[-2000:]}")


def diagnose(tree, folder):
    start = time.perf_counter()
    done = in_tree(tree, "diag.cli", "case.h5", "--reference", "ref.h5", cwd=folder)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"bench_diag: rt-diag in {tree} failed: {done.stderr[-2000:]}")
    return elapsed, done.stdout.splitlines()[0]


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/bench_diag.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 measured; 1 a recording or rt-diag failed in a tree (its stderr follows); 2 bad flags.")
    parser.add_argument("--baseline", type=Path, required=True, help="a checkout of the commit to compare with")
    parser.add_argument("--work", type=Path, required=True, help="folder for the recordings (about 0.9 GB: the baseline's are float64)")
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)
    trees = {"baseline": args.baseline.resolve(), "this tree": HERE}
    folders = {label: args.work / label.replace(" ", "_") for label in trees}
    for label, tree in trees.items():
        record(tree, folders[label])
        diagnose(tree, folders[label])  # warm-up
    times = {label: [] for label in trees}
    results = {}
    for _ in range(args.rounds):
        for label, tree in trees.items():
            elapsed, results[label] = diagnose(tree, folders[label])
            times[label].append(elapsed)
    for label in trees:
        print(f"{label}: median {statistics.median(times[label]):.2f} s of {len(times[label])} "
              f"({', '.join(f'{t:.2f}' for t in times[label])}); {results[label]}")
    print(f"this tree / baseline: {statistics.median(times['this tree']) / statistics.median(times['baseline']):.2f}")


if __name__ == "__main__":
    main()
