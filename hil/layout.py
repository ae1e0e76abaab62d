"""Every layout of a rig, derived in one place from its rig description (the rotor spec).

The actuators and sensors of a :class:`hil.spec.RotorSpec` decide the
columns of everything that moves a sample around:

* the **sim frame** the plant writes each tick: time, speed, angle, zero
  mark, the voltage and current of every actuator, every spec sensor
  (noisy), then the noise-free stack elongation of every actuator;
* the **link frame** a bus driver delivers: the same channels (a DAQ
  block fills those it carries, :meth:`RigLayout.block_target`, and leaves
  NaN in the others: a strain gauge's reading is also its stack's
  reference elongation);
* the **ring row** the loop writes per tick, which is also a recording's
  row: time, speed, angle, zero mark, then per actuator the virtual
  (self-sensed) displacement, the true elongation, the command, the
  filtered voltage, then the safety mode, the raw voltage and current the
  tick read, ``input_lost``, then every spec sensor's reading as the frame
  delivered it (NaN where the frame carries none: a channel the DAQ does
  not send, a lost sample);
* the **command** the loop sends: one voltage per actuator.

Kernels get the column positions as the namedtuples :class:`FrameIndex` and
:class:`RingIndex` (arguments, never module globals: numba would freeze a
global into its on-disk cache). Nothing else in the package computes a
column number; it asks a :class:`RigLayout` by name.

Per-actuator columns are in the spec's actuator order. A name ends in its
unit (``_v`` V, ``_a`` A, ``_m`` m, ``_rpm``, ``_s``, ``_rad``), except for the
few in :data:`UNITS`.
"""

import math
import re
from collections import namedtuple

import numpy as np

from hil.spec import SENSOR_KINDS_AT_ACTUATOR

FrameIndex = namedtuple("FrameIndex", "time speed angle zero_mark voltage current sensors true actuators width")
FrameIndex.__doc__ = """Column positions of a frame: first column of each per-actuator group, counts, width.

``voltage``, ``current``, ``true``: first column of the group of ``actuators``
columns; ``sensors``: first spec-sensor column (the mechanical outputs of
the plant start here; a frame without spec sensors has ``sensors == true``);
``width``: the frame's length. The channels a tick checks for finiteness
are ``[0, sensors)``: time, speed, angle, zero mark, voltages, currents."""

RingIndex = namedtuple("RingIndex", "time speed angle zero_mark virtual true command filtered safety_mode voltage "
                                    "current input_lost sensors n_sensors actuators width")
RingIndex.__doc__ = """Column positions of a ring row (= a recording row); per-actuator groups by first column;
``sensors``: the first of the ``n_sensors`` spec-sensor columns (spec order, after ``input_lost``)."""

UNITS = {"zero_mark": "1", "safety_mode": "dsp.safety.MODE_*", "input_lost": "1"}
SUFFIX_UNITS = {"v": "V", "a": "A", "m": "m", "s": "s", "rpm": "rpm", "rad": "rad", "n": "N"}
HEAD = ("time_s", "speed_rpm", "angle_rad", "zero_mark")
SENSOR_UNITS = {"displacement": "m", "eddy_current": "m", "strain": "m", "force": "N"}
WIRE_SUFFIXES = {"displacement": "m", "eddy_current": "m", "strain": "m", "force": "n"}  # a sensor's DAQ name ends so
SENSOR_RESOLUTIONS = {  # a spec sensor kind -> its count's value in the rig's hil.spec.AdcModel
    "displacement": lambda adc: adc.displacement_resolution_m, "eddy_current": lambda adc: adc.displacement_resolution_m,
    "strain": lambda adc: adc.strain_resolution_m, "force": lambda adc: adc.force_resolution_n}


def unit(name):
    """Unit of a column name: :data:`UNITS`, else the unit its last ``_`` part names (``""`` if none)."""
    if name in UNITS:
        return UNITS[name]
    return SUFFIX_UNITS.get(name.rsplit("_", 1)[-1], "")


def voltage(actuator):
    return f"voltage_{actuator}_v"


def current(actuator):
    return f"current_{actuator}_a"


def true_stack(actuator):
    """Frame channel of the stack elongation (plant: noise-free; link: a strain gauge's reading or NaN)."""
    return f"true_stack_{actuator}_m"


def command(actuator):
    return f"command_{actuator}_v"


def displacement(kind, actuator):
    """Ring column of an actuator's displacement, ``kind`` 'virtual' (self-sensed) or 'true' (reference)."""
    return f"{kind}_{actuator}_m"


PER_ACTUATOR = re.compile(r"(virtual|true_stack|true|command|filtered_voltage|voltage|current)_(\w+)_(m|v|a)")


def actuator_column(name):
    """(group, actuator) of a per-actuator column name such as ``voltage_left_v`` -> ("voltage", "left"); None for
    any other name (time_s, safety_mode, a spec sensor's name). ``true_stack_NAME_m`` (a frame channel) is read
    as group 'true_stack', before the ring's ``true_NAME_m``."""
    found = PER_ACTUATOR.fullmatch(name)
    if found is None or (found.group(1), found.group(3)) not in {
            ("virtual", "m"), ("true", "m"), ("command", "v"), ("filtered_voltage", "v"), ("voltage", "v"),
            ("current", "a"), ("true_stack", "m")}:
        return None
    return found.group(1), found.group(2)


def _position(names, name, what):
    try:
        return names.index(name)
    except ValueError:
        raise ValueError(f"unknown {what} {name!r} ({what}s: {', '.join(names)})") from None


class RigLayout:
    """The layouts of one rig description. ``actuators``: names in column order; ``sensors``: spec sensors.

    Build it with :meth:`from_spec`. Two rigs with equal layouts can be
    swapped for each other (a model spec and the plant spec it simulates
    must agree, see :meth:`same_channels`).
    """

    def __init__(self, actuators, sensors=(), spec=None):
        self.spec = spec  # the hil.spec.RotorSpec it came from, if any (a DBC is generated from it)
        self.actuators = tuple(actuators)
        if not self.actuators:
            raise ValueError("the rig has no actuators: a spec needs [[active_bearings]] with actuators, or "
                             "[[connections]] of kind actuator")
        self.sensors = tuple(sensors)  # hil.spec.Sensor items
        self._sensor_names = frozenset(x.name for x in self.sensors)
        n = len(self.actuators)
        s = len(self.sensors)
        self.frame_channels = (HEAD + tuple(voltage(a) for a in self.actuators)
                               + tuple(current(a) for a in self.actuators)
                               + tuple(x.name for x in self.sensors) + tuple(true_stack(a) for a in self.actuators))
        self.frame = FrameIndex(0, 1, 2, 3, 4, 4 + n, 4 + 2 * n, 4 + 2 * n + s, n, 4 + 3 * n + s)
        # a DAQ delivers the sim frame's channels: those its blocks carry, NaN in the others (block_target)
        self.link_channels = self.frame_channels
        self.link_frame = self.frame
        groups = ("virtual", "true", "command", "filtered")
        self.ring_columns = (HEAD + tuple(displacement("virtual", a) for a in self.actuators)
                             + tuple(displacement("true", a) for a in self.actuators)
                             + tuple(command(a) for a in self.actuators)
                             + tuple(f"filtered_voltage_{a}_v" for a in self.actuators)
                             + ("safety_mode",) + tuple(voltage(a) for a in self.actuators)
                             + tuple(current(a) for a in self.actuators) + ("input_lost",)
                             + tuple(x.name for x in self.sensors))
        first = {group: 4 + k * n for k, group in enumerate(groups)}
        mode = 4 + 4 * n
        self.ring = RingIndex(0, 1, 2, 3, first["virtual"], first["true"], first["command"], first["filtered"], mode,
                              mode + 1, mode + 1 + n, mode + 1 + 2 * n, mode + 2 + 2 * n, s, n, mode + 2 + 2 * n + s)
        self.command_channels = tuple(command(a) for a in self.actuators)

    @classmethod
    def from_spec(cls, spec):
        """The layout of a :class:`hil.spec.RotorSpec` (ValueError if it has no actuators)."""
        return cls(spec.actuator_names, spec.sensors, spec)

    @property
    def n_actuators(self):
        return len(self.actuators)

    def index(self, name):
        """Position of an actuator name (ValueError naming the actuators otherwise)."""
        try:
            return self.actuators.index(name)
        except ValueError:
            raise ValueError(f"unknown actuator {name!r} (actuators: {', '.join(self.actuators)})") from None

    def indices(self, names, what="actuators"):
        """Positions of actuator names, as a list; ValueError naming ``what`` and the actuators on a bad one."""
        out = []
        for name in names:
            if name not in self.actuators:
                raise ValueError(f"{what}: unknown actuator {name!r} (actuators: {', '.join(self.actuators)})")
            out.append(self.actuators.index(name))
        return out

    def ring_column(self, name):
        """Position of a ring (recording) column name (ValueError naming the columns otherwise)."""
        return _position(self.ring_columns, name, "ring column")

    def frame_column(self, name):
        """Position of a sim-frame channel name (ValueError naming the channels otherwise)."""
        return _position(self.frame_channels, name, "channel")

    def ring_units(self):
        kinds = {x.name: SENSOR_UNITS[x.kind] for x in self.sensors}
        return tuple(kinds.get(name) or unit(name) for name in self.ring_columns)

    def frame_units(self):
        kinds = {x.name: SENSOR_UNITS[x.kind] for x in self.sensors}
        return tuple(kinds.get(name) or unit(name) for name in self.frame_channels)

    def block_target(self, name, wire=True):
        """The link-frame channels a DAQ block channel fills, as a tuple (empty: it has no place in the frame).

        On a wire (a DBC's DAQ_BLOCK, ``wire``) a spec sensor goes by its name with its unit's suffix
        (:meth:`wire_name`: ``eddy_a_y_m``, ``force_2H_n``), every other channel by its frame name; a strain
        gauge's reading is also its actuator's reference elongation, so ``strain_2H_m`` fills
        ``true_stack_2H_m`` (first: what a fake DAQ samples) and ``strain_2H``. Not on a wire (a replay's
        recorded columns) every channel goes by its frame name and fills itself only."""
        by_wire = {self.wire_name(x): x for x in self.sensors}
        if name in by_wire and wire:
            sensor = by_wire[name]
            return (true_stack(sensor.actuator), sensor.name) if sensor.kind == "strain" else (sensor.name,)
        if name in self.link_channels and not (wire and name in self._sensor_names):
            return (name,)
        return ()

    @staticmethod
    def wire_name(sensor):
        """A spec sensor's DAQ channel name: its name and its unit's suffix (``_m``, or ``_n`` for a force)."""
        return f"{sensor.name}_{WIRE_SUFFIXES[sensor.kind]}"

    def strain_sensor_of(self, actuator):
        """The spec's strain sensor on ``actuator`` (its elongation as measured), or None."""
        for sensor in self.sensors:
            if sensor.kind == "strain" and sensor.actuator == actuator:
                return sensor
        return None

    def same_channels(self, other):
        """True when ``other`` has the same actuators and sensors in the same order (the same layouts)."""
        return (self.actuators == other.actuators
                and tuple((x.name, x.kind, x.actuator) for x in self.sensors)
                == tuple((x.name, x.kind, x.actuator) for x in other.sensors))

    def adc_coding(self, name):
        """(scale, offset) of DAQ channel ``name`` in the rig description's ADC model (hil.spec.AdcModel):
        value = offset + scale * count. Channels: every actuator's voltage, current and command, angle_rad,
        speed_rpm, zero_mark, and a spec sensor's wire name (:meth:`wire_name`) at its kind's resolution
        (:data:`SENSOR_RESOLUTIONS`); ValueError for any other name."""
        if self.spec is None:
            raise ValueError("this layout was built without a rig description: no ADC model to code with")
        adc = self.spec.adc
        fixed = {"angle_rad": (adc.angle_resolution_rad, math.pi),
                 "speed_rpm": (adc.speed_resolution_rpm, adc.speed_centre_rpm), "zero_mark": (1.0, 0.0)}
        if name in fixed:
            return fixed[name]
        group = actuator_column(name)
        if group is not None and group[1] in self.actuators:
            kind, actuator = group
            if kind in ("voltage", "command"):
                return adc.voltage_resolution_v, self.spec.stack_of(actuator).offset_v
            if kind == "current":
                return adc.current_resolution_a, 0.0
        for sensor in self.sensors:
            if name == self.wire_name(sensor):
                return SENSOR_RESOLUTIONS[sensor.kind](adc), 0.0
        raise ValueError(f"{name!r} is no DAQ channel of the rig (voltages, currents, commands, angle_rad, "
                         "speed_rpm, zero_mark, a spec sensor's NAME_m, or NAME_n of a force sensor)")

    def recording_codings(self, rate_hz):
        """(scales, offsets), each (ring width,) float64: how a compact recording stores each ring column as
        integer counts (value = offset + scale * count). The DAQ's channels at their ADC coding (exact for a
        link driver, whose values are those counts); displacements at the strain gauges' resolution, the
        filtered voltage at the voltage resolution about 0; a spec sensor at its kind's resolution
        (:data:`SENSOR_RESOLUTIONS`); time in ticks from the first row's time (offset
        NaN: hil.recording_file.RecordingWriter takes it from the first row); safety mode and flags as they
        are."""
        adc = self.spec.adc
        sensor_kinds = {x.name: x.kind for x in self.sensors}
        scales, offsets = [], []
        for name in self.ring_columns:
            group = actuator_column(name)
            if name == "time_s":
                coding = (1.0 / rate_hz, np.nan)  # about the first row's time: a DAQ's clock starts anywhere
            elif name in ("safety_mode", "input_lost"):
                coding = (1.0, 0.0)
            elif group is not None and group[0] in ("virtual", "true"):
                coding = (adc.strain_resolution_m, 0.0)
            elif group is not None and group[0] == "filtered_voltage":
                coding = (adc.voltage_resolution_v, 0.0)
            elif name in sensor_kinds:
                coding = (SENSOR_RESOLUTIONS[sensor_kinds[name]](adc), 0.0)
            else:
                coding = self.adc_coding(name)
            scales.append(coding[0])
            offsets.append(coding[1])
        return np.array(scales), np.array(offsets)

    def describe(self):
        """A JSON-ready dict of every layout: names -> columns and units."""
        def table(names, units):
            return [{"column": i, "name": n, "unit": u} for i, (n, u) in enumerate(zip(names, units))]

        return {
            "actuators": list(self.actuators),
            "sensors": [{"name": x.name, "kind": x.kind,
                         **({"actuator": x.actuator} if x.kind in SENSOR_KINDS_AT_ACTUATOR
                            else {"node": x.node, "direction": x.direction, "body": x.body,
                                  **({"line_yz": list(x.line)} if x.line is not None else {})})}
                        for x in self.sensors],
            "sim_frame": table(self.frame_channels, self.frame_units()),
            "link_frame": table(self.link_channels, self.frame_units()),
            "ring_and_recording": table(self.ring_columns, self.ring_units()),
            "command": table(self.command_channels, tuple(unit(n) for n in self.command_channels)),
        }
