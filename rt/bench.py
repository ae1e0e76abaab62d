"""``rt-bench``: loop latency on this machine, against its own stall floor and the naive Python way.

In one run, on the loop's core and with the same real-time privileges:

1. **stall floor**: the loop's own pacing (sleep, then spin to each
   deadline) with no work, recording every gap between two clock reads while
   spinning and the lateness of every wake. Periods it loses are stalls the
   machine imposes (the hypervisor, interrupts, other work) that no loop can
   avoid;
2. **the loop**: the full sim pipeline (4 actuators self-sensing, PPF, FxLMS
   2x2, safety, plant) at 10 kHz real time, with the diagnosis thread busy on
   the other core (live phasors plus a numpy matmul every period, BLAS capped
   at one thread);
3. **the naive pipeline**: the same tick written the way a Python user
   would, per sample with ``scipy.signal.lfilter``/``sosfilt`` and ``zi``,
   timed per tick.

Prints both histograms' percentiles and the ratio of the medians; ``--json``
writes the numbers, ``--write BENCHMARKS.md`` replaces its rt-bench section.

``--parts`` measures something else instead: where the fused tick's time goes,
each part of the loop timed on its own over one run's data (:mod:`rt.tick_parts`),
in its own section of the file ``--write`` names. It runs in the calling thread,
unpinned and without real-time privileges: it compares parts, not latencies.
"""

import argparse
import json
import os
import platform
import sys
import threading
import time
from pathlib import Path

import numpy as np
import scipy.signal
from numba import njit

from dsp import fxlms
from dsp import histogram
from rt import loop
from rt.build import build
from dsp.clock import monotonic_ns, sleep_until_ns
from hil.config import RigConfig
from hil.outputs import OutputError, check_output_path
from rt.diagnosis_worker import DiagnosisWorker
from rt.markdown import write_section
from dsp.realtime import acquire_realtime, loop_cpu
from rt.runner import LoopRun
from dsp.pipes import quiet_on_closed_pipe

BEGIN, END = "<!-- rt-bench:begin -->", "<!-- rt-bench:end -->"
PARTS_BEGIN, PARTS_END = "<!-- rt-bench-parts:begin -->", "<!-- rt-bench-parts:end -->"


@njit(cache=True, nogil=True)
def stall_floor(duration_ns, period_ns, spin_ns, gaps, lateness):
    """The loop's pacing with no work: sleep, then spin to each deadline, recording clock gaps while spinning.

    A pure spin under SCHED_FIFO would measure the kernel's RT throttling
    (50 ms every second), which the loop's hybrid wait never triggers; this
    floor paces exactly like the loop. Histograms: ``gaps`` between clock
    reads while spinning, ``lateness`` of each wake. Returns (periods lost:
    what the loop would count as overruns with zero work, longest gap ns while
    spinning, latest wake ns: a stall while asleep shows there, not as a gap).
    """
    start = monotonic_ns()
    deadline = start
    lost = 0
    longest = 0
    latest = 0
    while deadline - start < duration_ns:
        deadline += period_ns
        now = monotonic_ns()
        if now > deadline:
            if now - deadline > latest:  # a stall between the last wake and this read
                latest = now - deadline
            missed = (now - deadline) // period_ns + 1
            lost += missed
            deadline += missed * period_ns
            continue
        if deadline - now > spin_ns:
            sleep_until_ns(deadline - spin_ns)
        last = monotonic_ns()
        while last < deadline:
            now = monotonic_ns()
            gap = now - last
            gaps[histogram.histogram_bin(gap)] += 1
            if gap > longest:
                longest = gap
            last = now
        lateness[histogram.histogram_bin(last - deadline)] += 1
        if last - deadline > latest:
            latest = last - deadline
    return lost, longest, latest


def measure_stall_floor(seconds, period_ns, spin_ns, cpu=None):
    """The pacing loop with no work for ``seconds``, pinned to ``cpu`` (default the loop's core) with what
    real-time setup it gets: gaps and lateness (us percentiles), periods lost, the privileges got."""
    gaps = np.zeros(histogram.HIST_BINS, dtype=np.int64)
    lateness = np.zeros(histogram.HIST_BINS, dtype=np.int64)
    stall_floor(1_000_000, period_ns, spin_ns, gaps, lateness)  # compile outside the measurement
    gaps[:] = 0
    lateness[:] = 0
    result = {}

    def target():
        result["privileges"] = acquire_realtime(cpu)
        result["lost"], result["longest"], result["latest"] = stall_floor(int(seconds * 1e9), period_ns, spin_ns, gaps,
                                                                          lateness)

    thread = threading.Thread(target=target)
    thread.start()
    thread.join()
    keys = ("p50", "p99", "p99_9", "p99_99")
    return {"gaps_us": dict(zip(keys, histogram.percentiles_us(gaps, max_us=result["longest"] / 1e3))),
            "longest_gap_us": result["longest"] / 1e3, "latest_wake_us": result["latest"] / 1e3,
            "lateness_us": dict(zip(keys, histogram.percentiles_us(lateness, max_us=result["latest"] / 1e3))),
            "periods_lost": int(result["lost"]), "periods_lost_per_s": result["lost"] / seconds,
            "privileges": result["privileges"]}


def busy_matmul():
    a = np.random.default_rng(0).standard_normal((200, 200))
    return lambda: a @ a


def measure_loop(seconds):
    config = (RigConfig().replace("loop", duration_s=seconds, pace="realtime")
              .replace("controller", mode="ppf+fxlms"))
    setup = build(config)
    warm = build(config.replace("loop", duration_s=0.01, pace="fast"))
    loop.run_loop(*warm.kernel_args())
    worker = DiagnosisWorker(setup.ring, setup.layout.ring, loop_cpu(), period_s=1e-3, extra_work=busy_matmul()).start()
    run = LoopRun(setup, realtime=True, diagnosis=worker).start()
    run.wait()
    worker.stop()
    summary = run.summary()
    summary["diagnosis_updates"] = worker.updates
    return summary


def naive_pipeline(ticks=2000):
    """Per-tick seconds of the pipeline written with per-sample scipy calls."""
    config = RigConfig().replace("controller", mode="ppf+fxlms")
    setup = build(config.replace("loop", duration_s=0.01, pace="fast"))
    chain = setup.chain
    plant = setup.driver.plant
    bank = setup.pp.bank
    fx = setup.fx
    grid, scalars = fx.grid, fx.scalars
    table = fxlms.SecondaryPathTable(grid, fx.path_re + 1j * fx.path_im)
    fi = setup.lay.frame
    n = fi.actuators
    offset = setup.sf.params.offset_v
    taps = (chain.charge_taps, chain.voltage_taps, chain.quadrature_taps)
    zi = [[np.zeros(t.size - 1) for t in taps] for _ in range(n)]
    ppf_zi = [np.zeros((1, 2)) for _ in range(n)]
    charge = np.zeros(n)
    w = np.zeros((fx.actuators.size, 2))
    frame = plant.run(np.full((1, n), offset))[0]
    command = np.full(n, offset)
    times = np.empty(ticks)
    step = 20.0
    for k in range(ticks):
        began = time.perf_counter()
        virtual = np.empty(n)
        for a in range(n):
            charge[a] += frame[fi.current + a] / 10_000.0
            qf, zi[a][0] = scipy.signal.lfilter(taps[0], 1.0, [charge[a]], zi=zi[a][0])
            uf, zi[a][1] = scipy.signal.lfilter(taps[1], 1.0, [frame[fi.voltage + a]], zi=zi[a][1])
            uq, zi[a][2] = scipy.signal.lfilter(taps[2], 1.0, [frame[fi.voltage + a]], zi=zi[a][2])
            virtual[a] = chain.gain_m_per_c * (qf[0] - chain.hysteresis.electrical_charge_c(uf[0], uq[0]))
        target = np.full(n, offset)
        for a in range(n):
            y, ppf_zi[a] = scipy.signal.sosfilt(bank, [virtual[a]], zi=ppf_zi[a])
            target[a] += y[0]
        phi = frame[fi.angle]
        x = np.array([np.sin(phi), np.cos(phi)])
        target[fx.actuators] += w @ x
        s = table.at(min(max(frame[fi.speed] / 60.0, grid[0]), grid[-1]))
        rotated = s * np.exp(1j * phi)
        gradient = np.einsum("mnk,n->mk", np.stack([rotated.imag, rotated.real], -1), virtual[fx.sensors])
        normalised = scalars[fxlms.MU] / (scalars[fxlms.REGULARIZATION] + np.sum(np.abs(s) ** 2, axis=1))
        w = (1 - scalars[fxlms.LEAKAGE]) * w - normalised[:, None] * gradient
        if not np.all(np.isfinite(target)):
            target[:] = offset
        command = np.clip(np.clip(target, offset - 400.0, offset + 400.0), command - step, command + step)
        frame = plant.run(command[None, :])[0]
        times[k] = time.perf_counter() - began
    return times


def markdown(result, command):
    floor, run, naive = result["stall_floor"], result["loop"], result["naive"]
    c, l, g, fl = run["compute_time_us"], run["lateness_us"], floor["gaps_us"], floor["lateness_us"]
    return "\n".join([
        f"Measured {result['date']} on {result['machine']}, command `{command}`.",
        "",
        "| measurement | p50 | p99 | p99.9 | max | events |",
        "| --- | --- | --- | --- | --- | --- |",
        f"| stall floor: gap between clock reads while spinning, no work (us) | {g['p50']:.2f} | {g['p99']:.2f} | "
        f"{g['p99_9']:.2f} | {floor['longest_gap_us']:.0f} | {floor['periods_lost']} periods lost "
        f"({floor['periods_lost_per_s']:.1f}/s) |",
        f"| stall floor: wake lateness, no work (us) | {fl['p50']:.1f} | {fl['p99']:.1f} | {fl['p99_9']:.1f} | | |",
        f"| loop tick compute, full sim pipeline, 10 kHz real time, diagnosis busy (us) | {c['p50']:.1f} | {c['p99']:.1f} | "
        f"{c['p99_9']:.1f} | {c['max']:.0f} | {run['overruns']} periods lost to overruns "
        f"({run['overruns'] / run['sim_time_s']:.1f}/s) |",
        f"| loop wake lateness (us) | {l['p50']:.1f} | {l['p99']:.1f} | {l['p99_9']:.1f} | {l['max']:.0f} | |",
        f"| naive per-sample scipy pipeline, per tick (us) | {1e6 * np.median(naive):.0f} | "
        f"{1e6 * np.percentile(naive, 99):.0f} | {1e6 * np.percentile(naive, 99.9):.0f} | {1e6 * naive.max():.0f} | |",
        "",
        f"Median tick: naive / compiled = {result['ratio']:.0f}x. Overruns above the stall floor: "
        f"{run['overruns'] / run['sim_time_s'] - floor['periods_lost_per_s']:+.1f} periods/s "
        f"(the loop's lost periods per second minus the floor's; the two runs are consecutive, "
        f"so a stall burst in either moves this). "
        f"Privileges: {', '.join(f'{k} {v}' for k, v in run['rt_privileges'].items())}; diagnosis thread: "
        f"{', '.join(f'{k} {v}' for k, v in (run['diagnosis_thread'] or {}).items())}.",
    ])


@quiet_on_closed_pipe
def main(argv=None):
    parser = argparse.ArgumentParser(prog="rt-bench", description=__doc__.splitlines()[0].replace("``", ""),
                                     epilog="Exit status: 0 measured (and written), 2 bad input (one line, "
                                            "nothing measured).")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds for the floor and for the loop (default 10)")
    parser.add_argument("--json", type=Path, help="write the numbers as JSON")
    parser.add_argument("--write", type=Path, metavar="MARKDOWN",
                        help="replace the rt-bench section of this file (with --parts: its --parts section)")
    parser.add_argument("--parts", action="store_true",
                        help="instead: time each part of the tick on its own (plant, self-sensing, controllers, "
                             "safety, ring, statistics, the controller side, the whole tick)")
    parser.add_argument("--ticks", type=int, default=50_000, help="--parts: ticks per part and round (default 50000)")
    parser.add_argument("--rounds", type=int, default=7, help="--parts: rounds, parts alternating (default 7)")
    args = parser.parse_args(argv)
    for flag, path in (("--json", args.json), ("--write", args.write)):
        if path is not None:  # before measuring: a result that cannot be written would be lost after it
            try:
                check_output_path(path, flag)
            except OutputError as error:
                print(f"rt-bench: {error}", file=sys.stderr)
                return 2
    given = set(argv if argv is not None else sys.argv[1:])
    if args.parts and any(flag.split("=")[0] == "--duration" for flag in given):
        print("rt-bench: --duration has no effect with --parts (it times --ticks ticks per part)", file=sys.stderr)
        return 2
    if not args.parts and any(flag.split("=")[0] in ("--ticks", "--rounds") for flag in given):
        print("rt-bench: --ticks and --rounds go with --parts", file=sys.stderr)
        return 2
    if args.parts:
        return parts_main(args, argv)
    if not 0.1 <= args.duration <= 600:
        print(f"rt-bench: --duration must lie in [0.1, 600] s, got {args.duration:g}", file=sys.stderr)
        return 2
    print(f"1/3 stall floor: spinning on the clock for {args.duration:g} s ...", file=sys.stderr, flush=True)
    floor = measure_stall_floor(args.duration, 100_000, int(RigConfig().loop.spin_us * 1e3))
    print(f"2/3 the loop at 10 kHz for {args.duration:g} s, diagnosis thread busy ...", file=sys.stderr, flush=True)
    run = measure_loop(args.duration)
    print("3/3 the naive per-sample pipeline, 2000 ticks ...", file=sys.stderr, flush=True)
    naive = naive_pipeline()
    ratio = 1e6 * np.median(naive) / run["compute_time_us"]["p50"]
    result = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "machine": f"{platform.processor() or platform.machine()}, {len(os.sched_getaffinity(0))} cores, "
                         f"Linux {platform.release()}, Python {platform.python_version()}",
              "stall_floor": floor, "loop": run, "naive": naive, "ratio": ratio}
    command = " ".join(["rt-bench"] + (argv if argv is not None else sys.argv[1:]))
    text = markdown(result, command)
    print(text)
    if args.json:
        serialisable = dict(result, naive={"median_us": 1e6 * float(np.median(naive)),
                                           "p99_us": 1e6 * float(np.percentile(naive, 99))})
        args.json.write_text(json.dumps(serialisable, indent=2, default=float))
    if args.write:
        write_section(args.write, BEGIN, END, text, "rt-bench: loop latency against the stall floor")
    return 0


def parts_main(args, argv):
    """``rt-bench --parts``: the tick's breakdown (rt.tick_parts), printed and optionally written."""
    from rt import tick_parts

    if not 1_000 <= args.ticks <= 1_000_000:
        print(f"rt-bench: --ticks must lie in [1000, 1000000], got {args.ticks}", file=sys.stderr)
        return 2
    if not 1 <= args.rounds <= 1000:
        print(f"rt-bench: --rounds must lie in [1, 1000], got {args.rounds}", file=sys.stderr)
        return 2
    print(f"recording {args.ticks} ticks, then {args.rounds} rounds of every part (the first compiles) ...",
          file=sys.stderr, flush=True)
    results = tick_parts.measure(args.ticks, args.rounds,
                                 progress=lambda done, total: print(f"round {done}/{total}", file=sys.stderr,
                                                                    flush=True))
    command = " ".join(["rt-bench"] + (argv if argv is not None else sys.argv[1:]))
    machine = (f"{platform.processor() or platform.machine()}, {len(os.sched_getaffinity(0))} cores, "
               f"Linux {platform.release()}, Python {platform.python_version()}")
    text = "\n".join([f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {machine}, "
                      f"command `{command}` (IMS preset, 8000 rpm, PPF + FxLMS 2x2).", "", tick_parts.table(results)])
    print(text)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    if args.write:
        write_section(args.write, PARTS_BEGIN, PARTS_END, text, "Where the tick's time goes (rt-bench --parts)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
