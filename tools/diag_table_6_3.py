"""Thesis Table 6.3 cases in the HIL with noise and a stated model mismatch, next to the thesis's Table 6.4.

Usage: ``python tools/diag_table_6_3.py``. The plant differs from the reference model by
+3 % stiffness, +20 % damping and -2 % mass (``[sim] perturb_*``); the diagnosis uses the unperturbed
preset. Cases 1-8 (rings 1-3; the thesis left ring 4 out, see docs/diagnosis.md), five stationary speeds
8000-12000 rpm, virtual sensors, WLS. Prints the markdown table of docs/diagnosis.md.
"""

import tempfile
from pathlib import Path

import numpy as np

from diag.recording import phasor_points
from diag.localize import localise
from diag.pipeline import stack_sensors
from rt.build import model_rotor
from rt.cli import main as loop_main

SPEEDS = "8000,9000,10000,11000,12000"
CASES = [(1, 1, 57, -45), (2, 1, 74, -45), (3, 1, 103, -45), (4, 2, 57, 0), (5, 2, 74, 0),
         (6, 3, 57, -45), (7, 3, 74, -45), (8, 3, 103, -45)]
# Thesis Table 6.4 (detected ring, magnitude g mm, phase deg)
THESIS = {1: ("3", 17.2, 41), 2: ("1", 82.5, -136), 3: ("1", 123.6, -2), 4: ("4", 11.7, 33.8), 5: ("1,2", 86.1, -9),
          6: ("1,2", 52.9, -13), 7: ("1,2", 84.3, -34), 8: ("1", 89.3, -56)}
PERTURB = "perturb_stiffness = 0.03\nperturb_damping = 0.20\nperturb_mass = -0.02\n"


def record(folder, name, unbalance, seed):
    config = folder / f"{name}.toml"
    config.write_text("[loop]\npace = 'fast'\n[sim]\n" + PERTURB)
    path = folder / f"{name}.h5"
    assert loop_main(["--config", str(config), "--driver", "sim", "--steps-rpm", SPEEDS, "--dwell", "1.5", "--quiet",
                      "--unbalance", unbalance, "--seed", str(seed), "--record", str(path)]) == 0
    return phasor_points(path, "virtual", 16, 10.0)


def main():
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        reference, _, config = record(folder, "reference", "ring=1,gmm=0", 300)
        rotor = model_rotor(config)
        sensors = stack_sensors(rotor)
        n = len(sensors)
        print("| case | test unbalance (ring, g mm, deg) | rotorsense: located, g mm, deg, error % / deg | "
              "thesis Table 6.4: ring, g mm, deg |")
        print("| --- | --- | --- | --- |")
        for case, ring, gmm, deg in CASES:
            points, _, _ = record(folder, f"case{case}", f"ring={ring},gmm={gmm},deg={deg}", 300 + case)
            y = np.concatenate([p.phasors[:n] - r.phasors[:n] for p, r in zip(points, reference)])
            result = localise(rotor, y, [p.speed_rpm for p in points], sensors, method="wls")
            best = result.best
            error_phase = (best.phase_deg - deg + 180) % 360 - 180
            thesis = THESIS[case]
            print(f"| {case} | {ring}, {gmm}, {deg} | {result.location}, {best.magnitude_gmm:.1f}, {best.phase_deg:.1f}, "
                  f"{100 * (best.magnitude_gmm / gmm - 1):+.1f} % / {error_phase:+.1f} deg | "
                  f"{thesis[0]}, {thesis[1]}, {thesis[2]} |")


if __name__ == "__main__":
    main()
