"""No kernel compiles while the loop runs: a compile holds the GIL, and mid-run that stalls a link driver's I/O
threads past the link watchdog (on a cold cache the serial example latched 'no input from the link within the
watchdog time' at tick 5: the live diagnosis took its phasors of strided ring columns, a layout the warm-up
did not compile)."""

import sys

from numba.core.registry import CPUDispatcher

from hil.config import RigConfig, overlay
from rt.session import Session, warm_diagnosis


def dispatchers():
    """Every compiled function of the package's modules loaded now, with the signatures it has."""
    found = {}
    for name, module in list(sys.modules.items()):
        if name.split(".")[0] in ("dsp", "diag", "hil", "drivers", "rt") and module is not None:
            for attribute, value in vars(module).items():
                if isinstance(value, CPUDispatcher):
                    found[f"{value.py_func.__module__}.{value.py_func.__qualname__}"] = value
    return found


def test_the_diagnosis_thread_compiles_nothing_once_the_run_has_started():
    session = Session(overlay(RigConfig(), pace="fast", duration_s=2.0))
    warm_diagnosis(session.live)
    session.setup.kernel.compile(tuple(__import__("numba").typeof(a) for a in session.setup.kernel_args()))
    before = {name: len(d.signatures) for name, d in dispatchers().items()}
    result = session.run()
    assert result.summary["one_x"] is not None  # the diagnosis thread did take its phasors
    grown = {name: (before.get(name, 0), len(d.signatures)) for name, d in dispatchers().items()
             if len(d.signatures) > before.get(name, 0)}
    assert grown == {}, f"compiled during the run (signatures before, after): {grown}"
