"""Tick cost of this source tree against another one (an earlier commit), side by side in alternating runs.

Usage:

    git clone -q . /tmp/before && git -C /tmp/before checkout -q <commit>   # the build to compare with
    python tools/bench_ab.py --baseline /tmp/before [--rounds 9] [--ticks 50000]
    python tools/bench_ab.py --baseline /tmp/before --cli [--duration 10]

`--cli` times the command a user runs instead: `rt-loop --driver sim --pace fast --duration D
--controller ppf+fxlms` (the IMS preset at its default 8000 rpm) in each tree, and reports the
real-time factor and the median tick compute time of its summary.

Each round starts one fresh process per tree, in alternating order: it builds the IMS preset's loop
(sim driver, 8000 rpm, PPF + FxLMS 2x2 on, pace fast), compiles it (numba's cache of that tree), then
times the compiled `run_loop` over `--ticks` ticks three times and reports the fastest. The table gives
the median over rounds of the per-tick cost and the ratio this / baseline, with the spread. Nothing is
written; both trees' numba caches live in their own `__pycache__` folders.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
PROBE = r"""
import json, os, sys, time
from rt.build import build
if os.path.exists("hil/config.py"):  # run in the tree itself: its own config module, wherever it lives
    from hil.config import RigConfig
else:  # a tree from before the rig config moved to hil/
    from rt.config import RigConfig
ticks = int(sys.argv[1])
config = (RigConfig().replace("loop", pace="fast", duration_s=ticks / 10_000.0)
          .replace("controller", mode="ppf+fxlms"))
warm = build(config.replace("loop", duration_s=0.01))
warm.kernel(*warm.kernel_args())  # compiled (or loaded from the cache) before timing
times = []
for _ in range(3):
    setup = build(config)
    args = setup.kernel_args()
    began = time.perf_counter()
    setup.kernel(*args)
    times.append((time.perf_counter() - began) / ticks)
print(json.dumps({"tick_us": min(times) * 1e6}))
"""


def measure_cli(tree, duration_s):
    """(real-time factor, compute p50 us) of one rt-loop --pace fast run in ``tree``."""
    with tempfile.TemporaryDirectory() as folder:
        summary = Path(folder) / "summary.json"
        done = subprocess.run([sys.executable, "-m", "rt.cli", "--driver", "sim", "--pace", "fast", "--duration",
                               str(duration_s), "--controller", "ppf+fxlms", "--summary-json", str(summary)],
                              capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(tree)}, cwd=tree)
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
            raise SystemExit(f"bench_ab: rt-loop failed in {tree}: {last}")
        result = json.loads(summary.read_text())
    return result["realtime_factor"], result["compute_time_us"]["p50"]


def measure(tree, ticks):
    done = subprocess.run([sys.executable, "-c", PROBE, str(ticks)], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(tree)}, cwd=tree)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
        raise SystemExit(f"bench_ab: the probe failed in {tree}: {last}")
    return json.loads(done.stdout.strip().splitlines()[-1])["tick_us"]


def main():
    parser = argparse.ArgumentParser(prog="python tools/bench_ab.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 measured; 1 a run or the probe failed, or --baseline is not a rotorsense tree (one line).")
    parser.add_argument("--baseline", type=Path, required=True, help="the source tree to compare with")
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--ticks", type=int, default=50_000)
    parser.add_argument("--cli", action="store_true", help="time rt-loop --pace fast itself (module docstring)")
    parser.add_argument("--duration", type=float, default=10.0, help="--cli: seconds of loop time per run")
    args = parser.parse_args()
    if not (args.baseline / "rt" / "loop.py").is_file():
        raise SystemExit(f"bench_ab: {args.baseline} is not a rotorsense source tree (no rt/loop.py)")
    if args.cli:
        return compare_cli(args)
    results = alternate(args, lambda tree: measure(tree, args.ticks), lambda us: f"{us:.3f} us")
    ratios = [t / b for t, b in zip(results["this"], results["baseline"])]
    print("| build | tick us, median | min | max |")
    print("| --- | --- | --- | --- |")
    for name in ("baseline", "this"):
        values = results[name]
        print(f"| {name} | {statistics.median(values):.3f} | {min(values):.3f} | {max(values):.3f} |")
    print(f"\nthis / baseline per round: median {statistics.median(ratios):.3f} "
          f"(min {min(ratios):.3f}, max {max(ratios):.3f}) over {args.rounds} rounds of {args.ticks} ticks")


def alternate(args, measure_one, shown):
    """{"baseline": [...], "this": [...]}: ``measure_one(tree)`` per tree and round, the order alternating."""
    results = {"baseline": [], "this": []}
    for round_ in range(args.rounds):
        order = [("baseline", args.baseline), ("this", HERE)]
        for name, tree in order if round_ % 2 == 0 else order[::-1]:
            results[name].append(measure_one(tree))
        print(f"round {round_ + 1}/{args.rounds}: baseline {shown(results['baseline'][-1])}, "
              f"this {shown(results['this'][-1])}", file=sys.stderr, flush=True)
    return results


def compare_cli(args):
    results = alternate(args, lambda tree: measure_cli(tree, args.duration), lambda r: f"{r[0]:.1f}x real time")
    ratios = [t[0] / b[0] for t, b in zip(results["this"], results["baseline"])]
    print("| build | real-time factor, median | min | max | tick compute p50 us, median |")
    print("| --- | --- | --- | --- | --- |")
    for name in ("baseline", "this"):
        factors = [r[0] for r in results[name]]
        print(f"| {name} | {statistics.median(factors):.1f}x | {min(factors):.1f}x | {max(factors):.1f}x | "
              f"{statistics.median(r[1] for r in results[name]):.2f} |")
    print(f"\nthis / baseline real-time factor per round: median {statistics.median(ratios):.2f} "
          f"(min {min(ratios):.2f}, max {max(ratios):.2f}) over {args.rounds} rounds of "
          f"rt-loop --pace fast --duration {args.duration:g}")


if __name__ == "__main__":
    main()
