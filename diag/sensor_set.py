"""Which measured channels a diagnosis reads, what the model predicts for each, and how they are weighed.

A selection is a comma-separated list (``--sensors``, ``[diagnosis].sensors``) of

* ``virtual``: every actuator's self-sensed displacement (``virtual_A_m``), seen through the self-sensing
  filter, which the phasors divide out (diag.recording.compensation);
* ``true``: every actuator's reference elongation (``true_A_m``: the sim's noise-free one, a link DAQ's
  strain gauge reading);
* a spec sensor kind (``displacement``, ``eddy_current``, ``strain``, ``force``): every ``[[sensors]]`` item of
  that kind, in spec order;
* a ``[[sensors]]`` item's name.

Each item gives channels in that order, the items in the order given; a channel named twice is refused. The
model's row of a stack channel is that actuator's elongation (``stack:A``), of a spec sensor the sensor's own
(hil.rotor.RotorModel.output_row: a node's displacement, a stack's elongation, the force through its contact).

Weighing: least squares adds squared residuals, so channels of different units or noise must be put on one
scale first. Each channel is divided by its stated noise (``noise_m`` / ``noise_n`` in ``[[sensors]]``) where
every channel of the selection states one and they are not all equal; otherwise the channels count alike, and a
selection mixing units (m and N) without every noise stated is refused (there is no common scale to put them
on). ``virtual`` and ``true`` state no noise: they mix unweighted with other metre channels only.
"""

from dataclasses import dataclass

import numpy as np

from hil import layout as rig_layout
from hil.spec import SENSOR_KINDS_AT_ACTUATOR, SENSOR_KINDS_AT_NODE

STACK_KINDS = ("virtual", "true")
SPEC_KINDS = SENSOR_KINDS_AT_NODE + SENSOR_KINDS_AT_ACTUATOR


class SensorSelectionError(ValueError):
    """A selection that names nothing, something unknown, a channel twice, or units with no common scale."""


@dataclass(frozen=True)
class Channel:
    """One measured channel of a diagnosis: its ring/recording ``column``, the model ``output`` predicting it
    (hil.rotor.RotorModel.output_row), its ``unit`` (m or N), its stated ``noise`` rms in that unit (None: not
    stated) and whether it went through the self-sensing filter (``filtered``)."""

    column: str
    output: str
    unit: str
    noise: float
    filtered: bool = False


def parse(selection):
    """The items of a selection string or sequence, stripped, in order; SensorSelectionError when empty."""
    items = selection.split(",") if isinstance(selection, str) else list(selection)
    items = [str(x).strip() for x in items]
    if not items or any(not x for x in items):
        raise SensorSelectionError(f"sensors: a comma-separated list of virtual, true, sensor kinds or sensor "
                                   f"names, got {selection!r}")
    return items


def select(selection, actuators, sensors):
    """The :class:`Channel` tuple of ``selection`` on a rig of ``actuators`` (names) and ``sensors``
    (hil.spec.Sensor items). SensorSelectionError names the rule broken and the choices."""
    by_name = {s.name: s for s in sensors}
    channels = []
    for item in parse(selection):
        if item in STACK_KINDS:
            channels += [Channel(rig_layout.displacement(item, a), f"stack:{a}", "m", None, item == "virtual")
                         for a in actuators]
        elif item in SPEC_KINDS:
            found = [s for s in sensors if s.kind == item]
            if not found:
                raise SensorSelectionError(f"sensors: the rig has no {item} sensor ({_choices(sensors)})")
            channels += [_spec_channel(s) for s in found]
        elif item in by_name:
            channels.append(_spec_channel(by_name[item]))
        else:
            raise SensorSelectionError(f"sensors: unknown {item!r} ({_choices(sensors)})")
    columns = [c.column for c in channels]
    twice = sorted({c for c in columns if columns.count(c) > 1})
    if twice:
        raise SensorSelectionError(f"sensors: {selection!r} names {', '.join(twice)} twice")
    weights(channels)  # refuses units with no common scale now, not at the estimate
    return tuple(channels)


def weights(channels):
    """(channels,) float64 multipliers putting every channel on one scale (1 / stated noise), or None where they
    count alike (see the module docstring). SensorSelectionError for mixed units without every noise stated."""
    noises = [c.noise for c in channels]
    units = sorted({c.unit for c in channels})
    if all(n is not None and n > 0 for n in noises):
        if len(set(noises)) == 1 and len(units) == 1:
            return None
        return 1.0 / np.array(noises, dtype=float)
    if len(units) > 1:
        unstated = [c.column for c in channels if c.noise is None]
        zero = [c.column for c in channels if c.noise is not None and c.noise <= 0]
        raise SensorSelectionError(
            f"sensors: a mix of {' and '.join(units)} needs every sensor's noise stated to weigh them (noise_m / "
            f"noise_n > 0 in [[sensors]]); " + "; ".join(
                part for part in (f"not stated: {', '.join(unstated)}" if unstated else "",
                                  f"stated 0 (no scale to weigh by): {', '.join(zero)}" if zero else "") if part))
    return None


def weighing(channels):
    """How the channels are weighed, in words (the result's ``sensors_weighed``)."""
    scale = weights(channels)
    if scale is not None:
        return "by their stated noise"
    if len(channels) > 1 and any(c.noise is None for c in channels) and any(c.noise is not None for c in channels):
        return "alike (not every sensor states its noise)"
    return "alike"


def _spec_channel(sensor):
    return Channel(sensor.name, sensor.name, rig_layout.SENSOR_UNITS[sensor.kind], sensor.noise_rms)


def _choices(sensors):
    kinds = [k for k in SPEC_KINDS if any(s.kind == k for s in sensors)]
    return ("choose virtual, true" + (f", a kind ({', '.join(kinds)})" if kinds else "")
            + (f" or a sensor ({', '.join(s.name for s in sensors)})" if sensors else ""))
