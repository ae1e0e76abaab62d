"""``rt-loop``: run the 10 kHz loop against a driver: the simulated rig, a DAQ over CAN or serial, a recording.

    rt-loop --driver sim                                   # IMS preset, 8000 rpm, 10 s, real time
    rt-loop --driver sim --pace fast --duration 30 --controller fxlms
    rt-loop --driver sim --ramp-rpm 4000:8000:18 --controller ppf --summary-json run.json
    rt-loop --driver sim --unbalance plane=ring4,gmm=100,deg=90 --seed 3 --record run.h5
    rt-loop --driver can --interface socketcan --channel can0 --rate 5000 --controller fxlms
    rt-loop --driver serial --device /dev/ttyUSB0 --baud 921600 --rate 2000
    rt-loop --driver replay --recording run.h5 --replay-pace fast

Exit status: 0 when the run ended normally, 1 when it ended with a latched
safety fault (the reason is printed), 2 on bad input (one line, nothing run),
3 when the run went to its end but its recording stopped early (a full
disk: the reason printed, the file holds the ticks before), 130 when
interrupted (Ctrl-C, SIGTERM) before the run started. Ctrl-C or
SIGTERM during the run ramps the stacks down and ends it as usual: summary
printed, recording closed. SIGUSR1 clears a latched safety fault (the
summary still lists it, marked cleared).
"""

import argparse
import json
import math
import os
import shutil
import signal
import sys
import threading
from pathlib import Path

from diag.separation import location_words
from dsp.safety import MODE_STOPPING
from hil.config import CONTROLLERS, DRIVERS, ConfigError, ExcitationSection, RigConfig, load_config, overlay
from hil.outputs import check_output_path
from hil.recording_file import (RESERVE_BYTES, RecordingError, being_recorded, open_recording, parts_folder,
                                recording_exists)
from hil.rig import check_speed_program
from rt.session import RECORD_PRECISIONS, Session, check_compact_duration
from dsp.pipes import quiet_on_closed_pipe


_CHIRP = ExcitationSection()  # the --excite help states its defaults from the section itself

def _ramp(text):
    try:
        start, end, seconds = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--ramp-rpm must be START:END:SECONDS, got {text!r}") from None
    return (start, end, seconds)


def _speeds(text):
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--steps-rpm must be comma-separated speeds, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("--steps-rpm needs at least one speed")
    return values


def _unbalance(text):
    """``plane=NAME,gmm=G[,deg=P]`` as a [sim].unbalances entry; ``ring=N`` (earlier releases) reads as
    ``plane=ringN``, ``ring=NAME`` as ``plane=NAME``. The plane is checked against the spec by the build."""
    fields = {}
    for part in text.split(","):
        key, _, value = part.partition("=")
        if key.strip() in fields:
            raise argparse.ArgumentTypeError(f"--unbalance gives {key.strip()} twice, in {text!r}")
        fields[key.strip()] = value.strip()
    if "ring" in fields and "plane" not in fields:
        ring = fields.pop("ring")
        fields["plane"] = f"ring{ring}" if ring.isdigit() else ring
    if set(fields) - {"plane", "gmm", "deg"} or not fields.get("plane") or "gmm" not in fields:
        raise argparse.ArgumentTypeError(f"--unbalance must be plane=NAME,gmm=G[,deg=P] (a plane of the spec), "
                                         f"got {text!r}")
    try:
        values = float(fields["gmm"]), float(fields.get("deg", 0.0))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--unbalance gmm and deg must be numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values) or values[0] < 0:
        raise argparse.ArgumentTypeError(f"--unbalance gmm must be a finite number >= 0 and deg finite, got {text!r}")
    return {"plane": fields["plane"], "gmm": values[0], "deg": values[1]}


def parser():
    p = argparse.ArgumentParser(prog="rt-loop", description="Run the deterministic 10 kHz self-sensing / control loop.",
                                epilog="Defaults are the IMS test-bench preset with the sim driver; a --config "
                                       "file sets everything, these flags override it. Exit status: 0 ended "
                                       "normally, 1 a latched safety fault, 2 bad input (nothing run), 3 the "
                                       "recording stopped early (the run went on), 130 interrupted before the run.")
    p.add_argument("--driver", default=None, choices=DRIVERS,
                   help="sim: the simulated rig (default); can, serial: a DAQ over a bus; shm: a DAQ process "
                        "through shared memory (10 kHz per sample); replay: a recording")
    p.add_argument("--config", help="rig configuration TOML (docs/loop.md)")
    p.add_argument("--duration", type=float, help="run time in seconds of loop time (default 10; replay: the "
                                                    "recording's length)")
    p.add_argument("--rate", type=float, metavar="HZ", help="loop and DAQ sample rate (default 10000; the link "
                                                           "must carry it: CAN FD 5000, serial 2000)")
    link = p.add_argument_group("link drivers (docs/drivers.md)")
    link.add_argument("--interface", help="can: python-can interface (socketcan, virtual, pcan, ...; default socketcan)")
    link.add_argument("--channel", help="can: the interface's channel (default can0)")
    link.add_argument("--bitrate", type=int, help="can: arbitration bit rate (default 1000000)")
    link.add_argument("--data-bitrate", type=int, help="can: CAN FD data bit rate (default 5000000)")
    link.add_argument("--dbc", help="can, serial: DBC file of the frames (default: generated from the rig "
                                    "description, rt-layout --dbc writes it)")
    link.add_argument("--device", help="serial: pymavlink connection: /dev/ttyUSB0, /dev/pts/N, udpin:HOST:PORT, ...")
    link.add_argument("--baud", type=int, help="serial: baud rate (default 921600)")
    link.add_argument("--shm-path", metavar="PATH", help="shm: the shared-memory segment the DAQ process writes "
                                                        "(default /dev/shm/rotorsense)")
    link.add_argument("--recording", metavar="RUN.h5", help="replay: the rt-loop recording to feed back")
    link.add_argument("--replay-pace", choices=("original", "fast"), help="replay: at the recorded rate or as fast "
                                                                          "as the loop takes it (default original)")
    link.add_argument("--watchdog-ms", type=float, help="no input for this long: link fault, safe state (default: "
                                                        "derived from the link, 20 block periods and at least 100)")
    p.add_argument("--pace", choices=("realtime", "fast"),
                   help="sim: realtime (wall clock) or fast (as fast as possible); a link driver is paced by the "
                        "DAQ, and realtime only asks for real-time privileges for the loop thread")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--speed-rpm", type=float, help="constant rotor speed (default 8000)")
    speed.add_argument("--ramp-rpm", type=_ramp, metavar="A:B:SECONDS", help="linear run-up from A to B rpm")
    speed.add_argument("--steps-rpm", type=_speeds, metavar="N1,N2,...",
                       help="stationary speeds in turn, --dwell seconds each (the duration follows unless given)")
    p.add_argument("--dwell", type=float, help="seconds at each of --steps-rpm (default 3)")
    p.add_argument("--controller", choices=CONTROLLERS, help="which controllers act (default off)")
    p.add_argument("--fxlms-on", type=float, metavar="S", help="switch the FxLMS on at this loop time (s)")
    p.add_argument("--unbalance", type=_unbalance, action="append", metavar="plane=NAME,gmm=G,deg=P",
                   help="test unbalance on a plane of the spec (repeatable; ring=N still reads as plane=ringN); "
                        "replaces the config's; default: the plant spec's [[test_unbalances]] (the IMS preset: "
                        "ring2, 100 g mm)")
    p.add_argument("--seed", type=int, help="seed of every noise source of the sim")
    p.add_argument("--no-noise", action="store_true", help="sim without sensor noise and drift")
    p.add_argument("--record", metavar="FILE.h5",
                   help="record every tick: FILE.h5 (an HDF5 index any HDF5 tool opens) and FILE.h5.parts/ (the "
                        "data); durable every second, so a killed run keeps all but its last second")
    p.add_argument("--overwrite", action="store_true", help="--record may replace a recording already there")
    p.add_argument("--record-precision", choices=RECORD_PRECISIONS,
                   help="compact (default): every column as int32 counts at the rig's ADC resolutions (docs/loop.md, "
                        "about 0.2 MB/s on the IMS rig); full: float64, lossless (about 1.5 MB/s)")
    p.add_argument("--reference", metavar="REF",
                   help="diagnose the unbalance live against a run of the same speeds without it: its recording "
                        "(.h5) or its saved reference (.json); [diagnosis] in the config sets method, candidates, ...")
    p.add_argument("--two-unbalances", action="store_true", help="the live diagnosis also estimates two at once")
    p.add_argument("--save-reference", metavar="REF.json",
                   help="write this run's operating points (1X phasors per speed bin) as a reference for later runs")
    p.add_argument("--excite", choices=("chirp", "stepped_sine", "sine"),
                   help="add an identification signal ([excitation] of --config sets its fields; default chirp "
                        f"{_CHIRP.f0_hz:g}-{_CHIRP.f1_hz:g} Hz, {_CHIRP.amplitude_v:g} V, {_CHIRP.duration_s:g} s on "
                        f"the spec's first actuator from {_CHIRP.start_s:g} s; the duration follows unless given)")
    p.add_argument("--excite-actuators", metavar="NAME,NAME,...",
                   help="the actuators (names of the model spec) the --excite signal drives")
    p.add_argument("--summary-json", help="write the summary to this file")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    return p


def configure(args):
    """The run's config: the --config file (or the defaults) with the flags on it (:func:`hil.config.overlay`)."""
    config = load_config(args.config) if args.config else RigConfig()
    rate, duration = args.rate, args.duration
    recording = args.recording or config.driver.recording
    if (args.driver or config.driver.name) == "replay" and recording:  # its rate and length, unless given
        recorded_rate, recorded_s = recording_span(recording)
        rate = rate or recorded_rate
        duration = duration or recorded_s
    excite_actuators = None
    if args.excite_actuators:
        excite_actuators = tuple(a.strip() for a in args.excite_actuators.split(",") if a.strip())
    return overlay(
        config, driver=args.driver, interface=args.interface, channel=args.channel, bitrate=args.bitrate,
        data_bitrate=args.data_bitrate, dbc=args.dbc, device=args.device, baud=args.baud, shm_path=args.shm_path,
        recording=args.recording,
        replay_pace=args.replay_pace, watchdog_ms=args.watchdog_ms, duration_s=duration, pace=args.pace,
        rate_hz=rate, speed_rpm=args.speed_rpm, ramp_rpm=args.ramp_rpm, steps_rpm=args.steps_rpm,
        dwell_s=args.dwell, unbalances=tuple(args.unbalance) if args.unbalance else None, seed=args.seed,
        noise=False if args.no_noise else None, controller=args.controller, fxlms_on_s=args.fxlms_on,
        excite=args.excite, excite_actuators=excite_actuators, reference=args.reference,
        two_unbalances=True if args.two_unbalances else None)


def recording_span(path):
    """(rate_hz, seconds of loop time before the recording's stop ramp) of an rt-loop recording."""
    import numpy as np

    try:
        recording = open_recording(path)
        recording.require_rows()
        mode = recording.column("safety_mode")
    except RecordingError as error:
        raise ConfigError(f"--recording: {error}") from None
    stopping = np.flatnonzero(mode >= MODE_STOPPING)
    rows = int(stopping[0]) if stopping.size else mode.size
    return recording.rate_hz, max(rows, 1) / recording.rate_hz


# flag (its argparse dest) -> the drivers it acts on
DRIVER_FLAGS = {
    "interface": ("can",), "channel": ("can",), "bitrate": ("can",), "data_bitrate": ("can",),
    "dbc": ("can", "serial"), "device": ("serial",), "baud": ("serial",), "recording": ("replay",),
    "replay_pace": ("replay",), "watchdog_ms": ("can", "serial", "shm", "replay"), "shm_path": ("shm",),
    "speed_rpm": ("sim",), "ramp_rpm": ("sim",), "steps_rpm": ("sim",), "dwell": ("sim",), "unbalance": ("sim",),
    "seed": ("sim",), "no_noise": ("sim",),
}


def _flag(dest):
    return "--" + dest.replace("_", "-")


def check_combination(args, config):
    """ConfigError naming a flag that would have no effect in this combination (a silent no-op hides a mistake)."""
    driver = config.driver.name
    for dest, drivers in DRIVER_FLAGS.items():
        value = getattr(args, dest)
        if value is not None and value is not False and driver not in drivers:  # 0 is a value given
            raise ConfigError(f"{_flag(dest)} acts on the {' and '.join(drivers)} driver{'s' * (len(drivers) > 1)} "
                              f"only; this run uses the {driver} driver")
    if args.fxlms_on is not None and "fxlms" not in config.controller.mode:
        raise ConfigError(f"--fxlms-on switches the FxLMS on, but the controller is {config.controller.mode!r} "
                          "(--controller fxlms or ppf+fxlms)")
    if args.two_unbalances and not config.diagnosis.reference:
        raise ConfigError("--two-unbalances needs a live diagnosis: give --reference REF")
    if args.excite_actuators and config.excitation.kind == "none":
        raise ConfigError("--excite-actuators needs an excitation: give --excite (or [excitation].kind)")
    if args.dwell is not None and not config.sim.steps_rpm:
        raise ConfigError("--dwell is the time at each of --steps-rpm, and the run has no steps")


def check_flag_values(args):
    """ConfigError naming a numeric flag whose value no run can have (before the config, which would name its
    field instead of the flag)."""
    for flag, value in (("--rate", args.rate), ("--duration", args.duration), ("--watchdog-ms", args.watchdog_ms),
                        ("--dwell", args.dwell)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{flag} must be a finite number > 0, got {value:g}")
    for flag, value in (("--speed-rpm", args.speed_rpm), ("--fxlms-on", args.fxlms_on)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"{flag} must be a finite number >= 0, got {value:g}")


def check_speed_flags(args, config):
    """The sim's speed program inside the rig's operating range (hil.rig.check_speed_program), the refusal naming
    the flag that set it (--speed-rpm, --ramp-rpm or --steps-rpm) where one did."""
    try:
        check_speed_program(config)
    except ConfigError as error:
        given = [flag for flag, value in (("--speed-rpm", args.speed_rpm), ("--ramp-rpm", args.ramp_rpm),
                                          ("--steps-rpm", args.steps_rpm)) if value is not None]
        if not given:
            raise
        raise ConfigError(f"{given[0]}: {str(error).removeprefix('[sim]: ')}") from None


def check_same_files(args, config):
    """RecordingError when an output of the run is one of its inputs or another of its outputs (the later write
    would destroy the earlier file): --record (and its parts folder), --summary-json, --save-reference against
    each other and against the recording replayed and the reference read (flags or config)."""
    outputs = [(flag, path) for flag, path in (("--record", args.record), ("--summary-json", args.summary_json),
                                               ("--save-reference", args.save_reference)) if path]
    if args.record:
        outputs.append(("--record's parts folder", str(parts_folder(args.record))))
    inputs = [(what, path) for what, path in (("the recording replayed", config.driver.recording
                                               if config.driver.name == "replay" else ""),
                                              ("the reference read", config.diagnosis.reference)) if path]
    for index, (flag, path) in enumerate(outputs):
        for other, source in outputs[index + 1:] + inputs:
            if Path(path).resolve() == Path(source).resolve():
                raise RecordingError(f"{flag} {path} is also {other}: one of them would destroy the other")


def check_outputs(args):
    """Every output path a run will write, checked before it starts (a ValueError naming the flag)."""
    for flag, path in (("--summary-json", args.summary_json), ("--save-reference", args.save_reference)):
        if path:
            check_output_path(path, flag)
    for flag, given in (("--overwrite", args.overwrite), ("--record-precision", args.record_precision)):
        if given and not args.record:
            raise RecordingError(f"{flag} applies to --record only, and no --record was given")
    if args.record:  # checked again, with the lock taken, when the recorder opens it
        check_output_path(args.record, "--record")
        folder = Path(args.record).resolve().parent
        if folder.is_dir() and shutil.disk_usage(folder).free < RESERVE_BYTES:
            raise RecordingError(f"--record {args.record}: the disk is full ({shutil.disk_usage(folder).free} "
                                 f"bytes free, a recording holds {RESERVE_BYTES >> 20} MiB for its last index)")
        if being_recorded(args.record):
            raise RecordingError(f"--record {args.record}: another process is recording to it (not even --overwrite "
                                 "replaces a recording being made)")
        if not args.overwrite and recording_exists(args.record):
            raise RecordingError(f"--record {args.record}: a recording is there already, or being recorded "
                                 "(--overwrite replaces one that no process is recording)")


def status_line(status):
    """One line: time, speed, the first actuator's displacement and command, tick cost, 1X, diagnosis, link."""
    fault = status["fault"]
    first = status["actuators"][0]
    return (f"t={status['time_s']:7.2f} s  {status['speed_rpm']:7.0f} rpm  "
            f"{first} virt/true {status['virtual_um'][0]:+6.2f}/{status['true_um'][0]:+6.2f} um  "
            f"U{first} {status['command_v'][0]:6.1f} V  "
            f"tick p50/p99/max {status['compute_p50_us'] or 0:4.1f}/{status['compute_p99_us'] or 0:5.1f}/"
            f"{status['compute_max_us']:6.1f} us  overruns {status['overruns']}"
            + (f"  1X {first} {abs(status['one_x']['virtual'][0]) * 1e6:5.2f} um" if status["one_x"] else "")
            + diagnosis_brief(status.get("diagnosis"))
            + link_brief(status.get("link"))
            + unbalance_brief(status.get("sim_unbalances"))
            + (f"  FAULT@{fault[1]}: {fault[2]}" if fault[0] else ""))


def unbalance_brief(unbalances):
    """The sim's test unbalances for the status line ("" when the run is not the sim)."""
    if unbalances is None:
        return ""
    test = [u for u in unbalances["test"] if u["gmm"] > 0]
    return "  unb " + (",".join(f"{u['plane']}:{u['gmm']:g}gmm@{u['deg']:g}" for u in test) or "none")


def describe_unbalances(unbalances):
    """One summary line on the sim's unbalances (None when the run is not the sim)."""
    if unbalances is None:
        return None
    test = [u for u in unbalances["test"] if u["gmm"] > 0]
    said = "; ".join(f"{u['plane']} {u['gmm']:g} g mm at {u['deg']:g} deg" for u in test) or "none"
    hint = (f" (the spec's default [[test_unbalances]]: a reference run needs --unbalance plane={test[0]['plane']},gmm=0)"
            if test and unbalances.get("from_spec") else "")
    return (f"sim test unbalances: {said}{hint}; the rotor's own residual {unbalances['residual_gmm']:g} g mm "
            "([sim].residual_gmm)")


def link_brief(link):
    """The link's loss counters for the status line."""
    if not link:
        return ""
    if link.get("driver") == "ShmDriver" or "torn" in link:  # one sample per slot, no wire: no CRC, no reconnects
        return (f"  link smp {link['samples_received']} lost {link['samples_lost']} dup {link['duplicates']} "
                f"torn {link['torn']} over {link['overwritten']}")
    return (f"  link blk {link['blocks_received']} lost {link['samples_lost']} dup {link['duplicates']} "
            f"late {link['late']} crc {link['crc_failures']}" + (f" reconn {link['reconnects']}" if link['reconnects']
                                                                 else ""))


def diagnosis_brief(diagnosis):
    """A few words for the status line: the current location, magnitude and phase, or what it waits for."""
    if not diagnosis or not diagnosis.get("reference"):
        return ""
    if diagnosis["status"] != "estimated":
        return f"  diag: {len(diagnosis['operating_points_seen'])} points, waiting"
    where = diagnosis["location"] if diagnosis.get("located") is not False else f"not located ({diagnosis['location']}?)"
    return (f"  diag {'EVENT ' if diagnosis['detected'] else ''}{where} "
            f"{diagnosis['magnitude_gmm']:.1f} g mm @ {diagnosis['phase_deg']:.1f} deg "
            f"({len(diagnosis['operating_points'])} pts)")


def _shown(value, spec, unit="", missing="not finite"):
    """``value`` in the format ``spec`` with its unit, or ``missing`` where the summary holds None."""
    if value is None:
        return missing
    return f"{value:{spec}}" + (f" {unit}" if unit and unit != "x" else unit)


def _print_shm_link(link, out):
    """The shared-memory link's lines of the summary: one sample per block, no wire (no CRC, no partial messages)."""
    out.write(f"link {link['link']}: {link['samples_received']} samples, {link['samples_lost']} lost in {link['gaps']} "
              f"gaps ({link['jumps']} longer than the watchdog, bridged), {link['duplicates']} duplicate or late, "
              f"{link['torn']} torn, {link['overwritten']} overwritten, {link['command_blocks_sent']} commands written"
              + (f"; fault: {link['fault']}" if link["fault"] else "") + "\n")
    syncs = link["sync_log"]
    if syncs:
        out.write(f"joined the DAQ at its sample {syncs[0]['first_sample']} ({syncs[0]['samples_skipped']} samples the "
                  "ring held skipped)"
                  + (f"; {len(syncs) - 1} resyncs after silences, {sum(x['samples_skipped'] for x in syncs[1:])} "
                     "samples skipped" if len(syncs) > 1 else "") + "\n")
    lat = link["latency_us"]
    if lat["p50"] is not None:
        out.write(f"input-to-output latency (DAQ's write -> command written) p50 {lat['p50']:.1f} us, p99 "
                  f"{lat['p99']:.1f} us, p99.9 {lat['p99_9']:.1f} us, max {lat['max']:.0f} us over {lat['blocks']} "
                  "samples\n")


def print_summary(summary, out):
    c, l = summary["compute_time_us"], summary["lateness_us"]
    out.write(f"ran {summary['ticks']} ticks = {summary['sim_time_s']:.2f} s loop time in {summary['wall_time_s']:.2f} s "
              f"({_shown(summary['realtime_factor'], '.1f', 'x')} real time, pace {summary['pace']})\n")
    # a run of no tick (a link that never delivered) has no percentiles: said, not a traceback
    out.write(f"tick compute p50 {_shown(c['p50'], '.1f', 'us', 'none')}, p99 {_shown(c['p99'], '.1f', 'us', 'none')}, "
              f"p99.9 {_shown(c['p99_9'], '.1f', 'us', 'none')}, max {_shown(c['max'], '.1f', 'us', 'none')}; "
              f"overruns {summary['overruns']}\n")
    if summary["pace"] == "realtime":
        out.write(f"wake lateness p50 {_shown(l['p50'], '.1f', 'us', 'none')}, p99 {_shown(l['p99'], '.1f', 'us', 'none')}, "
                  f"max {_shown(l['max'], '.1f', 'us', 'none')}\n")
    link = summary.get("link")
    if link and link["driver"] == "ShmDriver":
        _print_shm_link(link, out)
    elif link:
        lat = link["latency_us"]
        out.write(f"link {link['link']}: {link['blocks_received']} blocks, {link['samples_lost']} samples lost in "
                  f"{link['gaps']} gaps, {link['duplicates']} duplicates, {link['late']} late, {link['crc_failures']} "
                  f"CRC failures, {link['command_blocks_sent']} command blocks sent"
                  + (f"; fault: {link['fault']}" if link["fault"] else "") + "\n")
        syncs = link.get("sync_log") or []
        if syncs:
            out.write(f"joined the DAQ at its sample {syncs[0]['first_sample']} ({syncs[0]['samples_skipped']} samples "
                      f"already queued skipped, {link['sync_discarded']} partial messages discarded)"
                      + (f"; {len(syncs) - 1} resyncs after silences, {sum(x['samples_skipped'] for x in syncs[1:])} "
                         "samples skipped" if len(syncs) > 1 else "") + "\n")
        if lat["p50"] is not None:
            out.write(f"input-to-output latency (block in -> command block out) p50 {lat['p50']:.0f} us, "
                      f"p99 {lat['p99']:.0f} us, max {lat['max']:.0f} us over {lat['blocks']} blocks\n")
    unbalances = describe_unbalances(summary.get("sim_unbalances"))
    if unbalances:
        out.write(unbalances + "\n")
    ppf = summary.get("ppf")
    if ppf:
        fed = (f"the {ppf['input']}" if "sensors" not in ppf else
               "each one's sensor (" + ", ".join(f"{a}: {x}" for a, x in ppf["sensors"].items()) + ")")
        out.write(f"PPF on {', '.join(ppf['actuators'])}: {ppf['freq_hz']:g} Hz, damping {ppf['damping']:g}, "
                  f"g {ppf['gain_v_rad2_per_s2_m']:.4g} V rad^2/s^2 per m of {fed} ({ppf['source']})\n")
    privileges = ", ".join(f"{k} {v}" for k, v in summary["rt_privileges"].items())
    out.write(f"real-time setup: {privileges or 'none requested (pace fast)'}\n")
    for name, values in summary["actuators"].items():
        d = values["displacement_rms_um"]
        true = _shown(d["true"], ".3f", "um", missing="not measured")
        out.write(f"  {name}: displacement rms virtual {_shown(d['virtual'], '.3f', 'um')}, true {true}, "
                  f"command rms {_shown(values['command_rms_v'], '.2f', 'V')}\n")
    one_x = summary.get("one_x")
    if one_x:
        out.write(f"1X over the last {one_x['revolutions']} revolutions at {one_x['speed_rpm']:.0f} rpm (virtual / true): "
                  + ", ".join(f"{n} {_shown(one_x['virtual'][n]['amplitude_um'], '.3f')}/"
                              f"{_shown(one_x['true'][n]['amplitude_um'], '.3f')} um" for n in one_x["virtual"]) + "\n")
    diagnosis = summary.get("diagnosis")
    if diagnosis and diagnosis.get("status") == "estimated":
        loop = (", closed loop" + (", charge-driven stroke" if "charge" in (diagnosis.get("stack_force"),
                                                                          diagnosis.get("reference_stack_force"))
                                   else "") if diagnosis["closed_loop"] else "")
        out.write(f"diagnosis ({diagnosis['method']}{loop}, "
                  f"{len(diagnosis['operating_points'])} operating points against {diagnosis['reference']}): "
                  f"{'event' if diagnosis['detected'] else 'no deviation above threshold'}; "
                  f"{location_words(diagnosis)}, "
                  f"{diagnosis['magnitude_gmm']:.2f} g mm at {diagnosis['phase_deg']:.2f} deg\n")
    elif diagnosis:
        out.write(f"diagnosis: {diagnosis['status']}; {len(diagnosis['operating_points_seen'])} operating points "
                  f"seen, {diagnosis['windows_dropped']} windows dropped\n")
    for fault in summary["faults"]:
        out.write(f"FAULT at tick {fault['tick']} ({fault['time_s']:.4f} s): {fault['reason']}"
                  + (" (cleared during the run)" if fault.get("cleared") else "") + "\n")


@quiet_on_closed_pipe
def main(argv=None, restore_signals=True):
    """rt-loop: flags into a config (:func:`configure`), one :class:`rt.session.Session`, the summary printed.

    ``restore_signals``: put the previous signal handlers back on return (for callers in the same process);
    the command itself (:func:`command`) keeps its own to the end, so a signal in the last moment of an
    ended run does not turn its exit status into a kill."""
    args = parser().parse_args(argv)
    if args.duration is not None and not math.isfinite(args.duration):  # [loop].duration_s checks the rest
        print(f"rt-loop: --duration must be a finite number of seconds, got {args.duration:g}", file=sys.stderr)
        return 2
    with _SignalHandlers(restore_signals) as handlers:
        return _run(args, handlers)


def command():
    """The ``rt-loop`` executable."""
    status = main(restore_signals=False)
    # Everything is written. The interpreter's shutdown puts the default back for every handler Python set
    # (SIGINT, SIGTERM and SIGUSR1 would kill the process and turn its exit status into a signal's) but leaves
    # an ignored signal ignored: a Ctrl-C, SIGTERM or late fault clear in the last moments changes nothing.
    for number in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
        signal.signal(number, signal.SIG_IGN)
    sys.exit(status)


class _SignalHandlers:
    """rt-loop's signals, for the life of one :func:`main` (the previous handlers come back after it).

    SIGINT and SIGTERM (Ctrl-C, systemd, timeout, kill) before the run: nothing has run, exit 130;
    during it: the stop ramp is requested (no exception, so a second signal while the stacks ramp down
    cannot cut the summary or the recording short); after it: ignored while the summary and the
    recording are written. SIGUSR1 during the run clears a latched fault. Messages go straight to the
    file descriptor: a handler must not re-enter a print the status line may be in."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)

    def __init__(self, restore=True):
        self.session = None
        self.restore = restore
        self.ended = False
        self.previous = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():  # only the main thread may set handlers
            for number in self.SIGNALS:
                self.previous[number] = signal.signal(number, self._handle)
        return self

    def __exit__(self, *exc):
        self.ended = True  # from now on every signal is ignored, until the previous handlers are back
        if self.restore:
            for number, handler in self.previous.items():
                signal.signal(number, signal.SIG_DFL if handler is None else handler)

    def _handle(self, number, frame):
        if self.ended:
            return
        session = self.session
        if number == signal.SIGUSR1:
            fault = session.clear_fault() if session is not None else None
            _say("SIGUSR1: " + (f"cleared the fault at tick {fault['tick']} ({fault['reason']})" if fault else
                                "no fault latched in a running loop, nothing cleared"))
            return
        if session is None:
            raise KeyboardInterrupt  # before the run: nothing ran
        if session.request_stop():
            _say(f"{signal.Signals(number).name}: stopping (the stop ramp, then the summary)")


def _say(text):
    try:
        os.write(sys.stderr.fileno(), f"\nrt-loop: {text}\n".encode())
    except (OSError, ValueError):  # no stderr to write to (closed pipe, captured): the signal still acts
        return


def _run(args, handlers):
    try:
        check_outputs(args)
        check_flag_values(args)
        config = configure(args)
        check_combination(args, config)
        check_speed_flags(args, config)
        check_same_files(args, config)
        if args.record and (args.record_precision or "compact") == "compact":
            check_compact_duration(config)
        print("preparing the loop (numba compiles it on first use, cached afterwards) ...", file=sys.stderr, flush=True)
        session = handlers.session = Session(config, record=args.record, overwrite=args.overwrite,
                                             record_precision=args.record_precision or "compact")
    except (ConfigError, ValueError) as error:  # RecordingError, DiagnosisInputError (a bad reference) too
        print(f"rt-loop: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # a device, a bus, a reference file
        print(f"rt-loop: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rt-loop: interrupted before the run started; nothing ran", file=sys.stderr)
        return 130
    interactive = sys.stderr.isatty() and not args.quiet

    def show(status):
        line = status_line(status)
        print(("\r" + line) if interactive else line, end="" if interactive else "\n", file=sys.stderr, flush=True)

    def announce(privileges):
        print("real-time setup: " + ", ".join(f"{k} {v}" for k, v in privileges.items()), file=sys.stderr)

    result = session.run(status=None if args.quiet else show, on_privileges=None if args.quiet else announce)
    if interactive:
        print(file=sys.stderr)
    summary = result.summary
    print_summary(summary, sys.stdout)
    recording = summary.get("recording")
    if recording is not None:
        seconds = recording["rows"] / config.loop.rate_hz
        rate = f", {recording['bytes'] / seconds / 1e6:.2f} MB per second of loop time" if seconds > 0 else ""
        print(f"recorded {recording['rows']} ticks to {args.record} ({recording['precision']}, "
              f"{recording['bytes'] / 1e6:.1f} MB{rate})"
              + (f", {recording['rows_lost']} lost (see /gaps)" if recording["rows_lost"] else "")
              + (f", {recording['values_saturated']} values beyond the int32 range stored at its limit"
                 if recording["values_saturated"] else ""))
        if recording["error"]:
            print(f"rt-loop: the recording stopped early ({recording['error']}); the run went on, "
                  f"{recording['rows_not_recorded']} ticks are not in {args.record}, which holds the ticks "
                  "before", file=sys.stderr)
    if args.save_reference:
        with open(args.save_reference, "w") as handle:
            json.dump(result.reference, handle, indent=1)
        print(f"saved {len(result.reference['points'])} operating points as a reference to {args.save_reference}")
    if args.summary_json:
        with open(args.summary_json, "w") as handle:
            json.dump(summary, handle, indent=2)
    return result.exit_status


if __name__ == "__main__":
    command()
