"""Operating points from an rt-loop recording (HDF5) or from ring rows: channels, filter compensation, windows.

Both the off-line ``rt-diag`` and the loop's diagnosis thread take phasors
the same way: the measured channels of a sensor selection (diag.sensor_set:
the self-sensed virtual displacement, compensated for the self-sensing
filter's response, the true stack elongation, any spec sensor), then one
voltage per actuator: the stack voltage the driver measured (the default),
or the command turned into the voltage the stack got through the command
path (hil.rig.command_path: the zero-order hold and the run's command
delay, and that actuator's amplifier lag, its nominal bandwidth in the
model spec), so that all share the encoder's time reference. The
actuators are those of the model spec (``config.model_spec``), in its
order.
"""

import dataclasses
import json
import math
import sys
import tomllib

import numpy as np

from diag import sensor_set
from diag.phasors import OperatingPoint, operating_points, windows
from hil import layout, spec_document
from dsp import excitation as excitation_signals
from hil.rig import chain_taps, command_delay_ticks, command_path, measured_voltage_path, model_layout, model_rotor
from hil.config import DAQ_SAMPLINGS, ConfigError, parse_config
from hil.presets import resolve_spec
from hil.recording_file import RecordingError, open_recording
from hil.spec import SpecError
from hil.stack_stroke import STACK_FORCES
from dsp.safety import MODE_RUN

SENSOR_KINDS = sensor_set.STACK_KINDS  # the stacks' own channels; any spec sensor too (diag.sensor_set)


class DiagnosisInputError(ValueError):
    """Data that cannot be diagnosed; the message says what is missing."""


def diagnosis_channels(sensors, actuators, spec_sensors=()):
    """The measured channels (diag.sensor_set.Channel) of selection ``sensors`` on a rig of ``actuators`` and
    ``spec_sensors`` (hil.spec.Sensor items); DiagnosisInputError naming the rule otherwise."""
    try:
        return sensor_set.select(sensors, actuators, spec_sensors)
    except sensor_set.SensorSelectionError as error:
        raise DiagnosisInputError(str(error)) from None


VOLTAGE_SOURCES = ("command", "measured")


def voltage_column(source, actuator):
    """The column an actuator's voltage phasor is taken from: its command (``command``: what the loop sent,
    through the modelled command path) or the stack voltage the driver measured (``measured``: sampled with
    the displacements, through the DAQ's sampling of it: :func:`compensation`)."""
    if source not in VOLTAGE_SOURCES:
        raise DiagnosisInputError(f"voltages must be one of {', '.join(VOLTAGE_SOURCES)}, got {source!r}")
    return layout.command(actuator) if source == "command" else layout.voltage(actuator)


def channel_names(sensors, actuators, spec_sensors=(), voltages="measured"):
    """The channels a phasor point holds: the measured channels of selection ``sensors`` (diag.sensor_set: m,
    or N for force sensors), then a voltage (V) per actuator, from ``voltages`` (:func:`voltage_column`)."""
    return ([c.column for c in diagnosis_channels(sensors, actuators, spec_sensors)]
            + [voltage_column(voltages, a) for a in actuators])


def compensation(config, sensors, rotor, taps=None, voltages="measured"):
    """Callable freq_hz -> complex (channels,): the response each channel of :func:`channel_names` was seen
    through, to divide out: the self-sensing filter for a virtual displacement, nothing (1) for another
    measured channel, for a measured voltage the DAQ's sampling of it (``[driver] sampling`` of the run:
    "held" hil.rig.measured_voltage_path, "ideal" 1), and for a command the inverse of the command
    path P (hil.rig.command_path, with the command delay the run stated: hil.rig.command_delay_ticks), so that
    either phasor becomes the voltage P c that drove the stack. ``taps``: the
    self-sensing filter (hil.rig.chain_taps of ``config``; None: designed here)."""
    rate = config.loop.rate_hz
    amplifiers_hz = np.array([a.electrics.amplifier_bandwidth_hz for a in rotor.spec.actuators])
    delay_ticks = command_delay_ticks(config)
    held = config.driver.sampling == "held"
    filtered = np.array([c.filtered for c in diagnosis_channels(sensors, rotor.actuator_names, rotor.spec.sensors)])
    if filtered.any() and taps is None:
        taps = chain_taps(config)  # designed once, not per window
    delays = np.arange(0 if taps is None else taps.size)

    def response(freq_hz):
        # the taps' DTFT at one frequency, sum_n h[n] exp(-j 2 pi f n / fs): what hil.rig.chain_response
        # gives (scipy's freqz, 50x slower per call; tests/diag/test_recording.py compares the two)
        displacement = taps @ np.exp(-2j * np.pi * freq_hz / rate * delays) if filtered.any() else 1.0
        if voltages == "measured":
            path = (measured_voltage_path(freq_hz, rate, amplifiers_hz) if held
                    else np.ones(amplifiers_hz.size, dtype=complex))
        else:  # the stack's voltage is the command through the path, V = P c: the command is V seen through 1 / P
            transport, lag = command_path(freq_hz, rate, delay_ticks, amplifiers_hz)
            path = 1.0 / (transport * lag)
        return np.concatenate([np.where(filtered, displacement, 1.0 + 0j), path])

    return response


def excited_actuators(config):
    """The actuators a recorded run's [excitation] drove, by name (empty section: the model's first)."""
    return excitation_signals.excited_actuators(config.excitation, model_layout(config))


def require_actuator(columns, actuator, path):
    """DiagnosisInputError unless a recording's ``columns`` hold ``actuator`` (its voltage column)."""
    if layout.voltage(actuator) not in columns:
        present = [found[1] for found in map(layout.actuator_column, columns) if found and found[0] == "voltage"]
        raise DiagnosisInputError(f"{path}: no actuator {actuator!r} in this recording (actuators: "
                                  f"{', '.join(present) or 'none'})")


def load_recording(path, columns=None):
    """(ticks (n, columns), column names, RigConfig) of an rt-loop recording (hil.recording_file reads it).

    ``columns``: None (every column), or a callable RigConfig -> the column names to read (only those
    are decompressed; a name the recording lacks raises DiagnosisInputError)."""
    return _read_recording(path, columns)[:3]


def recorded_config(recording, out=None):
    """The RigConfig a recording (hil.recording_file.Recording) was made with, keeping the specs it was made on
    by value: those the recording kept (its ``rig_description``), bound to the config's model and plant spec
    by role, so a spec file edited or removed since changes nothing. A recording made before specs were kept
    by value holds each file's text only: that text is read where it includes no other file; otherwise the
    file is read as it is now, with one ``note:`` line (to ``out``, default stderr)."""
    config = parse_config(recording.config)
    kept = recording.rig_description or {}
    documents = kept.get("specs")
    roles = (("model", config.model_spec, "model_spec"), ("plant", config.plant_spec, "plant_spec"))
    try:
        if documents is not None:
            if not isinstance(documents, dict) or "model" not in documents:
                raise SpecError("rig_description.specs holds no model spec")
            return config.with_specs([dataclasses.replace(
                spec_document.from_dict(documents[role], f"rig_description.specs.{role}"), name=name)
                for role, name, _ in roles if role in documents])
        texts = [(name, kept.get(key)) for _, name, key in roles if kept.get(key) is not None]
        if texts and all("include" not in tomllib.loads(text) for _, text in texts):
            return config.with_specs([spec_document.from_text(name, text, f"{name} (as recorded)")
                                      for name, text in texts])
    except (SpecError, tomllib.TOMLDecodeError) as error:
        raise DiagnosisInputError(f"{recording.path}: the specs it kept are unreadable: {error}") from None
    note_spec_read_from_file(recording, config, out)
    return config


def note_spec_read_from_file(recording, config, out=None):
    """One ``note:`` line: this recording kept no complete copy of its model spec (none at all, or the text of a
    file whose includes it did not keep), so the diagnosis reads the spec files as they are now."""
    kept = (recording.rig_description or {}).get("model_spec")
    try:
        now = resolve_spec(config.model_spec).read_text()
    except OSError:
        now = None
    if kept is None:
        state = "kept no copy of it"
    elif now is None:
        state = "kept its text, and the file is not found"
    elif now != kept:
        state = "kept its text only, and the file has changed since"
    else:
        state = "kept its text only, not the files it includes, which may have changed since"
    print(f"note: {recording.path}: the model spec {config.model_spec!r}: this recording, made before specs were "
          f"kept by value, {state}: the diagnosis reads the files as they are now", file=sys.stderr if out is None else out)


def _read_recording(path, columns, order="C"):
    """:func:`load_recording`'s result and the hil.recording_file.Recording; ``order``: the ticks' layout
    (hil.recording_file.Recording.ticks)."""
    try:
        recording = open_recording(path)
        recording.require_rows()
        if recording.config is None:
            raise RecordingError(f"{path}: not an rt-loop recording (no stored config)")
        config = recorded_config(recording)
        names = recording.columns if columns is None else list(columns(config))
        missing = [name for name in names if name not in recording.columns]
        if missing:
            if any(missing[0] == s.name for s in model_layout(config).sensors):
                raise DiagnosisInputError(f"{path}: the recording has no column {missing[0]!r}: recorded before the "
                                          "ring carried the spec sensors, it holds the stacks' channels only "
                                          "(virtual_*, true_*)")
            raise DiagnosisInputError(f"{path}: the recording has no column {missing[0]!r}: recorded on another "
                                      f"rig than the model {config.model_spec!r}?")
        ticks = recording.ticks(None if columns is None else names, order=order)
        recording.note_if_cut_short()
    except RecordingError as error:
        raise DiagnosisInputError(str(error)) from None
    except ConfigError as error:
        raise DiagnosisInputError(f"{path}: its stored config is invalid: {error}") from None
    return ticks, list(names), config, recording


def phasor_windows(ticks, columns, config, sensors, revolutions, rotor=None, taps=None, voltages="measured"):
    """Phasor windows of rows (recording ticks or ring rows with the same column names).

    ``rotor``: the model (default: the config's ``model_spec``); ``taps``: the self-sensing filter
    (:func:`compensation`). Rows the loop
    did not run normally (a fault, the stop ramp) are set to NaN, so a window
    that holds one is dropped and counted, never averaged in.
    """
    rotor = model_rotor(config) if rotor is None else rotor
    names = channel_names(sensors, rotor.actuator_names, rotor.spec.sensors, voltages)
    missing = [name for name in names if name not in columns]
    if missing:
        spec_sensor = any(name == s.name for s in rotor.spec.sensors for name in missing)
        raise DiagnosisInputError(
            f"the rows have no column {missing[0]!r}: " + (
                "recorded before the ring carried the spec sensors (choose --sensors virtual or true)" if spec_sensor
                else f"recorded on another rig than the model {config.model_spec!r} (actuators "
                     f"{', '.join(rotor.actuator_names)})"))
    indices = [columns.index(name) for name in names]
    signals = ticks[:, indices]  # a copy (fancy indexing)
    signals[ticks[:, columns.index("safety_mode")] != MODE_RUN] = np.nan
    time_s, speed, angle, mark = (ticks[:, columns.index(name)] for name in
                                  ("time_s", "speed_rpm", "angle_rad", "zero_mark"))
    taken = windows(time_s, speed, angle, mark, signals, revolutions, compensation(config, sensors, rotor, taps,
                                                                                 voltages))
    held, force = held_at_hz(config), diagnosis_stack_force(config)  # how the run sampled, and drove its stacks
    return [dataclasses.replace(w, held_at_hz=held, stack_force=force) for w in taken]


PHASOR_BASE_COLUMNS = ("time_s", "speed_rpm", "angle_rad", "zero_mark", "safety_mode")


def phasor_points(path, sensors="virtual", revolutions=16, max_spread_rpm=10.0, bin_rpm=100.0, voltages="measured",
                  sampling=None):
    """Operating points of a recording (see :func:`phasor_windows`): (points, windows dropped, config).
    Only the columns the phasors need are read. ``sampling``: how its DAQ held and sampled
    (hil.config.DAQ_SAMPLINGS) instead of its stored [driver] sampling, which the config returned then says."""
    def needed(config):
        rig = model_layout(config)
        return list(PHASOR_BASE_COLUMNS) + channel_names(sensors, rig.actuators, rig.sensors, voltages)

    ticks, columns, config, recording = _read_recording(path, needed, order="F")  # phasors take columns
    if sampling is not None:
        config = config.replace("driver", sampling=sampling)
    running = ticks[:, columns.index("safety_mode")] == MODE_RUN
    if not running.any():
        raise DiagnosisInputError(f"{path}: no tick ran normally (faulted from the start?)")
    rig = model_layout(config)
    measured = len(channel_names(sensors, rig.actuators, rig.sensors, voltages)) - rig.n_actuators
    carried = np.any(np.isfinite(ticks[running][:, len(PHASOR_BASE_COLUMNS):len(PHASOR_BASE_COLUMNS) + measured]),
                     axis=0)
    if not carried.all():
        raise DiagnosisInputError(f"{path}: {columns[len(PHASOR_BASE_COLUMNS) + int(np.flatnonzero(~carried)[0])]} "
                                  "holds no value in any tick that ran: the driver's frames did not carry it (a link "
                                  "driver's carry the stacks' voltages and currents, so virtual always reads; true_* "
                                  "and the spec sensors only those its DAQ sends, docs/wire-formats.md)")
    found = phasor_windows(ticks, columns, config, sensors, revolutions, taps=recording.selfsense_taps,
                           voltages=voltages)
    points, dropped = operating_points(found, bin_rpm=bin_rpm, max_spread_rpm=max_spread_rpm)
    return points, dropped, config


def diagnosis_stack_force(config):
    """What drove a run's stacks' force (hil.stack_stroke.STACK_FORCES), as its diagnosis takes it: ``[diagnosis]
    stack_force`` where stated (a real rig's stacks: "charge"), else what its plant ran, ``[sim] stack_force``."""
    return config.diagnosis.stack_force or config.sim.stack_force


def held_at_hz(config):
    """The loop rate of ``config`` where its DAQ holds and samples at the end of each hold ([driver] sampling
    "held"), None where its samples are taken as ideal ("ideal")."""
    return float(config.loop.rate_hz) if config.driver.sampling == "held" else None


REFERENCE_FORMAT = "rotorsense-reference-1"


def reference_document(points, config, windows_dropped=0):
    """A JSON-ready reference: the operating points (speed, windows, 2 x actuators phasors as [re, im]) and how
    they were taken."""
    s = config.diagnosis
    return {
        "format": REFERENCE_FORMAT,
        "spec": config.model_spec,
        "spec_sha256": _spec_sha256(config),
        "sensors": s.sensors,
        "window_revolutions": s.window_revolutions,
        "bin_rpm": s.bin_rpm,
        "max_spread_rpm": s.max_spread_rpm,
        "rate_hz": config.loop.rate_hz,
        "voltages": s.voltages,
        "sampling": config.driver.sampling,  # how the DAQ sampled: the voltages' compensation, the hold images
        "stack_force": diagnosis_stack_force(config),  # how the closed-loop correction takes its voltages
        "channels": channel_names(s.sensors, model_layout(config).actuators, model_layout(config).sensors, s.voltages),
        "windows_dropped": int(windows_dropped),
        "points": [{"speed_rpm": p.speed_rpm, "windows": p.windows,
                    "phasors": [[float(z.real), float(z.imag)] for z in p.phasors]} for p in points],
    }


def _spec_sha256(config):
    """The SHA-256 of the model spec ``config`` keeps by value, or None where it keeps none."""
    kept = config.kept_spec(config.model_spec)
    return None if kept is None else kept.sha256


def load_reference(path, config, sampling=None):
    """Operating points of a reference: an rt-loop recording (.h5) or a saved reference (JSON).

    Taken with the settings of ``config``'s [diagnosis] section; a JSON
    reference taken with other settings, a reference of another rotor spec
    (by the SHA-256 of the spec kept by value where both keep one, else by
    its name), or one with fewer than two speeds raises
    :class:`DiagnosisInputError`. ``sampling``: a recording's DAQ sampling instead of its stored one
    (:func:`phasor_points`; a saved reference keeps its own).
    Returns (points, source spec).
    """
    s = config.diagnosis
    try:
        with open(path, "rb") as handle:
            head = handle.read(8)
    except OSError as error:
        raise DiagnosisInputError(f"{path}: not an rt-loop recording or reference ({error.strerror})") from None
    if head.startswith(b"\x89HDF"):
        points, _, reference_config = phasor_points(path, s.sensors, s.window_revolutions, s.max_spread_rpm, s.bin_rpm,
                                                    s.voltages, sampling)
        spec, digest = reference_config.model_spec, _spec_sha256(reference_config)
    else:
        try:
            with open(path) as handle:
                document = json.load(handle)
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise DiagnosisInputError(f"{path}: not an rt-loop recording or reference (neither HDF5 nor JSON)") from None
        if not isinstance(document, dict) or document.get("format") != REFERENCE_FORMAT:
            raise DiagnosisInputError(f"{path}: not a rotorsense reference (format {REFERENCE_FORMAT!r} expected)")
        rig = model_layout(config)
        mine = channel_names(s.sensors, rig.actuators, rig.sensors, s.voltages)
        measured = len(mine) - rig.n_actuators
        theirs = document.get("channels")
        theirs_voltages = document.get("voltages", "command")  # saved before they were stated: commands
        if (theirs is None and document.get("sensors") != s.sensors) or (
                theirs is not None and (len(theirs) != len(mine) or theirs[:measured] != mine[:measured])):
            raise DiagnosisInputError(f"{path}: taken with sensors = {document.get('sensors')!r}, this diagnosis uses "
                                      f"{s.sensors!r}: other channels, or in another order")
        # the voltage phasors matter to the closed-loop correction only (eq. 5.36)
        if s.closed_loop_with(config.controller.mode):
            if "voltages" not in document:
                raise DiagnosisInputError(
                    f"{path}: saved before 2026-12-21, when its command phasors were compensated for the command path "
                    "the wrong way round: unusable for the closed-loop correction; give the reference recording "
                    "itself, or save it again (rt-loop --save-reference)")
            if theirs_voltages == "measured" == s.voltages and "sampling" not in document:
                raise DiagnosisInputError(
                    f"{path}: saved before the measured voltages were compensated for the DAQ's sampling "
                    "([driver] sampling, 2026-12-21): its voltage phasors read about half a sample late, less the "
                    "amplifier's lag: unusable for the closed-loop correction; give the reference recording "
                    "itself, or save it again (rt-loop --save-reference)")
            if theirs_voltages != s.voltages:
                raise DiagnosisInputError(
                    f"{path}: taken with voltages = {theirs_voltages!r}, this diagnosis uses {s.voltages!r} (to read "
                    f"its {theirs_voltages} voltages: --voltages {theirs_voltages}, or [diagnosis] voltages = "
                    f"\"{theirs_voltages}\")")
        for key, mine in (("window_revolutions", s.window_revolutions), ("bin_rpm", s.bin_rpm)):
            if document.get(key) != mine:
                raise DiagnosisInputError(f"{path}: taken with {key} = {document.get(key)!r}, this diagnosis uses {mine!r}")
        rate = document.get("rate_hz")
        rate_ok = isinstance(rate, (int, float)) and not isinstance(rate, bool) and math.isfinite(rate) and rate > 0
        if "sampling" in document:
            sampling = document["sampling"]
            if sampling not in DAQ_SAMPLINGS or (sampling == "held" and not rate_ok):
                raise DiagnosisInputError(f"{path}: sampling must be one of {', '.join(DAQ_SAMPLINGS)} (held with a "
                                          f"rate_hz > 0), got sampling {sampling!r}, rate_hz {rate!r}")
        else:  # saved before it was stated, by the sim or the fake DAQ, which hold (its measured voltage phasors
            # were not compensated for it: refused for closed loop above); without its rate, as ideal
            sampling = "held" if rate_ok else "ideal"
        force = document.get("stack_force", "voltage")  # saved before it was stated: every run's was the voltage's
        if force not in STACK_FORCES:
            raise DiagnosisInputError(f"{path}: stack_force must be one of {', '.join(STACK_FORCES)}, got {force!r}")
        try:
            points = [OperatingPoint(float(p["speed_rpm"]), np.array([complex(re, im) for re, im in p["phasors"]]),
                                     int(p["windows"]), held_at_hz=float(rate) if sampling == "held" else None,
                                     stack_force=force)
                      for p in document["points"]]
        except (KeyError, TypeError, ValueError):
            raise DiagnosisInputError(f"{path}: malformed reference points") from None
        width = len(channel_names(s.sensors, rig.actuators, rig.sensors, s.voltages))
        if any(p.phasors.shape != (width,) or not np.all(np.isfinite(p.phasors)) for p in points):
            raise DiagnosisInputError(f"{path}: every reference point needs {width} finite phasors (one per measured "
                                      "channel of its sensors, then a voltage per actuator)")
        if any(p.windows < 1 or not np.isfinite(p.speed_rpm) or p.speed_rpm <= 0 for p in points):
            raise DiagnosisInputError(f"{path}: every reference point needs windows >= 1 (the windows averaged) and "
                                      "a finite speed_rpm > 0")
        spec, digest = document.get("spec"), document.get("spec_sha256")
        if digest is not None and not isinstance(digest, str):
            raise DiagnosisInputError(f"{path}: spec_sha256 must be a hex string, got {digest!r}")
    ours = _spec_sha256(config)
    if digest is not None and ours is not None:  # both kept by value: the same rig whatever its files' names
        if digest != ours:
            raise DiagnosisInputError(f"{path}: recorded on rotor spec {spec!r} (sha256 {digest[:12]}), the case "
                                      f"on {config.model_spec!r} (sha256 {ours[:12]}): another rig, or the same "
                                      "edited in between")
    elif spec != config.model_spec:
        raise DiagnosisInputError(f"{path}: recorded with rotor spec {spec!r}, this run uses {config.model_spec!r}")
    if len(points) < 2:
        raise DiagnosisInputError(f"{path}: the reference holds {len(points)} operating point(s); "
                                  "it needs at least two stationary speeds")
    return points, spec
