"""``rt-loop``: run the 10 kHz loop against a driver: the simulated rig, a DAQ over CAN or serial, a recording.

    rt-loop --driver sim                                   # IMS preset, 8000 rpm, 10 s, real time
    rt-loop --driver sim --pace fast --duration 30 --controller fxlms
    rt-loop --driver sim --ramp-rpm 4000:8000:18 --controller ppf --summary-json run.json
    rt-loop --driver sim --unbalance ring=4,gmm=100,deg=90 --seed 3 --record run.h5
    rt-loop --driver can --interface socketcan --channel can0 --rate 5000 --controller fxlms
    rt-loop --driver serial --device /dev/ttyUSB0 --baud 921600 --rate 2000
    rt-loop --driver replay --recording run.h5 --replay-pace fast

Exit status: 0 when the run ended normally, 1 when it ended with a latched
safety fault (the reason is printed), 2 on bad input (one line, nothing run).
"""

import argparse
import json
import sys
import time

import numba

from rt import loop
from diag.live import LiveDiagnosis
from rt.build import build, load_rotor, steps_duration_s
from rt.config import CONTROLLERS, DRIVERS, ConfigError, RigConfig, load_config
from rt.diagnosis_worker import DiagnosisWorker
from rt.excitation import excitation_end_s
from rt.recorder import Recorder
from rt.runner import LoopRun, loop_cpu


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
    fields = {}
    for part in text.split(","):
        key, _, value = part.partition("=")
        fields[key.strip()] = value.strip()
    if set(fields) - {"ring", "gmm", "deg"} or "ring" not in fields or "gmm" not in fields:
        raise argparse.ArgumentTypeError(f"--unbalance must be ring=N,gmm=M[,deg=P], got {text!r}")
    ring = fields["ring"] if fields["ring"].startswith("ring") else f"ring{fields['ring']}"
    try:
        return {"ring": ring, "gmm": float(fields["gmm"]), "deg": float(fields.get("deg", 0.0))}
    except ValueError:
        raise argparse.ArgumentTypeError(f"--unbalance gmm and deg must be numbers, got {text!r}") from None


def parser():
    p = argparse.ArgumentParser(prog="rt-loop", description="Run the deterministic 10 kHz self-sensing / control loop.",
                                epilog="Defaults are the IMS test-bench preset with the sim driver; a --config "
                                       "file sets everything, the flags below override it.")
    p.add_argument("--driver", default=None, choices=DRIVERS,
                   help="sim: the simulated rig (default); can, serial: a DAQ over a bus; replay: a recording")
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
    link.add_argument("--recording", metavar="RUN.h5", help="replay: the rt-loop recording to feed back")
    link.add_argument("--replay-pace", choices=("original", "fast"), help="replay: at the recorded rate or as fast "
                                                                          "as the loop takes it (default original)")
    link.add_argument("--watchdog-ms", type=float, help="no input for this long: link fault, safe state (default 100)")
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
    p.add_argument("--unbalance", type=_unbalance, action="append", metavar="ring=N,gmm=M,deg=P",
                   help="test unbalance (repeatable); replaces the config's")
    p.add_argument("--seed", type=int, help="seed of every noise source of the sim")
    p.add_argument("--no-noise", action="store_true", help="sim without sensor noise and drift")
    p.add_argument("--record", metavar="FILE.h5", help="record every tick to HDF5 (flushed every second)")
    p.add_argument("--reference", metavar="REF",
                   help="diagnose the unbalance live against a run of the same speeds without it: its recording "
                        "(.h5) or its saved reference (.json); [diagnosis] in the config sets method, candidates, ...")
    p.add_argument("--two-unbalances", action="store_true", help="the live diagnosis also estimates two at once")
    p.add_argument("--save-reference", metavar="REF.json",
                   help="write this run's operating points (1X phasors per speed bin) as a reference for later runs")
    p.add_argument("--excite", choices=("chirp", "stepped_sine", "sine"),
                   help="add an identification signal ([excitation] of --config sets its fields; default chirp "
                        "0.1-600 Hz, 50 V, 20 s on the spec's first actuator from 0.5 s; the duration follows unless given)")
    p.add_argument("--excite-actuators", metavar="NAME,NAME,...",
                   help="the actuators (names of the model spec) the --excite signal drives")
    p.add_argument("--summary-json", help="write the summary to this file")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    return p


def configure(args):
    config = load_config(args.config) if args.config else RigConfig()
    driver = {key: value for key, value in (
        ("name", args.driver), ("interface", args.interface), ("channel", args.channel), ("bitrate", args.bitrate),
        ("data_bitrate", args.data_bitrate), ("dbc", args.dbc), ("device", args.device), ("baud", args.baud),
        ("recording", args.recording), ("replay_pace", args.replay_pace), ("watchdog_ms", args.watchdog_ms))
        if value is not None}
    if driver:
        config = config.replace("driver", **driver)
    rate = args.rate
    duration = args.duration
    if config.driver.name == "replay":
        recorded_rate, recorded_s = recording_span(config.driver.recording)
        rate = rate or recorded_rate
        duration = duration or recorded_s
    loop_changes = {k: v for k, v in (("duration_s", duration), ("pace", args.pace), ("rate_hz", rate))
                    if v is not None}
    if loop_changes:
        config = config.replace("loop", **loop_changes)
    sim = {}
    if args.speed_rpm is not None:
        sim.update(speed_rpm=args.speed_rpm, ramp_rpm=())
    if args.ramp_rpm is not None:
        sim["ramp_rpm"] = args.ramp_rpm
    if args.steps_rpm is not None:
        sim["steps_rpm"] = args.steps_rpm
    if args.dwell is not None:
        sim["dwell_s"] = args.dwell
    if args.unbalance:
        sim["unbalances"] = tuple(args.unbalance)
    if args.seed is not None:
        sim["seed"] = args.seed
    if args.no_noise:
        sim["noise"] = False
    if sim:
        config = config.replace("sim", **sim)
    if config.sim.steps_rpm and args.duration is None:
        config = config.replace("loop", duration_s=steps_duration_s(config.sim))
    controller = {}
    if args.controller:
        controller["mode"] = args.controller
    if args.fxlms_on is not None:
        controller["fxlms_on_s"] = args.fxlms_on
    if controller:
        config = config.replace("controller", **controller)
    excitation = {}
    if args.excite:
        excitation["kind"] = args.excite
    if args.excite_actuators:
        excitation["actuators"] = tuple(a.strip() for a in args.excite_actuators.split(",") if a.strip())
    if excitation:
        config = config.replace("excitation", **excitation)
    if config.excitation.kind != "none" and args.duration is None and not config.sim.steps_rpm:
        config = config.replace("loop", duration_s=max(config.loop.duration_s,
                                                       excitation_end_s(config.excitation) + 0.5))
    diagnosis = {}
    if args.reference:
        diagnosis["reference"] = args.reference
    if args.two_unbalances:
        diagnosis["two_unbalances"] = True
    if diagnosis:
        config = config.replace("diagnosis", **diagnosis)
    return config


def recording_span(path):
    """(rate_hz, seconds of loop time before the recording's stop ramp) of an rt-loop recording."""
    import h5py
    import numpy as np

    from rt.safety import MODE_STOPPING

    try:
        with h5py.File(path, "r") as handle:
            rate = float(handle.attrs["rate_hz"])
            columns = [str(c) for c in handle["ticks"].attrs["columns"]]
            mode = handle["ticks"][:, columns.index("safety_mode")]
    except (OSError, KeyError, ValueError) as error:
        raise ConfigError(f"--recording {path}: not an rt-loop recording: {error}") from None
    stopping = np.flatnonzero(mode >= MODE_STOPPING)
    rows = int(stopping[0]) if stopping.size else mode.size
    return rate, max(rows, 1) / rate


def live_diagnosis(config, ring, rotor):
    """The diagnosis the worker runs (on the model ``rotor``): against the reference when one is configured."""
    if config.diagnosis.reference:
        return LiveDiagnosis.from_reference_file(config, rotor, ring.columns, config.diagnosis.reference)
    return LiveDiagnosis(config, rotor, ring.columns)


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
            + (f"  FAULT@{fault[1]}: {fault[2]}" if fault[0] else ""))


def link_brief(link):
    """The link's loss counters for the status line."""
    if not link:
        return ""
    return (f"  link blk {link['blocks_received']} lost {link['samples_lost']} dup {link['duplicates']} "
            f"late {link['late']} crc {link['crc_failures']}" + (f" reconn {link['reconnects']}" if link['reconnects']
                                                                 else ""))


def diagnosis_brief(diagnosis):
    """A few words for the status line: the current location, magnitude and phase, or what it waits for."""
    if not diagnosis or not diagnosis.get("reference"):
        return ""
    if diagnosis["status"] != "estimated":
        return f"  diag: {len(diagnosis['operating_points_seen'])} points, waiting"
    return (f"  diag {'EVENT ' if diagnosis['detected'] else ''}{diagnosis['location']} "
            f"{diagnosis['magnitude_gmm']:.1f} g mm @ {diagnosis['phase_deg']:.1f} deg "
            f"({len(diagnosis['operating_points'])} pts)")


def print_summary(summary, out):
    c, l = summary["compute_time_us"], summary["lateness_us"]
    out.write(f"ran {summary['ticks']} ticks = {summary['sim_time_s']:.2f} s loop time in {summary['wall_time_s']:.2f} s "
              f"({summary['realtime_factor']:.1f}x real time, pace {summary['pace']})\n")
    out.write(f"tick compute p50 {c['p50']:.1f} us, p99 {c['p99']:.1f} us, p99.9 {c['p99_9']:.1f} us, max {c['max']:.1f} us; "
              f"overruns {summary['overruns']}\n")
    if summary["pace"] == "realtime":
        out.write(f"wake lateness p50 {l['p50']:.1f} us, p99 {l['p99']:.1f} us, max {l['max']:.1f} us\n")
    link = summary.get("link")
    if link:
        lat = link["latency_us"]
        out.write(f"link {link['link']}: {link['blocks_received']} blocks, {link['samples_lost']} samples lost in "
                  f"{link['gaps']} gaps, {link['duplicates']} duplicates, {link['late']} late, {link['crc_failures']} "
                  f"CRC failures, {link['command_blocks_sent']} command blocks sent"
                  + (f"; fault: {link['fault']}" if link["fault"] else "") + "\n")
        if lat["p50"] is not None:
            out.write(f"input-to-output latency (block in -> command block out) p50 {lat['p50']:.0f} us, "
                      f"p99 {lat['p99']:.0f} us, max {lat['max']:.0f} us over {lat['blocks']} blocks\n")
    privileges = ", ".join(f"{k} {v}" for k, v in summary["rt_privileges"].items())
    out.write(f"real-time setup: {privileges or 'none requested (pace fast)'}\n")
    for name, values in summary["actuators"].items():
        d = values["displacement_rms_um"]
        true = f"{d['true']:.3f} um" if d["true"] is not None else "not measured"
        out.write(f"  {name}: displacement rms virtual {d['virtual']:.3f} um, true {true}, "
                  f"command rms {values['command_rms_v']:.2f} V\n")
    one_x = summary.get("one_x")
    if one_x:
        out.write(f"1X over the last {one_x['revolutions']} revolutions at {one_x['speed_rpm']:.0f} rpm (virtual / true): "
                  + ", ".join(f"{n} {one_x['virtual'][n]['amplitude_um']:.3f}/{one_x['true'][n]['amplitude_um']:.3f} um"
                              for n in one_x["virtual"]) + "\n")
    diagnosis = summary.get("diagnosis")
    if diagnosis and diagnosis.get("status") == "estimated":
        out.write(f"diagnosis ({diagnosis['method']}{', closed loop' if diagnosis['closed_loop'] else ''}, "
                  f"{len(diagnosis['operating_points'])} operating points against {diagnosis['reference']}): "
                  f"{'event' if diagnosis['detected'] else 'no deviation above threshold'}; "
                  f"location {diagnosis['location']} (margin {diagnosis['margin']:.2f}), "
                  f"{diagnosis['magnitude_gmm']:.2f} g mm at {diagnosis['phase_deg']:.2f} deg\n")
    elif diagnosis:
        out.write(f"diagnosis: {diagnosis['status']}; {len(diagnosis['operating_points_seen'])} operating points "
                  f"seen, {diagnosis['windows_dropped']} windows dropped\n")
    for fault in summary["faults"]:
        out.write(f"FAULT at tick {fault['tick']} ({fault['time_s']:.4f} s): {fault['reason']}\n")


def _close(setup):
    if setup is not None:
        setup.driver.close()


def main(argv=None):
    args = parser().parse_args(argv)
    setup = None
    try:
        config = configure(args)
        print("preparing the loop (numba compiles it on first use, cached afterwards) ...", file=sys.stderr, flush=True)
        setup = build(config)
        setup.kernel.compile(tuple(numba.typeof(a) for a in setup.kernel_args()))
        live = live_diagnosis(config, setup.ring, setup.rotor)
        recorder = None
        if args.record:
            recorder = Recorder(args.record, setup.ring, config, config.loop.rate_hz, loop_cpu=loop_cpu())
            setup.timing[loop.T_BACKPRESSURE] = 1
    except (ConfigError, ValueError) as error:  # DiagnosisInputError (a bad reference) is a ValueError
        print(f"rt-loop: {error}", file=sys.stderr)
        _close(setup)
        return 2
    except OSError as error:
        print(f"rt-loop: cannot record to {args.record}: {error}", file=sys.stderr)
        _close(setup)
        return 2
    if recorder is not None:
        recorder.start()
    # Nobody records a fast run: let the loop wait for the diagnosis thread rather than lap it.
    waits_for_diagnosis = recorder is None and config.loop.pace == "fast"
    if waits_for_diagnosis:
        setup.timing[loop.T_BACKPRESSURE] = 1
    worker = DiagnosisWorker(setup.ring, setup.layout.ring, loop_cpu(), period_s=config.diagnosis.period_s,
                             revolutions=config.diagnosis.revolutions, live=live,
                             tracks_consumption=waits_for_diagnosis).start()
    run = LoopRun(setup, realtime=config.loop.pace == "realtime", diagnosis=worker).start()
    interactive = sys.stderr.isatty() and not args.quiet
    period = 1.0 / config.loop.status_hz
    announced = False
    try:
        while run.running:
            time.sleep(period)
            if not announced and run.privileges and not args.quiet:
                print("real-time setup: " + ", ".join(f"{k} {v}" for k, v in run.privileges.items()), file=sys.stderr)
                announced = True
            if not args.quiet:
                line = status_line(run.status())
                print(("\r" + line) if interactive else line, end="" if interactive else "\n", file=sys.stderr,
                      flush=True)
    except KeyboardInterrupt:
        run.request_stop()  # ramps the stacks down at the slew limit
    run.wait()
    setup.driver.close()  # a link driver's I/O threads end here
    worker.stop()
    if interactive:
        print(file=sys.stderr)
    summary = run.summary()
    if recorder is not None:
        written, lost = recorder.stop(summary)
        summary["recording"] = {"file": args.record, "rows": written, "rows_lost": lost}
    print_summary(summary, sys.stdout)
    if recorder is not None:
        print(f"recorded {written} ticks to {args.record}" + (f", {lost} lost (see /gaps)" if lost else ""))
    if args.save_reference:
        document = live.reference_document()
        with open(args.save_reference, "w") as handle:
            json.dump(document, handle, indent=1)
        print(f"saved {len(document['points'])} operating points as a reference to {args.save_reference}")
    if args.summary_json:
        with open(args.summary_json, "w") as handle:
            json.dump(summary, handle, indent=2)
    return 1 if summary["faults"] else 0


if __name__ == "__main__":
    sys.exit(main())
