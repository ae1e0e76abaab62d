"""The stationary HIL runs the diagnosis tests record: three speeds, 1.5 s each, the sim at --pace fast."""

from rt.cli import main as loop_main

SPEEDS = "8000,10000,12000"


def stationary_run(unbalances, seed, *extra):
    """rt-loop over SPEEDS with the given ``--unbalance`` values and ``--seed``; True when it exits 0."""
    argv = ["--driver", "sim", "--pace", "fast", "--steps-rpm", SPEEDS, "--dwell", "1.5", "--quiet", "--seed", str(seed)]
    for unbalance in unbalances:
        argv += ["--unbalance", unbalance]
    return loop_main(argv + list(extra)) == 0
