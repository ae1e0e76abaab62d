"""The shared-memory link at 10 kHz per sample, DAQ in another process, for BENCHMARKS.md.

    python tools/bench_shm.py [--duration 60] [--json OUT.json]

Runs, one after the other on this machine:

1. the stall floor (rt-bench's: the loop's pacing with no work, 10 s), the run next to which the real-time
   run's late commands are read;
2. `rt-fake-daq --link shm --pace realtime --cpu 0` in its own process (its clock pinned to the first core,
   SCHED_FIFO where allowed; rt-loop pins its loop to the last) and `rt-loop --driver shm --controller
   fxlms` for `--duration` s: samples lost, commands late (arriving after the sample they were due at)
   and missing at the DAQ, the samples the DAQ's own clock woke a period late for (this host stalling it),
   the latency from the DAQ's write of a sample to its command (p50/p99/p99.9);
3. the same with `--pace lockstep` (the DAQ waits for each command): commands late must be 0;
4. `rt-loop --driver sim --pace fast` with the same controller, and without it: the FxLMS attenuation of
   the 1X (the last 8 revolutions' true displacement at 2H and 2V, against the uncontrolled run) in each.

Writes nothing but `--json`; the segment lives under /dev/shm for the run and is removed.

Exit status: 0 measured, 1 a run failed (its output printed), 2 bad input.
"""

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil.config import RigConfig  # noqa: E402
from rt.bench import measure_stall_floor  # noqa: E402

FXLMS_ACTUATORS = ("2H", "2V")


class RunFailed(RuntimeError):
    """A run of rt-loop or rt-fake-daq exited with an error; the message holds its output."""


def _python(module, *argv, **options):
    return subprocess.Popen([sys.executable, "-m", module, *argv], text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, **options)


def rig_pc(folder, name, *argv):
    """One rt-loop run; its summary (RunFailed with its output when it exits with an error)."""
    summary = Path(folder) / f"{name}.json"
    process = _python("rt.cli", *argv, "--quiet", "--summary-json", str(summary), cwd=folder)
    out, err = process.communicate()
    if process.returncode not in (0, 1) or not summary.exists():
        raise RunFailed(f"rt-loop {' '.join(argv)} exited {process.returncode}:\n{out}{err}")
    return json.loads(summary.read_text())


def over_shm(folder, pace, duration_s):
    """(rig PC summary, DAQ report) of one run with the DAQ in its own process."""
    path = f"/dev/shm/rotorsense-bench-{os.getpid()}-{pace}"
    cores = sorted(os.sched_getaffinity(0))
    pin = ["--cpu", str(cores[0])] if len(cores) > 1 else []  # rt-loop pins its loop to the last core
    daq = _python("drivers.fake_daq_cli", "--link", "shm", "--shm-path", path, "--pace", pace, *pin, cwd=folder)
    try:
        banner = daq.stdout.readline()
        if not banner.startswith("fake DAQ on"):
            raise RunFailed(f"rt-fake-daq did not start: {banner}{daq.stderr.read()}")
        time.sleep(1.0)  # a DAQ that has streamed a while: the rig PC joins it
        summary = rig_pc(folder, f"shm-{pace}", "--driver", "shm", "--shm-path", path, "--controller", "fxlms",
                         "--duration", str(duration_s))
        if pace == "realtime":
            daq.send_signal(signal.SIGTERM)
        out, err = daq.communicate(timeout=60)  # lockstep: it ends once the rig PC is gone (2 s)
    finally:
        if daq.poll() is None:
            daq.kill()
        if os.path.exists(path):
            os.unlink(path)
    if daq.returncode != 0:
        raise RunFailed(f"rt-fake-daq exited {daq.returncode}:\n{err}")
    return summary, json.loads(out.splitlines()[-1])


def one_x_true(summary):
    return {name: summary["one_x"]["true"][name]["amplitude_um"] for name in FXLMS_ACTUATORS}


def attenuation(controlled, uncontrolled):
    return {name: 1.0 - controlled[name] / uncontrolled[name] for name in FXLMS_ACTUATORS}


def measure(duration_s):
    rate = RigConfig().loop.rate_hz
    with tempfile.TemporaryDirectory() as folder:
        print("1/4 stall floor, 10 s ...", file=sys.stderr, flush=True)
        floor = measure_stall_floor(10.0, int(round(1e9 / rate)), int(RigConfig().loop.spin_us * 1e3))
        print(f"2/4 shm, DAQ in real time, {duration_s:g} s ...", file=sys.stderr, flush=True)
        realtime, realtime_daq = over_shm(folder, "realtime", duration_s)
        print(f"3/4 shm, DAQ in lockstep, {duration_s:g} s of samples ...", file=sys.stderr, flush=True)
        lockstep, lockstep_daq = over_shm(folder, "lockstep", duration_s)
        print("4/4 sim driver, with and without the FxLMS ...", file=sys.stderr, flush=True)
        sim = rig_pc(folder, "sim", "--driver", "sim", "--pace", "fast", "--controller", "fxlms", "--duration",
                     str(duration_s))
        off = rig_pc(folder, "off", "--driver", "sim", "--pace", "fast", "--duration", "2")
    baseline = one_x_true(off)
    runs = {}
    for name, summary, daq in (("shm realtime", realtime, realtime_daq), ("shm lockstep", lockstep, lockstep_daq),
                               ("sim", sim, None)):
        runs[name] = {"attenuation": attenuation(one_x_true(summary), baseline), "faults": summary["faults"],
                      "ticks": summary["ticks"], "wall_time_s": summary["wall_time_s"],
                      "compute_time_us": summary["compute_time_us"], "link": summary["link"], "daq": daq,
                      "rt_privileges": summary["rt_privileges"]}
    return {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, Linux {platform.release()}, "
                       f"Python {platform.python_version()}",
            "duration_s": duration_s, "stall_floor": floor, "uncontrolled_one_x_um": baseline, "runs": runs}


def markdown(result):
    floor = result["stall_floor"]
    lines = ["| run | samples lost | commands late / missing at the DAQ | DAQ clock more than a period late (samples) "
             "| latency p50 / p99 / p99.9 / max (us) | 1X attenuation 2H / 2V | faults |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, run in result["runs"].items():
        a = run["attenuation"]
        if run["link"]:
            link, daq, lat = run["link"], run["daq"], run["link"]["latency_us"]
            lost = f"{link['samples_lost']} of {link['samples_received'] + link['samples_lost']}"
            late = f"{daq['commands_late']} / {daq['commands_missing']}"
            slips = str(daq["clock_late"]) if name.endswith("realtime") else "- (lockstep)"
            latency = f"{lat['p50']:.1f} / {lat['p99']:.1f} / {lat['p99_9']:.1f} / {lat['max']:.0f}"
        else:
            lost = late = latency = slips = "-"
        lines.append(f"| {name} | {lost} | {late} | {slips} | {latency} | {100 * a['2H']:.1f} % / {100 * a['2V']:.1f} % | "
                     f"{len(run['faults'])} |")
    lines.append("")
    lines.append(f"Stall floor next to it (10 s, no work): {floor['periods_lost']} periods lost "
                 f"({floor['periods_lost_per_s']:.1f}/s), longest stall {max(floor['longest_gap_us'], floor['latest_wake_us']):.0f} us (a gap while spinning "
                 f"or a late wake), clock-read "
                 f"gaps p99.9 {floor['gaps_us']['p99_9']:.1f} us.")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python tools/bench_shm.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of each shm and sim run (default 60)")
    parser.add_argument("--json", metavar="OUT.json", help="write the numbers as JSON")
    args = parser.parse_args(argv)
    if not 1.0 <= args.duration <= 3600:
        parser.error(f"--duration must lie in 1..3600 s, got {args.duration:g}")
    if args.json and not Path(args.json).resolve().parent.is_dir():
        parser.error(f"--json: folder {Path(args.json).resolve().parent} does not exist")
    try:
        result = measure(args.duration)
    except RunFailed as error:
        print(f"bench_shm: {error}", file=sys.stderr)
        return 1
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1, default=float))
    print(f"Measured {result['when']} on {result['machine']}, command `python tools/bench_shm.py --duration "
          f"{args.duration:g}`.\n")
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
