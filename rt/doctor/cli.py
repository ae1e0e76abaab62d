"""``rt-doctor``: a readiness report of this machine for the 10 kHz loop, each line OK / WARN / FAIL with the fix.

    rt-doctor                      # every check, and a 5 s stall floor on the loop's core
    rt-doctor --json > doctor.json # the same as JSON
    rt-doctor --warm               # first compile every kernel into the cache (once per install)
    rt-doctor --cpu 3 --rate 5000  # the loop on core 3 at 5 kHz

The checks: the kernel (PREEMPT_RT), isolated cores (isolcpus, nohz_full,
rcu_nocbs), the loop core's frequency governor, SCHED_FIFO and mlockall
(this process's capabilities and limits: run it as the loop's user, under
the loop's limits), the timer slack, device interrupts on the loop's core,
CAN interfaces, USB serial adapters and their latency timer, /dev/shm, the
compiled cache, and the stall floor (rt-bench's: the pacing loop with no
work on the loop's core). docs/deployment.md explains each line and its fix.

Exit status: 0 nothing FAILs, 1 something FAILs, 2 bad input (one line, nothing measured).
"""

import argparse
import json
import os
import platform
import sys

from rt.doctor import cache, cpu as cpu_checks, devices, privileges
from rt.doctor.host import Host, format_cpu_list
from rt.doctor.report import FAIL, WARN, Finding, text, worst
from dsp.pipes import quiet_on_closed_pipe

WATCHDOG_S = 0.1  # the links' shortest watchdog (hil.config.link_watchdogs): a stall longer latches a link fault


def parser():
    p = argparse.ArgumentParser(prog="rt-doctor", description="Is this machine ready for the 10 kHz loop? Each "
                                "line OK / WARN / FAIL with the fix (docs/deployment.md).",
                                epilog="Exit status: 0 nothing FAILs, 1 something FAILs, 2 bad input.")
    p.add_argument("--cpu", type=int, metavar="N", help="the loop's core (default: the last this process may use, "
                                                       "the one rt-loop pins its loop to)")
    p.add_argument("--rate", type=float, default=10_000.0, metavar="HZ",
                   help="the loop's rate, for the stall floor's period and the shm segment's size (default 10000)")
    p.add_argument("--stall-s", type=float, default=5.0, metavar="S",
                   help="seconds of stall-floor measurement (default 5; 0: not measured)")
    p.add_argument("--warm", action="store_true", help="compile every kernel into the cache first (about a minute "
                                                       "cold; seconds when warm)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--root", metavar="DIR", default="/",
                   help="read /proc, /sys and /dev under DIR (a copy of another machine's tree); the stall floor "
                        "and the compiled cache are this machine's and not checked then")
    return p


def stall_floor(seconds, rate_hz, cpu):
    """The stall floor on the loop's core: OK when no period was lost, WARN when some were, FAIL when a gap
    reached the links' watchdog (a fault on a real link)."""
    from hil.config import RigConfig
    from rt.bench import measure_stall_floor

    period_ns = int(round(1e9 / rate_hz))
    spin_ns = min(int(RigConfig().loop.spin_us * 1e3), period_ns // 2)
    floor = measure_stall_floor(seconds, period_ns, spin_ns, cpu)
    # a stall while spinning is a gap between clock reads; one while asleep, a late wake
    lost, longest = floor["periods_lost"], max(floor["longest_gap_us"], floor["latest_wake_us"])
    got = floor["privileges"]
    setup = ", ".join(f"{k} {v}" for k, v in got.items())
    found = (f"{lost} periods of {period_ns / 1e3:g} us lost in {seconds:g} s ({floor['periods_lost_per_s']:.1f}/s), "
             f"longest stall {longest:.0f} us, wake lateness p99.9 {floor['lateness_us']['p99_9']:.1f} us ({setup})")
    if longest >= WATCHDOG_S * 1e6:
        return Finding("stall_floor", FAIL, found + f": a stall as long as the links' watchdog "
                       f"({WATCHDOG_S * 1e3:g} ms) latches a link fault", "see the WARN lines above: an RT kernel, an isolated core, "
                       "SCHED_FIFO", floor)
    if lost:
        return Finding("stall_floor", WARN, found + ": each lost period is a late command at 10 kHz",
                       "an RT kernel and an isolated core (the lines above) take it toward zero; rt-bench "
                       "measures it against the loop", floor)
    return Finding("stall_floor", OK, found, data=floor)


def running_loops(host):
    """The pids of the rt-loop processes running on this machine (their command lines in /proc), this one
    aside."""
    found = []
    for entry in host.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        line, _ = host.read(f"/proc/{entry}/cmdline")
        words = (line or "").split("\0")
        if any(os.path.basename(w) == "rt-loop" for w in words[:2]) or "rt.cli" in words[1:3]:
            found.append(int(entry))
    return found


def run_checks(host, loop_cpu, rate_hz, stall_s=0.0):
    """Every finding, in report order. ``host``: a Host; ``loop_cpu``: the loop's core."""
    from drivers.shm_layout import geometry_for
    from hil.config import RigConfig
    from hil.rig import model_rotor, rig_layout

    findings = []
    for check in (*cpu_checks.CHECKS, *privileges.CHECKS):
        findings.append(check(host, loop_cpu))
    findings.extend(devices.can(host, loop_cpu))
    findings.extend(devices.serial(host, loop_cpu))
    config = RigConfig()  # rt-fake-daq's default rings, [loop].ring_seconds
    segment = geometry_for(rig_layout(model_rotor(config)), rate_hz, config.loop.ring_seconds).total_bytes
    findings.append(devices.shared_memory(host, loop_cpu, segment))
    if host.is_this_machine:
        findings.append(cache.compiled_cache(host, loop_cpu))
        busy = running_loops(host) if stall_s > 0 else []
        if busy:  # a SCHED_FIFO spin on the loop's core would take the running loop's time
            findings.append(Finding("stall_floor", WARN, f"not measured: rt-loop runs (pid {', '.join(map(str, busy))})"
                                    " and the measurement would compete with it on its core",
                                    "measure with the loop stopped (rt-doctor --stall-s 5)", {"running_loops": busy}))
        elif stall_s > 0:
            findings.append(stall_floor(stall_s, rate_hz, loop_cpu))
    return findings


@quiet_on_closed_pipe
def main(argv=None):
    args = parser().parse_args(argv)
    allowed = sorted(os.sched_getaffinity(0))
    try:
        if args.cpu is not None and args.cpu not in allowed:
            raise ValueError(f"--cpu {args.cpu}: this process may use cores {format_cpu_list(allowed)} only")
        if not 100.0 <= args.rate <= 100_000.0:
            raise ValueError(f"--rate must lie in 100..100000 Hz, got {args.rate:g}")
        if not 0.0 <= args.stall_s <= 600.0:
            raise ValueError(f"--stall-s must lie in 0..600 s, got {args.stall_s:g}")
        if not os.path.isdir(args.root):
            raise ValueError(f"--root {args.root}: no such folder")
    except ValueError as error:
        print(f"rt-doctor: {error}", file=sys.stderr)
        return 2
    host = Host(args.root)
    if args.warm and not host.is_this_machine:
        print("rt-doctor: --warm compiles on this machine: leave out --root", file=sys.stderr)
        return 2
    loop_cpu = allowed[-1] if args.cpu is None else args.cpu
    if args.warm:
        try:
            seconds = cache.warm(progress=lambda line: print(line, file=sys.stderr, flush=True))
        except Exception as error:  # noqa: BLE001 - whatever stops a compile run, one line and the checks below
            print(f"rt-doctor: --warm failed: {type(error).__name__}: {error}", file=sys.stderr)
        else:
            print(f"warmed the compiled cache in {seconds:.0f} s", file=sys.stderr)
    if args.stall_s > 0 and host.is_this_machine and not args.json:
        print(f"measuring the stall floor on core {loop_cpu} for {args.stall_s:g} s ...", file=sys.stderr, flush=True)
    findings = run_checks(host, loop_cpu, args.rate, args.stall_s)
    status = worst(findings)
    if args.json:
        json.dump({"machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} "
                              f"{platform.release()}", "root": str(args.root), "loop_cpu": loop_cpu,
                   "cpus": format_cpu_list(allowed), "rate_hz": args.rate, "worst": status,
                   "checks": [f.as_dict() for f in findings]}, sys.stdout, indent=1, default=str)
        sys.stdout.write("\n")
    else:
        where = "this machine" if host.is_this_machine else f"the tree under {args.root}"
        unmeasured = "" if args.stall_s > 0 and host.is_this_machine else (
            "; stall floor not measured (--stall-s 0)" if host.is_this_machine else
            "; compiled cache and stall floor are this machine's: not checked")
        sys.stdout.write(text(findings, f"rt-doctor: {where} for a {args.rate:g} Hz loop on core {loop_cpu} "
                                        f"(cores {format_cpu_list(allowed)}){unmeasured}"))
    return 1 if status == FAIL else 0


if __name__ == "__main__":
    sys.exit(main())
