"""Operating points from an rt-loop recording (HDF5) or from ring rows: channels, filter compensation, windows.

Both the off-line ``rt-diag`` and the loop's diagnosis thread take phasors
the same way: the 4 displacement channels (the self-sensed virtual
displacement, compensated for the self-sensing filter's response, or the
true stack elongation) and the 4 commanded voltages, compensated for the
zero-order hold (half a sample) and the amplifier's lag, so that all eight
share the encoder's time reference.
"""

import json

import numpy as np

from diag.phasors import OperatingPoint, operating_points, windows
from hil.plant import StackElectrics
from rt.build import chain_response
from rt.config import ACTUATORS, ConfigError, parse_config
from rt.safety import MODE_RUN

AMPLIFIER_HZ = StackElectrics().amplifier_bandwidth_hz
SENSOR_KINDS = ("virtual", "true")


class DiagnosisInputError(ValueError):
    """Data that cannot be diagnosed; the message says what is missing."""


def channel_names(sensors):
    """The 8 channels a phasor point holds: 4 displacements (m), then 4 commanded voltages (V)."""
    if sensors not in SENSOR_KINDS:
        raise DiagnosisInputError(f"sensors must be one of {', '.join(SENSOR_KINDS)}, got {sensors!r}")
    return [f"{sensors}_{a}_m" for a in ACTUATORS] + [f"command_{a}_v" for a in ACTUATORS]


def compensation(config, sensors):
    """Callable freq_hz -> complex (8,): the response each channel was seen through, to divide out."""
    rate = config.loop.rate_hz

    def response(freq_hz):
        displacement = chain_response(config, [freq_hz])[0] if sensors == "virtual" else 1.0
        held = np.exp(-1j * np.pi * freq_hz / rate) / (1.0 + 1j * freq_hz / AMPLIFIER_HZ)
        return np.array([displacement] * 4 + [held] * 4)

    return response


def load_recording(path):
    """(ticks (n, columns), column names, RigConfig) of an rt-loop recording."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            ticks = f["ticks"][:]
            columns = [c.decode() if isinstance(c, bytes) else str(c) for c in f["ticks"].attrs["columns"]]
            config = parse_config(json.loads(f.attrs["config"]))
    except (OSError, KeyError) as error:
        raise DiagnosisInputError(f"{path}: not an rt-loop recording ({error})") from None
    except ConfigError as error:
        raise DiagnosisInputError(f"{path}: its stored config is invalid: {error}") from None
    return ticks, columns, config


def phasor_windows(ticks, columns, config, sensors, revolutions):
    """Phasor windows of rows (recording ticks or ring rows with the same column names).

    Rows the loop did not run normally (a fault, the stop ramp) are set to
    NaN, so a window that holds one is dropped and counted, never averaged in.
    """
    indices = [columns.index(name) for name in channel_names(sensors)]
    signals = ticks[:, indices].copy()
    signals[ticks[:, columns.index("safety_mode")] != MODE_RUN] = np.nan
    time_s, speed, angle, mark = (ticks[:, columns.index(name)] for name in
                                  ("time_s", "speed_rpm", "angle_rad", "zero_mark"))
    return windows(time_s, speed, angle, mark, signals, revolutions, compensation(config, sensors))


def phasor_points(path, sensors="virtual", revolutions=16, max_spread_rpm=10.0, bin_rpm=100.0):
    """Operating points of a recording (see :func:`phasor_windows`): (points, windows dropped, config)."""
    ticks, columns, config = load_recording(path)
    running = ticks[:, columns.index("safety_mode")] == MODE_RUN
    if not running.any():
        raise DiagnosisInputError(f"{path}: no tick ran normally (faulted from the start?)")
    found = phasor_windows(ticks, columns, config, sensors, revolutions)
    points, dropped = operating_points(found, bin_rpm=bin_rpm, max_spread_rpm=max_spread_rpm)
    return points, dropped, config


REFERENCE_FORMAT = "rotorsense-reference-1"


def reference_document(points, config, windows_dropped=0):
    """A JSON-ready reference: the operating points (speed, windows, 8 phasors as [re, im]) and how they were taken."""
    s = config.diagnosis
    return {
        "format": REFERENCE_FORMAT,
        "spec": config.sim.spec,
        "sensors": s.sensors,
        "window_revolutions": s.window_revolutions,
        "bin_rpm": s.bin_rpm,
        "max_spread_rpm": s.max_spread_rpm,
        "rate_hz": config.loop.rate_hz,
        "channels": channel_names(s.sensors),
        "windows_dropped": int(windows_dropped),
        "points": [{"speed_rpm": p.speed_rpm, "windows": p.windows,
                    "phasors": [[float(z.real), float(z.imag)] for z in p.phasors]} for p in points],
    }


def load_reference(path, config):
    """Operating points of a reference: an rt-loop recording (.h5) or a saved reference (JSON).

    Taken with the settings of ``config``'s [diagnosis] section; a JSON
    reference taken with other settings, a reference of another rotor spec,
    or one with fewer than two speeds raises :class:`DiagnosisInputError`.
    Returns (points, source spec).
    """
    s = config.diagnosis
    try:
        with open(path, "rb") as handle:
            head = handle.read(8)
    except OSError as error:
        raise DiagnosisInputError(f"{path}: not an rt-loop recording or reference ({error.strerror})") from None
    if head.startswith(b"\x89HDF"):
        points, _, reference_config = phasor_points(path, s.sensors, s.window_revolutions, s.max_spread_rpm, s.bin_rpm)
        spec = reference_config.sim.spec
    else:
        try:
            with open(path) as handle:
                document = json.load(handle)
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise DiagnosisInputError(f"{path}: not an rt-loop recording or reference (neither HDF5 nor JSON)") from None
        if not isinstance(document, dict) or document.get("format") != REFERENCE_FORMAT:
            raise DiagnosisInputError(f"{path}: not a rotorsense reference (format {REFERENCE_FORMAT!r} expected)")
        for key, mine in (("sensors", s.sensors), ("window_revolutions", s.window_revolutions),
                          ("bin_rpm", s.bin_rpm)):
            if document.get(key) != mine:
                raise DiagnosisInputError(f"{path}: taken with {key} = {document.get(key)!r}, this diagnosis uses {mine!r}")
        try:
            points = [OperatingPoint(float(p["speed_rpm"]), np.array([complex(re, im) for re, im in p["phasors"]]),
                                     int(p["windows"])) for p in document["points"]]
        except (KeyError, TypeError, ValueError):
            raise DiagnosisInputError(f"{path}: malformed reference points") from None
        if any(p.phasors.shape != (8,) or not np.all(np.isfinite(p.phasors)) for p in points):
            raise DiagnosisInputError(f"{path}: every reference point needs 8 finite phasors")
        spec = document.get("spec")
    if spec != config.sim.spec:
        raise DiagnosisInputError(f"{path}: recorded with rotor spec {spec!r}, this run uses {config.sim.spec!r}")
    if len(points) < 2:
        raise DiagnosisInputError(f"{path}: the reference holds {len(points)} operating point(s); "
                                  "it needs at least two stationary speeds")
    return points, spec
