"""The real-time setup a pacing thread asks the OS for: a core, SCHED_FIFO, locked memory, a short timer slack.

Used by the loop's thread (rt.runner), rt-bench's stall floor and the fake DAQ's shared-memory clock
(rt-fake-daq --link shm --cpu N): each reports what it got, since a VM or an unprivileged user gets
some of it or none.
"""

import ctypes
import ctypes.util
import os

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
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        got["sched_fifo"] = priority
    except (OSError, AttributeError) as error:
        got["sched_fifo"] = f"no ({getattr(error, 'strerror', error)})"
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    got["mlockall"] = "yes" if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0 else f"no ({os.strerror(ctypes.get_errno())})"
    got["timer_slack_ns"] = 1 if libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0 else "default"
    return got
