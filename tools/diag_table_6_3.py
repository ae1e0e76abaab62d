"""Thesis Table 6.3 cases in the HIL with noise and a stated model mismatch, next to the thesis's Table 6.4.

Usage: `python tools/diag_table_6_3.py`. The plant differs from the reference model by
+3 % stiffness, +20 % damping and -2 % mass (`[sim] perturb_*`); the diagnosis uses the unperturbed
preset. Cases 1-8 (rings 1-3; the thesis left ring 4 out, see docs/diagnosis.md), five stationary speeds
8000-12000 rpm, virtual sensors, WLS. Prints the markdown table of docs/diagnosis.md.
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from diag.recording import phasor_points
from diag.localize import localise
from diag.pipeline import stack_sensors
from hil.rig import model_rotor
from hil.config import RigConfig, overlay
from rt.session import run

SPEEDS = (8000.0, 9000.0, 10000.0, 11000.0, 12000.0)
CASES = [(1, 1, 57, -45), (2, 1, 74, -45), (3, 1, 103, -45), (4, 2, 57, 0), (5, 2, 74, 0),
         (6, 3, 57, -45), (7, 3, 74, -45), (8, 3, 103, -45)]
# Thesis Table 6.4 (detected ring, magnitude g mm, phase deg)
THESIS = {1: ("3", 17.2, 41), 2: ("1", 82.5, -136), 3: ("1", 123.6, -2), 4: ("4", 11.7, 33.8), 5: ("1,2", 86.1, -9),
          6: ("1,2", 52.9, -13), 7: ("1,2", 84.3, -34), 8: ("1", 89.3, -56)}
PERTURB = {"perturb_stiffness": 0.03, "perturb_damping": 0.20, "perturb_mass": -0.02}


def record(folder, name, ring, gmm, deg, seed):
    """One stationary run over SPEEDS on the perturbed plant, through rt.session.run; its operating points."""
    config = overlay(RigConfig().replace("sim", **PERTURB), pace="fast", steps_rpm=SPEEDS, dwell_s=1.5, seed=seed,
                     unbalances=({"plane": f"ring{ring}", "gmm": float(gmm), "deg": float(deg)},))
    path = folder / f"{name}.h5"
    assert run(config, record=path, overwrite=True).exit_status == 0  # the tool's own output folder
    return phasor_points(path, "virtual", 16, 10.0)


def main():
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        reference, _, config = record(folder, "reference", 1, 0, 0, 300)
        rotor = model_rotor(config)
        sensors = stack_sensors(rotor)
        n = len(sensors)
        print("| case | test unbalance (ring, g mm, deg) | rotorsense: best candidate, g mm, deg, error % / deg | "
              "thesis Table 6.4: ring, g mm, deg |")
        print("| --- | --- | --- | --- |")
        for case, ring, gmm, deg in CASES:
            points, _, _ = record(folder, f"case{case}", ring, gmm, deg, 300 + case)
            y = np.concatenate([p.phasors[:n] - r.phasors[:n] for p, r in zip(points, reference)])
            result = localise(rotor, y, [p.speed_rpm for p in points], sensors, method="wls")
            best = result.best
            error_phase = (best.phase_deg - deg + 180) % 360 - 180
            thesis = THESIS[case]
            print(f"| {case} | {ring}, {gmm}, {deg} | {result.location}, {best.magnitude_gmm:.1f}, {best.phase_deg:.1f}, "
                  f"{100 * (best.magnitude_gmm / gmm - 1):+.1f} % / {error_phase:+.1f} deg | "
                  f"{thesis[0]}, {thesis[1]}, {thesis[2]} |")


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/diag_table_6_3.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; non-zero when a run or the diagnosis failed (the traceback says which).")
    return parser.parse_args(argv)


if __name__ == "__main__":
    parse_args()
    main()
