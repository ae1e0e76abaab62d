"""What a DAQ's zero-order hold does to the closed-loop diagnosis's voltage phasors, per loop rate.

For a rig (default the IMS preset) at one speed (default 10000 rpm), at each loop rate (default 10000, 5000 and
2000 Hz): the phase of a stack voltage sampled at the end of each held command against the voltage whose
fundamental drives the stack (hil.rig.measured_voltage_path, the first actuator's amplifier), and how far the
hold's images put each of the first actuator's model outputs behind their FRF (diag.estimation.actuator_influence
with held_at_hz against without): the stack's own elongation and each spec sensor named by --outputs (default
the first eddy-current probe). These are the numbers docs/diagnosis.md quotes under "How the DAQ samples".
Prints one markdown table; about two seconds.
"""

import argparse
import math
import sys

import numpy as np

from diag.estimation import actuator_influence
from hil.config import RigConfig
from hil.rig import measured_voltage_path, model_rotor

RATES_HZ = (10_000.0, 5_000.0, 2_000.0)


def rates(text):
    """--rates: loop rates in Hz, comma-separated, each > 0."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give loop rates in Hz separated by commas") from None
    if not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: every rate must be finite and > 0")
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"{text!r}: each rate once")
    return values


def table(spec, speed_rpm, rates_hz, outputs=None):
    """(actuator, outputs, rows): per rate (rate, measured-voltage phase (deg), {output: image phase (deg)})."""
    rotor = model_rotor(RigConfig().replace("model", spec=spec))
    actuator = rotor.actuator_names[0]
    if outputs is None:
        outputs = tuple(s.name for s in rotor.spec.sensors if s.kind == "eddy_current")[:1]
    outputs = tuple(dict.fromkeys((f"stack:{actuator}",) + tuple(outputs)))  # each once, the stack's first
    amplifier_hz = rotor.spec.actuator(actuator).electrics.amplifier_bandwidth_hz
    plain = actuator_influence(rotor, [speed_rpm], outputs, actuators=(actuator,))[:, 0]
    rows = []
    for rate_hz in rates_hz:
        if not rate_hz > 2.0 * speed_rpm / 60.0:
            raise ValueError(f"a loop rate of {rate_hz:g} Hz cannot carry the 1X at {speed_rpm / 60.0:g} Hz "
                             "(twice it at least)")
        voltage = float(np.angle(measured_voltage_path(speed_rpm / 60.0, rate_hz, amplifier_hz), deg=True))
        held = actuator_influence(rotor, [speed_rpm], outputs, actuators=(actuator,), held_at_hz=rate_hz)[:, 0]
        rows.append((rate_hz, voltage, dict(zip(outputs, np.angle(held / plain, deg=True)))))
    return actuator, outputs, rows


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/hold_table.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; 2 a bad argument or a rate that cannot carry "
                                            "the 1X (the usage, then the reason).")
    parser.add_argument("--spec", default="ims_testbench", help="a preset name or a TOML path (default ims_testbench)")
    parser.add_argument("--speed-rpm", type=float, default=10_000.0, help="the speed (default 10000 rpm)")
    parser.add_argument("--rates", type=rates, default=RATES_HZ, metavar="HZ,HZ,...",
                        help=f"loop rates (default {','.join(f'{r:g}' for r in RATES_HZ)})")
    parser.add_argument("--outputs", metavar="NAME,NAME,...", type=lambda text: tuple(text.split(",")),
                        help="spec sensors besides the stack's own elongation (default the first eddy-current probe)")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.speed_rpm) and args.speed_rpm > 0):
        parser.error(f"--speed-rpm must be finite and > 0, got {args.speed_rpm:g}")
    try:
        actuator, outputs, rows = table(args.spec, args.speed_rpm, args.rates, args.outputs)
    except ValueError as error:
        parser.error(str(error))
    print(f"{args.spec} at {args.speed_rpm:g} rpm, actuator {actuator}: phase in deg, sampled at the end of each "
          "hold; the voltage against the one driving the stack, the images' sum against the FRF")
    print("| loop rate | measured voltage | " + " | ".join(f"{o}, images" for o in outputs) + " |")
    print("| --- | --- | " + " | ".join("---" for _ in outputs) + " |")
    for rate_hz, voltage, images in rows:
        print(f"| {rate_hz:g} Hz | {voltage:+.2f} | " + " | ".join(f"{images[o]:+.3f}" for o in outputs) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
