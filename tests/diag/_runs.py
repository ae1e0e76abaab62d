"""The stationary HIL runs the diagnosis tests record: three speeds, 1.5 s each, the sim as fast as it goes."""

from hil.config import RigConfig, overlay
from rt.session import run

SPEEDS = (8000.0, 10000.0, 12000.0)


def ring(number, gmm, deg=0.0):
    """A test unbalance on ring ``number``: [sim].unbalances' item."""
    return {"plane": f"ring{number}", "gmm": float(gmm), "deg": float(deg)}


def stationary_config(unbalances, seed, **options):
    """The config of a run over SPEEDS with ``unbalances`` (see :func:`ring`) and noise ``seed``."""
    return overlay(RigConfig(), driver="sim", pace="fast", steps_rpm=SPEEDS, dwell_s=1.5, seed=seed,
                   unbalances=tuple(unbalances), **options)


def stationary_run(unbalances, seed, record=None, reference=None, record_precision="compact", **options):
    """One such run through the session API (rt.session.run); returns its RunResult, asserting a clean end."""
    result = run(stationary_config(unbalances, seed, **options), record=record, reference=reference,
                 record_precision=record_precision)
    assert result.exit_status == 0, result.faults
    return result
