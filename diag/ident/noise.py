"""Each spec sensor's white noise from a recording: what ``noise_m`` / ``noise_n`` in [[sensors]] should state.

The estimator works on fourth differences, d[k] = x[k+2] - 4 x[k+1] + 6 x[k] - 4 x[k-1] + x[k-2]: white
noise of standard deviation s gives d a standard deviation of sqrt(70) s (1 + 16 + 36 + 16 + 1), while a
signal slow against the sample rate nearly cancels (a sine of frequency f keeps (2 sin(pi f / fs))^4 of its
amplitude: 4.9e-5 for a 1X at 8000 rpm and 10 kHz, so the IMS shaft's 60 um at the eddy-current probes adds
0.02 % to their 100 nm; second differences kept 0.7 % of it and read 1.9 times the noise). So a quiet
recording or a run at a steady speed both serve. Spikes beyond eight times the interquartile spread are
left out first; a compact recording's rounding (one count, uniform) is taken out of the variance. Ticks the
loop did not run normally, and NaN samples, are left out with the differences that touch them.
"""

from dataclasses import dataclass

import numpy as np

from diag.recording import DiagnosisInputError, _read_recording, diagnosis_channels, load_recording
from dsp.safety import MODE_RUN
from hil.rig import model_layout

MIN_SAMPLES = 1000  # fewer fourth differences than this: too few to state a noise (flagged)
FOURTH_DIFFERENCE_GAIN = 70.0  # the variance of white noise's fourth differences over its own
IQR_TO_STD = 1.349  # the interquartile range over the standard deviation, for Gaussian data


@dataclass(frozen=True)
class SensorNoiseEstimate:
    """A sensor's estimated white-noise standard deviation ``noise_rms`` (its ``unit``), from ``samples`` fourth
    differences; ``stated``: what the recording's rig description stated (None: nothing)."""

    name: str
    kind: str
    unit: str
    noise_rms: float
    samples: int
    stated: float


def white_noise_rms(signal, resolution=0.0):
    """(standard deviation, fourth differences used) of the white noise in ``signal`` (n,); NaN where none.

    ``resolution``: the step the values were stored at (a compact recording's scale; 0 at full precision):
    its rounding, uniform over one step, adds resolution^2 / 12 to each sample's variance, taken out here."""
    x = np.asarray(signal, dtype=float)
    d = x[4:] - 4.0 * x[3:-1] + 6.0 * x[2:-2] - 4.0 * x[1:-3] + x[:-4]
    d = d[np.isfinite(d)]
    if d.size == 0:
        return float("nan"), 0
    # spikes (a speed step's transient, a glitch) out first: beyond 8 x the interquartile spread about the median
    low, middle, high = np.percentile(d, [25.0, 50.0, 75.0])
    spread = (high - low) / IQR_TO_STD
    if spread > 0:
        d = d[np.abs(d - middle) <= 8.0 * spread]
    variance = np.mean((d - np.mean(d)) ** 2) / FOURTH_DIFFERENCE_GAIN - resolution ** 2 / 12.0
    return float(np.sqrt(max(variance, 0.0))), int(d.size)


def sensor_noise(path, sensors=""):
    """(estimates, RigConfig) for the spec sensors of selection ``sensors`` (diag.sensor_set; "" = every
    [[sensors]] item) of the recording at ``path``. DiagnosisInputError for a selection of the stacks' own
    channels (they state no noise), a rig without spec sensors, or a recording without their columns."""
    _, _, config = load_recording(path, columns=lambda c: ["safety_mode"])
    rig = model_layout(config)
    if not rig.sensors:
        raise DiagnosisInputError(f"{path}: the rig description {config.model_spec!r} declares no [[sensors]]")
    selection = sensors or ",".join(s.name for s in rig.sensors)
    channels = diagnosis_channels(selection, rig.actuators, rig.sensors)
    stacks = [c.column for c in channels if c.output.startswith("stack:")]
    if stacks:
        raise DiagnosisInputError(f"sensors: {', '.join(stacks)} are the stacks' own channels, which state no noise "
                                  "in the rig description; name [[sensors]] items or kinds")
    ticks, columns, _, recording = _read_recording(path, lambda c: ["safety_mode"] + [ch.column for ch in channels])
    scales = dict(zip(recording.columns, recording.scales)) if recording.coding == "int32 counts" else {}
    running = ticks[:, 0] == MODE_RUN
    by_name = {s.name: s for s in rig.sensors}
    estimates = []
    for k, channel in enumerate(channels, start=1):
        values = np.where(running, ticks[:, k], np.nan)
        rms, samples = white_noise_rms(values, scales.get(channel.column, 0.0))
        if samples == 0:
            raise DiagnosisInputError(f"{path}: {channel.column} holds no value in any tick that ran: the driver's "
                                      "frames did not carry it (a CAN or serial DAQ sends the spec sensors its DBC "
                                      "names: docs/wire-formats.md)")
        sensor = by_name[channel.column]
        estimates.append(SensorNoiseEstimate(sensor.name, sensor.kind, channel.unit, rms, samples, sensor.noise_rms))
    return estimates, config


def with_noise(document, estimates):
    """A copy of a spec document (the include-resolved dict) with each estimated sensor's ``noise_m`` or
    ``noise_n`` set to its estimate (the others as they were)."""
    out = dict(document)
    found = {e.name: e for e in estimates}
    sensors = []
    for item in document.get("sensors", []):
        item = dict(item)
        estimate = found.get(item.get("name"))
        if estimate is not None:
            item.pop("noise_m", None)
            item.pop("noise_n", None)
            item["noise_n" if estimate.kind == "force" else "noise_m"] = float(f"{estimate.noise_rms:.4g}")
        sensors.append(item)
    out["sensors"] = sensors
    return out
