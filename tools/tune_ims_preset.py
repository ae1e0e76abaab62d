"""Refit the TUNED parameters of hil/presets/ims_testbench.toml to the rig's targets.

Usage: `python tools/tune_ims_preset.py` prints the fitted values and the
targets they reach; copy them into the preset by hand (with their comments).
`python tools/tune_ims_preset.py --report` prints what the shipped preset reaches.

Targets (docs/rotor-model.md, the rig's numbers): natural frequencies at standstill 109 and
220 Hz, first forward critical at 6500 rpm, anti-resonance of 2H near 110 Hz.
"""

import argparse
import copy
import sys
import tomllib

import numpy as np
import scipy.linalg
import scipy.optimize

from hil.presets import preset_path
from hil.rotor import RotorModel
from hil.spec import parse_spec

# (section, index or key, field, log10-scaled, lower, upper)
PARAMETERS = [
    ("bearings", 0, "kyy", True, 6.0, 10.0),
    ("active_bearings", 0, "ball_bearing_stiffness_n_per_m", True, 7.5, 9.0),
    ("disks", 0, "transverse_inertia_kgm2", False, 0.001, 0.5),
    ("active_bearings", 0, "disc_spring_stiffness_n_per_m", True, 4.0, 9.0),
    ("active_bearings", 0, "cage_mass_kg", False, 0.5, 8.0),
    ("active_bearings", 0, "contact_stiffness_n_per_m", True, 8.0, 10.0),
    ("disks", 0, "polar_inertia_kgm2", False, 0.002, 0.5),
]


def apply(base, values):
    spec = copy.deepcopy(base)
    for (section, index, field, logarithmic, _, _), value in zip(PARAMETERS, values):
        table = spec[section] if index is None else spec[section][index]
        table[field] = float(10**value if logarithmic else value)
    spec["bearings"][0]["kzz"] = spec["bearings"][0]["kyy"]
    return spec


def y_plane_clamped_hz(rotor, actuator="2H"):
    """Undamped natural frequencies of the y plane with the actuator's stack held: its anti-resonances."""
    n = rotor.shaft_nodes
    dofs = sorted([4 * i for i in range(n)] + [4 * i + 1 for i in range(n)]
                  + [rotor.shaft_dofs, rotor.shaft_dofs + 1, rotor.stack_dof("2H"), rotor.stack_dof("3H")])
    keep = [d for d in dofs if d != rotor.stack_dof(actuator)]
    values = scipy.linalg.eigh(rotor.K[np.ix_(keep, keep)], rotor.M[np.ix_(keep, keep)], eigvals_only=True)
    return np.sqrt(np.abs(values)) / (2 * np.pi)


def first_forward_hz(rotor, speed_rpm):
    return next(m.frequency_hz for m in rotor.modes(speed_rpm) if m.whirl == "forward")


def residuals(values, base):
    rotor = RotorModel(parse_spec(apply(base, values)))
    undamped = np.sqrt(np.abs(scipy.linalg.eigh(rotor.K, rotor.M, eigvals_only=True)[::2])) / (2 * np.pi)
    anti = y_plane_clamped_hz(rotor)
    nearest = anti[np.argmin(np.abs(anti - 110.0))]
    return [undamped[0] / 109 - 1, undamped[1] / 220 - 1, 0.5 * (nearest / 110 - 1),
            first_forward_hz(rotor, 6500.0) / (6500.0 / 60.0) - 1]


def report():
    """The targets as the shipped preset reaches them (the numbers quoted in docs/rotor-model.md)."""
    rotor = RotorModel(parse_spec(tomllib.loads(preset_path().read_text())))
    distinct = rotor.natural_frequencies_hz(0.0)[::2]
    critical = scipy.optimize.brentq(lambda s: first_forward_hz(rotor, s) - s / 60.0, 4000.0, 9000.0, xtol=1.0)
    freq = np.linspace(80.0, 140.0, 1201)
    anti = freq[np.argmin(np.abs(rotor.frf("voltage:2H", "strain_2H", freq)))]
    print(f"rotor mass {rotor.total_mass_kg():.2f} kg; standstill {distinct[0]:.1f} Hz and {distinct[1]:.1f} Hz; "
          f"first forward critical {critical:.0f} rpm; 2H anti-resonance {anti:.1f} Hz")


def main(report_only=False):
    if report_only:
        report()
        return
    base = tomllib.loads(preset_path().read_text())
    start = []
    for section, index, field, logarithmic, _, _ in PARAMETERS:
        value = (base[section] if index is None else base[section][index])[field]
        start.append(np.log10(value) if logarithmic else value)
    lower = [p[4] for p in PARAMETERS]
    upper = [p[5] for p in PARAMETERS]
    start = np.clip(start, lower, upper)
    print("fitting", len(PARAMETERS), "parameters to 4 targets ...", flush=True)
    solution = scipy.optimize.least_squares(residuals, start, bounds=(lower, upper), args=(base,), diff_step=1e-3)
    for (section, index, field, logarithmic, _, _), value in zip(PARAMETERS, solution.x):
        where = section if index is None else f"{section}[{index}]"
        print(f"{where}.{field} = {10**value if logarithmic else value:.4g}")
    print("relative errors (f1, f2, anti-resonance/2, critical):", np.round(residuals(solution.x, base), 4))


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/tune_ims_preset.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 fitted (or reported).")
    parser.add_argument("--report", action="store_true", help="print what the shipped preset reaches; fit nothing")
    return parser.parse_args(argv)


if __name__ == "__main__":
    main(parse_args().report)
