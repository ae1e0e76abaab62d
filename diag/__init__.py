"""Unbalance diagnosis (thesis ch. 5): model-based estimation, robust weighting and localisation."""

import dsp  # noqa: F401,E402 - dsp.cache keeps numba's on-disk cache in step with the kernel sources
