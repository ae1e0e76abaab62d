"""Compiled per-sample kernels of rotorsense and their off-line design.

Modules, one job each:

- :mod:`dsp.fir`         linear-phase FIR band-pass (design + kernel)
- :mod:`dsp.iir`         second-order-sections IIR high-pass (design + kernel)
- :mod:`dsp.ppf`         positive position feedback filters, thesis eq. A.1
- :mod:`dsp.hysteresis`  ellipse model of the actuator's charge-voltage loop
- :mod:`dsp.selfsense`   the self-sensing chain: voltage and current -> displacement
- :mod:`dsp.fxlms`       narrowband MIMO FxLMS with a secondary-path lookup table

Kernel convention (docs/dsp.md): every per-sample kernel is a plain
``@njit(cache=True, nogil=True)`` function over preallocated float64/int64
arrays, never compiled with ``fastmath`` (it would delete the NaN checks the
safety layer relies on), allocation- and exception-free inside a step.
Parameters live in frozen dataclasses in SI units with the unit in the name,
validated up front with a ``ValueError`` that names the broken rule.
"""

from dsp.cache import ensure_fresh

ensure_fresh()  # before any kernel runs: numba's cache must not hold a build of other sources
