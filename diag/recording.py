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

from diag.phasors import operating_points, windows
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
