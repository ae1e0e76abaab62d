"""``rt-fake-daq``: the simulated rig behind a real bus, for ``rt-loop --driver can|serial|shm`` without hardware.

    rt-fake-daq --link can --interface socketcan --channel vcan0 --rate 5000      # then, in another shell:
    rt-loop --driver can --interface socketcan --channel vcan0 --rate 5000 --controller fxlms

    rt-fake-daq --link serial --rate 2000                    # prints the pty to give rt-loop --device
    rt-fake-daq --link serial --rate 2000 --drop-every 50 --stall-at 2000 --stall-ms 500

    rt-fake-daq --link shm                                   # 10 kHz, one sample per block, /dev/shm/rotorsense
    rt-loop --driver shm --controller fxlms

The plant is the one ``rt-loop --driver sim`` would run with the same
``--config`` (speed, unbalances, seed, noise). ``--pace realtime`` (default)
samples on the wall clock from start-up, as a real DAQ streams from power-on,
whether a rig PC listens or not (blocks a full line cannot take are not sent,
counted), and goes on for the next rig PC when one leaves; ``--pace lockstep``
waits for each block's commands (deterministic, whatever the machine's
speed), offers its first block until a rig PC answers, and ends when the rig
PC has been silent for ``--peer-gone-s`` (default 2 s). Faults are injected by
block number (``--link shm``: one sample per block, so by sample number). On exit (Ctrl-C, SIGTERM, ``--duration``, the rig PC gone) it
prints what it injected as JSON, the counts a ``rt-loop`` summary's ``link``
key must show, and why it ended.
"""

import argparse
import json
import math
import os
import signal
import sys
import threading

from drivers.fake_daq import can_daq, pty_daq
from hil.daq import FaultPlan
from hil.rig import model_rotor, plant_config, plant_rotor
from hil.config import ConfigError, RigConfig, load_config
from dsp.pipes import quiet_on_closed_pipe
from dsp.realtime import heap_frozen


def parser():
    p = argparse.ArgumentParser(prog="rt-fake-daq", description="The HIL plant behind a CAN bus, a pseudo-terminal or "
                                                                 "a shared-memory segment, speaking rotorsense's wire "
                                                                 "formats (docs/wire-formats.md).",
                                epilog="It prints where it listens (the pty to give rt-loop --device, the segment for "
                                       "--shm-path), then runs until "
                                       "Ctrl-C, SIGTERM, --duration or the rig PC gone for --peer-gone-s, and prints what "
                                       "it injected as JSON: the counts the rt-loop summary's link key must show, "
                                       "and why it ended. Exit status: 0, 1 when the DAQ stopped on an error, 2 on "
                                       "bad input.")
    p.add_argument("--link", choices=("can", "serial", "shm"), required=True,
                   help="can: python-can bus; serial: a new pty; shm: a shared-memory segment, one sample per block")
    p.add_argument("--config", help="rig configuration TOML: the plant's [sim] section and [loop].rate_hz")
    p.add_argument("--rate", type=float, help="sample rate in Hz (default: the config's, 10000)")
    p.add_argument("--interface", help="can: python-can interface (default socketcan)")
    p.add_argument("--channel", help="can: channel (default vcan0)")
    p.add_argument("--samples-per-block", type=int, help="serial: samples per TUNNEL message (default the config's "
                                                           "[driver].samples_per_block, 5)")
    p.add_argument("--dbc", metavar="FILE", help="can, serial: the DBC of the blocks to send (default the config's "
                                                 "[driver].dbc, else the one generated from the model spec; "
                                                 "rt-layout --references NAMES --dbc FILE writes one with other "
                                                 "sensors): the rig PC's rt-loop must take the same")
    p.add_argument("--shm-path", metavar="PATH", help="shm: the segment to create (default /dev/shm/rotorsense; one "
                                                      "left by a DAQ that died is replaced)")
    p.add_argument("--cpu", type=int, metavar="N",
                   help="pin the DAQ's clock to core N with SCHED_FIFO where allowed (default: unpinned); "
                        "rt-loop pins its loop to the last core, so give another")
    p.add_argument("--ring-ms", type=float, metavar="MS",
                   help="shm: length of each ring (default [loop].ring_seconds, 4 s; at least 100)")
    p.add_argument("--pace", choices=("realtime", "lockstep"), default="realtime",
                   help="realtime (default): the sample clock is the wall clock; lockstep: each block waits for "
                        "the commands answering the one before (a deterministic closed loop)")
    p.add_argument("--duration", type=float, help="stop after this many seconds of samples (default: until Ctrl-C)")
    p.add_argument("--command-delay", type=int, metavar="SAMPLES",
                   help="a command acts this many samples after the sample it answers (default one block; rt-loop's "
                        "[driver].command_delay_ticks must match)")
    p.add_argument("--watchdog-ms", type=float, default=100.0,
                   help="no command for this long: take the stacks to the offset (default 100); lockstep: how long "
                        "it waits for a block's answer, and how often it offers its first block to a rig PC not "
                        "yet there")
    p.add_argument("--peer-gone-s", type=float, metavar="S",
                   help="end once the rig PC that answered has been silent this long (default: lockstep 2, "
                        "realtime never: a real-time DAQ streams on for the next rig PC)")
    faults = p.add_argument_group("fault injection (by block number)")
    for name, text in (("drop-every", "drop every K-th block"), ("duplicate-every", "send every K-th block twice"),
                       ("reorder-every", "swap every K-th block with the next"),
                       ("corrupt-every", "flip a byte of every K-th block")):
        faults.add_argument(f"--{name}", type=int, default=0, metavar="K", help=text)
    faults.add_argument("--stall-at", type=int, default=-1, metavar="BLOCK",
                        help="stop sending at this block (realtime: the blocks due meanwhile are never sent) ...")
    faults.add_argument("--stall-ms", type=float, default=0.0, help="... for this long")
    faults.add_argument("--bus-off-at", type=int, default=-1, metavar="BLOCK", help="can: go bus-off at this block")
    faults.add_argument("--bus-off-ms", type=float, help="can: ... for this long, then restart (default 500)")
    faults.add_argument("--disconnect-at", type=int, default=-1, metavar="BLOCK", help="serial: hang up at this block")
    faults.add_argument("--spike-at", type=int, default=-1, metavar="BLOCK",
                        help="the first sample of this block reads --spike-value on --spike-channel (can, serial: "
                             "clipped to the channel's coding as a converter would; shm: as written)")
    faults.add_argument("--spike-channel", metavar="NAME", help="... on this channel of the sample (rt-layout lists "
                                                                 "them: the link frame)")
    faults.add_argument("--spike-value", type=float, metavar="X", help="... this value, in the channel's unit")
    return p


def check_arguments(args):
    """ValueError naming a flag out of range, or one with no effect on this --link."""
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be a finite number of seconds > 0, got {args.duration:g}")
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        raise ValueError(f"--rate must be a finite rate > 0 Hz, got {args.rate:g}")
    if args.peer_gone_s is not None and not (math.isfinite(args.peer_gone_s) and args.peer_gone_s > 0):
        raise ValueError(f"--peer-gone-s must be a finite number of seconds > 0, got {args.peer_gone_s:g}")
    if args.samples_per_block is not None and not 1 <= args.samples_per_block <= 255:
        raise ValueError(f"--samples-per-block must lie in 1..255, got {args.samples_per_block}")
    only = {"can": (("--interface", args.interface is not None), ("--channel", args.channel is not None),
                    ("--bus-off-at", args.bus_off_at >= 0), ("--bus-off-ms", args.bus_off_ms is not None)),
            "serial": (("--samples-per-block", args.samples_per_block is not None),
                       ("--disconnect-at", args.disconnect_at >= 0)),
            "shm": (("--shm-path", args.shm_path is not None), ("--ring-ms", args.ring_ms is not None))}
    if args.dbc is not None and args.link == "shm":
        raise ValueError("--dbc acts on --link can and serial only (a shared-memory DAQ writes every channel of the "
                         "rig's link frame); this DAQ uses --link shm")
    if args.cpu is not None and args.cpu not in os.sched_getaffinity(0):
        raise ValueError(f"--cpu {args.cpu}: this process may run on cores {sorted(os.sched_getaffinity(0))}")
    if args.ring_ms is not None and not (math.isfinite(args.ring_ms) and args.ring_ms >= 100):
        raise ValueError(f"--ring-ms must be at least 100 ms (a rig PC descheduled that long loses no sample), "
                         f"got {args.ring_ms:g}")
    if args.command_delay is not None and args.command_delay < 1:
        raise ValueError(f"--command-delay must be >= 1 sample, got {args.command_delay}")
    spike = (args.spike_channel is not None, args.spike_value is not None)
    if (args.spike_at >= 0) != spike[0] or (args.spike_at >= 0) != spike[1]:
        raise ValueError("--spike-at, --spike-channel and --spike-value go together: give all three or none")
    if args.spike_value is not None and math.isnan(args.spike_value):
        raise ValueError("--spike-value must be a number (NaN is what a NaN-free wire cannot carry)")
    for link, flags in only.items():
        for flag, given in flags:
            if given and args.link != link:
                raise ValueError(f"{flag} acts on --link {link} only; this DAQ uses --link {args.link}")


@quiet_on_closed_pipe
def main(argv=None, late_signals="restore"):
    """Run the fake DAQ; its exit status. ``late_signals``: what SIGINT and SIGTERM do once the report is
    out: "restore" the handlers they had (a caller in the same process), or "ignore" them (the executable:
    a Ctrl-C between the report and the interpreter's end would otherwise raise KeyboardInterrupt wherever
    the shutdown is, a weakref callback's traceback on stderr)."""
    args = parser().parse_args(argv)
    try:
        check_arguments(args)
        config = load_config(args.config) if args.config else RigConfig()
        if args.rate is not None:
            config = config.replace("loop", rate_hz=args.rate)
        plant = plant_config(config.replace("driver", name="sim"), plant_rotor(config, model_rotor(config)))
        plan = FaultPlan(drop_every=args.drop_every, duplicate_every=args.duplicate_every,
                         reorder_every=args.reorder_every, corrupt_every=args.corrupt_every,
                         stall_at_block=args.stall_at, stall_s=args.stall_ms / 1e3, bus_off_at_block=args.bus_off_at,
                         bus_off_s=(500.0 if args.bus_off_ms is None else args.bus_off_ms) / 1e3,
                         disconnect_at_block=args.disconnect_at, spike_at_block=args.spike_at,
                         spike_channel=args.spike_channel or "", spike_value=args.spike_value or 0.0)
        peer_gone_s = args.peer_gone_s if args.peer_gone_s is not None else (2.0 if args.pace == "lockstep" else None)
        options = dict(pace=args.pace, faults=plan, command_watchdog_s=args.watchdog_ms / 1e3,
                       command_delay=args.command_delay, peer_gone_s=peer_gone_s,
                       offset_v=config.safety.offset_v, slew_v_per_s=config.safety.slew_v_per_s)
        dbc = config.driver.dbc if args.dbc is None else args.dbc
        print("rt-fake-daq: preparing the plant (numba compiles its step on first use, cached afterwards) ...",
              file=sys.stderr, flush=True)
        if args.link == "can":
            interface, channel = args.interface or "socketcan", args.channel or "vcan0"
            daq = can_daq(plant, interface=interface, channel=channel, dbc=dbc or None, cpu=args.cpu, **options)
            where = f"python-can {interface} {channel}"
        elif args.link == "shm":
            from drivers.shm_daq import ShmDaq
            from drivers.shm_layout import DEFAULT_PATH

            ring_s = config.loop.ring_seconds if args.ring_ms is None else args.ring_ms / 1e3
            options["command_delay"] = 1 if args.command_delay is None else args.command_delay
            daq = ShmDaq(plant, path=args.shm_path or DEFAULT_PATH, ring_seconds=ring_s, spin_us=config.loop.spin_us,
                         cpu=args.cpu, **options)
            where = f"shared memory {daq.path}"
        else:
            samples = config.driver.samples_per_block if args.samples_per_block is None else args.samples_per_block
            daq = pty_daq(plant, samples_per_block=samples, dbc=dbc, cpu=args.cpu, **options)
            where = daq.device
    except (ConfigError, ValueError, OSError) as error:
        print(f"rt-fake-daq: {error}", file=sys.stderr)
        return 2
    if args.duration:
        daq.blocks = int(args.duration * config.loop.rate_hz / daq.samples)
    requested = []

    def request_stop(number, frame):
        requested.append(signal.Signals(number).name)

    if threading.current_thread() is threading.main_thread():  # Ctrl-C, systemd, kill: a clean end with the report
        previous = {number: signal.signal(number, request_stop) for number in (signal.SIGINT, signal.SIGTERM)}
    else:
        previous = {}
    try:
        # the banner says it is ready: printed once Ctrl-C is ours, so a signal right after it ends the run cleanly
        print(f"fake DAQ on {where}: {config.loop.rate_hz:g} Hz, {daq.samples} sample{'s' if daq.samples != 1 else ''} "
              f"per block, pace {args.pace}", flush=True)
        with heap_frozen():  # its plant and bus threads never wait out a full garbage collection
            daq.start()
            while not requested:  # a signal's handler only notes it: the DAQ is stopped here, in the main thread
                if daq.join(0.1):
                    break
        stopped_by = requested[0] if requested else None  # a signal after this one changes nothing
        if stopped_by:
            print(f"rt-fake-daq: stopping ({stopped_by})", file=sys.stderr, flush=True)
        elif daq.ended == "peer_gone":
            print(f"rt-fake-daq: the rig PC has been silent for {peer_gone_s:g} s: it left; stopping", file=sys.stderr,
                  flush=True)
        daq.stop()
        daq.close()
        # still under this function's handlers: a second Ctrl-C while stopping only notes itself, it cannot
        # cut the report short
        report = daq.report() if hasattr(daq, "report") else {
            "blocks_sent": daq.blocks_sent, "resent_before_peer": daq.resent_before_peer,
            "unsent_line_full": daq.unsent_line_full, "command_blocks_received": daq.command_blocks_received,
            "saturated": daq.saturated, "rt_privileges": daq.privileges, **daq.injected}
        report["ended"] = stopped_by or daq.ended
        print(json.dumps({"ended": report.pop("ended"), **report}), flush=True)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler if late_signals == "restore" else signal.SIG_IGN)
    if daq.error is not None:
        print(f"rt-fake-daq: stopped: {daq.error}", file=sys.stderr)
        return 1
    return 0


def command():
    """The ``rt-fake-daq`` executable: :func:`main` with late signals ignored from the report on, through the
    interpreter's shutdown (restoring them would put Python's KeyboardInterrupt and the default kill back),
    so neither the exit status nor stderr changes after the run has ended."""
    status = main(late_signals="ignore")
    for number in (signal.SIGINT, signal.SIGTERM):  # an error before the handlers were set: ignore them now
        signal.signal(number, signal.SIG_IGN)
    sys.exit(status)


if __name__ == "__main__":
    command()
