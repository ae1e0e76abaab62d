"""The plant's step with the truncated modes coupled against the static correction alone, side by side.

Usage: `python tools/bench_plant_step.py [--spec hp_rotor] [--max-mode-hz 0] [--rounds 7] [--ticks 50000]`

One process builds the spec's plant twice (truncated_modes auto, which couples where the spec has
connection damping, and static), 9000 rpm held, 1000 g mm at the spec's first unbalance plane, noise on,
and times Plant.run over --ticks ticks at the offset voltages, the two in alternation, per round.
Prints the median per-tick cost of each and the median, min and max of the per-round ratio. Nothing is
written.
"""

import argparse
import statistics
import sys
import time

import numpy as np

from hil.plant import STABLE_MODE_FRACTION, Plant, PlantConfig, SpeedProfile, Unbalance, default_max_mode_hz
from hil.presets import resolve_spec
from hil.rotor import load_spec


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/bench_plant_step.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 printed; 2 bad flags or a spec that does not load.")
    parser.add_argument("--spec", default="hp_rotor",
                        help="preset name or a rotor spec's TOML path (default hp_rotor)")
    parser.add_argument("--max-mode-hz", type=float, default=0.0,
                        help="the plant's modes kept, as [sim] max_mode_hz (default 0: 2500 Hz at 10 kHz)")
    parser.add_argument("--rounds", type=int, default=7, help="rounds, each timing both plants (default 7)")
    parser.add_argument("--ticks", type=int, default=50_000, help="ticks timed per plant and round (default 50000)")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.ticks < 1:
        parser.error("--rounds and --ticks must be >= 1")
    if not 0.0 <= args.max_mode_hz <= STABLE_MODE_FRACTION * 10_000.0:
        parser.error(f"--max-mode-hz must lie in 0..{STABLE_MODE_FRACTION * 10_000.0:g} Hz (0: the default)")
    try:
        rotor = load_spec(resolve_spec(args.spec))
    except (OSError, ValueError) as error:
        print(f"bench_plant_step: {error}", file=sys.stderr)
        return 2
    planes = rotor.spec.unbalance_planes
    unbalances = (Unbalance(planes[0].name, 1000.0),) if planes else ()
    max_mode_hz = args.max_mode_hz or default_max_mode_hz(10_000.0)
    try:
        plants = {mode: Plant(PlantConfig(rotor, speed=SpeedProfile.constant(9000.0), unbalances=unbalances,
                                          max_mode_hz=max_mode_hz, truncated_modes=mode)) for mode in ("auto", "static")}
    except ValueError as error:
        print(f"bench_plant_step: {args.spec}: {error}", file=sys.stderr)
        return 2
    if not plants["auto"].reduced.coupled:
        print(f"bench_plant_step: {args.spec} has no connection damping: auto is static there", file=sys.stderr)
    commands = {mode: np.tile(plant.offset_v, (args.ticks, 1)) for mode, plant in plants.items()}
    for mode, plant in plants.items():
        plant.run(commands[mode][:1000])  # compiled and warm
    costs = {mode: [] for mode in plants}
    for _ in range(args.rounds):
        for mode, plant in plants.items():
            started = time.perf_counter()
            plant.run(commands[mode])
            costs[mode].append((time.perf_counter() - started) / args.ticks * 1e6)
    ratios = [a / b for a, b in zip(costs["auto"], costs["static"])]
    print(f"{args.spec}: {plants['auto'].modes_kept} modes, {len(rotor.actuator_names)} actuators; "
          f"{args.rounds} rounds of {args.ticks} ticks")
    for mode in plants:
        label = "coupled" if plants[mode].reduced.coupled else "static"
        print(f"  {mode:6s} ({label}): {statistics.median(costs[mode]):.3f} us per tick, median")
    print(f"  auto / static per round: median {statistics.median(ratios):.3f} (min {min(ratios):.3f}, "
          f"max {max(ratios):.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
