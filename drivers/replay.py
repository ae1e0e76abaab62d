"""The ``replay`` driver: an rt-loop HDF5 recording fed back through the DAQ-paced loop.

    rt-loop --driver replay --recording run.h5 --replay-pace fast --controller off

The recording's raw inputs (voltage and current per stack, speed, angle,
zero mark, the reference displacement, and every spec sensor the
recording has a column of) go through the same self-sensing,
controllers and safety as on the rig, paced at the recording's rate
(``original``) or as fast as the loop takes them (``fast``). Stretches the
recorder lost (``/gaps``) and samples the link lost (``input_lost``) come
back as gaps: counted, marked, the time axis unshifted. Commands go nowhere
(counted): a replay is open loop, so with a controller on it shows what the
controller would have commanded, not what the plant would have done.
"""

import time

import numpy as np

from drivers.budget import Budget
from drivers.link import LinkDriver, Samples
from drivers.wire import BlockFormat, ChannelCoding
from hil import layout as names
from hil.recording_file import open_recording
from dsp.clock import monotonic_ns

BLOCK_SAMPLES = 10


def recorded_channels(layout, columns=None):
    """(recording column, link-frame channel) pairs a replay feeds back, for a rig's layout: the stacks'
    channels, then the spec sensors (those among the recording's ``columns``, every one when None; a
    recording made before the ring carried them has none, and they stay NaN)."""
    per_actuator = [(names.voltage(a), names.voltage(a)) for a in layout.actuators]
    per_actuator += [(names.current(a), names.current(a)) for a in layout.actuators]
    per_actuator += [(names.displacement("true", a), names.true_stack(a)) for a in layout.actuators]
    sensors = tuple((x.name, x.name) for x in layout.sensors if columns is None or x.name in columns)
    return (("speed_rpm", "speed_rpm"), ("angle_rad", "angle_rad"), ("zero_mark", "zero_mark")) + \
        tuple(per_actuator) + sensors


def filled_in(recorded, values):
    """time_s and the link-frame channels of ``recorded`` pairs whose ``values`` (samples, pairs) column holds
    a finite value somewhere (a link run's recording has NaN columns for the sensors its DAQ did not send)."""
    held = np.any(np.isfinite(values), axis=0) if values.shape[0] else np.zeros(len(recorded), dtype=bool)
    return ("time_s",) + tuple(frame for (_, frame), any_value in zip(recorded, held) if any_value)


def recorded_filled_channels(path, layout):
    """:func:`filled_in` of the recording at ``path`` (None when it lacks a column the replay needs): only the
    columns a DAQ may not have sent (the stacks' references, the spec sensors) are read; the stacks' voltages,
    currents and the encoder's channels, which every recording a replay takes holds, are not."""
    recording = open_recording(path)
    recording.require_rows()  # RecordingError (a ValueError) naming a file without rows
    recorded = recorded_channels(layout, recording.columns)
    if any(name not in recording.columns for name, _ in recorded):
        return None  # not a recording the replay takes: opening the driver says which column it lacks
    optional = {names.true_stack(a) for a in layout.actuators} | {x.name for x in layout.sensors}
    always = [pair for pair in recorded if pair[1] not in optional]
    maybe = [pair for pair in recorded if pair[1] in optional and pair[0] in recording.columns]
    values = recording.ticks(columns=[name for name, _ in maybe]) if maybe else np.zeros((0, 0))
    return ("time_s",) + tuple(frame for _, frame in always) + (filled_in(maybe, values)[1:] if maybe else ())


class ReplayDriver(LinkDriver):
    """``ReplayDriver(path, pace="original"|"fast")``; the rate is the recording's."""

    io_realtime = False  # no bus to serve; at --replay-pace fast its rx thread is CPU-bound

    wire = False  # its channels are the recording's columns, by their frame names, as recorded

    sync_at_start = False  # a file starts where it starts: every sample of it is the run's

    def __init__(self, path, layout, pace="original", rate_hz=None, **link_options):
        if pace not in ("original", "fast"):
            raise ValueError(f"replay pace must be original or fast, got {pace!r}")
        self.path = str(path)
        self.pace = pace
        self.recorded, self._rows, self._ticks, recorded_rate = self._load(self.path, layout)
        if rate_hz is not None and abs(rate_hz - recorded_rate) > 1e-9 * recorded_rate:
            raise ValueError(f"{self.path}: recorded at {recorded_rate:g} Hz, the loop runs at {rate_hz:g} Hz: "
                             "set [loop].rate_hz to the recording's rate")
        super().__init__(recorded_rate, layout, **link_options)
        self.wait_when_full = pace == "fast"
        self.commands_discarded = 0
        self._cursor = 0
        self._seq = 0
        self._started = None

    @classmethod
    def from_config(cls, config, layout, plant=None):
        d = config.driver
        options = cls.link_options(config, layout)
        return cls(d.recording, options.pop("layout"), pace=d.replay_pace, rate_hz=config.loop.rate_hz, **options)

    @staticmethod
    def _load(path, layout):
        """(recorded_channels pairs, values (samples, pairs), sample indices (samples,), rate Hz) of a file."""
        recording = open_recording(path)  # RecordingError (a ValueError) names what is wrong
        recording.require_rows()
        columns, ticks, rate = recording.columns, recording.ticks(), recording.rate_hz
        recorded = recorded_channels(layout, columns)
        recording.note_if_cut_short()
        missing = [name for name, _ in recorded if name not in columns]
        if missing:
            raise ValueError(f"{path}: the recording has no column {missing[0]!r} ({len(missing)} missing): made by "
                             "an rt-loop older than the replay driver, or on a rig with other actuators")
        keep = np.ones(ticks.shape[0], dtype=bool)
        if "input_lost" in columns:
            keep = ticks[:, columns.index("input_lost")] == 0
        index = np.round(ticks[keep, columns.index("time_s")] * rate).astype(np.int64)
        values = ticks[keep][:, [columns.index(name) for name, _ in recorded]]
        return recorded, values, index, rate

    def filled_channels(self):
        """The link-frame channels the recording holds a value of (in a row the link did not lose)."""
        return filled_in(self.recorded, self._rows)

    def _prepare(self):
        codings = tuple(ChannelCoding(frame, 1.0, 0.0) for _, frame in self.recorded)
        self.input_format = BlockFormat(codings, BLOCK_SAMPLES, crc=False)
        self.command_format = BlockFormat(tuple(ChannelCoding(name, 1.0, 0.0) for name in self.layout.command_channels),
                                          BLOCK_SAMPLES, crc=False)

    def _connect(self):
        self._started = time.monotonic()

    def _receive(self, timeout_s):
        if self._cursor >= self._ticks.size:
            time.sleep(timeout_s)
            return []
        start = self._cursor
        first = int(self._ticks[start])
        # one block: consecutive ticks only, so a recorded gap stays a gap
        stop = start + 1
        while stop < min(start + BLOCK_SAMPLES, self._ticks.size) and self._ticks[stop] == first + (stop - start):
            stop += 1
        values = self._rows[start:stop]  # shorter before a gap or at the end
        if self.pace == "original":
            due = self._started + (first - int(self._ticks[0]) + values.shape[0]) / self.rate_hz
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(min(delay, timeout_s))
                if time.monotonic() < due:
                    return []
        self._cursor = stop
        self._seq = (self._seq + 1) & 0xFFFF
        return [Samples(self._seq, first, values, monotonic_ns())]

    def _send(self, payload):
        self.commands_discarded += 1

    def _disconnect(self):
        """A file needs no release: it was read whole at construction."""

    def budget(self):
        return Budget("a file", 0.0, 1.0, "s per s")

    def describe(self):
        return f"replay of {self.path} ({self.pace})"
