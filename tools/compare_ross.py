"""Compare rotorsense's FE model with ROSS (ross-rotordynamics) on two rotors: one with a disk on two
bearings to ground, and the same rotor whose bearings sit on support masses (a multi-body model).

ROSS is an independent open-source rotordynamics code; it is not a runtime
dependency (it is heavy and needs plotly < 6). Run in an environment that has
both:

    python -m venv /tmp/ross && /tmp/ross/bin/pip install ross-rotordynamics 'plotly<6' -e .
    /tmp/ross/bin/python tools/compare_ross.py

Case grounded: a 1 m x 50 mm steel shaft in 10 Timoshenko elements, a 20 kg disk at node 4, bearings
of 1e7 N/m at nodes 0 and 10. Case supported: the same rotor, each bearing (1e7 N/m, 500 N s/m) from
the shaft to a 10 kg support mass, each support on 5e6 N/m and 2000 N s/m to ground: in rotorsense two
[[bodies]] of mass_kg and four [[connections]], in ROSS two PointMass elements, the shaft's
bearings n_link-ed to them and a bearing from each to ground. Prints the damped natural frequencies of
both codes at 0 and 10000 rpm (and, for the damped case, the damping ratios) and exits 1 if any of the first
six frequencies differ by more than 0.5 %. The output is recorded in docs/rotor-model.md.
"""

import argparse
import contextlib
import io
import os
import sys
import warnings

import numpy as np

from hil.rotor import RotorModel
from hil.spec import parse_spec

LENGTH_M, DIAMETER_M, ELEMENTS = 1.0, 0.05, 10
DISK_NODE, DISK_MASS_KG, DISK_IP, DISK_IT = 4, 20.0, 0.4, 0.2
BEARING_N_PER_M = 1e7
SUPPORTED_BEARING_NS_PER_M = 500.0
SUPPORT_MASS_KG, SUPPORT_N_PER_M, SUPPORT_NS_PER_M = 10.0, 5e6, 2000.0
E_PA, RHO, POISSON = 2.11e11, 7810.0, 0.3
SPEEDS_RPM = (0.0, 10000.0)
COUNT = 6
LIMIT = 0.005  # the 0.5 %
CASES = ("grounded", "supported")


def rotorsense_model(case):
    document = {
        "materials": {"steel": {"youngs_modulus_pa": E_PA, "density_kg_m3": RHO, "poisson": POISSON}},
        "shaft": [{"length_m": LENGTH_M, "outer_diameter_m": DIAMETER_M, "elements": ELEMENTS}],
        "disks": [{"node": DISK_NODE, "mass_kg": DISK_MASS_KG, "polar_inertia_kgm2": DISK_IP,
                   "transverse_inertia_kgm2": DISK_IT}],
    }
    if case == "grounded":
        document["bearings"] = [{"node": n, "kyy": BEARING_N_PER_M, "kzz": BEARING_N_PER_M} for n in (0, ELEMENTS)]
    else:
        document["bodies"] = [{"name": f"support{n}", "mass_kg": SUPPORT_MASS_KG} for n in (0, ELEMENTS)]
        document["connections"] = [
            {"name": f"bearing{n}", "from": f"rotor:{n}", "to": f"support{n}:0", "kyy": BEARING_N_PER_M,
             "kzz": BEARING_N_PER_M, "cyy": SUPPORTED_BEARING_NS_PER_M, "czz": SUPPORTED_BEARING_NS_PER_M}
            for n in (0, ELEMENTS)] + [
            {"name": f"support{n} to ground", "from": f"support{n}:0", "to": "ground", "kyy": SUPPORT_N_PER_M,
             "kzz": SUPPORT_N_PER_M, "cyy": SUPPORT_NS_PER_M, "czz": SUPPORT_NS_PER_M} for n in (0, ELEMENTS)]
    return RotorModel(parse_spec(document))


def import_ross():
    """ROSS, imported without the lines its thermodynamics dependency (ccp, through CoolProp's C library)
    prints about REFPROP: standard output is pointed at /dev/null at the descriptor while it loads."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as sink, contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            os.dup2(sink.fileno(), 1)
            warnings.simplefilter("ignore")
            import ross
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    return ross


def ross_model(case):
    rs = import_ross()

    steel = rs.Material(name="steel_cmp", rho=RHO, E=E_PA, Poisson=POISSON)
    shaft = [rs.ShaftElement(LENGTH_M / ELEMENTS, idl=0.0, odl=DIAMETER_M, material=steel,
                             shear_effects=True, rotary_inertia=True, gyroscopic=True) for _ in range(ELEMENTS)]
    disk = rs.DiskElement(n=DISK_NODE, m=DISK_MASS_KG, Id=DISK_IT, Ip=DISK_IP)
    if case == "grounded":
        bearings = [rs.BearingElement(n=n, kxx=BEARING_N_PER_M, cxx=0.0) for n in (0, ELEMENTS)]
        return rs.Rotor(shaft, [disk], bearings)
    support_nodes = {0: ELEMENTS + 1, ELEMENTS: ELEMENTS + 2}  # ROSS numbers extra nodes after the shaft's
    bearings = [rs.BearingElement(n=n, kxx=BEARING_N_PER_M, cxx=SUPPORTED_BEARING_NS_PER_M, n_link=link)
                for n, link in support_nodes.items()]
    bearings += [rs.BearingElement(n=link, kxx=SUPPORT_N_PER_M, cxx=SUPPORT_NS_PER_M)
                 for link in support_nodes.values()]
    masses = [rs.PointMass(n=link, m=SUPPORT_MASS_KG) for link in support_nodes.values()]
    return rs.Rotor(shaft, [disk], bearings, point_mass_elements=masses)


def compare(case):
    """The largest relative deviation of the first COUNT damped frequencies over SPEEDS_RPM; prints the table."""
    ours, theirs = rotorsense_model(case), ross_model(case)
    damped = case == "supported"
    print(f"case {case}: {LENGTH_M} m x {DIAMETER_M * 1e3:g} mm shaft, {ELEMENTS} elements, disk {DISK_MASS_KG} kg "
          f"at node {DISK_NODE}, bearings {BEARING_N_PER_M:g} N/m at nodes 0 and {ELEMENTS}"
          + (f" ({SUPPORTED_BEARING_NS_PER_M:g} N s/m) on {SUPPORT_MASS_KG:g} kg supports, {SUPPORT_N_PER_M:g} N/m "
             f"and {SUPPORT_NS_PER_M:g} N s/m to ground" if damped else ""))
    worst = 0.0
    for speed in SPEEDS_RPM:
        modes = ours.modes(speed)[:COUNT]
        mine = np.array([m.frequency_hz for m in modes])
        modal = theirs.run_modal(speed * 2 * np.pi / 60, num_modes=4 * COUNT, sparse=False)
        wd, wn = np.asarray(modal.wd), np.asarray(modal.wn)
        oscillating = wd > 1e-6
        order = np.argsort(wd[oscillating])[:COUNT]
        ross_hz = wd[oscillating][order] / (2 * np.pi)
        ross_zeta = np.sqrt(np.clip(1.0 - (wd[oscillating][order] / wn[oscillating][order]) ** 2, 0.0, None))
        deviation = mine / ross_hz - 1
        worst = max(worst, float(np.max(np.abs(deviation))))
        header = f"\n{speed:.0f} rpm   rotorsense Hz   ROSS Hz   deviation"
        print(header + ("   damping ratio rotorsense / ROSS" if damped else ""))
        for mode, a, b, d, z in zip(modes, mine, ross_hz, deviation, ross_zeta):
            print(f"            {a:12.3f}  {b:9.3f}   {100 * d:+.4f} %"
                  + (f"   {mode.damping_ratio:.4f} / {z:.4f}" if damped else ""))
    print(f"largest deviation: {100 * worst:.4f} % (limit {100 * LIMIT:g} %)\n")
    return worst


def main(argv=None):
    args = parse_args(argv)
    try:
        import_ross()
    except ImportError:
        print("compare_ross: needs ROSS in this environment (see --help: pip install ross-rotordynamics "
              "'plotly<6' -e .)", file=sys.stderr)
        return 2
    worst = max(compare(case) for case in ((args.case,) if args.case else CASES))
    return 0 if worst <= LIMIT else 1


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/compare_ross.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 agree within 0.5 %; 1 a frequency differs by more; 2 ROSS "
                                            "is not installed.")
    parser.add_argument("--case", choices=CASES, help="one case only (default: both)")
    return parser.parse_args(argv)


if __name__ == "__main__":
    sys.exit(main())
