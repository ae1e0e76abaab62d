"""The plausible range of every frame channel, from the rig description (docs/loop.md, "Plausible inputs").

A sample outside its channel's range is one the rig cannot have produced: the
compiled tick refuses it (dsp.safety.screen_sample) exactly as a non-finite
one: a fault in that tick, the channel's last plausible value held. The range
of a channel is the intersection of

* its **ADC coding** (hil.spec.AdcModel): for the bipolar channels centred on
  their operating point (stack voltages, currents) the values that code to a
  count short of full scale, so a saturated count (a CAN or serial DAQ whose
  converter clipped) is refused too; the speed channel's whole coding
  (its bottom count is 0 rpm, a value); the angle one turn, [0, 2 pi], give
  or take one count;
  the zero mark [0, 1]; the speed's range, one count either side;
* the rig's **stated limits** (hil.spec.RigLimits, the spec's ``[limits]``).

Time must be finite. A reference elongation (``true_stack_*``) may be NaN (the
rig has no such sensor) and is bounded by ``displacement_max_m`` only: the
controllers never read it, and the strain coding (+-32.8 um at 1 nm) clips a
stack's normal 0 V end of a stop ramp. A spec sensor the tick does not read
carries no range: a link DAQ's full-scale count of one is made NaN by the
driver (drivers.link, counted as ``sensor_full_scale``), a clipped reading the
diagnosis then drops. One it reads (``read``: a sensor-fed PPF's sensors) is
required (NaN a fault); a length (strain gauge, displacement or eddy-current
probe) is bounded by ``displacement_max_m`` where stated, a force is only
required finite.
"""

import math

import numpy as np

from dsp import safety
from hil.layout import actuator_column

FULL_SCALE_LOW, FULL_SCALE_HIGH = -32768, 32767  # the wire formats' signed 16-bit counts


def _interior(resolution, centre):
    """(low, high) of the values that code to a count short of full scale (rounded to the nearest count)."""
    return centre + (FULL_SCALE_LOW + 0.5) * resolution, centre + (FULL_SCALE_HIGH - 0.5) * resolution


def channel_range(spec, name, read=()):
    """(low, high, required, why) of frame channel ``name`` of rig description ``spec`` (hil.spec.RotorSpec);
    ``read``: the spec sensors (names) the tick reads.

    ``required``: NaN is a fault; ``why``: where the range comes from, for a fault message.
    """
    adc, limits = spec.adc, spec.limits
    if name == "time_s":
        return -math.inf, math.inf, True, "finite"
    if name == "speed_rpm":  # one count either side of the range: a tachometer's noise at standstill or top speed
        low, high = limits.speed_range_rpm(adc)
        stated = limits.speed_min_rpm is not None or limits.speed_max_rpm is not None
        margin = adc.speed_resolution_rpm
        return (low - margin, high + margin, True,
                "[limits] speed range within the [adc] coding" if stated else "[adc] coding")
    if name == "angle_rad":  # one count either side: a clock's rounding at the wrap is no fault
        return -adc.angle_resolution_rad, 2 * math.pi + adc.angle_resolution_rad, True, "one turn"
    if name == "zero_mark":
        return 0.0, 1.0, True, "a flag"
    group = actuator_column(name)
    if group is None and name in read:  # a spec sensor the tick reads (a sensor-fed PPF's)
        force = any(x.name == name and x.kind == "force" for x in spec.sensors)
        if force or limits.displacement_max_m is None:
            return -math.inf, math.inf, True, "finite: PPF reads it"
        return -limits.displacement_max_m, limits.displacement_max_m, True, "[limits]: PPF reads it"
    if group is None:  # a spec sensor: not read by the tick
        return -math.inf, math.inf, False, "unchecked"
    kind, actuator = group
    if kind == "voltage":
        low, high = _interior(adc.voltage_resolution_v, spec.stack_of(actuator).offset_v)
        why = "[adc] coding"
        if limits.voltage_min_v is not None and limits.voltage_min_v > low:
            low, why = limits.voltage_min_v, "[limits]"
        if limits.voltage_max_v is not None and limits.voltage_max_v < high:
            high, why = limits.voltage_max_v, "[limits]"
        return low, high, True, why
    if kind == "current":
        low, high = _interior(adc.current_resolution_a, 0.0)
        if limits.current_max_a is not None and limits.current_max_a < high:
            return max(low, -limits.current_max_a), limits.current_max_a, True, "[limits]"
        return low, high, True, "[adc] coding"
    if kind == "true_stack":
        bound = limits.displacement_max_m
        if bound is None:
            return -math.inf, math.inf, False, "unchecked"
        return -bound, bound, False, "[limits]"
    raise ValueError(f"{name!r} is no frame channel")


def frame_limits(spec, channels, read=()):
    """The limits array (3, len(channels)) of dsp.safety.input_limits for frame ``channels`` (names, in order);
    ``read``: the spec sensors the tick reads (:func:`channel_range`)."""
    ranges = [channel_range(spec, name, read) for name in channels]
    return safety.input_limits([r[0] for r in ranges], [r[1] for r in ranges], [r[2] for r in ranges])


def describe_refusal(spec, name, value, read=()):
    """One line on a refused sample: ``voltage_2H_v = 1100 V, plausible -50..1050 V ([limits])``; ``read`` as
    :func:`frame_limits`'s."""
    low, high, _, why = channel_range(spec, name, read)
    unit = {"s": "s", "rpm": "rpm", "rad": "rad", "v": "V", "a": "A", "m": "m"}.get(name.rsplit("_", 1)[-1], "")
    shown = f"{value:.6g}" + (f" {unit}" if unit else "")
    if not np.isfinite(value):
        return f"{name} = {shown}"
    return f"{name} = {shown}, plausible {low:.6g}..{high:.6g}" + (f" {unit}" if unit else "") + f" ({why})"

