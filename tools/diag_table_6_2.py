"""Thesis Table 6.2 through the whole HIL chain: 100 g mm at 0 deg on each ring, five stationary speeds.

Usage: `python tools/diag_table_6_2.py [--out folder]`. Records a reference and one case per ring with
`rt-loop --pace fast --steps-rpm 8000,...,12000` (each with its own noise seed), takes 1X phasors of the
virtual (self-sensed) displacement, and estimates with LS and WLS, clean and with the thesis's outliers
(operating point 2 x0.5 at +45 deg, operating point 4 x2 at +135 deg). Prints the markdown table of
docs/diagnosis.md.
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


def record(path, ring, gmm, seed):
    """One stationary run over SPEEDS with ``gmm`` at 0 deg on ring ``ring``, through rt.session.run."""
    config = overlay(RigConfig(), pace="fast", steps_rpm=SPEEDS, dwell_s=1.5, seed=seed,
                     unbalances=({"plane": f"ring{ring}", "gmm": float(gmm), "deg": 0.0},))
    assert run(config, record=path, overwrite=True).exit_status == 0  # the tool's own output folder


def with_outliers(y):
    y = y.copy()
    y[1] *= 0.5 * np.exp(1j * np.radians(45.0))
    y[3] *= 2.0 * np.exp(1j * np.radians(135.0))
    return y


def table(folder):
    record(folder / "reference.h5", 1, 0.0, 50)
    reference, _, config = phasor_points(folder / "reference.h5", "virtual", 16, 10.0)
    rotor = model_rotor(config)
    sensors = stack_sensors(rotor)
    n = len(sensors)
    rows = []
    for ring in (1, 2, 3, 4):
        record(folder / f"ring{ring}.h5", ring, 100.0, 60 + ring)
        case, _, _ = phasor_points(folder / f"ring{ring}.h5", "virtual", 16, 10.0)
        speeds = [p.speed_rpm for p in case]
        y = np.array([p.phasors[:n] - r.phasors[:n] for p, r in zip(case, reference)])  # displacements only
        for label, data in (("no", y), ("2 of 5", with_outliers(y))):
            for method in ("ls", "wls"):
                result = localise(rotor, data.ravel(), speeds, sensors, method=method)
                at_ring = dict(zip(result.names, result.estimates))[f"ring{ring}"]
                rows.append((ring, label, method, result.location, at_ring.magnitude_gmm, at_ring.phase_deg,
                             result.margin, [e.relative_residual for e in result.estimates]))
    return rows


def main():
    parser = argparse.ArgumentParser(prog="python tools/diag_table_6_2.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; non-zero when a run or the diagnosis failed.")
    parser.add_argument("--out", type=Path, help="keep the recordings in this folder")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.out or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        rows = table(folder)
    print("| ring | outliers | method | best candidate | magnitude error | phase error | margin | relative residual ring 1 / 2 / 3 / 4 |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for ring, label, method, located, magnitude, phase, margin, residuals in rows:
        print(f"| {ring} | {label} | {method} | {located} | {magnitude - 100.0:+.2f} % | {phase:+.2f} deg | "
              f"{margin:.1f} | {' / '.join(f'{r:.3f}' for r in residuals)} |")


if __name__ == "__main__":
    main()
