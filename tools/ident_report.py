"""Identified against true: the numbers of docs/identification.md, from a folder `rt-identify all` wrote.

    rt-identify all --driver sim --out-dir identified
    python tools/ident_report.py identified

The truth is what only the simulator knows: the plant's own electrical
model fitted the same way (permittivity), the minimum of its model's FRF
(anti-resonance), 1 / (n d33 k) (f1 gain) and the FE model's secondary path
through the chain (the plant is the unperturbed IMS preset).
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from diag.ident.secondary_path import load_secondary_path  # noqa: E402
from dsp.hysteresis import fit_table  # noqa: E402
from hil.plant import stack_charge_c  # noqa: E402
from diag.ident.secondary_path import model_secondary_path  # noqa: E402
from hil.rig import model_rotor, plant_rotor  # noqa: E402
from rt.build import build  # noqa: E402
from hil.config import RigConfig  # noqa: E402


REQUIRED = ("antiresonance.json", "permittivity.json", "gain.json", "secondary_path.npz")


def main(folder):
    folder = Path(folder)
    missing = [name for name in REQUIRED if not (folder / name).is_file()]
    if missing:
        print(f"ident_report: {folder} lacks {', '.join(missing)}: give the --out-dir of "
              "`rt-identify all --driver sim --out-dir FOLDER`", file=sys.stderr)
        return 2
    config = RigConfig()
    rate = config.loop.rate_hz
    rotor = model_rotor(config)
    plant = plant_rotor(config, rotor)  # the truth the identified values are compared with

    anti = json.loads((folder / "antiresonance.json").read_text())
    actuator = anti["actuator"]
    magnitude = lambda f: abs(rotor.frf(f"voltage:{actuator}", f"stack:{actuator}", np.array([f]), 0.0)[0])  # noqa: E731
    true_anti = minimize_scalar(magnitude, bounds=(0.9 * anti["freq_hz"], 1.1 * anti["freq_hz"]), method="bounded").x
    print(f"anti-resonance {actuator}: {anti['freq_hz']:.3f} Hz, true {true_anti:.3f} Hz "
          f"({100 * (anti['freq_hz'] / true_anti - 1):+.2f} %), {anti['depth_db']:.1f} dB deep")

    perm = json.loads((folder / "permittivity.json").read_text())
    t = np.arange(int(rate * 0.6)) / rate
    runs = []
    for amplitude in perm["amplitude_v"]:
        u = amplitude * np.sin(2 * np.pi * perm["freq_hz"] * t)
        runs.append((u[t.size // 2:], stack_charge_c(plant.spec.actuator(actuator).electrics, u, rate)[t.size // 2:]))
    truth, _ = fit_table(runs)
    c_error = np.asarray(perm["capacitance_f"]) / truth.capacitance_f - 1
    loss_error = np.degrees(np.asarray(perm["loss_angle_rad"]) - truth.loss_angle_rad)
    print(f"permittivity: C' off by {', '.join(f'{100 * e:+.2f} %' for e in c_error)}; loss angle off by "
          f"{', '.join(f'{e:+.2f} deg' for e in loss_error)}")

    gain = json.loads((folder / "gain.json").read_text())
    stack = plant.spec.stack_of(gain['actuator'])
    true_gain = 1.0 / (stack.n_d33_m_per_v * stack.stack_stiffness_n_per_m)
    print(f"f1 gain: {gain['gain_m_per_c']:.7g} m/C, true {true_gain:.7g} ({100 * (gain['gain_m_per_c'] / true_gain - 1):+.4f} %)")

    found = load_secondary_path(folder / "secondary_path.npz")
    true_path = model_secondary_path(plant, build(config).chain, found.actuators, found.sensors, found.table.freq_hz,
                               found.speed_rpm, rate)
    for m, a in enumerate(found.actuators):
        n = found.sensors.index(a)
        ratio = found.table.response[:, m, n] / true_path.response[:, m, n]
        worst = np.argmax(np.abs(np.abs(ratio) - 1))
        print(f"secondary path {a} -> {a}: magnitude within {100 * np.max(np.abs(np.abs(ratio) - 1)):.2f} % "
              f"(worst at {found.table.freq_hz[worst]:g} Hz), phase within {np.max(np.abs(np.angle(ratio, deg=True))):.2f} deg; "
              f"above 100 Hz {100 * np.max(np.abs(np.abs(ratio[found.table.freq_hz > 100]) - 1)):.2f} % and "
              f"{np.max(np.abs(np.angle(ratio[found.table.freq_hz > 100], deg=True))):.2f} deg")


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/ident_report.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; 2 when the folder lacks a file rt-identify all writes.")
    parser.add_argument("folder", nargs="?", default="identified", type=Path,
                        help="the --out-dir of rt-identify all (default: identified)")
    return parser.parse_args(argv)


if __name__ == "__main__":
    sys.exit(main(parse_args().folder))
