"""Localisation cost: all 57 nodes x 5 speeds x 4 stack sensors, model rows cached, LS and WLS (IRLS).

Usage: `python tools/bench_localise.py` prints the BENCHMARKS.md rows (medians of repeated runs).
"""

import argparse
import time

import numpy as np

from diag.estimation import InfluenceCache
from diag.localize import localise, localise_pairs
from diag.robust import tukey_median
from hil.presets import preset_path
from hil.rotor import load_spec

SPEEDS = [8000.0, 9000.0, 10000.0, 11000.0, 12000.0]
SENSORS = ["strain_2H", "strain_2V", "strain_3H", "strain_3V"]


def timed(function, repeats):
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - began)
    return float(np.median(times)), result


def main():
    rotor = load_spec(preset_path())
    y = np.concatenate([[rotor.unbalance_response("ring2", 100.0, 0.0, s)[n] for n in SENSORS] for s in SPEEDS])
    cache = InfluenceCache(rotor)
    first, _ = timed(lambda: localise(rotor, y, SPEEDS, SENSORS, kind="nodes", influence_cache=cache), 1)
    ls, located = timed(lambda: localise(rotor, y, SPEEDS, SENSORS, kind="nodes", influence_cache=cache), 20)
    wls, robust = timed(lambda: localise(rotor, y, SPEEDS, SENSORS, kind="nodes", method="wls",
                                         influence_cache=cache), 3)
    rng = np.random.default_rng(0)
    twenty, run_up = (rng.standard_normal(n) + 1j * rng.standard_normal(n) for n in (20, 164))
    tukey_median(twenty)
    median20, _ = timed(lambda: tukey_median(twenty), 200)
    median164, _ = timed(lambda: tukey_median(run_up), 5)
    pairs, paired = timed(lambda: localise_pairs(rotor, y, SPEEDS, SENSORS, kind="nodes", influence_cache=cache), 5)
    print("| step | median | target |")
    print("| --- | --- | --- |")
    print(f"| model rows for 57 nodes x 5 speeds (once, then cached) | {first * 1e3:.0f} ms | - |")
    print(f"| LS at all 57 nodes (located {located.location}) | {ls * 1e3:.2f} ms | - |")
    print(f"| LS for two unbalances at all {len(paired.estimates)} separable node pairs ({paired.skipped} skipped) "
          f"| {pairs * 1e3:.0f} ms | - |")
    print(f"| exact Tukey median of 20 points (one IRLS scale) | {median20 * 1e6:.0f} us | - |")
    print(f"| exact Tukey median of 164 points (the run-up's residual count) | {median164 * 1e3:.1f} ms | - |")
    print(f"| WLS (Huber IRLS, Tukey-median scale) at all 57 nodes (located {robust.location}) | {wls * 1e3:.0f} ms | <= 10 ms |")


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/bench_localise.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed.")
    return parser.parse_args(argv)


if __name__ == "__main__":
    parse_args()
    main()
