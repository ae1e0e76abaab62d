"""How much memory a dense solve of a model needs, how much this process may use, and a clear refusal.

A dense n x n float64 matrix is 8 n^2 bytes: a 5000-element shaft (20 004 DOF) asks 3.2 GB for each of
M, K, D and G0 and 128 GB for its dense eigenproblem, which would fail after minutes of swapping or with a
bare MemoryError. :func:`require_memory` refuses it first, naming what needs how much and the way out.
"""

import os
import resource

from hil.spec import SpecError

HEADROOM = 0.8  # of what is available: the interpreter, the libraries and the other arrays need the rest


class ModelTooLarge(SpecError):
    """A dense computation that cannot fit in the memory this process may use; the message says the way out."""


def available_bytes():
    """What this process may still allocate: the smaller of the memory the kernel reports available
    (``MemAvailable``) and what the address-space limit (``ulimit -v``) leaves; None where neither is known."""
    limits = []
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    limits.append(int(line.split()[1]) * 1024)
    except OSError:  # no /proc (not Linux): that limit is unknown, the address-space one may still apply
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        try:
            with open(f"/proc/{os.getpid()}/statm") as handle:
                used = int(handle.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError):
            used = 0
        limits.append(max(soft - used, 0))
    return min(limits) if limits else None


def dense_bytes(n, count=1, itemsize=8):
    """Bytes of ``count`` dense (n, n) arrays of ``itemsize``-byte items."""
    return int(count) * int(n) * int(n) * int(itemsize)


def require_memory(needed_bytes, what, way_out):
    """Raise :class:`ModelTooLarge` when ``needed_bytes`` exceed :data:`HEADROOM` of :func:`available_bytes`."""
    available = available_bytes()
    if available is not None and needed_bytes > HEADROOM * available:
        raise ModelTooLarge(f"{what} needs {needed_bytes / 1e9:.3g} GB, more than this process may use "
                            f"({available / 1e9:.3g} GB available, {HEADROOM:.0%} of it usable): {way_out}")
