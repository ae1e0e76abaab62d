"""PPF through a rig's first critical speed in the 10 kHz sim: a run-up passive and with PPF, side by side.

Usage: `python tools/ppf_runup.py SPEC --ramp-rpm FROM:TO:SECONDS [--config CONFIG.toml] [--seed N]`

Both runs are `rt-loop --driver sim --pace fast` with [model].spec SPEC, the spec's test unbalance and
sensor noise, PPF as the spec's [ppf] states it on its ppf_actuators (every actuator by default); a rig
config named by --config gives the rest (its [loop] rate, [sim] max_mode_hz and unbalances, [controller]
ppf_* fields over the spec's). How the shaft's motion is read (a replay of the run's commands) and what is
printed: rt/ppf_runup.py.
"""

import argparse
import sys

from hil.config import ConfigError, RigConfig, load_config
from rt.build import build
from rt.ppf_runup import measure


def _ramp(text):
    try:
        start, stop, seconds = (float(part) for part in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--ramp-rpm must be FROM:TO:SECONDS, got {text!r}") from None
    if not seconds > 0:
        raise argparse.ArgumentTypeError(f"--ramp-rpm's SECONDS must be > 0, got {text!r}")
    return start, stop, seconds


def replay(difference_m):
    """How close the shaft's replay came to the run, in words."""
    return "replay exact to 1e-12 m" if difference_m <= 1e-12 else f"replay off by {difference_m:.1e} m"


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/ppf_runup.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; 2 bad flags or a spec or config that does not build.")
    parser.add_argument("spec", help="a preset name (hp_rotor) or a rotor spec's TOML path")
    parser.add_argument("--ramp-rpm", type=_ramp, required=True, metavar="FROM:TO:SECONDS",
                        help="the run-up: from, to (rpm) and its length (s), through the first critical")
    parser.add_argument("--config", help="a rig config to start from (its [sim] max_mode_hz, [selfsense], ...)")
    parser.add_argument("--seed", type=int, default=1, help="the sim's noise seed (default 1)")
    args = parser.parse_args(argv)
    start, stop, seconds = args.ramp_rpm
    try:
        base = load_config(args.config) if args.config else RigConfig()
        base = (base.replace("model", spec=args.spec)
                .replace("loop", duration_s=seconds, pace="fast", ring_seconds=seconds + 1.0)
                .replace("sim", ramp_rpm=(start, stop, seconds), seed=args.seed))
        build(base.replace("loop", duration_s=0.01).replace("controller", mode="ppf"))  # refused before any run
        results = {mode: measure(base.replace("controller", mode=mode), seconds) for mode in ("off", "ppf")}
    except (ConfigError, OSError, RuntimeError) as error:
        print(f"ppf_runup: {error}", file=sys.stderr)
        return 2
    off, on = results["off"], results["ppf"]
    print(f"{args.spec}, run-up {start:g} -> {stop:g} rpm in {seconds:g} s:")
    for mode, r in results.items():
        print(f"  {'passive' if mode == 'off' else 'PPF':7s}  shaft {r['shaft_um']:7.2f} um at {r['at_rpm']:5.0f} rpm, "
              f"stacks' elongation {r['elongation_um']:.3f} um, compression {r['compression_um']:.3f} um, "
              f"commands {r['command_v']:5.1f} V ({replay(r['replay_m'])})")
    ratio = on["compression_um"] / off["compression_um"]
    stacks = (f"the stacks' compression by {100 * (1 - ratio):.0f} %" if ratio <= 1 else
              f"raises the stacks' compression {ratio:.1f} x (they carry the control force)")
    print(f"  PPF lowers the shaft's peak by {100 * (1 - on['shaft_um'] / off['shaft_um']):.0f} % and {stacks}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
