"""Compare rotorsense's FE model with ROSS (ross-rotordynamics) on one rotor with a disk and two bearings.

ROSS is an independent open-source rotordynamics code; it is not a runtime
dependency (it is heavy and needs plotly < 6). Run in an environment that has
both:

    python -m venv /tmp/ross && /tmp/ross/bin/pip install ross-rotordynamics 'plotly<6' -e .
    /tmp/ross/bin/python tools/compare_ross.py

Prints the damped natural frequencies of both codes at 0 and 10000 rpm and
exits 1 if any of the first six differ by more than 1 %. The output is
recorded in docs/rotor-model.md.
"""

import argparse
import sys

import numpy as np

from hil.rotor import RotorModel
from hil.spec import parse_spec

LENGTH_M, DIAMETER_M, ELEMENTS = 1.0, 0.05, 10
DISK_NODE, DISK_MASS_KG, DISK_IP, DISK_IT = 4, 20.0, 0.4, 0.2
BEARING_N_PER_M, BEARING_NS_PER_M = 1e7, 0.0
E_PA, RHO, POISSON = 2.11e11, 7810.0, 0.3
SPEEDS_RPM = (0.0, 10000.0)
COUNT = 6


def rotorsense_model():
    return RotorModel(parse_spec({
        "materials": {"steel": {"youngs_modulus_pa": E_PA, "density_kg_m3": RHO, "poisson": POISSON}},
        "shaft": [{"length_m": LENGTH_M, "outer_diameter_m": DIAMETER_M, "elements": ELEMENTS}],
        "disks": [{"node": DISK_NODE, "mass_kg": DISK_MASS_KG, "polar_inertia_kgm2": DISK_IP,
                   "transverse_inertia_kgm2": DISK_IT}],
        "bearings": [{"node": n, "kyy": BEARING_N_PER_M, "kzz": BEARING_N_PER_M,
                      "cyy": BEARING_NS_PER_M, "czz": BEARING_NS_PER_M} for n in (0, ELEMENTS)],
    }))


def ross_model():
    import ross as rs

    steel = rs.Material(name="steel_cmp", rho=RHO, E=E_PA, Poisson=POISSON)
    shaft = [rs.ShaftElement(LENGTH_M / ELEMENTS, idl=0.0, odl=DIAMETER_M, material=steel,
                             shear_effects=True, rotary_inertia=True, gyroscopic=True) for _ in range(ELEMENTS)]
    disk = rs.DiskElement(n=DISK_NODE, m=DISK_MASS_KG, Id=DISK_IT, Ip=DISK_IP)
    bearings = [rs.BearingElement(n=n, kxx=BEARING_N_PER_M, cxx=BEARING_NS_PER_M) for n in (0, ELEMENTS)]
    return rs.Rotor(shaft, [disk], bearings)


def main():
    try:
        import ross  # noqa: F401
    except ImportError:
        print("compare_ross: needs ROSS in this environment (see --help: pip install ross-rotordynamics "
              "'plotly<6' -e .)", file=sys.stderr)
        return 2
    ours = rotorsense_model()
    theirs = ross_model()
    worst = 0.0
    print(f"rotor: {LENGTH_M} m x {DIAMETER_M * 1e3:g} mm shaft, {ELEMENTS} elements, disk {DISK_MASS_KG} kg "
          f"at node {DISK_NODE}, bearings {BEARING_N_PER_M:g} N/m at nodes 0 and {ELEMENTS}")
    for speed in SPEEDS_RPM:
        mine = ours.natural_frequencies_hz(speed)[:COUNT]
        modal = theirs.run_modal(speed * 2 * np.pi / 60, num_modes=4 * COUNT, sparse=False)
        ross_hz = np.sort(np.asarray(modal.wd)[np.asarray(modal.wd) > 1e-6])[:COUNT] / (2 * np.pi)
        deviation = mine / ross_hz - 1
        worst = max(worst, float(np.max(np.abs(deviation))))
        print(f"\n{speed:.0f} rpm   rotorsense Hz   ROSS Hz   deviation")
        for a, b, d in zip(mine, ross_hz, deviation):
            print(f"            {a:12.3f}  {b:9.3f}   {100 * d:+.4f} %")
    print(f"\nlargest deviation: {100 * worst:.4f} % (limit 1 %)")
    return 0 if worst <= 0.01 else 1


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/compare_ross.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 agree within 1 %; 1 a frequency differs by more; 2 ROSS is not installed.")
    return parser.parse_args(argv)


if __name__ == "__main__":
    parse_args()
    sys.exit(main())
