"""Derive a PPF tuning for a rig from its model and print it as the spec's [ppf] table.

Usage: `python tools/ppf_design.py SPEC [--config CONFIG.toml] [--sensing chain|gauge|sensor] [--sensors
A=S,...]`; SPEC is a preset name or a rotor spec's
TOML path. The self-sensing chain is the one the loop would build for it; a rig config named by --config
gives its [loop] rate and [selfsense] filter (the nominal chain only: an identified table, the linear model
or a stated gain_m_per_c are refused), its [controller] ppf_actuators (default every actuator) and its [sim]
unbalances (default the spec's test unbalance). How the tuning is found and what it assumes:
rt/ppf_design.py. Prints a line per stage on stderr (it takes 15 s to a few minutes on a 2-core machine),
then what the model predicts for the test unbalance and the [ppf] table to paste into the spec.
`--sensing gauge` designs for PPF fed by each stack's strain gauge (inputs gauge_elongation, gauge_compression:
no chain delay, a 1 Hz high-pass; the spec needs a strain gauge on every PPF actuator) instead of the chain;
`--sensing sensor` for PPF fed a spec sensor per actuator (input sensor, the same high-pass): the spec's
[ppf].sensors, each named in `--sensors ACTUATOR=SENSOR,...` replaced.
"""

import argparse
import sys

from hil.config import ConfigError, RigConfig, load_config
from hil.rig import controller_channels, load_rotor, sim_test_unbalances
from rt.build import self_sensing_bank
from rt.ppf_design import GAIN_MARGIN, SENSING_ERROR, SENSINGS, PpfDesignError, design_ppf


def sensor_mapping(text):
    """{actuator: sensor} of --sensors "A=S,B=T"; PpfDesignError naming a malformed item."""
    mapping = {}
    for item in text.split(","):
        actuator, equals, sensor = item.strip().partition("=")
        if not (equals and actuator.strip() and sensor.strip()):
            raise PpfDesignError(f"--sensors: {item.strip()!r} is not ACTUATOR=SENSOR")
        mapping[actuator.strip()] = sensor.strip()
    return mapping


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/ppf_design.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; 2 bad flags, a spec or config that does not load, or a model that gives no tuning.")
    parser.add_argument("spec", help="a preset name (hp_rotor) or a rotor spec's TOML path")
    parser.add_argument("--config", help="a rig config: its [loop] rate, [selfsense] filter, [controller] "
                                         "ppf_actuators and [sim] unbalances")
    parser.add_argument("--sensing", choices=SENSINGS, default="chain",
                        help="what PPF is fed through: chain (default), the self-sensing chain; gauge, each "
                             "stack's strain gauge (the spec must declare one on every PPF actuator); sensor, a "
                             "spec sensor per actuator (--sensors)")
    parser.add_argument("--sensors", metavar="ACTUATOR=SENSOR,...",
                        help="with --sensing sensor: the spec sensor each named PPF actuator's filter reads, "
                             "over the spec's [ppf].sensors (the others keep theirs)")
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config) if args.config else RigConfig()
        config = config.replace("model", spec=args.spec)
        rotor = load_rotor(config.model_spec, "SPEC")
        chains, _ = self_sensing_bank(config, rotor)
        actuators = controller_channels(config, rotor)[0]
        unbalance = sim_test_unbalances(config.sim, rotor.spec)[0]
        ss = config.selfsense
        if args.sensing == "chain" and (ss.capacitance_f or ss.model != "ellipse" or ss.gain_m_per_c):
            raise PpfDesignError("the config's [selfsense] states an identified table, the linear model or its "
                                 "own gain_m_per_c: the design models the error of the nominal chain only (the "
                                 "ellipse fitted to the stacks' nominal model, gain 1 / (n d33 k))")
        if args.sensors and args.sensing != "sensor":
            raise PpfDesignError("--sensors names what --sensing sensor reads: give --sensing sensor too")
        sensors = None
        if args.sensing == "sensor":  # --sensors over the spec's mapping, actuator by actuator
            sensors = {**dict(rotor.spec.ppf.sensors if rotor.spec.ppf else ()),
                       **(sensor_mapping(args.sensors) if args.sensors else {})}
        design = design_ppf(rotor, chains[0], config.loop.rate_hz, actuators, unbalance,
                            progress=lambda text: print(text, file=sys.stderr, flush=True), sensing=args.sensing,
                            sensors=sensors)
    except (ConfigError, PpfDesignError, OSError) as error:
        print(f"ppf_design: {error}", file=sys.stderr)
        return 2
    compression, shaft = design.reductions
    print(f"{rotor.spec.name}: first peak {design.peak_hz:.2f} Hz ({60 * design.peak_hz:.0f} rpm) for "
          + ", ".join(f"{u['gmm']:g} g mm at {u['plane']}" for u in unbalance))
    sensed = {"chain": "the self-sensing", "gauge": "the gauges"}.get(args.sensing, "the sensors")
    fed = (f"the {design.input}" if not design.sensors else
           "each one's sensor (" + ", ".join(f"{a}: {x}" for a, x in design.sensors) + ")")
    print(f"PPF on {', '.join(actuators)}, fed {fed}: the shaft's largest displacement "
          f"{1e6 * design.open_shaft_m:.2f} -> {1e6 * design.closed_shaft_m:.2f} um ({100 * shaft:.0f} %), "
          f"the stacks' largest compression {1e6 * design.open_compression_m:.3f} -> "
          f"{1e6 * design.closed_compression_m:.3f} um ("
          + (f"{100 * compression:.0f} %" if compression >= 0 else
             f"{design.closed_compression_m / design.open_compression_m:.1f} x: the stacks carry the control force")
          + "), commands up to "
          f"{design.max_command_v:.1f} V (budget {design.budget_v:.0f} V); stable at its gain and at "
          f"{GAIN_MARGIN:g} x it with {sensed} {100 * SENSING_ERROR:g} % off at "
          + ", ".join(f"{s:.0f}" for s in design.speeds_checked_rpm) + " rpm")
    print()
    print(design.toml(), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
