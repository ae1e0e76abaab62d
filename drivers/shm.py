"""The ``shm`` driver: samples from a DAQ process through shared memory, one per tick, at 10 kHz.

    rt-fake-daq --link shm --pace realtime          # the DAQ: creates /dev/shm/rotorsense, streams
    rt-loop --driver shm --controller fxlms           # the rig PC: attaches, runs, leaves

A DAQ card's or an EtherCAT master's own process (C, a vendor SDK) writes
each sample into a memory-mapped segment (drivers.shm_layout; the C side is
``drivers/rotorsense_shm.h``) and takes the command blocks the rig PC writes
back. There is no I/O thread: the compiled loop (rt.shm_loop.run_shm_loop)
reads and writes the rings itself. ``read``/``write`` (the driver contract,
for Python callers) work on the same rings: ``read`` joins at the newest
sample, then returns every sample in order, counting what was lost, and
resyncs to the newest after the caller was away longer than the watchdog, as
the compiled loop does (the loop also latches the link fault then).

The driver checks at open that the segment is this rig's (layout version,
the contract hash of rate and channels) and that no other rig PC reads it.
"""

import os
import time

import numpy as np

from drivers import shm_layout as sl
from drivers import shm_ring as sr
from drivers.base import Driver, DriverInitError, DriverIOError, DriverTimeoutError
from dsp.histogram import HIST_BINS, percentiles_us


class ShmDriver(Driver):
    """``ShmDriver(rate_hz, layout, path, watchdog_s, give_up_s)``; ``layout``: the rig's hil.layout.RigLayout."""

    compiled_loop = "shm"  # rt.build runs rt.shm_loop.run_shm_loop with kernel_rings()

    def __init__(self, rate_hz, layout, path=sl.DEFAULT_PATH, watchdog_s=0.1, give_up_s=2.0):
        super().__init__()
        if layout is None or not hasattr(layout, "link_channels"):
            raise DriverInitError(f"ShmDriver: needs the rig's layout (hil.layout.RigLayout), got {layout!r}")
        if not rate_hz > 0:
            raise DriverInitError(f"ShmDriver: rate_hz must be > 0, got {rate_hz!r}")
        if not watchdog_s > 0:
            raise DriverInitError(f"ShmDriver: watchdog_s must be > 0, got {watchdog_s!r}")
        self.rate_hz = float(rate_hz)
        self.layout = layout
        self.path = os.fspath(path)
        self.watchdog_s = float(watchdog_s)
        self.give_up_s = float(give_up_s)
        self.segment = None
        self.reader = np.zeros(sr.READER_COUNTERS, dtype=np.int64)
        self.reader[sr.R_FIRST_SAMPLE] = -1
        self.sync_log = np.zeros((sr.SYNC_LOG_ROWS, 3), dtype=np.int64)
        self.latency = np.zeros(HIST_BINS, dtype=np.int64)
        self._next_k = 0
        self._expected = -1
        self._last = None  # (index, DAQ stamp ns) of the sample read() returned last
        self._resync_skipped = -1  # >= 0: a resync passed over this many blocks; the next sample follows it
        self._returned_ns = 0  # when read() last returned a sample (monotonic ns)
        self._values = np.zeros(len(layout.link_channels))
        self._meta = np.zeros(2, dtype=np.int64)

    @classmethod
    def from_config(cls, config, layout, plant=None):
        d = config.driver
        return cls(config.loop.rate_hz, layout, path=d.shm_path, watchdog_s=d.watchdog_ms / 1e3, give_up_s=d.give_up_s)

    # -- Driver template --------------------------------------------------------------------------
    def _open(self):
        # a DAQ that has not made its segment yet is waited for up to the give-up time, as a DAQ that has not
        # started streaming is; a segment of another rig, or one already read, is refused at once
        sr.warm()  # before the segment: no compile between the first samples
        deadline = time.monotonic() + self.give_up_s
        while True:
            try:
                self.segment = sl.attach(self.path, self.layout, self.rate_hz)
                break
            except sl.ShmLayoutError as error:
                if isinstance(error, sl.ShmNotReadyError) and time.monotonic() < deadline:
                    time.sleep(0.01)
                    continue
                raise DriverInitError(f"ShmDriver: {error}") from None
        self.channels = self.layout.link_channels
        self.actuators = self.layout.n_actuators
        h = self.segment.header
        h[sl.H_READER_PID] = os.getpid()
        h[sl.H_READER_STATE] = sl.READER_ATTACHED

    def _close(self):
        if self.segment is not None:
            self.segment.header[sl.H_READER_STATE] = sl.READER_LEFT
            self.segment.close()  # unmaps and drops the reader's lock

    def kernel_rings(self):
        """The arguments of rt.shm_loop.run_shm_loop before the loop's own: the segment's rings, the reader's
        counters, its sync log and latency histogram."""
        self._require_open("hand its rings to the loop")
        return (*self.segment.rings(), self.reader, self.sync_log, self.latency)

    def _read(self):
        """The next sample in the DAQ's order (lost ones skipped), joining at the newest at the first call and
        again when the oldest unread sample is older than the watchdog (the caller was away: counted as a
        sync, the samples passed over skipped, those the DAQ never wrote lost)."""
        h = self.segment.header
        h[sl.H_READER_STATE] = sl.READER_RUNNING
        called_ns = time.monotonic_ns()
        h[sl.H_READER_HEARTBEAT_NS] = called_ns
        started = self._expected >= 0
        # away longer than the watchdog since the last sample returned: the ring may have been lapped meanwhile,
        # so the oldest slot's stamp cannot tell
        away = started and called_ns - self._returned_ns > self.watchdog_s * 1e9
        deadline = time.monotonic() + (self.watchdog_s if started else max(self.watchdog_s, self.give_up_s))
        while True:
            newest = sr.published(h, sl.H_IN_PUBLISHED)
            if self._next_k == 0 and newest > 0:
                self._next_k = newest
                skipped = min(newest - 1, self.segment.geometry.in_slots - 1)
                self.reader[sr.R_SKIPPED] += skipped
                self.reader[sr.R_SYNCS] = sr.sync_log_append(self.sync_log, self.reader[sr.R_SYNCS], 0, skipped, 0)
            elif started and newest >= self._next_k and (away or time.monotonic_ns() - sr.slot_stamp(
                    self.segment.in_i64, self._next_k) > self.watchdog_s * 1e9):
                self._resync_skipped = newest - self._next_k
                self.reader[sr.R_SKIPPED] += self._resync_skipped
                self._next_k = newest
                away = False
            elif self._next_k and newest - self._next_k >= self.segment.geometry.in_slots - 1:
                lapped = newest - self.segment.geometry.in_slots + 2
                self.reader[sr.R_OVERWRITTEN] += lapped - self._next_k
                self._next_k = lapped
            if self._next_k and newest >= self._next_k:
                status = sr.read_slot(self.segment.in_i64, self.segment.in_f64, self._next_k, self._values, self._meta)
                self._next_k += 1
                if status != sr.READ_OK:
                    self.reader[sr.R_TORN if status == sr.READ_TORN else sr.R_OVERWRITTEN] += 1
                    continue
                index, stamp = int(self._meta[0]), int(self._meta[1])
                if self._expected >= 0 and index < self._expected:
                    self.reader[sr.R_DUPLICATES] += 1
                    continue
                if self._expected < 0:
                    self.reader[sr.R_FIRST_SAMPLE] = index
                    self.sync_log[(self.reader[sr.R_SYNCS] - 1) % sr.SYNC_LOG_ROWS, 0] = index
                elif self._resync_skipped >= 0:  # the first sample after a resync
                    unwritten = max(index - self._expected - self._resync_skipped, 0)
                    self.reader[sr.R_LOST] += unwritten
                    self.reader[sr.R_SYNCS] = sr.sync_log_append(self.sync_log, self.reader[sr.R_SYNCS], index,
                                                                 self._resync_skipped, unwritten)
                elif index > self._expected:
                    self.reader[sr.R_GAPS] += 1
                    self.reader[sr.R_LOST] += index - self._expected
                self._resync_skipped = -1
                self._expected = index + 1
                self.reader[sr.R_NEXT_INDEX] = self._expected
                self.reader[sr.R_RECEIVED] += 1
                self._last = (index, stamp)
                frame = self._values.copy()
                frame[self.layout.link_frame.time] = index / self.rate_hz
                self._returned_ns = time.monotonic_ns()
                return frame
            if h[sl.H_WRITER_STATE] == sl.WRITER_ENDED:
                raise DriverIOError(f"ShmDriver: the DAQ ended its stream in {self.path}")
            if time.monotonic() > deadline:
                waited = self.watchdog_s if started else max(self.watchdog_s, self.give_up_s)
                raise DriverTimeoutError(f"ShmDriver: no sample within {waited:g} s")
            time.sleep(0.0001)

    def _write(self, command_v):
        """The command answering the sample read last."""
        if self._last is None:
            raise DriverIOError("ShmDriver: write before the first read: a command answers a sample")
        h = self.segment.header
        k = int(h[sl.H_OUT_PUBLISHED]) + 1
        sr.write_slot(self.segment.out_i64, self.segment.out_f64, k, self._last[0], self._last[1], command_v, True)
        sr.publish(h, sl.H_OUT_PUBLISHED, k)
        self.reader[sr.R_COMMANDS] += 1

    # -- reporting --------------------------------------------------------------------------------
    ENDED = {sr.ENDED_RUNNING: None, sr.ENDED_TICKS: "ticks", sr.ENDED_STOP: "stopped",
             sr.ENDED_WRITER: "the DAQ ended its stream", sr.ENDED_SILENCE: "no sample for the give-up time"}

    def counts(self):
        """Every counter of the reader (docs/drivers.md, "Shared memory")."""
        r = self.reader
        return {"blocks_received": int(r[sr.R_RECEIVED]), "samples_received": int(r[sr.R_RECEIVED]),
                "samples_lost": int(r[sr.R_LOST]), "gaps": int(r[sr.R_GAPS]), "jumps": int(r[sr.R_JUMPS]),
                "duplicates": int(r[sr.R_DUPLICATES]), "torn": int(r[sr.R_TORN]),
                "overwritten": int(r[sr.R_OVERWRITTEN]), "samples_skipped": int(r[sr.R_SKIPPED]),
                "syncs": int(r[sr.R_SYNCS]), "command_blocks_sent": int(r[sr.R_COMMANDS]),
                "first_sample": int(r[sr.R_FIRST_SAMPLE]), "next_sample": int(r[sr.R_NEXT_INDEX])}

    def summary(self):
        """The ``link`` key of rt-loop's summary."""
        maximum_us = self.reader[sr.R_LATENCY_MAX_NS] / 1e3
        p50, p99, p999 = percentiles_us(self.latency, (0.5, 0.99, 0.999), max_us=maximum_us)
        syncs = int(self.reader[sr.R_SYNCS])
        rows = [self.sync_log[i % sr.SYNC_LOG_ROWS] for i in range(max(0, syncs - sr.SYNC_LOG_ROWS), syncs)]
        ended = self.ENDED[int(self.reader[sr.R_ENDED])]
        return {
            "driver": "ShmDriver", "link": f"shared memory {self.path}", "rate_hz": self.rate_hz,
            "samples_per_block": 1, **self.counts(),
            "fault": ended if ended in (self.ENDED[sr.ENDED_WRITER], self.ENDED[sr.ENDED_SILENCE]) else None,
            "ended": ended,
            "sync_log": [{"first_sample": int(r[0]), "samples_skipped": int(r[1]), "samples_lost": int(r[2])}
                         for r in rows],
            "latency_us": {"p50": p50, "p99": p99, "p99_9": p999, "max": maximum_us,
                           "blocks": int(self.latency.sum())},
        }

    def describe(self):
        return f"shared memory {self.path}"
