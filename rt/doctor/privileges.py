"""What the loop's thread may ask for: SCHED_FIFO, locked memory, a short timer slack (dsp.realtime asks).

Read from this process's /proc/self (its capabilities and resource limits,
which a systemd unit's LimitRTPRIO / LimitMEMLOCK set for the service), so
run rt-doctor as the user, and under the limits, the loop will run with.
"""

from rt.doctor.report import FAIL, OK, WARN, Finding

LOOP_PRIORITY = 80  # dsp.realtime.acquire_realtime's SCHED_FIFO priority
# mlockall(MCL_CURRENT) locks every page rt-loop maps: about 0.9 GiB (numba, scipy, the rings; the VmLck of a
# running rt-loop); a limit below this is taken as refusing it
LOCKED_BYTES_NEEDED = 4 * 2**30
CAP_IPC_LOCK, CAP_SYS_NICE = 14, 23


def capabilities(host):
    """(effective capability bits, None) or (None, why) from /proc/self/status."""
    status, why = host.read("/proc/self/status")
    if status is None:
        return None, f"cannot read /proc/self/status ({why})"
    for line in status.splitlines():
        if line.startswith("CapEff:"):
            try:
                return int(line.split()[1], 16), None
            except (IndexError, ValueError):
                return None, f"cannot parse {line.strip()!r} in /proc/self/status"
    return None, "no CapEff line in /proc/self/status"


def limit(host, title):
    """(soft limit as int, or the string "unlimited", None) or (None, why) from /proc/self/limits."""
    table, why = host.read("/proc/self/limits")
    if table is None:
        return None, f"cannot read /proc/self/limits ({why})"
    for line in table.splitlines():
        if line.startswith(title):
            words = line[len(title):].split()
            if not words:
                break
            if words[0] == "unlimited":
                return "unlimited", None
            try:
                return int(words[0]), None
            except ValueError:
                return None, f"cannot parse {line.strip()!r} in /proc/self/limits"
    return None, f"no {title!r} line in /proc/self/limits"


def _has(caps, bit):
    return caps is not None and bool(caps >> bit & 1)


def sched_fifo(host, cpu):
    """SCHED_FIFO at the loop's priority: CAP_SYS_NICE, or RLIMIT_RTPRIO at least that; and RT throttling."""
    caps, why_caps = capabilities(host)
    rtprio, why_limit = limit(host, "Max realtime priority")
    runtime, _ = host.read("/proc/sys/kernel/sched_rt_runtime_us")
    data = {"cap_sys_nice": _has(caps, CAP_SYS_NICE), "rlimit_rtprio": rtprio, "sched_rt_runtime_us": runtime}
    fix = (f"run the loop under a systemd unit with LimitRTPRIO={LOOP_PRIORITY} (docs/deployment.md), or add "
           f"'@realtime - rtprio {LOOP_PRIORITY}' to /etc/security/limits.d/rotorsense.conf and put the user "
           "in that group")
    throttle = ""
    if runtime not in (None, "-1"):
        # RT throttling: FIFO tasks may run this much of each second (the loop sleeps part of each period)
        throttle = f"; RT tasks throttled to {runtime} us of each second"
    if _has(caps, CAP_SYS_NICE):
        return Finding("sched_fifo", OK, f"allowed (CAP_SYS_NICE){throttle}", data=data)
    if rtprio == "unlimited" or (isinstance(rtprio, int) and rtprio >= LOOP_PRIORITY):
        return Finding("sched_fifo", OK, f"allowed (RLIMIT_RTPRIO {rtprio}){throttle}", data=data)
    if rtprio is None and caps is None:
        return Finding("sched_fifo", WARN, f"unknown: {why_caps}; {why_limit}", fix, data)
    found = (f"not allowed: RLIMIT_RTPRIO {rtprio if rtprio is not None else '?'} < {LOOP_PRIORITY} and no "
             "CAP_SYS_NICE (the loop runs as an ordinary task: every other task may preempt it)")
    return Finding("sched_fifo", FAIL, found, fix, data)


def mlockall(host, cpu):
    """mlockall(MCL_CURRENT | MCL_FUTURE): CAP_IPC_LOCK, or an unlimited RLIMIT_MEMLOCK (the process maps
    hundreds of MB: numba, scipy)."""
    caps, why_caps = capabilities(host)
    memlock, why_limit = limit(host, "Max locked memory")
    data = {"cap_ipc_lock": _has(caps, CAP_IPC_LOCK), "rlimit_memlock": memlock}
    fix = "LimitMEMLOCK=infinity in the systemd unit (or '@realtime - memlock unlimited' in limits.d)"
    if _has(caps, CAP_IPC_LOCK):
        return Finding("mlockall", OK, "allowed (CAP_IPC_LOCK)", data=data)
    if memlock == "unlimited":
        return Finding("mlockall", OK, "allowed (RLIMIT_MEMLOCK unlimited)", data=data)
    if isinstance(memlock, int) and memlock >= LOCKED_BYTES_NEEDED:
        return Finding("mlockall", OK, f"allowed (RLIMIT_MEMLOCK {memlock / 2**30:g} GiB; rt-loop locks about 0.9 GiB)",
                       data=data)
    if memlock is None and caps is None:
        return Finding("mlockall", WARN, f"unknown: {why_caps}; {why_limit}", fix, data)
    shown = f"{memlock / 2**20:g} MiB" if isinstance(memlock, int) else "unread"
    verdict = "refused" if isinstance(memlock, int) and memlock < 2**30 else "at risk"
    return Finding("mlockall", WARN, f"{verdict}: RLIMIT_MEMLOCK {shown} (rt-loop locks about 0.9 GiB; less than "
                   "4 GiB leaves little headroom) and no CAP_IPC_LOCK (a page fault in the loop costs tens of us to "
                   "ms)", fix, data)


def timer_slack(host, cpu):
    """The timer slack a sleep may overshoot by; the loop's thread sets its own to 1 ns (prctl)."""
    slack, why = host.read("/proc/self/timerslack_ns")
    if slack is None:
        return Finding("timer_slack", WARN, f"cannot read /proc/self/timerslack_ns ({why}): a kernel older than "
                       "4.6 has no per-thread slack to read", "a kernel of 4.6 or later")
    try:
        value = int(slack)
    except ValueError:
        return Finding("timer_slack", WARN, f"cannot parse /proc/self/timerslack_ns: {slack[:40]!r}",
                       "check the kernel by hand")
    return Finding("timer_slack", OK, f"{value} ns by default; the loop's thread sets its own to 1 ns "
                   "(prctl PR_SET_TIMERSLACK, no privilege needed)", data={"default_ns": value})


CHECKS = (sched_fifo, mlockall, timer_slack)
