"""Drivers whose samples travel in blocks over a bus: I/O threads between the bus and two SPSC rings.

::

    bus --> rx thread: decode, CRC, sequence --> input ring  --> compiled loop (rt.loop.run_link_loop)
    bus <-- tx thread: command blocks        <-- output ring <--

The rx thread decodes every block (:mod:`drivers.wire`), classifies it by
the DAQ's sample index (:mod:`drivers.sequence`) and pushes one input-ring
row per sample; a gap becomes rows marked lost, so the loop's tick stays the
DAQ's sample index and the recorded time axis never shifts. Duplicates, late
(reordered) and corrupted blocks are dropped and counted. A link fault
(bus-off, error-passive, a disconnect, a full transmit queue) sets the
shared fault code the loop latches; the rx thread then follows the
reconnect policy of :meth:`LinkDriver._recover`. The tx thread gathers the
loop's commands into blocks, one per input block, and records the latency
from the input block's arrival to its command block leaving (a log-binned
histogram, as the loop's).

The per-sample ``read``/``write`` of the driver contract run on the same
rings (Python consumes the input ring instead of the compiled loop).

Subclasses implement ``_prepare`` (the block formats), ``_connect``, ``_receive(timeout_s)`` (a list of
:class:`Received` and :class:`LinkEvent`), ``_send(payload)``, ``_disconnect``
and ``budget()``. The budget is checked between ``_prepare`` and ``_connect``.
"""

import threading
import time
from abc import abstractmethod
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from drivers.base import Driver, DriverInitError, DriverIOError, DriverTimeoutError
from drivers.budget import BudgetError, check
from drivers.dbc import check_against_layout
from drivers.sequence import DUPLICATE, GAP, LATE, BlockSequence, SequenceCounters
from drivers.wire import WireCrcError, WireError
from drivers import rings  # the rings' row layout, shared with rt.loop.run_link_loop
from dsp.histogram import HIST_BINS, histogram_bin, percentiles_us
from dsp.clock import monotonic_ns
from dsp.realtime import acquire_io_realtime

# The frame every link driver delivers is the link frame of hil.layout (the sim frame's channels): those the
# DAQ's block carries (a spec sensor as NAME_m, a force sensor NAME_n; a strain gauge also fills its stack's
# reference elongation), NaN in the others.


@dataclass
class Received:
    """One payload from the bus: the block's bytes and when they arrived (CLOCK_MONOTONIC ns)."""

    payload: bytes
    arrival_ns: int


@dataclass
class Samples:
    """Samples already decoded (the replay driver): the block's seq, first sample index, values (N, C)."""

    seq: int
    first_sample: int
    values: np.ndarray
    arrival_ns: int


@dataclass
class LinkEvent:
    """Something the bus reported. ``fault``: True if it must take the actuators to the safe state."""

    kind: str
    fault: bool = False
    detail: str = ""


@dataclass
class LinkCounters:
    """What the link saw besides the sequence accounting (:class:`drivers.sequence.SequenceCounters`)."""

    samples_received: int = 0
    blocks_skipped: int = 0  # whole blocks arrived but passed over to sync to the newest (before the loop ran)
    samples_skipped: int = 0
    sync_discarded: int = 0  # damaged or partial messages before the first whole block (joining mid-stream)
    syncs: int = 0
    crc_failures: int = 0
    malformed: int = 0
    input_overflows: int = 0
    command_blocks_sent: int = 0
    commands_unsent: int = 0
    send_failures: int = 0
    reconnects: int = 0
    events: dict = field(default_factory=dict)

    def as_dict(self):
        out = dict(self.__dict__)
        out["events"] = dict(self.events)
        return out


def _latency_bin(nanoseconds):
    return histogram_bin.py_func(max(int(nanoseconds), 0))


class LinkDriver(Driver):
    """Base of the bus drivers. ``rate_hz``: the DAQ's sample rate; ``layout``: the rig's
    :class:`hil.layout.RigLayout` (its link frame and commands); ``watchdog_s``: longest silence."""

    def __init__(self, rate_hz, layout, watchdog_s=0.1, ring_seconds=1.0, give_up_s=2.0, reconnect_s=5.0):
        super().__init__()
        if layout is None or not hasattr(layout, "link_channels"):
            raise DriverInitError(f"{type(self).__name__}: needs the rig's layout (hil.layout.RigLayout), got "
                                  f"{layout!r}")
        if not rate_hz > 0:
            raise DriverInitError(f"{type(self).__name__}: rate_hz must be > 0, got {rate_hz!r}")
        if not watchdog_s > 0:
            raise DriverInitError(f"{type(self).__name__}: watchdog_s must be > 0, got {watchdog_s!r}")
        self.rate_hz = float(rate_hz)
        self.watchdog_s = float(watchdog_s)
        self.give_up_s = float(give_up_s)
        self.reconnect_s = float(reconnect_s)
        self.ring_rows = max(int(ring_seconds * rate_hz), 64)
        self.input_format = None
        self.command_format = None
        self.layout = layout
        self.channels = layout.link_channels
        self.actuators = layout.n_actuators
        self.in_width = rings.IN_FRAME + len(self.channels)
        self.counters = LinkCounters()
        self.fault_reason = None
        self.io_privileges = {}  # per I/O thread, what dsp.realtime.acquire_io_realtime got
        self.latency = np.zeros(HIST_BINS, dtype=np.int64)
        self.latency_max_ns = 0
        self.wait_when_full = False  # replay: wait for the loop instead of counting an overflow
        self.gap_log = deque(maxlen=100_000)  # (first lost sample index, samples lost) of the latest gaps
        self._threads = []
        self._running = threading.Event()
        self._sequence = None  # drivers.sequence.BlockSequence, made at open (it needs the block length)
        self._read_position = 0
        self._last_index = None  # the sample read last through read() (write() answers it)
        self._last_arrival = 0
        self._last_angle = None  # encoder angle and speed of the newest sample: lost ones advance from them
        self._last_speed = 0.0
        self._synced = False
        self._pending_sync = None  # the sync just made, logged when its block is taken
        self._passed_over = set()  # first sample indices of the blocks the current sync passed over
        self._newest_waiting = None  # before the sync: the newest whole block, (seq, first, values, arrival ns)
        self._drained_ns = None  # when the backlog was read (the loop had started)
        self._last_take_ns = None  # arrival of the newest block taken (a longer silence than the watchdog resyncs)
        self._sync_skipped_from = 0  # samples_skipped when the current sync began
        self.sync_log = deque(maxlen=100)  # per sync: where the run (re)started, what was skipped and lost

    @staticmethod
    def link_options(config, layout):
        """The keyword arguments every link driver takes from a rig config: watchdog, give-up and reconnect
        times ([driver]), the rings' length ([loop].ring_seconds) and the rig's layout."""
        d = config.driver
        return {"watchdog_s": d.watchdog_ms / 1e3, "give_up_s": d.give_up_s, "reconnect_s": d.reconnect_s,
                "ring_seconds": config.loop.ring_seconds, "layout": layout}

    def filled_channels(self):
        """The link-frame channels the DAQ's blocks fill (their block targets) and time_s (from the index)."""
        if self.input_format is None:
            self._prepare()
        filled = [target for name in self.input_format.names
                  for target in self.layout.block_target(name, wire=self.wire)]
        return ("time_s",) + tuple(filled)

    def _full_scale_marks(self):
        """[(block column, in-ring column, lowest value, highest value)] of every spec sensor column a block
        fills from a count: a full-scale count is a clipped reading, not a value (:meth:`_take` makes it NaN).
        The stacks' channels are not marked (the loop's plausibility screen refuses theirs), nor a strain
        gauge's reference elongation (it clips at a stop ramp's 0 V end, see hil.plausibility)."""
        if not self.wire:
            return []
        sensors = {x.name for x in self.layout.sensors}
        bits = 8 * self.input_format.count_bytes
        low_count, high_count = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
        marks = []
        for k, column in zip(self._block_columns, self._frame_columns):
            if self.channels[column - rings.IN_FRAME] in sensors:
                coding = self.input_format.channels[k]
                ends = sorted((coding.offset + coding.scale * float(low_count),
                               coding.offset + coding.scale * float(high_count)))
                marks.append((int(k), int(column), ends[0], ends[1]))
        return marks

    # -- the rings the compiled loop shares --------------------------------------------------------
    @staticmethod
    def _ring_arrays(rows, in_width, out_width):
        """(in_data, in_counter, out_data, out_counter, link) zeroed."""
        return (np.zeros((rows, in_width)), np.zeros(1, dtype=np.int64), np.zeros((rows, out_width)),
                np.zeros(1, dtype=np.int64), np.zeros(rings.LINK_SIZE, dtype=np.int64))

    def _make_rings(self):
        (self.in_data, self.in_counter, self.out_data, self.out_counter,
         self.link) = self._ring_arrays(self.ring_rows, self.in_width, rings.out_width(self.actuators))
        self._out_position = 0

    @classmethod
    def kernel_ring_prototypes(cls):
        """Empty arrays of :meth:`kernel_rings`' types (numba's signature of them), without opening: the loop
        can be compiled before the I/O threads start (rt.build), so a cold compile does not let a streaming
        source fill the input ring before the first tick."""
        return cls._ring_arrays(0, 1, 1)

    def kernel_rings(self):
        """(in_data, in_counter, out_data, out_counter, link) for :func:`rt.loop.run_link_loop`."""
        self._require_open("hand its rings to the loop")
        return self.in_data, self.in_counter, self.out_data, self.out_counter, self.link

    # -- Driver template --------------------------------------------------------------------------
    def check_configuration(self):
        """What :meth:`open` refuses before touching the bus (DriverInitError): the link's blocks against the rig
        and its budget. rt.build calls it before the loop compiles, so a refusal comes at once."""
        self._prepare()
        if self.input_format is None or self.command_format is None:
            raise DriverInitError(f"{type(self).__name__}: _prepare must set input_format and command_format")
        try:
            check_against_layout(self.input_format, self.command_format, self.layout, wire=self.wire)
        except WireError as error:
            raise DriverInitError(f"{type(self).__name__}: the link's blocks do not fit the rig: {error}") from None
        try:  # before touching the bus: a configuration the link cannot carry is refused up front
            check(self.budget())
        except BudgetError as error:
            raise DriverInitError(f"{type(self).__name__}: the link cannot carry this configuration: {error}") from None

    def _open(self):
        self._make_rings()
        self.check_configuration()
        self._connect()
        self._block_columns, self._frame_columns = self._column_map(self.input_format.names)
        self._clip_marks = self._full_scale_marks()
        self._sequence = BlockSequence(self.input_format.samples)
        self._running.set()
        # the compiled clock the I/O threads stamp with, loaded here: loaded in a thread while this one types
        # the loop's arguments (numba.typeof), numba's type registry changed under it ("dictionary changed
        # size during iteration", seen beside a busy process)
        monotonic_ns()
        self._threads = [threading.Thread(target=self._rx_loop, name=f"{type(self).__name__}-rx", daemon=True),
                         threading.Thread(target=self._tx_loop, name=f"{type(self).__name__}-tx", daemon=True)]
        for thread in self._threads:
            thread.start()

    def _close(self):
        self._running.clear()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads = []
        self._disconnect()

    def _read(self):
        """The next received sample (lost ones skipped), waiting at most ``watchdog_s``."""
        # before the first sample, waiting for a DAQ (and the sync) is no fault until the give-up time
        deadline = time.monotonic() + (self.watchdog_s if self._last_index is not None else
                                       max(self.watchdog_s, self.give_up_s))
        self.link[rings.L_STARTED] = 1  # Python takes the samples now: the rx thread syncs to the newest block
        while True:
            if self.link[rings.L_FAULT] != 0:
                raise DriverIOError(f"{type(self).__name__}: link fault: {self.fault_reason}")
            if self._read_position < self.in_counter[0]:
                row = self.in_data[self._read_position % self.ring_rows].copy()
                self._read_position += 1
                self.link[rings.L_IN_CONSUMED] = self._read_position
                if row[rings.IN_LOST] != 0:
                    continue
                self._last_index = int(row[rings.IN_INDEX])
                self._last_arrival = int(row[rings.IN_ARRIVAL])
                return row[rings.IN_FRAME:]
            if time.monotonic() > deadline:
                waited = self.watchdog_s if self._last_index is not None else max(self.watchdog_s, self.give_up_s)
                raise DriverTimeoutError(f"{type(self).__name__}: no sample within {waited:g} s")
            time.sleep(0.0002)

    def _write(self, command_v):
        """The command answering the sample read last."""
        if self._last_index is None:
            raise DriverIOError(f"{type(self).__name__}: write before the first read: a command answers a sample")
        row = np.concatenate(([self._last_index, self._last_arrival], command_v))
        self.out_data[self.out_counter[0] % self.ring_rows] = row
        self.out_counter[0] += 1

    # -- the subclass's part ----------------------------------------------------------------------
    @abstractmethod
    def _prepare(self):
        """Set ``input_format`` and ``command_format`` (no I/O yet)."""

    @abstractmethod
    def _connect(self):
        """Open the bus or connection."""

    @abstractmethod
    def _receive(self, timeout_s):
        """What arrived within ``timeout_s``: a list of :class:`Received`, :class:`Samples` and :class:`LinkEvent`."""

    @abstractmethod
    def _send(self, payload):
        """Put one command block's bytes on the bus (raise on failure: a link fault)."""

    @abstractmethod
    def _disconnect(self):
        """Release the bus or connection."""

    @abstractmethod
    def budget(self):
        """The :class:`drivers.budget.Budget` of this link and configuration."""

    def _recover(self):
        """Reconnect policy after a fault, on the rx thread: True once a new connection is open. The
        default does nothing and takes blocks again when they flow (a CAN controller restarts itself);
        the serial driver reopens its connection."""
        return False

    # -- rx ---------------------------------------------------------------------------------------
    def _column_map(self, names):
        """(block columns, in-ring columns): block channel ``names[k]`` fills every link-frame channel its
        hil.layout.RigLayout.block_target names (a strain gauge: its sensor column and its stack's reference)."""
        frame = {name: i for i, name in enumerate(self.channels)}
        sources, columns = [], []
        for k, name in enumerate(names):
            targets = self.layout.block_target(name, wire=self.wire)
            if not targets:
                raise DriverInitError(f"{type(self).__name__}: block channel {name!r} has no place in the frame "
                                      f"(frame channels: {', '.join(self.channels)}; spec sensors as NAME_m, a "
                                      "force sensor as NAME_n)")
            for target in targets:
                sources.append(k)
                columns.append(rings.IN_FRAME + frame[target])
        return np.array(sources, dtype=np.int64), np.array(columns, dtype=np.int64)

    wire = True  # block channels go by their wire names (hil.layout.RigLayout.block_target); the replay's do not
    sync_at_start = True  # a bus DAQ streams from power-on; the replay's file starts where it starts
    backlog_quiet = 0.5  # block periods without a block that end a backlog (SerialDriver: a pty's pauses)

    # a bus's I/O threads run SCHED_FIFO where granted (a busy host must not hold the blocks back); the replay
    # driver's have no bus to serve, and at --replay-pace fast its rx thread is CPU-bound
    io_realtime = True

    def _io_setup(self, thread):
        if self.io_realtime:
            self.io_privileges[thread] = acquire_io_realtime()

    def _rx_loop(self):
        self._io_setup("rx")
        while self._running.is_set():
            try:
                items = self._receive(0.05)
            except Exception as error:  # noqa: BLE001 - any failure of the bus is a link fault, never a dead thread
                items = [LinkEvent("receive_failed", fault=True, detail=str(error))]
            if self._synced and self._last_take_ns is not None and self._resyncs_now(items):
                self._synced, self._drained_ns = False, None
                self._sync_skipped_from = self.counters.samples_skipped
            if self.sync_at_start and not self._synced:
                items = self._sync(items)
            for item in items:
                if isinstance(item, LinkEvent):
                    self._on_event(item)
                elif isinstance(item, Samples):
                    self._take(item.seq, item.first_sample, item.values, item.arrival_ns)
                else:
                    self._on_block(item)

    def _resyncs_now(self, items):
        """True when blocks arrive after a silence longer than the watchdog: the rig PC (its process stopped,
        descheduled) or the line was silent, and what queued meanwhile is a backlog to skip, as at start.
        Arrival times, not the time of taking: a stop that falls while a read's blocks are being taken
        must not hide the silence after them."""
        arrivals = [item.arrival_ns for item in items if isinstance(item, Received)]
        return (self.sync_at_start and self.link[rings.L_STARTED] == 1 and bool(arrivals)
                and min(arrivals) - self._last_take_ns > self.watchdog_s * 1e9)

    def _sync(self, items):
        """Joining a DAQ that is already streaming, on the rx thread; the items to process now are returned.

        Until the loop has started, only the newest whole block is kept. Once it runs, whatever the bus still
        holds is read at once (the backlog: a pty's buffer, a socket's queue) and the run begins at the
        first block that arrives after it, fresh from the DAQ; a DAQ that sends nothing new within 150 ms
        (lockstep: it waits for the answer to the newest one) is joined at the newest block of the backlog. Every block passed over is counted (``blocks_skipped``, ``samples_skipped``);
        damaged or partial messages before the first whole one (a line joined mid-message) are
        ``sync_discarded``, not CRC failures. The bus's other events pass through."""
        started = bool(self.link[rings.L_STARTED])
        backlog = started and self._drained_ns is None
        if backlog:
            # the backlog flows without pause, a live DAQ pauses between blocks: the backlog ends at the first
            # quiet spell of ``backlog_quiet`` block periods (never reading for more than a second)
            quiet_s = self.backlog_quiet * self.input_format.samples / self.rate_hz
            items = list(items)
            until = monotonic_ns() + 1_000_000_000
            while self._running.is_set() and monotonic_ns() < until:
                try:
                    more = self._receive(quiet_s)
                except Exception as error:  # noqa: BLE001 - as in _rx_loop: a link fault, never a dead thread
                    more = [LinkEvent("receive_failed", fault=True, detail=str(error))]
                if not more:
                    break
                items.extend(more)
                if any(isinstance(item, LinkEvent) and item.fault for item in more):
                    break
        keep, fresh = [], None
        for item in items:
            if isinstance(item, LinkEvent):
                if item.kind in ("crc_failure", "bad_data"):
                    self.counters.sync_discarded += 1
                else:
                    keep.append(item)
                continue
            try:
                block = (*self.input_format.decode(item.payload[:self.input_format.size_bytes]), item.arrival_ns)
            except WireError:
                self.counters.sync_discarded += 1
                continue
            if not started or backlog:
                self._pass_over(self._newest_waiting)
                self._newest_waiting = block
            else:
                self._pass_over(fresh)
                fresh = block
        now = monotonic_ns()
        if backlog:
            self._drained_ns = now
            return keep
        if not started:
            return keep
        if fresh is not None:
            self._pass_over(self._newest_waiting)
            chosen = fresh
        elif self._newest_waiting is not None and now - self._drained_ns > self._sync_wait_ns:
            chosen = self._newest_waiting
        else:
            return keep
        if chosen[1] in self._passed_over:  # a copy of the block it starts at was counted passed over
            self.counters.blocks_skipped -= 1
            self.counters.samples_skipped -= chosen[2].shape[0]
        self._newest_waiting = None
        self._passed_over = set()
        self._synced = True
        self.counters.syncs += 1
        self._pending_sync = {"first_sample": int(chosen[1]),
                              "samples_skipped": self.counters.samples_skipped - self._sync_skipped_from}
        # latency counts from the sync: a block of the backlog may have waited for the loop to start
        keep.append(Samples(chosen[0], chosen[1], chosen[2], chosen[3] if chosen is fresh else now))
        return keep

    # How long the sync waits for a fresh block after the backlog before it starts at the backlog's newest:
    # longer than a lockstep DAQ waits for an answer (100 ms by default) before it sends again. Starting at
    # the backlog's newest while a live DAQ's next block is merely late would put the blocks it could not
    # send meanwhile (its line was full) right after the start, as lost samples.
    _sync_wait_ns = 150_000_000

    def _pass_over(self, block):
        """Count a block the sync passes over, once per sample index: copies of it (a lockstep DAQ's offers,
        duplicates) are not samples skipped again."""
        if block is not None and block[1] not in self._passed_over:
            self._passed_over.add(block[1])
            self.counters.blocks_skipped += 1
            self.counters.samples_skipped += block[2].shape[0]

    def _on_event(self, event):
        if event.kind == "crc_failure":
            self.counters.crc_failures += 1
            return
        self.counters.events[event.kind] = self.counters.events.get(event.kind, 0) + 1
        if event.fault:
            self._fault(f"{event.kind}: {event.detail}" if event.detail else event.kind)
            if self._running.is_set() and self._recover():
                self.counters.reconnects += 1

    def _fault(self, reason):
        if self.fault_reason is None:
            self.fault_reason = reason
        self.link[rings.L_FAULT] = 1

    def _on_block(self, received):
        try:
            seq, first, values = self.input_format.decode(received.payload[:self.input_format.size_bytes])
        except WireCrcError:
            self.counters.crc_failures += 1
            return
        except WireError:
            self.counters.malformed += 1
            return
        self._take(seq, first, values, received.arrival_ns)

    def _take(self, seq, first, values, arrival_ns):
        """Account one decoded block and push its samples (after rows marking any gap before it)."""
        verdict, lost = self._sequence.accept(seq, first, values.shape[0])  # counts gaps, duplicates, late
        if verdict in (DUPLICATE, LATE):
            return
        self._last_take_ns = arrival_ns  # the arrival of the newest block taken
        samples = values.shape[0]
        first_index = self._sequence.next_sample - samples  # unwrapped
        if verdict == GAP:
            self.gap_log.append((first_index - lost, lost))
        jump = 0
        sync, self._pending_sync = self._pending_sync, None
        if sync is not None:
            sync["samples_lost"] = 0
            self.sync_log.append(sync)
        if sync is not None and len(self.sync_log) > 1:
            # a resync after a silence: the samples passed over arrived and were skipped, not lost; the loop
            # gets one row marking the gap (its tick jumps to the DAQ's index), not a held row per sample
            skipped = sync["samples_skipped"]
            if verdict == GAP:
                self._sequence.counters.samples_lost -= min(skipped, lost)
                sync["samples_lost"] = max(lost - skipped, 0)  # sent while the rig PC was away, never arrived
                jump, lost = lost - 1, 1
        elif lost > self.ring_rows - 1 - samples:
            # more lost samples than the input ring holds: not a gap to bridge but a DAQ that restarted
            # or jumped; say so, and do not fill memory with rows nobody can act on
            self._fault(f"the DAQ's sample index jumped ahead by {lost} samples (more than the input ring's "
                        f"{self.ring_rows})")
            lost = 0
        rows = np.full((lost + samples, self.in_width), np.nan)
        indices = np.arange(first_index - lost, first_index + samples)
        rows[:, rings.IN_INDEX] = indices
        rows[:, rings.IN_ARRIVAL] = arrival_ns
        rows[:, rings.IN_LOST] = 0.0
        rows[:lost, rings.IN_LOST] = 1.0
        rows[lost:, self._frame_columns] = values[:, self._block_columns]
        for k, column, low, high in self._clip_marks:
            clipped = (values[:, k] <= low) | (values[:, k] >= high)
            if clipped.any():
                rows[lost:, column][clipped] = np.nan
                self.counters.events["sensor_full_scale"] = (self.counters.events.get("sensor_full_scale", 0)
                                                             + int(clipped.sum()))
        frame = self.layout.link_frame
        rows[:, rings.IN_FRAME + frame.time] = indices / self.rate_hz
        if lost and self._last_angle is not None:
            # held samples advance on the last known speed, so the loop's phase reference stays right
            step = 2 * np.pi * self._last_speed / 60.0 / self.rate_hz
            advance = step * (jump + np.arange(1, lost + 1))  # a resync's marking row: past the whole gap
            rows[:lost, rings.IN_FRAME + frame.angle] = (self._last_angle + advance) % (2 * np.pi)
        self._last_angle = rows[-1, rings.IN_FRAME + frame.angle]
        self._last_speed = rows[-1, rings.IN_FRAME + frame.speed]
        self.counters.samples_received += samples
        self._push(rows)

    def _push(self, rows):
        while True:
            free = self.ring_rows - 1 - (int(self.in_counter[0]) - int(self.link[rings.L_IN_CONSUMED]))
            if free >= rows.shape[0]:
                break
            if not self.wait_when_full or not self._running.is_set():
                self.counters.input_overflows += 1
                self._fault("input ring overflow: the loop fell behind the link")
                return
            time.sleep(0.0005)
        start = int(self.in_counter[0])
        slots = np.arange(start, start + rows.shape[0]) % self.ring_rows
        self.in_data[slots] = rows
        self.in_counter[0] = start + rows.shape[0]  # publish after the rows (x86-64 keeps stores in order)

    # -- tx ---------------------------------------------------------------------------------------
    def _tx_loop(self):
        samples = self.command_format.samples
        pending = []
        seq = 0
        self._io_setup("tx")
        while self._running.is_set():
            end = int(self.out_counter[0])
            if self._out_position == end:
                time.sleep(0.0001)
                continue
            rows = self.out_data[np.arange(self._out_position, end) % self.ring_rows].copy()
            self._out_position = end
            for row in rows:
                if pending and int(row[rings.OUT_INDEX]) != int(pending[-1][rings.OUT_INDEX]) + 1:
                    self.counters.commands_unsent += len(pending)  # a block the loop did not finish
                    pending = []
                pending.append(row)
                if len(pending) == samples:
                    block = np.array(pending)
                    pending = []
                    self._send_block(block, seq)
                    seq = (seq + 1) & 0xFFFF

    def _send_block(self, block, seq):
        first = int(block[0, rings.OUT_INDEX])
        try:
            payload = self.command_format.encode(block[:, rings.OUT_COMMAND:], seq, first)
            self._send(payload)
        except WireError as error:
            self.counters.commands_unsent += block.shape[0]
            self._fault(f"command not representable: {error}")
            return
        except Exception as error:  # noqa: BLE001 - a full queue, a dead port: the link has failed
            self.counters.send_failures += 1
            self._fault(f"send failed: {error}")
            return
        self.counters.command_blocks_sent += 1
        latency = monotonic_ns() - int(block[-1, rings.OUT_ARRIVAL])
        self.latency[_latency_bin(latency)] += 1
        self.latency_max_ns = max(self.latency_max_ns, latency)

    # -- reporting --------------------------------------------------------------------------------
    def summary(self):
        """The ``link`` key of rt-loop's summary."""
        p50, p99, p999 = percentiles_us(self.latency, (0.5, 0.99, 0.999), max_us=self.latency_max_ns / 1e3)
        return {
            "driver": type(self).__name__, "link": self.describe(), "rate_hz": self.rate_hz,
            "samples_per_block": self.input_format.samples if self.input_format else None,
            "budget_utilisation": round(self.budget().utilisation, 4) if self.input_format else None,
            **self.counts(),
            "fault": self.fault_reason,
            "io_rt_privileges": dict(self.io_privileges),
            "sync_log": list(self.sync_log),
            "latency_us": {"p50": p50, "p99": p99, "p99_9": p999, "max": self.latency_max_ns / 1e3,
                           "blocks": int(self.latency.sum())},
        }

    def counts(self):
        """Every counter of the link: blocks taken, samples lost in gaps, duplicates, late, CRC failures, ..."""
        sequence = self._sequence.counters if self._sequence is not None else SequenceCounters()
        return {"blocks_received": sequence.blocks_in_order + sequence.gaps, "samples_lost": sequence.samples_lost,
                "gaps": sequence.gaps, "duplicates": sequence.duplicates, "late": sequence.late,
                **self.counters.as_dict()}

    def describe(self):
        return type(self).__name__
