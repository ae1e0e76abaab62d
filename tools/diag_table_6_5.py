"""Thesis Tables 6.5-6.6 through the HIL: the same cases diagnosed from each kind of sensor, and from their mix.

The IMS rig's sensors side by side, as the thesis compared them on its bench: the virtual (self-sensed) stack
displacement, the strain gauges on the stacks, the force sensors collocated with them, the eddy-current
probes at the shaft, and the mix of the three physical kinds weighed by the noise each states in the rig
description (diag.sensor_set). Cases 1-8 of Table 6.3 (rings 1-3; the thesis left ring 4 out), five
stationary speeds 8000-12000 rpm, one recording per case (the ring carries every sensor) and one reference,
each with its own noise seed; every diagnosis is rt-diag's function (WLS, the separation test included).
Prints a magnitude and a phase table case by case, then the worst over the cases per sensor kind (the table of
docs/diagnosis.md, "Which sensors"); under a minute on a 2-core VM.
--sensor-noise-scale X multiplies the spec sensors' noise (all alike, so the weights stay right) to show where
the sensors differ: at the stated noise the model's own error is most of what is left.
"""

import argparse
import sys
import tempfile
from pathlib import Path

from diag.api import diagnose
from hil.config import RigConfig, overlay
from rt.session import run

SPEEDS = (8000.0, 9000.0, 10000.0, 11000.0, 12000.0)
CASES = [(1, 1, 57, -45), (2, 1, 74, -45), (3, 1, 103, -45), (4, 2, 57, 0), (5, 2, 74, 0),
         (6, 3, 57, -45), (7, 3, 74, -45), (8, 3, 103, -45)]
SENSORS = {"virtual": "virtual", "strain gauge": "strain", "force": "force", "eddy current": "eddy_current",
           "mix (noise-weighted)": "strain,force,eddy_current"}


def record(path, ring, gmm, deg, seed, noise_scale):
    """One stationary run over SPEEDS with ``gmm`` at ``deg`` on ring ``ring`` (gmm 0: the reference), the spec
    sensors' noise times ``noise_scale``."""
    config = overlay(RigConfig().replace("sim", sensor_noise_scale=noise_scale), pace="fast", steps_rpm=SPEEDS,
                     dwell_s=1.5, seed=seed, unbalances=({"plane": f"ring{ring}", "gmm": float(gmm), "deg": float(deg)},))
    assert run(config, record=path, overwrite=True).exit_status == 0  # the tool's own output folder


def table(folder, progress, noise_scale=1.0):
    reference = folder / "reference.h5"
    record(reference, 1, 0.0, 0.0, 500, noise_scale)
    rows = []
    for case, ring, gmm, deg in CASES:
        progress(f"case {case} of {len(CASES)}: {gmm} g mm at {deg} deg on ring {ring}")
        path = folder / f"case{case}.h5"
        record(path, ring, gmm, deg, 500 + case, noise_scale)
        found = {label: diagnose(path, reference, sensors=selection) for label, selection in SENSORS.items()}
        rows.append((case, ring, gmm, deg, found))
    return rows


def cell_magnitude(result, ring, gmm):
    mark = "" if result["located"] and result["location"] == f"ring{ring}" else (
        f" ({result['location']}, not located)" if not result["located"] else f" ({result['location']})")
    return f"{result['magnitude_gmm']:.1f} ({100 * (result['magnitude_gmm'] / gmm - 1):+.1f} %){mark}"


def cell_phase(result, deg):
    error = (result["phase_deg"] - deg + 180.0) % 360.0 - 180.0
    return f"{result['phase_deg']:.1f} ({error:+.1f})"


def print_tables(rows, out=sys.stdout):
    labels = list(SENSORS)
    print("Magnitude, g mm (error; the best candidate named where it is not the true ring or not located):",
          file=out)
    print("| case | ring | test g mm | " + " | ".join(labels) + " |", file=out)
    print("| --- | --- | --- | " + " | ".join("---" for _ in labels) + " |", file=out)
    for case, ring, gmm, deg, found in rows:
        print(f"| {case} | {ring} | {gmm} | " + " | ".join(cell_magnitude(found[k], ring, gmm) for k in labels) + " |",
              file=out)
    print("\nPhase, deg (error, deg):", file=out)
    print("| case | ring | test deg | " + " | ".join(labels) + " |", file=out)
    print("| --- | --- | --- | " + " | ".join("---" for _ in labels) + " |", file=out)
    for case, ring, gmm, deg, found in rows:
        print(f"| {case} | {ring} | {deg} | " + " | ".join(cell_phase(found[k], deg) for k in labels) + " |", file=out)
    print("\nWorst over the cases (magnitude error, phase error, cases located at the true ring):", file=out)
    for label in labels:
        results = [(found[label], ring, gmm, deg) for _, ring, gmm, deg, found in rows]
        magnitude = max(abs(r["magnitude_gmm"] / gmm - 1) for r, _, gmm, _ in results)
        phase = max(abs((r["phase_deg"] - deg + 180.0) % 360.0 - 180.0) for r, _, _, deg in results)
        located = sum(bool(r["located"]) and r["location"] == f"ring{ring}" for r, ring, _, _ in results)
        print(f"- {label}: {100 * magnitude:.2f} %, {phase:.2f} deg, {located} of {len(results)}", file=out)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/diag_table_6_5.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; non-zero when a run or a diagnosis failed.")
    parser.add_argument("--out", type=Path, help="keep the recordings in this folder (default: a temporary one)")
    parser.add_argument("--sensor-noise-scale", type=float, default=1.0, metavar="X",
                        help="the spec sensors' noise times X ([sim] sensor_noise_scale; default 1: as the rig "
                             "description states it); the stacks' voltage and current noise stay")
    args = parser.parse_args(argv)
    if not (args.sensor_noise_scale >= 0 and args.sensor_noise_scale < float("inf")):
        parser.error(f"--sensor-noise-scale must be a finite number >= 0, got {args.sensor_noise_scale}")
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.out or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        rows = table(folder, lambda line: print(line, file=sys.stderr, flush=True), args.sensor_noise_scale)
    print_tables(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
