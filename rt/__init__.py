"""The real-time side of rotorsense: clocks, ring buffers, safety, the compiled loop and its CLIs."""

import dsp  # noqa: F401,E402 - dsp.cache keeps numba's on-disk cache in step with the kernel sources
