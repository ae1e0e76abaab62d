"""numba's reference-count calls per tick of the compiled loop, by the function that makes them (needs gdb).

Usage:

    python tools/count_refcounts.py [--ticks 1000] [--loop link|sim]
    python tools/count_refcounts.py --baseline /tmp/before     # also another tree, side by side

Every array a compiled function takes costs numba a call to `NRT_incref` and one to `NRT_decref` (an
atomic add each) unless it is borrowed (dsp.borrow). This counts them: in a fresh process per tree
(the kernels compiled afresh into a temporary cache, so their code can be inspected), under gdb, it
runs the IMS preset (8000 rpm, PPF + FxLMS 2x2) for `--ticks` ticks, either the controller side
(`--loop link`, the default: `rt.loop.run_link_loop` fed from a full input ring, as `rt-bench --parts`
does) or the whole sim tick (`--loop sim`: `rt.loop.run_loop`), with a breakpoint on every copy of
the two functions, and attributes each call to the compiled function it returns to. The table gives
calls per tick (both functions together; the run's one-time calls are spread over the ticks) and, in
brackets, how many of them were on a real owner (an atomic add; a borrowed array's null owner is a test
and a return). It
takes one to three minutes per tree (the compile); nothing is written but temporary files.
"""

import argparse
import bisect
import collections
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

# Runs in the inferior: compiles, writes every compiled function's address, stops itself for gdb, runs.
PROBE = r"""
import copy, os, sys
from numba.core.registry import CPUDispatcher
from rt import loop, tick_parts
ticks, which, folder = int(sys.argv[1]), sys.argv[2], sys.argv[3]
setup, frames, rows = tick_parts.record(ticks)
template = tick_parts.build(tick_parts._config(ticks, 8000.0, "ppf+fxlms"))
def arguments():
    s = copy.deepcopy(template)
    return (loop.run_link_loop, tick_parts._controller_side(s, frames)) if which == "link" else (
        loop.run_loop, s.kernel_args())
function, args = arguments()
function(*args)  # compiled here, outside the count
functions = set()
for name in list(sys.modules):
    if name.split(".")[0] not in ("dsp", "rt", "hil", "drivers"):
        continue
    for obj in list(vars(sys.modules[name]).values()):
        if isinstance(obj, CPUDispatcher):
            for compiled in obj.overloads.values():
                library = compiled.library
                for defined in library._final_module.functions:
                    if not defined.is_declaration:
                        address = library._codegen._engine.get_function_address(defined.name)
                        if address:
                            functions.add((address, defined.name))
with open(os.path.join(folder, "functions.txt"), "w") as out:
    for address, name in sorted(functions):
        out.write(f"{address:x} {name}\n")
function, args = arguments()
os.kill(os.getpid(), 19)  # SIGSTOP: gdb sets its breakpoints now
function(*args)
"""

# Runs in gdb: starts the inferior, then counts every call of NRT_incref/NRT_decref by return address.
GDB_SCRIPT = r"""
import collections, os, gdb
folder = os.environ["ROTORSENSE_REFCOUNT_FOLDER"]
gdb.execute("set pagination off")
gdb.execute("handle SIGSTOP stop nopass")
gdb.execute("run")
calls = collections.Counter()
class Counting(gdb.Breakpoint):
    def stop(self):  # the return address, and whether the owner (the first argument) is a real one
        owned = int(gdb.parse_and_eval("$rdi")) != 0
        calls[(int(gdb.parse_and_eval("*(unsigned long *)$rsp")), owned)] += 1
        return False
for line in open(os.path.join(folder, "functions.txt")):
    address, name = line.split()
    if name in ("NRT_incref", "NRT_decref"):
        Counting("*0x" + address, internal=True)
gdb.execute("continue")
with open(os.path.join(folder, "calls.txt"), "w") as out:
    for (address, owned), count in calls.items():
        out.write(f"{address:x} {int(owned)} {count}\n")
"""


def readable(symbol):
    """`_ZN2rt4loop10_link_loopB4v1...` -> `rt.loop._link_loop` (numba's mangled names, their first parts)."""
    if not symbol.startswith("_ZN"):
        return symbol
    parts, rest = [], symbol[3:]
    while rest and rest[0].isdigit():
        digits = len(rest) - len(rest.lstrip("0123456789"))
        length = int(rest[:digits])
        parts.append(rest[digits:digits + length])
        rest = rest[digits + length:]
    return ".".join(parts)


def count(tree, ticks, which):
    """{function: (calls per tick, of which on a real owner: an atomic add)} of the loop in ``tree``."""
    with tempfile.TemporaryDirectory() as folder:
        env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": os.path.join(folder, "cache"),
               "ROTORSENSE_REFCOUNT_FOLDER": folder}
        script = Path(folder) / "count.py"
        script.write_text(GDB_SCRIPT)
        probe = Path(folder) / "probe.py"
        probe.write_text(PROBE)
        done = subprocess.run(["gdb", "-q", "-batch", "-x", str(script), "--args", sys.executable, str(probe),
                               str(ticks), which, folder], capture_output=True, text=True, env=env, cwd=tree)
        calls_file = Path(folder) / "calls.txt"
        if done.returncode != 0 or not calls_file.is_file():
            last = ([line for line in (done.stderr + done.stdout).strip().splitlines() if line.strip()]
                    or [f"exit status {done.returncode}"])[-1]
            raise SystemExit(f"count_refcounts: the counted run failed in {tree}: {last}")
        functions = [(int(a, 16), n) for a, n in (line.split() for line in open(Path(folder) / "functions.txt"))]
        starts = [address for address, _ in functions]
        per_function = collections.defaultdict(lambda: [0, 0])
        for line in open(calls_file):
            address, owned, calls = line.split()
            at = bisect.bisect_right(starts, int(address, 16)) - 1
            totals = per_function[readable(functions[at][1]) if at >= 0 else "?"]
            totals[0] += int(calls)
            totals[1] += int(calls) if owned == "1" else 0
    return {name: (calls / ticks, owned / ticks) for name, (calls, owned) in per_function.items()}


def main():
    parser = argparse.ArgumentParser(prog="python tools/count_refcounts.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 counted; 1 gdb is missing, a run failed or --baseline "
                                            "is not a rotorsense tree (one line); 2 bad flags.")
    parser.add_argument("--ticks", type=int, default=1000, help="ticks of the counted run (default 1000)")
    parser.add_argument("--loop", choices=("link", "sim"), default="link",
                        help="link: the controller side (default); sim: the whole sim tick")
    parser.add_argument("--baseline", type=Path, help="another source tree, counted the same way beside this one")
    args = parser.parse_args()
    if not 100 <= args.ticks <= 100_000:
        parser.error(f"--ticks must lie in [100, 100000], got {args.ticks}")
    if shutil.which("gdb") is None:
        raise SystemExit("count_refcounts: gdb is not installed (it sets the breakpoints that count the calls)")
    trees = [("this", HERE)]
    if args.baseline is not None:
        if not (args.baseline / "rt" / "tick_parts.py").is_file():
            raise SystemExit(f"count_refcounts: {args.baseline} is not a rotorsense tree with rt/tick_parts.py")
        trees.insert(0, ("baseline", args.baseline.resolve()))
    results = {}
    for label, tree in trees:
        print(f"counting in {tree} ({args.ticks} ticks, compiling afresh) ...", file=sys.stderr, flush=True)
        results[label] = count(tree, args.ticks, args.loop)
    names = sorted({name for result in results.values() for name in result},
                   key=lambda name: -max(result.get(name, (0.0, 0.0))[0] for result in results.values()))

    def cell(calls, owned):
        return f"{calls:.1f} ({owned:.1f})"

    print(f"| function ({args.loop} loop) | "
          + " | ".join(f"{label}: calls per tick (on a real owner)" for label, _ in trees) + " |")
    print("| --- |" + " --- |" * len(trees))
    for name in names:
        print(f"| {name} | " + " | ".join(cell(*results[label].get(name, (0.0, 0.0))) for label, _ in trees) + " |")
    print("| all | " + " | ".join(cell(sum(c for c, _ in results[label].values()),
                                        sum(o for _, o in results[label].values())) for label, _ in trees) + " |")


if __name__ == "__main__":
    main()
