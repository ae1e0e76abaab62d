"""How long a full garbage collection holds the GIL in a built run, with its heap frozen and without.

Usage:

    python tools/gc_pause.py [--spec ims_testbench] [--repeats 7]

Builds the run rt-loop would (the sim driver on the spec, its loop compiled: numba's cache), then times
gc.collect() --repeats times as the objects stand and as many times inside
dsp.realtime.heap_frozen() (what Session.run and rt-fake-daq hold while their loop runs), and prints the
tracked objects each walks and the median and the largest pause. Python's link I/O threads wait for the GIL
that long: a pause beyond the link watchdog (100 ms) is a fault. Nothing is written.
"""

import argparse
import gc
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def pauses_s(repeats):
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        gc.collect()
        times.append(time.perf_counter() - began)
    return times


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/gc_pause.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 measured; 2 bad flags or a spec that does not build.")
    parser.add_argument("--spec", default="ims_testbench", help="[model].spec of the run (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=7, help="collections timed each way (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    from dsp.realtime import heap_frozen
    from hil.config import ConfigError, RigConfig
    from rt.session import Session

    try:
        session = Session(RigConfig().replace("model", spec=args.spec).replace("loop", pace="fast", duration_s=0.1))
    except ConfigError as error:
        print(f"gc_pause.py: {error}", file=sys.stderr)
        return 2
    try:
        rows = [("as built", len(gc.get_objects()), pauses_s(args.repeats))]
        with heap_frozen():
            rows.append(("frozen (a run)", len(gc.get_objects()), pauses_s(args.repeats)))
    finally:
        session.close()
    print("| heap | objects a collection walks | median pause | largest |")
    print("| --- | --- | --- | --- |")
    for name, walked, times in rows:
        print(f"| {name} | {walked} | {statistics.median(times) * 1e3:.3f} ms | {max(times) * 1e3:.3f} ms |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
