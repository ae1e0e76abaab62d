"""Thesis Table 6.3 cases in the HIL with noise and a stated model mismatch, next to the thesis's Table 6.4.

Usage: `python tools/diag_table_6_3.py [--update]`. The plant differs from the reference model by
+3 % stiffness, +20 % damping and -2 % mass (`[sim] perturb_*`); the diagnosis uses the unperturbed
preset. Cases 1-8 (rings 1-3; the thesis left ring 4 out, see docs/diagnosis.md), five stationary speeds
8000-12000 rpm, virtual sensors, WLS. Prints the markdown table of docs/diagnosis.md.

With --update, the thesis's answer (model updating, eqs 3.19-3.22) first: chirps on 2H and on 3H of the
perturbed plant at standstill, their three FRFs (rt-identify chirp), rt-identify update of the nominal
spec's mass, stiffness and damping groups (UPDATE_BOUNDS) against them; then every case diagnosed through
rt-diag's function (the separation test included) with the model its recording kept (the nominal preset)
and with --model the updated spec, side by side.
"""

import argparse
import sys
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
# rt-identify update's --param bounds (absolute, around the IMS preset's values): the mass, the stiffness
# groups and the Rayleigh damping; the stacks' contact stiffness stays (in series with the stack, the two
# are one compliance to the FRFs)
UPDATE_BOUNDS = {"mass": (7300.0, 8400.0), "youngs_modulus": (1.9e11, 2.4e11), "bearing_stiffness": (3.3e7, 4.3e7),
                 "stack_stiffness": (0.9e8, 1.45e8), "disc_spring_stiffness": (3.9e7, 5.0e7),
                 "ball_bearing_stiffness": (4.3e8, 5.5e8), "damping_alpha": (2.0, 10.0), "damping_beta": (1e-5, 4e-5)}
CHIRP = {"kind": "chirp", "f0_hz": 20.0, "f1_hz": 300.0, "duration_s": 12.0, "amplitude_v": 50.0}


def record(folder, name, ring, gmm, deg, seed):
    """One stationary run over SPEEDS on the perturbed plant, through rt.session.run; its operating points."""
    config = overlay(RigConfig().replace("sim", **PERTURB), pace="fast", steps_rpm=SPEEDS, dwell_s=1.5, seed=seed,
                     unbalances=({"plane": f"ring{ring}", "gmm": float(gmm), "deg": float(deg)},))
    path = folder / f"{name}.h5"
    assert run(config, record=path, overwrite=True).exit_status == 0  # the tool's own output folder
    return phasor_points(path, "virtual", 16, 10.0)


def updated_spec(folder, out):
    """The spec rt-identify update makes of the nominal preset from chirps on the perturbed plant (its path);
    the steps' progress to ``out``."""
    from rt.identify_cli import run_step

    for actuator in ("2H", "3H"):
        config = overlay(RigConfig().replace("sim", **PERTURB).replace("excitation", **CHIRP, actuators=(actuator,)),
                         pace="fast", speed_rpm=0.0)
        assert run(config, record=folder / f"chirp_{actuator}.h5", overwrite=True).exit_status == 0
    frfs = []
    for source, output in (("2H", "2H"), ("2H", "3H"), ("3H", "3H")):
        frfs.append(str(folder / f"frf_{source}_{output}.npz"))
        assert run_step("chirp", out, recording=str(folder / f"chirp_{source}.h5"), input=f"voltage_{source}_v",
                        output=f"true_{output}_m", out=frfs[-1]) == 0
    spec = folder / "updated.toml"
    assert run_step("update", out, spec="ims_testbench", frf=frfs, popsize=6, maxiter=12, step_hz=10.0,
                    param=[f"{name}={lo:g}:{hi:g}" for name, (lo, hi) in UPDATE_BOUNDS.items()],
                    out=str(spec)) == 0
    return spec


def main(update=False):
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        reference, _, config = record(folder, "reference", 1, 0, 0, 300)
        rotor = model_rotor(config)
        sensors = stack_sensors(rotor)
        n = len(sensors)
        if update:
            from diag.api import diagnose, given_model

            updated = given_model(str(updated_spec(folder, sys.stderr)))  # progress on stderr, the table on stdout
            print("| case | test unbalance (ring, g mm, deg) | nominal model: location, g mm, deg, error % / deg | "
                  "updated model (--model): location, g mm, deg, error % / deg |")
            print("| --- | --- | --- | --- |")
            for case, ring, gmm, deg in CASES:
                record(folder, f"case{case}", ring, gmm, deg, 300 + case)
                cells = []
                for model in (None, updated):
                    result = diagnose(folder / f"case{case}.h5", folder / "reference.h5", model=model)
                    error_phase = (result["phase_deg"] - deg + 180) % 360 - 180
                    where = result["location"] if result["located"] else f"not located ({result['location']}?)"
                    cells.append(f"{where}, {result['magnitude_gmm']:.1f}, {result['phase_deg']:.1f}, "
                                 f"{100 * (result['magnitude_gmm'] / gmm - 1):+.1f} % / {error_phase:+.2f} deg")
                print(f"| {case} | {ring}, {gmm}, {deg} | {cells[0]} | {cells[1]} |")
            return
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
    parser.add_argument("--update", action="store_true",
                        help="identify and update the model first (chirps, FRFs, rt-identify update; about 2 "
                             "minutes), then diagnose every case with the nominal and with the updated model")
    return parser.parse_args(argv)


if __name__ == "__main__":
    main(update=parse_args().update)
