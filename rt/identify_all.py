"""``rt-identify all``: every excitation run and every step, from nothing to a rig config rt-loop reads.

The runs go through the session API (:mod:`rt.session`, any driver: the sim
by default), each from a config file written into the output folder, and
are recorded there; the steps are called as functions, read the recordings
and write their files there too, so a later step, or a person, can redo any
one of them by hand with the commands of docs/identification.md:

1. chirp on the permittivity actuator at standstill -> FRF, anti-resonance
2. sine at that anti-resonance at several amplitudes -> permittivity table
3. run-up -> f1^-1 gain
4. stepped sine at the operating speed, one run per FxLMS actuator -> secondary path
5. the config: the base config with the identified [selfsense] and [controller].secondary_path

Each line of progress names the step and how long it took.
"""

import contextlib
import io
import time
import tomllib
from pathlib import Path

import numpy as np

from diag.ident.antiresonance import load_antiresonance
from hil import layout
from hil.config import RigConfig, dump_config, load_config, overlay
from hil.rig import controller_channels, model_rotor
from rt.cli import print_summary
from rt.session import Session

AMPLITUDES_V = (10.0, 30.0, 60.0, 120.0, 200.0)


class Progress:
    """One line per step: '[k/n] what ... 3.2 s', and the times for the summary."""

    def __init__(self, total, out):
        self.total, self.out, self.done, self.times = total, out, 0, []

    @contextlib.contextmanager
    def step(self, what):
        self.done += 1
        self.out.write(f"[{self.done}/{self.total}] {what} ... ")
        self.out.flush()
        began = time.perf_counter()
        yield
        elapsed = time.perf_counter() - began
        self.times.append((what, elapsed))
        self.out.write(f"{elapsed:.1f} s\n")
        self.out.flush()


def _run(config, record, log):
    """One excitation run (a :class:`rt.session.Session`), recorded to ``record``, its summary into ``log``;
    RuntimeError naming the run when it ends with a fault."""
    result = Session(config, record=record, overwrite=True).run()  # the folder is this workflow's own output
    buffer = io.StringIO()
    print_summary(result.summary, buffer)
    Path(log).write_text(buffer.getvalue())
    recording_error = (result.summary.get("recording") or {}).get("error")
    if recording_error:
        raise RuntimeError(f"the run recorded to {record} could not be recorded whole: {recording_error}")
    if result.exit_status != 0:
        raise RuntimeError(f"the run recorded to {record} ended with a fault: "
                           + " | ".join(buffer.getvalue().strip().splitlines()[-2:]))


def _identify(run_step, step, log, **values):
    """One identification step, called as a function (``run_step(step, report, **values)``), its report into
    ``log``; (exit status 0 or 1, the report). RuntimeError naming the step when its input is bad."""
    buffer = io.StringIO()
    try:
        status = run_step(step, buffer, **values)
    except (ValueError, OSError) as error:  # DiagnosisInputError, FrfInputError and the like
        Path(log).write_text(buffer.getvalue() + f"{error}\n")
        raise RuntimeError(f"rt-identify {step}: {error}") from None
    Path(log).write_text(buffer.getvalue())
    return status, buffer.getvalue()


def run_all(args, out, run_step):
    """Run everything into ``args.out_dir``; returns 0, or 1 when a step flagged its result.

    ``run_step(step, report, **values)``: runs one rt-identify step as a function (passed in by the CLI,
    which runs this workflow)."""
    folder = Path(args.out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    base = load_config(args.config) if args.config else RigConfig()
    model = model_rotor(base)
    actuator = args.actuator or model.actuator_names[0]
    if actuator not in model.actuator_names:
        raise RuntimeError(f"--actuator {actuator!r} is not an actuator of {base.model_spec!r} "
                           f"({', '.join(model.actuator_names)})")
    ctl = base.controller
    _, fx_actuators, fx_sensors = controller_channels(base, model)
    speed = args.speed_rpm or base.sim.speed_rpm
    start, stop, _ = ctl.fxlms_grid_hz
    grid = np.arange(start, stop + args.path_step_hz / 2, args.path_step_hz)

    def run_config(path=None, **options):
        """The config of one run: its excitation file (or the base config), fast, through the chosen driver."""
        return overlay(load_config(path) if path else base, driver=args.driver, pace="fast", **options)
    flagged = []
    progress = Progress(5 + len(fx_actuators), out)

    def excitation_file(name, **fields):
        data = {"excitation": fields}
        path = folder / f"{name}.toml"
        if args.config:
            with open(args.config, "rb") as handle:
                data = {**tomllib.load(handle), **data}
        path.write_text(dump_config(data, f"rt-identify all: the {name} run"))
        return path

    def step_file(name):
        return str(folder / name)

    with progress.step(f"chirp {args.chirp_f0_hz:g}-{args.chirp_f1_hz:g} Hz on {actuator} at standstill"):
        cfg = excitation_file("chirp", kind="chirp", actuators=[actuator], f0_hz=args.chirp_f0_hz,
                              f1_hz=args.chirp_f1_hz, duration_s=args.chirp_s, amplitude_v=args.amplitude_v)
        _run(run_config(cfg, speed_rpm=0.0), step_file("chirp.h5"), step_file("chirp.log"))
    with progress.step(f"FRF and anti-resonance of {actuator}"):
        _identify(run_step, "chirp", step_file("frf.log"), recording=step_file("chirp.h5"),
                  input=layout.voltage(actuator), output=layout.displacement("true", actuator),
                  out=step_file("frf.npz"), plot=step_file("frf.png"))
        status, text = _identify(run_step, "antiresonance", step_file("antiresonance.log"),
                                 recording=step_file("chirp.h5"), actuator=actuator,
                                 out=step_file("antiresonance.json"), plot=step_file("antiresonance.png"))
        if status:
            flagged.append(text.strip())
    anti_hz = load_antiresonance(step_file("antiresonance.json"))["freq_hz"]
    with progress.step(f"sine at {anti_hz:.2f} Hz on {actuator}, {len(AMPLITUDES_V)} amplitudes, permittivity"):
        cfg = excitation_file("sine", kind="sine", actuators=[actuator], freqs_hz=[round(anti_hz, 3)],
                              amplitudes_v=list(AMPLITUDES_V), dwell_s=0.6)
        _run(run_config(cfg, speed_rpm=0.0), step_file("sine.h5"), step_file("sine.log"))
        status, text = _identify(run_step, "permittivity", step_file("permittivity.log"),
                                 recording=step_file("sine.h5"), actuator=actuator,
                                 antiresonance=step_file("antiresonance.json"), out=step_file("permittivity.json"),
                                 plot=step_file("permittivity.png"))
        if status:
            flagged.append(text.strip())
    with progress.step(f"run-up {args.run_up_rpm[0]:g}-{args.run_up_rpm[1]:g} rpm, f1 gain of {actuator}"):
        lo, hi = args.run_up_rpm
        _run(run_config(ramp_rpm=(float(lo), float(hi), float(args.run_up_s)), duration_s=float(args.run_up_s)),
             step_file("runup.h5"), step_file("runup.log"))
        status, text = _identify(run_step, "gain", step_file("gain.log"), recording=step_file("runup.h5"),
                                 actuator=actuator, permittivity=step_file("permittivity.json"),
                                 out=step_file("gain.json"))
        if status:
            flagged.append(text.strip())
    runs = []
    for fx_actuator in fx_actuators:
        with progress.step(f"stepped sine {grid[0]:g}-{grid[-1]:g} Hz ({grid.size} steps) on {fx_actuator} at "
                           f"{speed:g} rpm"):
            cfg = excitation_file(f"stepped_{fx_actuator}", kind="stepped_sine", actuators=[fx_actuator],
                                  freqs_hz=[float(f) for f in grid], amplitude_v=args.path_amplitude_v, dwell_s=0.5,
                                  start_s=1.0)
            runs.append(step_file(f"stepped_{fx_actuator}.h5"))
            _run(run_config(cfg, speed_rpm=float(speed)), runs[-1], step_file(f"stepped_{fx_actuator}.log"))
    with progress.step("secondary path and the config"):
        status, text = _identify(run_step, "secondary-path", step_file("secondary_path.log"), recordings=runs,
                                 sensors=",".join(fx_sensors), out=step_file("secondary_path.npz"))
        if status:
            flagged.append(text.strip())
        _identify(run_step, "config", step_file("config.log"), permittivity=step_file("permittivity.json"),
                  gain=step_file("gain.json"), secondary_path=step_file("secondary_path.npz"),
                  out=step_file("identified.toml"), base=args.config)
    total = sum(t for _, t in progress.times)
    out.write(f"identified in {total:.1f} s; wrote {folder / 'identified.toml'}: rt-loop --config "
              f"{folder / 'identified.toml'}\n")
    for what, seconds in progress.times:
        out.write(f"  {seconds:6.1f} s ({100 * seconds / total:4.1f} %)  {what}\n")
    for text in flagged:
        out.write(f"FLAGGED: {text}\n")
    return 1 if flagged else 0
