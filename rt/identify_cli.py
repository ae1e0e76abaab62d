"""``rt-identify``: identification steps on rt-loop recordings of excitation runs.

    rt-loop --driver sim --speed-rpm 0 --excite chirp --excite-actuators 2H --pace fast --record chirp_2H.h5
    rt-identify chirp chirp_2H.h5 --input voltage_2H_v --output true_2H_m --plot frf.png --out frf_2H.npz
    rt-identify antiresonance chirp_2H.h5 --actuator 2H --band 50:300 --out antiresonance_2H.json
    rt-identify noise quiet.h5 --out with_noise.toml

(2H: an actuator of the IMS preset; any actuator name of the recording's model spec.)

Every step reads recordings (and files earlier steps wrote) and writes a
file; see docs/identification.md. Exit status: 0 done, 1 done but flagged
(an FRF with too little coherence, a notch not pronounced enough to
decouple), 2 bad input (one line, nothing written).
"""

import argparse
import json
import sys
import tomllib

import numpy as np

from diag.ident.antiresonance import DEFAULT_MIN_DEPTH_DB, find_antiresonance, load_antiresonance, save_antiresonance
from hil.outputs import check_output_path, check_plot_output
from diag.ident.frf import ESTIMATORS, FrfInputError, coherent_fraction, estimate_frf, plot_frf
from diag.ident.gain import identify_gain, load_gain, save_gain
from diag.ident.noise import MIN_SAMPLES as NOISE_MIN_SAMPLES, sensor_noise, with_noise
from diag.ident.permittivity import identify_permittivity, load_permittivity, plot_loops, save_permittivity
from diag.ident.records import excited_records
from diag.ident.secondary_path import identify_secondary_path, load_secondary_path
from diag.ident.updating import PARAMETERS, measured_from_npz, plot_update, update_model
from diag.recording import DiagnosisInputError, excited_actuators, load_recording
from hil import layout
from hil.config import ConfigError, dump_config, dump_toml, parse_config
from hil.presets import resolve_spec
from hil.rig import controller_channels, model_rotor
from hil.spec import parse_spec, read_document, read_spec
from rt.identify_all import run_all
from dsp.pipes import quiet_on_closed_pipe

FLAG_FRACTION = 0.5  # an FRF coherent in less of its excited band than this is flagged


def _band(text):
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--band must be LO:HI in Hz, got {text!r}") from None
    if not 0 <= lo < hi:
        raise argparse.ArgumentTypeError(f"--band must have 0 <= LO < HI, got {text!r}")
    return lo, hi


class _Steps:
    """The subcommands, remembered by name (so a step's defaults can be read without parsing)."""

    def __init__(self, subparsers):
        self.subparsers = subparsers
        self.parsers = {}

    def add_parser(self, name, **options):
        options.setdefault("epilog", STEP_EXIT_STATUS)
        self.parsers[name] = self.subparsers.add_parser(name, **options)
        return self.parsers[name]


STEP_EXIT_STATUS = ("Exit status: 0 done, 1 done but flagged (the reason printed; the file written), 2 bad input "
                    "(one line, nothing written).")


STEP_PARSERS = {}  # step name -> its argparse parser, filled by parser()


def parser():
    p = argparse.ArgumentParser(prog="rt-identify", description="Identify the rig's parameters from excitation runs "
                                                                "recorded by rt-loop (docs/identification.md).",
                                epilog="Everything at once: rt-identify all --driver sim --out-dir identified, then "
                                       "rt-loop --config identified/identified.toml. Each step reads recordings and "
                                       "earlier results and writes a file; 'rt-identify STEP --help' for its options. "
                                       "Exit status: 0 done, 1 done but flagged (low coherence, a notch not "
                                       "pronounced, a run off the anti-resonance, a gain not linear), 2 bad input.")
    steps = _Steps(p.add_subparsers(dest="step", required=True))

    chirp = steps.add_parser("chirp", help="FRF (H1-H4) and coherence of any recorded input to any output")
    chirp.add_argument("recording", help="rt-loop recording of a run with --excite")
    chirp.add_argument("--input", required=True, help="input column, voltage_NAME_v or command_NAME_v (NAME: an "
                                                      "actuator)")
    chirp.add_argument("--output", required=True, help="output column, true_NAME_m or virtual_NAME_m")
    chirp.add_argument("--estimator", choices=ESTIMATORS, default="h1", help="the one plotted (default h1)")
    chirp.add_argument("--min-coherence", type=float, default=0.8,
                       help="bins below it are masked in the plot and flagged (default 0.8)")
    chirp.add_argument("--resolution-hz", type=float, default=1.0, help="frequency resolution (default 1 Hz)")
    chirp.add_argument("--plot", metavar="FRF.png", help="magnitude, phase and coherence")
    chirp.add_argument("--out", metavar="FRF.npz", help="frequencies, the four estimators and the coherence")

    anti = steps.add_parser("antiresonance", help="the anti-resonance of an actuator and how pronounced it is")
    anti.add_argument("recording", help="rt-loop recording of a run exciting that actuator alone")
    anti.add_argument("--actuator", required=True, metavar="NAME", help="an actuator of the recording's rig")
    anti.add_argument("--sensor", choices=("true", "virtual"), default="true",
                      help="true: the strain gauge (default); virtual: the self-sensed displacement")
    anti.add_argument("--band", type=_band, default=(50.0, 300.0), metavar="LO:HI", help="search band (default 50:300)")
    anti.add_argument("--min-depth-db", type=float, default=DEFAULT_MIN_DEPTH_DB,
                      help=f"a notch this deep is pronounced enough to decouple (default {DEFAULT_MIN_DEPTH_DB:g} dB)")
    anti.add_argument("--resolution-hz", type=float, default=0.5, help="frequency resolution (default 0.5 Hz)")
    anti.add_argument("--plot", metavar="FRF.png", help="the FRF around the notch")
    anti.add_argument("--out", metavar="ANTI.json", help="the result, for the permittivity step")
    perm = steps.add_parser("permittivity", help="ellipse table of charge against voltage at the anti-resonance")
    perm.add_argument("recording", help="rt-loop recording of a sine run at several amplitudes (--excite sine)")
    perm.add_argument("--actuator", required=True, metavar="NAME", help="an actuator of the recording's rig")
    perm.add_argument("--antiresonance", metavar="ANTI.json", help="the antiresonance step's result: warns when "
                                                                  "the run's frequency is off it")
    perm.add_argument("--no-reference", action="store_true",
                      help="do not remove the mechanical charge with the strain gauge (the thesis's method alone)")
    perm.add_argument("--plot", metavar="LOOPS.png", help="measured loops and fitted ellipses")
    perm.add_argument("--out", metavar="PERM.json", help="the table, for rt-identify config")
    gain = steps.add_parser("gain", help="the f1^-1 gain (m/C) from a run-up, against the strain gauge")
    gain.add_argument("recording", help="rt-loop recording of a run-up (e.g. --ramp-rpm 4000:8000:18)")
    gain.add_argument("--actuator", required=True, metavar="NAME", help="an actuator of the recording's rig")
    gain.add_argument("--permittivity", metavar="PERM.json", required=True, help="the permittivity step's table")
    gain.add_argument("--out", metavar="GAIN.json", help="the gain, for rt-identify config")

    path = steps.add_parser("secondary-path", help="the FxLMS secondary-path table from stepped-sine runs")
    path.add_argument("recordings", nargs="+", help="one stepped-sine run per actuator, at the operating speed")
    path.add_argument("--sensors", default="", metavar="NAME,NAME",
                      help="the FxLMS error sensors by actuator name (virtual displacements; default: the first "
                           "recording's [controller].fxlms_sensors, whose default is the actuators at the first plane "
                           "of the first active bearing)")
    path.add_argument("--min-coherence", type=float, default=0.8,
                      help="actuator-to-own-sensor entries below it are flagged (default 0.8)")
    path.add_argument("--out", metavar="PATH.npz", required=True, help="the table [controller].secondary_path reads")

    config = steps.add_parser("config", help="a rig config for rt-loop --config with the identified parameters")
    config.add_argument("--permittivity", metavar="PERM.json", required=True)
    config.add_argument("--gain", metavar="GAIN.json", required=True)
    config.add_argument("--secondary-path", metavar="PATH.npz", help="the secondary-path step's table")
    config.add_argument("--base", metavar="RIG.toml", help="the rig config to start from (default: the defaults)")
    config.add_argument("--out", metavar="IDENTIFIED.toml", required=True)
    update = steps.add_parser("update", help="model updating: tune rotor-spec parameters to measured FRFs")
    update.add_argument("--spec", required=True, help="the rotor spec to start from (TOML path or preset name)")
    update.add_argument("--frf", action="append", required=True, metavar="FRF.npz",
                        help="an rt-identify chirp result voltage_XX_v -> true_YY_m (repeat for several)")
    update.add_argument("--param", action="append", required=True, metavar="NAME=LO:HI",
                        help=f"a parameter and its absolute bounds (repeat); names: {', '.join(PARAMETERS)}")
    update.add_argument("--band", type=_band, default=(20.0, 300.0), metavar="LO:HI")
    update.add_argument("--step-hz", type=float, default=5.0, help="compare every this many Hz (default 5)")
    update.add_argument("--min-coherence", type=float, default=0.8)
    update.add_argument("--weight-frf", type=float, default=0.5, help="a of eq. 3.19 (default 0.5)")
    update.add_argument("--popsize", type=int, default=8)
    update.add_argument("--maxiter", type=int, default=20)
    update.add_argument("--seed", type=int, default=0)
    update.add_argument("--out", required=True, metavar="UPDATED.toml", help="the updated spec")
    update.add_argument("--report", metavar="UPDATE.json", help="start and updated values, objective before/after")
    update.add_argument("--plot", metavar="FRF.png", help="measured FRFs and the model before and after")

    noise = steps.add_parser(
        "noise", help="each spec sensor's white noise from a recording (what [[sensors]] noise_m / noise_n state)",
        description="Each [[sensors]] item's white-noise standard deviation from an rt-loop recording (a quiet one: "
                    "at standstill or a steady speed, no excitation), from the spread of its fourth differences, which "
                    "a signal slow against the sample rate hardly reaches. With --out, the model "
                    "spec the recording kept, each sensor's noise_m (noise_n for force) set to its estimate: the "
                    "weights a diagnosis mixing sensors uses (rt-diag --sensors). Flagged: a sensor with fewer than "
                    f"{NOISE_MIN_SAMPLES} usable samples.")
    noise.add_argument("recording")
    noise.add_argument("--sensors", default="", metavar="NAMES|KINDS",
                       help="the spec sensors, comma-separated names or kinds (default every [[sensors]] item)")
    noise.add_argument("--out", metavar="SPEC.toml", help="write the model spec with the estimated noise stated")

    every = steps.add_parser("all", help="run every excitation and every step, write the rig config",
                             epilog="Exit status: 0 every step done, 1 a step flagged its result (listed at the "
                                    "end), 2 a step failed or the input was bad (the reason in one line; the "
                                    "steps before it keep their files).")
    every.add_argument("--driver", default="sim", choices=("sim", "can", "serial"),
                       help="what the runs go through (default sim; can/serial need the DAQ and [driver] in --config)")
    every.add_argument("--config", help="the rig config to start from (also the config the result is based on)")
    every.add_argument("--out-dir", default="identified", help="where every recording and result goes "
                                                               "(default ./identified)")
    every.add_argument("--actuator", metavar="NAME",
                       help="the actuator with the strain gauge, for permittivity and gain (default: the model spec's "
                            "first)")
    every.add_argument("--speed-rpm", type=float, help="operating speed of the secondary path (default the config's)")
    every.add_argument("--chirp-f0-hz", type=float, default=20.0)
    every.add_argument("--chirp-f1-hz", type=float, default=300.0)
    every.add_argument("--chirp-s", type=float, default=12.0, help="chirp length (default 12 s)")
    every.add_argument("--amplitude-v", type=float, default=50.0, help="chirp amplitude (default 50 V)")
    every.add_argument("--run-up-rpm", type=_band, default=(4000.0, 8000.0), metavar="FROM:TO")
    every.add_argument("--run-up-s", type=float, default=8.0)
    every.add_argument("--path-step-hz", type=float, default=10.0,
                       help="secondary-path grid step over [controller].fxlms_grid_hz (default 10 Hz)")
    every.add_argument("--path-amplitude-v", type=float, default=20.0)
    STEP_PARSERS.update(steps.parsers)
    return p


def run_gain(args, out):
    table, _ = load_permittivity(args.permittivity)
    fit = identify_gain(args.recording, args.actuator, table)
    if args.out:
        save_gain(fit, args.permittivity, args.recording, args.out)
    out.write(fit.describe() + "\n")
    return 0 if fit.linear else 1


def run_secondary_path(args, out):
    sensors = tuple(x.strip() for x in args.sensors.split(",") if x.strip())
    if not sensors:  # the recorded runs' own [controller].fxlms_sensors, defaults filled in from their model
        config = load_recording(args.recordings[0])[2]
        sensors = controller_channels(config, model_rotor(config))[2]
    identified = identify_secondary_path(args.recordings, sensors)
    identified.save(args.out)
    out.write(f"secondary path at {identified.speed_rpm:.0f} rpm, {identified.table.freq_hz.size} frequencies "
              f"{identified.table.freq_hz[0]:g}-{identified.table.freq_hz[-1]:g} Hz, actuators "
              f"{', '.join(identified.actuators)} -> virtual {', '.join(identified.sensors)}; wrote {args.out}\n")
    status = 0
    for m, actuator in enumerate(identified.actuators):
        for n, sensor in enumerate(identified.sensors):
            low = identified.table.freq_hz[identified.coherence[:, m, n] < args.min_coherence]
            line = (f"  {actuator} -> {sensor}: |S| {np.abs(identified.table.response[:, m, n]).min():.3g} to "
                    f"{np.abs(identified.table.response[:, m, n]).max():.3g} m/V, fit coherence min "
                    f"{identified.coherence[:, m, n].min():.3f}")
            if low.size and actuator == sensor:
                line += f"; FLAGGED below {args.min_coherence:g} at {', '.join(f'{f:g}' for f in low)} Hz"
                status = 1
            elif low.size:
                line += " (a cross path: small, its low coherence is expected)"
            out.write(line + "\n")
    return status


def run_config(args, out):
    _, permittivity = load_permittivity(args.permittivity)
    gain = load_gain(args.gain)
    data = {}
    if args.base:
        try:
            with open(args.base, "rb") as handle:
                data = tomllib.load(handle)
        except (OSError, tomllib.TOMLDecodeError) as error:
            raise DiagnosisInputError(f"{args.base}: cannot read: {error}") from None
    selfsense = dict(data.get("selfsense", {}))
    selfsense.update(amplitude_v=permittivity["amplitude_v"], capacitance_f=permittivity["capacitance_f"],
                     loss_angle_rad=permittivity["loss_angle_rad"], gain_m_per_c=gain["gain_m_per_c"])
    data["selfsense"] = selfsense
    if args.secondary_path:
        from pathlib import Path

        identified = load_secondary_path(args.secondary_path)
        controller = dict(data.get("controller", {}))
        controller.update(secondary_path=str(Path(args.secondary_path).resolve()),
                          fxlms_actuators=list(identified.actuators), fxlms_sensors=list(identified.sensors))
        data["controller"] = controller
    try:
        parse_config(data)  # the file rt-loop will read must be valid
    except ConfigError as error:
        raise DiagnosisInputError(f"the identified config would be invalid: {error}") from None
    header = (f"Identified by rt-identify: permittivity of {permittivity['actuator']} from "
              f"{permittivity['recording']}, f1^-1 gain of {gain['actuator']} from {gain['recording']}.\n"
              "Used for every actuator's self-sensing; rt-loop --config this file.")
    with open(args.out, "w") as handle:
        handle.write(dump_config(data, header))
    out.write(f"wrote {args.out}: [selfsense] with {len(permittivity['amplitude_v'])} table rows and gain "
              f"{gain['gain_m_per_c']:.6g} m/C\n")
    return 0


def run_noise(args, out):
    estimates, config = sensor_noise(args.recording, args.sensors)
    status = 0
    out.write(f"white noise of {len(estimates)} sensor{'s' if len(estimates) != 1 else ''} in {args.recording}:\n")
    for e in estimates:
        stated = "not stated" if e.stated is None else f"stated {e.stated:.4g} {e.unit}"
        line = f"  {e.name} ({e.kind}): {e.noise_rms:.4g} {e.unit} rms from {e.samples} samples ({stated})"
        if e.samples < NOISE_MIN_SAMPLES:
            line += f"; FLAGGED: fewer than {NOISE_MIN_SAMPLES} usable samples"
            status = 1
        out.write(line + "\n")
    if args.out:
        kept = config.kept_spec(config.model_spec)
        document = json.loads(kept.document) if kept is not None else read_document(resolve_spec(config.model_spec))
        header = (f"{config.model_spec} with each sensor's noise estimated by rt-identify noise from "
                  f"{args.recording}.")
        text = dump_toml(with_noise(document, estimates), header)
        parse_spec(tomllib.loads(text))  # what is written must be a valid spec: checked before the file is opened
        with open(args.out, "w") as handle:
            handle.write(text)
        out.write(f"wrote {args.out}\n")
    return status


OFF_ANTIRESONANCE = 0.02  # a sine further than this (relative) from the anti-resonance is warned about


def run_permittivity(args, out):
    found = identify_permittivity(args.recording, args.actuator, reference=not args.no_reference)
    status = 0
    freq = found.fits[0].freq_hz
    if args.antiresonance:
        anti = load_antiresonance(args.antiresonance)
        off = abs(freq - anti["freq_hz"]) / anti["freq_hz"]
        if off > OFF_ANTIRESONANCE:
            out.write(f"WARNING: the run's {freq:.2f} Hz is {100 * off:.1f} % off the anti-resonance of "
                      f"{anti['actuator']} at {anti['freq_hz']:.2f} Hz: the mechanical charge is not decoupled there\n")
            status = 1
    if args.out:
        save_permittivity(found, args.actuator, args.recording, args.out)
    if args.plot:
        plot_loops(found, args.plot)
    out.write(found.describe() + "\n")
    return status


def _frf(records, resolution_hz):
    if not resolution_hz > 0:
        raise FrfInputError(f"--resolution-hz must be > 0, got {resolution_hz!r}")
    return estimate_frf(records.inputs, records.outputs, records.rate_hz, nperseg=int(round(records.rate_hz / resolution_hz)),
                        input_name=records.input_name, output_name=records.output_name)


def run_chirp(args, out):
    records = excited_records(args.recording, args.input, args.output)
    frf = _frf(records, args.resolution_hz)
    exc = records.config.excitation
    lo, hi = (exc.f0_hz, exc.f1_hz) if exc.kind == "chirp" else (min(exc.freqs_hz), max(exc.freqs_hz))
    fraction = coherent_fraction(frf, max(lo, frf.freq_hz[1]), hi, args.min_coherence)
    if args.out:
        np.savez(args.out, freq_hz=frf.freq_hz, h1=frf.h1, h2=frf.h2, h3=frf.h3, h4=frf.h4, coherence=frf.coherence,
                 input=args.input, output=args.output, min_coherence=args.min_coherence)
    if args.plot:
        plot_frf(frf, args.plot, args.estimator, args.min_coherence, title=f"{args.recording}",
                 freq_range=(0.0, 1.2 * hi))
    out.write(f"FRF {args.input} -> {args.output}: {frf.freq_hz.size} bins of {frf.freq_hz[1]:.3g} Hz, "
              f"{frf.segments} segments; coherence >= {args.min_coherence:g} in {100 * fraction:.0f} % of the "
              f"excited {lo:g}-{hi:g} Hz\n")
    if fraction < FLAG_FRACTION:
        out.write(f"FLAGGED: {args.output} hardly follows {args.input} (coherence >= {args.min_coherence:g} in "
                  f"{100 * fraction:.0f} % of the band): was this actuator excited? Masked bins are NaN in the "
                  "plot; do not use this FRF\n")
        return 1
    return 0


def run_antiresonance(args, out):
    records = excited_records(args.recording, layout.voltage(args.actuator),
                              layout.displacement(args.sensor, args.actuator))
    excited = excited_actuators(records.config)
    if excited != (args.actuator,):
        raise DiagnosisInputError(f"{args.recording}: the run excited {', '.join(excited)}; the anti-resonance of "
                                  f"{args.actuator} needs a run exciting it alone (--excite-actuators {args.actuator})")
    frf = _frf(records, args.resolution_hz)
    found = find_antiresonance(frf.freq_hz, frf.h1, *args.band, coherence=frf.coherence,
                               min_depth_db=args.min_depth_db)
    if args.out:
        save_antiresonance(found, args.actuator, args.sensor, args.recording, args.out)
    if args.plot:
        plot_frf(frf, args.plot, "h1", 0.0, title=f"{args.actuator}: anti-resonance {found.freq_hz:.2f} Hz, "
                 f"{found.depth_db:.1f} dB", freq_range=args.band, marks_hz=(found.freq_hz,))
    out.write(f"{args.actuator}: {found.describe()}\n")
    return 0 if found.pronounced else 1


def _param(text):
    name, _, bounds = text.partition("=")
    try:
        lo, hi = (float(v) for v in bounds.split(":"))
    except ValueError:
        raise DiagnosisInputError(f"--param must be NAME=LO:HI, got {text!r}") from None
    return name.strip(), (lo, hi)


def run_update(args, out):
    try:
        spec_path = resolve_spec(args.spec)
        spec = read_spec(spec_path)  # validates the file, names it on error
        document = read_document(spec_path)
    except (FileNotFoundError, ValueError) as error:
        raise DiagnosisInputError(f"--spec {args.spec}: {error}") from None
    bounds = dict(_param(p) for p in args.param)
    frfs = [measured_from_npz(path, args.band, args.step_hz, args.min_coherence) for path in args.frf]

    def progress(generation, total, value):
        out.write(f"  generation {generation}/{total}: V = {value:.4g}\n")
        out.flush()

    out.write(f"updating {', '.join(bounds)} against {len(frfs)} FRFs ({sum(f.freq_hz.size for f in frfs)} points) "
              f"and the measured resonances ...\n")
    result = update_model(document, frfs, bounds, args.weight_frf, args.seed, args.popsize, args.maxiter, progress)
    header = (f"{args.spec} updated by rt-identify update against {', '.join(args.frf)}: "
              + ", ".join(f"{n} x{k:.4f}" for n, k in zip(result.names, result.factors)))
    with open(args.out, "w") as handle:
        handle.write(dump_toml(result.document, header))
    if args.report:
        with open(args.report, "w") as handle:
            json.dump({"format": "rotorsense-update-1", "parameters": list(result.names),
                       "start": list(result.start_values), "updated": list(result.values),
                       "factors": list(result.factors), "objective_before": list(result.before),
                       "objective_after": list(result.after), "evaluations": result.evaluations}, handle, indent=1)
    if args.plot:
        plot_update(spec, result.spec, frfs, args.plot)
    for name, start, value in zip(result.names, result.start_values, result.values):
        out.write(f"  {name}: {start:.6g} -> {value:.6g} ({100 * (value / start - 1):+.1f} %)\n")
    out.write(f"objective V {result.before[0]:.4g} -> {result.after[0]:.4g}, FRF deviation V_H {result.before[1]:.4g} "
              f"-> {result.after[1]:.4g} ({result.before[1] / max(result.after[1], 1e-300):.0f}x less), "
              f"resonances V_f {result.before[2]:.3g} -> {result.after[2]:.3g}; wrote {args.out}\n")
    # apart: the count follows the last bits of the FRFs (another CPU, another count), the objective does not
    out.write(f"{result.evaluations} model evaluations\n")
    return 0


def step_arguments(step, **values):
    """The arguments rt-identify STEP takes, as a namespace: the step's defaults with ``values`` on them
    (option names with underscores). TypeError names a required one that is missing."""
    if not STEP_PARSERS:
        parser()
    actions = [a for a in STEP_PARSERS[step]._actions if a.dest != "help"]
    unknown = sorted(set(values) - {a.dest for a in actions})
    if unknown:
        raise TypeError(f"rt-identify {step} has no argument {unknown[0]!r}")
    missing = [a.dest for a in actions if a.required and a.dest not in values]
    if missing:
        raise TypeError(f"rt-identify {step} needs {', '.join(missing)}")
    return argparse.Namespace(**{**{a.dest: a.default for a in actions}, **values})


def run_step(step, report, **values):
    """Run one identification step as a function (the workflow's way): its exit status (0, 1 flagged)."""
    return STEPS[step](step_arguments(step, **values), report)


def _run_all(args, out):
    try:
        return run_all(args, out, run_step)
    except RuntimeError as error:
        raise DiagnosisInputError(str(error)) from None


STEPS = {"chirp": run_chirp, "antiresonance": run_antiresonance, "permittivity": run_permittivity, "gain": run_gain,
         "secondary-path": run_secondary_path, "config": run_config, "update": run_update, "noise": run_noise,
         "all": _run_all}


def check_outputs(args):
    """The step's --out and --plot, checked before it works (OutputError naming the flag)."""
    if getattr(args, "out", None):
        check_output_path(args.out, "--out")
    if getattr(args, "plot", None):
        check_plot_output(args.plot)


@quiet_on_closed_pipe
def main(argv=None):
    args = parser().parse_args(argv)
    try:
        check_outputs(args)
        return STEPS[args.step](args, sys.stdout)
    except (DiagnosisInputError, FrfInputError, ValueError) as error:
        print(f"rt-identify: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"rt-identify: cannot write: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
