"""What recording costs the loop, and what the recording costs on disk: side by side, alternating.

Usage (from any folder; everything is written into a temporary folder and removed):

    python tools/bench_recording.py [--rounds 4] [--duration 10]     # rt-loop with and without --record
    python tools/bench_recording.py --flushes 3600                     # the writer's flush cost as parts pile up
    python tools/bench_recording.py --storage run.h5                   # other chunkings / levels of a recording

The first form runs `rt-loop --driver sim --duration D --controller ppf+fxlms` in real time, in turn
without and with `--record` (alternating, each in a fresh process), and prints a row per run: overruns,
tick compute p99 / p99.9 / max, and for the recorded runs the rows written, lost and not recorded and the
bytes per second of loop time on disk (index and parts). The second writes `--flushes` one-second parts
of 10 rows through hil.recording_file.RecordingWriter and prints the time of a flush (the part, then the
index; both fsynced) at a few part counts, then the time to read it all back.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]


def folder_bytes(path):
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


def one_run(folder, record, duration_s):
    summary = Path(folder) / "summary.json"
    command = [sys.executable, "-m", "rt.cli", "--driver", "sim", "--duration", str(duration_s), "--controller",
               "ppf+fxlms", "--quiet", "--summary-json", str(summary)]
    target = Path(folder) / "run.h5"
    if record:
        command += ["--record", str(target), "--overwrite"]
    done = subprocess.run(command, capture_output=True, text=True, cwd=folder,
                          env={**os.environ, "PYTHONPATH": str(HERE)})
    if done.returncode != 0:
        raise SystemExit(f"bench_recording: rt-loop failed: {(done.stderr.strip().splitlines() or ['?'])[-1]}")
    result = json.loads(summary.read_text())
    row = {"overruns": result["overruns"], **{k: result["compute_time_us"][k] for k in ("p99", "p99_9", "max")}}
    if record:
        recording = result["recording"]
        size = target.stat().st_size + folder_bytes(Path(str(target) + ".parts"))
        row.update(rows=recording["rows"], lost=recording["rows_lost"],
                   not_recorded=recording["rows_not_recorded"], mb_per_s=size / 1e6 / result["sim_time_s"])
    return row


def compare(rounds, duration_s):
    print("| round | run | overruns | compute p99 us | p99.9 us | max us | rows | lost | not recorded | MB/s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    overruns = {"plain": [], "record": []}
    with tempfile.TemporaryDirectory() as folder:
        for round_ in range(rounds):
            order = ("plain", "record") if round_ % 2 == 0 else ("record", "plain")
            for name in order:
                row = one_run(folder, name == "record", duration_s)
                overruns[name].append(row["overruns"])
                extra = (f"{row['rows']} | {row['lost']} | {row['not_recorded']} | {row['mb_per_s']:.3f}"
                         if name == "record" else "| | |")
                print(f"| {round_ + 1} | {name} | {row['overruns']} | {row['p99']:.1f} | {row['p99_9']:.1f} | "
                      f"{row['max']:.1f} | {extra} |", flush=True)
    print(f"\noverruns, median (min-max) over {rounds} runs of {duration_s:g} s: without --record "
          f"{statistics.median(overruns['plain']):g} ({min(overruns['plain'])}-{max(overruns['plain'])}), with "
          f"{statistics.median(overruns['record']):g} ({min(overruns['record'])}-{max(overruns['record'])})")


def flush_cost(flushes):
    import numpy as np

    sys.path.insert(0, str(HERE))
    from hil.recording_file import RecordingWriter, open_recording

    marks = sorted({1, 10, 100, 1000, flushes} & set(range(1, flushes + 1)))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.h5"
        writer = RecordingWriter(path, [f"c{i}" for i in range(30)], ["1"] * 30, {"config": "{}", "rate_hz": 1e4})
        rows = np.zeros((10, 30))
        for k in range(1, flushes + 1):
            writer.append(rows)
            began = time.perf_counter()
            writer.flush()
            if k in marks:
                print(f"flush with {k} parts: {(time.perf_counter() - began) * 1e3:.1f} ms", flush=True)
        writer.finish()
        began = time.perf_counter()
        ticks = open_recording(path).ticks()
        print(f"read back {ticks.shape[0]} rows of {flushes} parts: {time.perf_counter() - began:.2f} s")


def storage(path):
    """A compact recording's counts stored again with other chunkings and deflate levels, in memory: the bytes,
    and the time to read the 13 columns rt-diag's phasors take (best of 3)."""
    import io

    import h5py

    from hil.recording_file import encode_counts, open_recording

    recording = open_recording(path)
    if recording.scales is None:
        raise SystemExit(f"bench_recording: {path} is not a compact recording")
    counts, _ = encode_counts(recording.ticks(), recording.scales, np.nan_to_num(recording.offsets))
    wanted = sorted(recording.columns.index(name) for name in recording.columns
                    if name in ("time_s", "speed_rpm", "angle_rad", "zero_mark", "safety_mode")
                    or name.startswith(("virtual_", "command_")))
    layouts = [("one column per chunk, 16384 rows, level 1 (rotorsense)", (16384, 1), 1),
               ("one column per chunk, 16384 rows, level 4", (16384, 1), 4),
               ("one column per chunk, 4096 rows, level 4", (4096, 1), 4),
               ("every column in one chunk, 4096 rows, level 4", (4096, counts.shape[1]), 4)]
    seconds = counts.shape[0] / recording.rate_hz
    for label, chunks, level in layouts:
        image = io.BytesIO()
        with h5py.File(image, "w") as handle:
            handle.create_dataset("ticks", data=counts, chunks=chunks, shuffle=True, compression="gzip",
                                  compression_opts=level, fletcher32=True)
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            with h5py.File(image, "r") as handle:
                for column in wanted:
                    handle["ticks"][:, column]
            best = min(best, time.perf_counter() - start)
        print(f"{label}: {len(image.getvalue()) / seconds / 1e6:.3f} MB/s, {len(wanted)} columns read in {best:.2f} s")


def main():
    parser = argparse.ArgumentParser(prog="python tools/bench_recording.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Exit status: 0 measured; 1 a run failed or a recording is not compact (one line); 2 bad flags.")
    parser.add_argument("--rounds", type=int, default=4, help="runs with and without --record (default 4 each)")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds of loop time per run (default 10)")
    parser.add_argument("--flushes", type=int, help="time the writer's flushes instead, up to this many parts")
    parser.add_argument("--storage", type=Path, metavar="RUN.h5",
                        help="store a compact recording's counts with other chunkings and levels instead")
    args = parser.parse_args()
    if args.storage:
        storage(args.storage)
        return
    if args.rounds < 1 or not args.duration > 0 or (args.flushes is not None and args.flushes < 1):
        raise SystemExit("bench_recording: --rounds, --duration and --flushes must be > 0")
    if args.flushes:
        flush_cost(args.flushes)
    else:
        compare(args.rounds, args.duration)


if __name__ == "__main__":
    main()
