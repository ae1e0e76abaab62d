"""The real-time setup a pacing thread asks the OS for: a core, SCHED_FIFO, locked memory, a short timer slack.

Used by the loop's thread (rt.runner), rt-bench's stall floor and the fake DAQ's clocks (rt-fake-daq
--cpu N); the link drivers' I/O threads ask for less (:func:`acquire_io_realtime`): each reports what it
got, since a VM or an unprivileged user gets some of it or none.
"""

import contextlib
import ctypes
import ctypes.util
import gc
import os
import threading

MCL_CURRENT, MCL_FUTURE = 1, 2
PR_SET_TIMERSLACK = 29


def loop_cpu():
    """The core the loop pins itself to: the last one this process may use."""
    return sorted(os.sched_getaffinity(0))[-1]


def acquire_realtime(cpu=None, priority=80):
    """Pin the calling thread, ask for SCHED_FIFO, lock memory, shrink the timer slack; report each."""
    got = {}
    cpu = loop_cpu() if cpu is None else cpu
    try:
        os.sched_setaffinity(0, {cpu})
        got["cpu_pinned"] = cpu
    except OSError as error:
        got["cpu_pinned"] = f"no ({error.strerror})"
    got["sched_fifo"] = _sched_fifo(priority)
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    got["mlockall"] = "yes" if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0 else f"no ({os.strerror(ctypes.get_errno())})"
    got["timer_slack_ns"] = 1 if libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0 else "default"
    return got


def _sched_fifo(priority):
    """SCHED_FIFO at ``priority`` for the calling thread: the priority got, or 'no (reason)'."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return priority
    except (OSError, AttributeError) as error:
        return f"no ({getattr(error, 'strerror', error)})"


IO_PRIORITY = 70  # below the loop's 80: an I/O thread never preempts the tick it feeds


def acquire_io_realtime(priority=IO_PRIORITY):
    """For a link's I/O thread (a bus's receive or send): SCHED_FIFO at ``priority``, every core but the
    loop's (:func:`loop_cpu`) where there are more, a short timer slack; report each. A busy host's
    ordinary processes then cannot hold the blocks back from the loop (docs/deployment.md)."""
    got = {}
    cores = set(os.sched_getaffinity(0))
    others = cores - {loop_cpu()}
    if others:
        try:
            os.sched_setaffinity(0, others)
            got["cpus"] = sorted(others)
        except OSError as error:
            got["cpus"] = f"no ({error.strerror})"
    else:
        got["cpus"] = "no (one core: shared with the loop)"
    got["sched_fifo"] = _sched_fifo(priority)
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    got["timer_slack_ns"] = 1 if libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0 else "default"
    return got


_freezes = 0
_freezes_lock = threading.Lock()


@contextlib.contextmanager
def heap_frozen():
    """While the body runs, every object that exists at its start is out of the cyclic collector's reach.

    A full collection walks every tracked object holding the GIL: about 0.15 s for the 150 000 objects a built
    run holds (numba, scipy, the model), 1 s and more inside a long test process, while a link's receive and
    send threads wait for the GIL and the link watchdog (100 ms) runs out. Frozen, a collection walks only
    what the run itself allocates (microseconds). Nested or overlapping uses (a fake DAQ in the rig PC's
    process) freeze again at each start and unfreeze when the last ends; garbage that existed at the start is
    collected after it. Costs microseconds: nothing is collected first.
    """
    global _freezes
    with _freezes_lock:
        _freezes += 1
        gc.freeze()
    try:
        yield
    finally:
        with _freezes_lock:
            _freezes -= 1
            if _freezes == 0:
                gc.unfreeze()
