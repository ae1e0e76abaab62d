"""Seeded, per-instance random numbers for compiled kernels (xorshift128+, Box-Muller).

numba's np.random is one global stream per thread: two plants, or a plant and
a test, would share it. Each plant owns a (2,) uint64 state instead, seeded
with splitmix64, so a run is reproducible from its seed alone.
"""

import numpy as np
from numba import njit

_MASK53 = np.uint64((1 << 53) - 1)


def seed_state(seed):
    """A (2,) uint64 xorshift128+ state from any integer seed (splitmix64)."""
    value = int(seed) & 0xFFFFFFFFFFFFFFFF
    state = np.empty(2, dtype=np.uint64)
    for index in range(2):
        value = (value + 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
        z = value
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
        state[index] = z ^ (z >> 31)
    if state[0] == 0 and state[1] == 0:
        state[0] = 1
    return state


@njit(cache=True, nogil=True)
def uniform(state):
    """A float64 in (0, 1) from the xorshift128+ state (updated in place)."""
    s1 = state[0]
    s0 = state[1]
    state[0] = s0
    s1 ^= s1 << np.uint64(23)
    state[1] = s1 ^ s0 ^ (s1 >> np.uint64(17)) ^ (s0 >> np.uint64(26))
    bits = (state[1] + s0) >> np.uint64(11)
    return (np.float64(bits) + 0.5) / 9007199254740992.0


@njit(cache=True, nogil=True)
def gaussian_pair(state):
    """Two independent standard normal samples (Box-Muller)."""
    radius = np.sqrt(-2.0 * np.log(uniform(state)))
    angle = 2.0 * np.pi * uniform(state)
    return radius * np.cos(angle), radius * np.sin(angle)
