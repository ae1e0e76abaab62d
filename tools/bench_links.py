"""Link benchmarks for BENCHMARKS.md: blocks/s through python-can's virtual bus and a pty, and latency.

    python tools/bench_links.py [--repeats 3]

1. Sustained one-way throughput: the fake DAQ's endpoint sends pre-encoded
   blocks as fast as it can; the driver's rx thread decodes, checks and
   pushes them into its input ring. Blocks/s until the last one is in, no loss.
2. Lockstep round trips: blocks/s of the closed loop when the DAQ waits for
   each block's commands (the rate the tests run at).
3. Real time at the demo rates (CAN FD 5 kHz in blocks of 2, serial 2 kHz in
   blocks of 5), FxLMS on: input-to-output latency (block arrival -> its
   command block handed to the bus) p50/p99, the 1X reduction of the true 2H
   displacement 0.5 s before the end against before switch-on, and what was lost.

Medians over `--repeats` runs; the machine is shared, so read the ratios.
"""

import argparse
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.canbus import CanDriver  # noqa: E402
from drivers.mavlink_serial import SerialDriver  # noqa: E402
from drivers.fake_daq import can_daq, pty_daq  # noqa: E402
from hil.rig import model_rotor, plant_config, plant_rotor, rig_layout  # noqa: E402
from hil.config import RigConfig  # noqa: E402
from rt.links import can_setup, fake_daq_for, run_against, serial_config  # noqa: E402
from rt.links import one_x_amplitude as one_x  # noqa: E402


def _plant(rate):
    config = RigConfig().replace("loop", rate_hz=rate)
    return plant_config(config, plant_rotor(config, model_rotor(config)))


def throughput(kind, blocks=20_000):
    """Blocks/s through the driver's rx path, sender as fast as it can."""
    rate = 5000.0 if kind == "can" else 2000.0
    layout = rig_layout(model_rotor(RigConfig()))
    if kind == "can":
        channel = f"bench-{time.monotonic_ns()}"
        daq = can_daq(_plant(rate), interface="virtual", channel=channel)
        driver = CanDriver(rate, layout, interface="virtual", channel=channel, ring_seconds=2 * blocks * 2 / rate)
    else:
        daq = pty_daq(_plant(rate))
        driver = SerialDriver(rate, layout, device=daq.device, ring_seconds=2 * blocks * 5 / rate)
    frames = daq.plant.run(np.tile(daq.plant.offset_v, (daq.samples, 1)))[:, daq._columns]
    payloads = [daq.input_format.encode(frames, k & 0xFFFF, k * daq.samples) for k in range(blocks)]
    driver.open()
    try:
        began = time.perf_counter()
        sender = threading.Thread(target=lambda: [daq.endpoint.send(p) for p in payloads])
        sender.start()
        while driver.counts()["blocks_received"] + driver.counts()["samples_lost"] // daq.samples < blocks:
            if time.perf_counter() - began > 120:
                break
            time.sleep(0.001)
        elapsed = time.perf_counter() - began
        sender.join()
        lost = driver.counts()["samples_lost"]
    finally:
        driver.close()
        daq.close()
    return driver.counts()["blocks_received"] / elapsed, lost


def closed_loop(kind, pace, seconds, delay_blocks):
    samples = 2 if kind == "can" else 5
    sections = {"loop": {"duration_s": seconds},
                "controller": {"mode": "fxlms", "fxlms_on_s": 0.5, "fxlms_mu": 0.2 if kind == "can" else 0.5}}
    options = dict(pace=pace, command_watchdog_s=0.5, command_delay=delay_blocks * samples)
    if kind == "can":
        cfg = can_setup(**sections)
        daq = fake_daq_for(cfg, **options)
    else:
        daq = pty_daq(_plant(2000.0), **options)
        cfg = serial_config(daq.device, **sections)
    cfg = cfg.replace("driver", command_delay_ticks=delay_blocks * samples)
    _, rows, summary, daq = run_against(cfg, daq)
    link = summary["link"]
    rate = cfg.loop.rate_hz
    before = one_x(rows[int(0.1 * rate):int(0.5 * rate)], 8, 8000.0)
    after = one_x(rows[int((seconds - 0.75) * rate):int((seconds - 0.25) * rate)], 8, 8000.0)
    return {"blocks_per_s": daq.blocks_sent / daq.elapsed_s, "p50_us": link["latency_us"]["p50"],
            "attenuation": 1 - after / before, "missing": daq.commands_missing,
            "p99_us": link["latency_us"]["p99"], "lost": link["samples_lost"], "daq_watchdog": daq.injected["watchdog_trips"],
            "faults": len(summary["faults"])}


def main():
    p = argparse.ArgumentParser(prog="python tools/bench_links.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Exit status: 0 measured; 2 bad flags.")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    print("| measurement | CAN FD over python-can virtual (5 kHz, 2 samples/block) | MAVLink 2 over a pty (2 kHz, 5 samples/block) |")
    print("| --- | --- | --- |")
    results = {kind: [throughput(kind) for _ in range(args.repeats)] for kind in ("can", "serial")}
    cells = [f"{statistics.median(r[0] for r in results[k]):,.0f} blocks/s "
             f"({statistics.median(r[0] for r in results[k]) * (2 if k == 'can' else 5):,.0f} samples/s), "
             f"lost {max(r[1] for r in results[k])}" for k in ("can", "serial")]
    print(f"| one-way, rx path (decode, CRC, sequence, ring) | {cells[0]} | {cells[1]} |")
    for pace, delay_blocks in (("lockstep", 1), ("realtime", 1), ("realtime", 3)):
        runs = {kind: [closed_loop(kind, pace, 3.0, delay_blocks) for _ in range(args.repeats)]
                for kind in ("can", "serial")}

        def cell(kind):
            r = runs[kind]
            return (f"{statistics.median(x['blocks_per_s'] for x in r):,.0f} blocks/s, 1X true 2H "
                    f"{-100 * statistics.median(x['attenuation'] for x in r):.1f} %, latency p50 "
                    f"{statistics.median(x['p50_us'] for x in r):.0f} us, p99 {statistics.median(x['p99_us'] for x in r):.0f} us; "
                    f"lost {max(x['lost'] for x in r)}, commands late {statistics.median(x['missing'] for x in r):.0f}, "
                    f"DAQ watchdog trips {max(x['daq_watchdog'] for x in r)}, "
                    f"faults {max(x['faults'] for x in r)}")

        print(f"| closed loop, FxLMS, DAQ {pace}, commands act {delay_blocks} block(s) after their samples "
              f"| {cell('can')} | {cell('serial')} |")


if __name__ == "__main__":
    main()
