"""The fake DAQ's shared-memory link: the HIL plant written into a segment sample by sample, compiled.

At 10 kHz per sample a Python loop per sample cannot keep a DAQ's clock, so
the whole DAQ runs in one nogil compiled function (:func:`run_shm_daq`) on a
thread of its own, as the DAQ process of a real rig does: per sample it takes
the command blocks the rig PC published, applies the one answering sample
``s - command_delay`` (holding the last when it is missing), steps the plant,
and writes sample ``s`` as the fault plan says. Two clocks, as
:class:`hil.daq.FakeDaq`'s:

- ``lockstep``: after writing sample s it waits for the command answering it
  (up to the command watchdog, once a rig PC has answered; before that it
  waits as long as it takes: the slot stays readable, so a rig PC joining
  later starts at it);
- ``realtime``: sample s is written at ``start + s / rate`` on CLOCK_MONOTONIC.

Faults by sample number (one sample per block): drop (the index skips),
duplicate (the block written twice), reorder (swapped with the next),
corrupt (published torn: its end stamp never written), spike (one value of
that sample replaced: shared memory carries float64, so it arrives as written,
unclipped), stall (realtime: no
sample written for ``stall_s``, the plant's clock goes on, so those samples
are lost; lockstep: a pause). No command for the command watchdog: every
stack slews to the offset (the DAQ's safe state) until commands come again.
A command arriving after the sample it was due at is counted late; a sample
stepped without its command while a rig PC runs, missing (the last one held);
the amplifier slews at the rig's limit (:func:`hil.daq.slewed_v`).
"""

import threading
import time

import numpy as np
from numba import njit

from drivers import shm_layout as sl
from drivers import shm_ring as sr
from dsp.clock import monotonic_ns, sleep_until_ns, wait_until_ns
from dsp.realtime import acquire_realtime
from hil.daq import FaultPlan, slewed_v
from hil.plant import Plant, plant_step_arrays

# params (int64)
P_LOCKSTEP, P_PERIOD_NS, P_SPIN_NS, P_SAMPLES, P_DELAY, P_WATCHDOG_NS, P_PEER_GONE_NS, P_DROP_EVERY, \
    P_DUPLICATE_EVERY, P_REORDER_EVERY, P_CORRUPT_EVERY, P_STALL_AT, P_STALL_NS, P_SPIKE_AT, P_SPIKE_COLUMN, \
    P_SPIKE_BITS = range(16)
PARAMS_SIZE = 16  # P_SPIKE_BITS: the spike's float64 value, its bits
# counters (int64): blocks published, samples stepped, injections, watchdog trips (changes to the safe state),
# command blocks taken, of them arriving after their sample was due, samples stepped without their command,
# command blocks lost in the command ring (torn or overwritten), why the clock stopped (DAQ_ENDED_*), the
# first sample a command answered (-1: none yet), the sample the DAQ went safe at first (-1: never),
# the samples written before the first command came (what a joining rig PC could have skipped), and the
# samples the DAQ's own clock woke for more than a period late (realtime: this host stalled the DAQ, which
# then writes the samples due meanwhile in a burst no rig PC can answer in time)
D_PUBLISHED, D_SAMPLES, D_DROPPED, D_DUPLICATED, D_REORDERED, D_CORRUPTED, D_STALLS, D_STALLED_SAMPLES, \
    D_WATCHDOG_TRIPS, D_COMMANDS, D_COMMANDS_LATE, D_COMMANDS_MISSING, D_COMMANDS_LOST, D_ENDED, \
    D_FIRST_ANSWERED, D_SAFE_FROM, D_WRITTEN_BEFORE_PEER, D_CLOCK_LATE, D_SPIKES = range(19)
COUNTERS_SIZE = 19
DAQ_RUNNING, DAQ_ENDED_SAMPLES, DAQ_ENDED_STOPPED, DAQ_ENDED_PEER_GONE = range(4)
ENDED_NAMES = {DAQ_RUNNING: None, DAQ_ENDED_SAMPLES: "blocks", DAQ_ENDED_STOPPED: "stopped",
               DAQ_ENDED_PEER_GONE: "peer_gone"}
ANSWERS = 4096  # commands kept by sample index (mod this): far more than any delay


@njit(cache=True, nogil=True)
def _hits(every, sample):
    return every > 0 and (sample + 1) % every == 0


@njit(cache=True, nogil=True)
def _drain(header, out_i64, out_f64, next_k, sample, delay, answers, answer_index, values, meta, counters):
    """Take the command blocks published since ``next_k``; returns (next_k, how many came)."""
    newest = sr.published(header, sl.H_OUT_PUBLISHED)
    if newest - next_k >= out_i64.shape[0] - 1:  # the rig PC lapped the DAQ: the oldest are gone
        lapped = newest - out_i64.shape[0] + 2
        counters[D_COMMANDS_LOST] += lapped - next_k
        next_k = lapped
    came = 0
    while next_k <= newest:
        status = sr.read_slot(out_i64, out_f64, next_k, values, meta)
        next_k += 1
        if status != sr.READ_OK:
            counters[D_COMMANDS_LOST] += 1
            continue
        answered = meta[0]
        slot = answered % answers.shape[0]
        for a in range(values.shape[0]):
            answers[slot, a] = values[a]
        answer_index[slot] = answered
        counters[D_COMMANDS] += 1
        if counters[D_FIRST_ANSWERED] < 0:
            counters[D_FIRST_ANSWERED] = answered
        if answered + delay < sample:
            counters[D_COMMANDS_LATE] += 1  # its sample has been stepped already: it never acted
        came += 1
    return next_k, came


@njit(cache=True, nogil=True)
def run_shm_daq(plant, plant_state, frame, header, in_i64, in_f64, out_i64, out_f64, columns, offset_v, slew_step_v,
                params, control, counters):
    """The DAQ's clock until ``P_SAMPLES`` samples (< 0: never), ``control[0]`` set, or the rig PC gone.

    ``plant``/``plant_state``: hil.plant.PlantKernel and its state; ``frame``: the plant's frame
    (channels,), scratch; ``columns`` (channels,) int64: the plant
    frame column of each value the input slot carries; ``offset_v`` (actuators,); ``params`` and
    ``counters``: the ``P_*`` and ``D_*`` vectors of this module."""
    lam, damp, gyro, b, c, residual, residual_rate, profile, radii, weights, noise_std, stacks, period_s, \
        current_offset_a, current_drift_a, current_drift_rad_s, fused_speeds, fused, plant_frame = plant
    modal, electric, clock, rng, stages, inputs, damping_now = plant_state
    actuators = offset_v.shape[0]
    values = np.zeros(columns.shape[0])
    held = np.zeros(columns.shape[0])
    command = offset_v.copy()
    answers = np.zeros((ANSWERS, actuators))
    answer_index = np.full(ANSWERS, -1, dtype=np.int64)
    command_in = np.zeros(actuators)
    meta = np.zeros(2, dtype=np.int64)
    lockstep = params[P_LOCKSTEP] != 0
    period = params[P_PERIOD_NS]
    delay = params[P_DELAY]
    k = sr.published(header, sl.H_IN_PUBLISHED)
    command_k = header[sl.H_OUT_PUBLISHED] + 1
    safe = False
    peer_seen = False
    last_command_ns = monotonic_ns()
    stall_until = np.int64(0)
    holding = False
    held_index = np.int64(0)
    start = monotonic_ns()
    sample = np.int64(0)
    header[sl.H_WRITER_STATE] = sl.WRITER_STREAMING
    while True:
        if control[0] != 0:
            counters[D_ENDED] = DAQ_ENDED_STOPPED
            break
        if params[P_SAMPLES] >= 0 and sample >= params[P_SAMPLES]:
            counters[D_ENDED] = DAQ_ENDED_SAMPLES
            break
        if not lockstep:
            due_ns = start + sample * period
            if wait_until_ns(due_ns, params[P_SPIN_NS]) - due_ns > period:
                counters[D_CLOCK_LATE] += 1
        now = monotonic_ns()
        command_k, came = _drain(header, out_i64, out_f64, command_k, sample, delay, answers, answer_index,
                                 command_in, meta, counters)
        if came > 0:
            peer_seen = True
            last_command_ns = now
            safe = False
        elif peer_seen and params[P_PEER_GONE_NS] > 0 and now - last_command_ns > params[P_PEER_GONE_NS]:
            counters[D_ENDED] = DAQ_ENDED_PEER_GONE
            break
        elif not lockstep and now - last_command_ns > params[P_WATCHDOG_NS] and not safe:
            safe = True  # realtime: no command for the watchdog; before any rig PC the stacks sit at the offset
            if peer_seen:
                counters[D_WATCHDOG_TRIPS] += 1
                if counters[D_SAFE_FROM] < 0:
                    counters[D_SAFE_FROM] = sample
        due = sample - delay
        if safe:
            for a in range(actuators):
                step = min(max(offset_v[a] - command[a], -slew_step_v), slew_step_v)
                command[a] += step
        elif due >= 0 and answer_index[due % ANSWERS] == due:
            for a in range(actuators):  # the amplifier reaches a late command at its slew rate
                command[a] = slewed_v(command[a], answers[due % ANSWERS, a], slew_step_v)
        elif due >= 0 and header[sl.H_READER_STATE] == sl.READER_RUNNING and \
                now - header[sl.H_READER_HEARTBEAT_NS] <= params[P_WATCHDOG_NS]:
            # a rig PC runs (its heartbeat is fresh: one that was killed leaves its state RUNNING), but the
            # command for this sample is not in
            counters[D_COMMANDS_MISSING] += 1
        plant_step_arrays(lam, damp, gyro, b, c, residual, residual_rate, profile, radii, weights, noise_std, stacks,
                          period_s, current_offset_a, current_drift_a, current_drift_rad_s, fused_speeds, fused,
                          plant_frame, modal, electric, clock, rng, stages, inputs, damping_now, command, frame)
        counters[D_SAMPLES] = sample + 1
        for j in range(columns.shape[0]):
            values[j] = frame[columns[j]]
        if sample == params[P_SPIKE_AT]:
            values[params[P_SPIKE_COLUMN]] = params[P_SPIKE_BITS:P_SPIKE_BITS + 1].view(np.float64)[0]
            counters[D_SPIKES] += 1
        now = monotonic_ns()
        written = False
        if sample == params[P_STALL_AT]:
            counters[D_STALLS] += 1
            if lockstep:
                sleep_until_ns(now + params[P_STALL_NS])
                now = monotonic_ns()
            else:
                stall_until = now + params[P_STALL_NS]
        if not lockstep and now < stall_until:
            counters[D_STALLED_SAMPLES] += 1
        elif _hits(params[P_DROP_EVERY], sample):
            counters[D_DROPPED] += 1
        elif _hits(params[P_CORRUPT_EVERY], sample):
            counters[D_CORRUPTED] += 1
            k += 1
            sr.write_slot(in_i64, in_f64, k, sample, now, values, False)
            sr.publish(header, sl.H_IN_PUBLISHED, k)
        elif holding:  # the held sample after its successor: late
            k += 1
            sr.write_slot(in_i64, in_f64, k, sample, now, values, True)
            k += 1
            sr.write_slot(in_i64, in_f64, k, held_index, now, held, True)
            sr.publish(header, sl.H_IN_PUBLISHED, k)
            holding = False
            written = True
        elif _hits(params[P_REORDER_EVERY], sample):
            counters[D_REORDERED] += 1
            holding = True
            held_index = sample
            for j in range(values.shape[0]):
                held[j] = values[j]
        else:
            k += 1
            sr.write_slot(in_i64, in_f64, k, sample, now, values, True)
            if _hits(params[P_DUPLICATE_EVERY], sample):
                counters[D_DUPLICATED] += 1
                k += 1
                sr.write_slot(in_i64, in_f64, k, sample, now, values, True)
            sr.publish(header, sl.H_IN_PUBLISHED, k)
            written = True
        counters[D_PUBLISHED] = k
        if not peer_seen:
            counters[D_WRITTEN_BEFORE_PEER] += 1
        header[sl.H_WRITER_HEARTBEAT_NS] = now
        if lockstep and written:
            # wait for the command answering this sample: up to the watchdog once a rig PC answered, before
            # that as long as it takes (the slot stays readable: a rig PC joining starts at it)
            deadline = now + params[P_WATCHDOG_NS]
            spin_until = now + params[P_SPIN_NS]
            while control[0] == 0:
                command_k, came = _drain(header, out_i64, out_f64, command_k, sample + 1, delay, answers,
                                         answer_index, command_in, meta, counters)
                now = monotonic_ns()
                if came > 0:
                    peer_seen = True
                    last_command_ns = now
                    safe = False
                if answer_index[sample % ANSWERS] == sample:
                    break
                if peer_seen and params[P_PEER_GONE_NS] > 0 and now - last_command_ns > params[P_PEER_GONE_NS]:
                    break
                if peer_seen and now > deadline:
                    if not safe:
                        safe = True
                        counters[D_WATCHDOG_TRIPS] += 1
                        if counters[D_SAFE_FROM] < 0:
                            counters[D_SAFE_FROM] = sample + 1
                    break
                if now > spin_until:
                    sleep_until_ns(now + 20_000)
        sample += 1
    # every command the rig PC wrote before the end is taken (and counted): a stop that came between its last
    # command and the next drain left that one out (one short of the rig PC's count, seen on a busy host)
    command_k, came = _drain(header, out_i64, out_f64, command_k, sample, delay, answers, answer_index, command_in,
                             meta, counters)
    header[sl.H_WRITER_STATE] = sl.WRITER_ENDED  # the stream has ended: a rig PC ends its run, not waits
    return sample


class ShmDaq:
    """A fake DAQ on a shared-memory segment it creates at ``path``; the compiled clock runs on a thread.

    ``ShmDaq(plant_config, path, pace, faults, samples, ...)``: the surface of :class:`hil.daq.FakeDaq`
    that rt-fake-daq and the tests use (``start``, ``stop``, ``join``, ``close``, ``ended``, ``injected``,
    ``blocks_sent``, ``command_blocks_received``). One sample per block: fault-plan block numbers are
    sample numbers."""

    def __init__(self, plant_config, path=sl.DEFAULT_PATH, pace="lockstep", faults=FaultPlan(), samples=None,
                 command_watchdog_s=0.1, offset_v=500.0, slew_v_per_s=2.0e5, command_delay=1, peer_gone_s=None,
                 ring_seconds=4.0, spin_us=60.0, cpu=None):
        if pace not in ("lockstep", "realtime"):
            raise ValueError(f"pace must be lockstep or realtime, got {pace!r}")
        if int(command_delay) < 1:
            raise ValueError(f"command_delay must be >= 1 sample: a command cannot act before its sample was "
                             f"written, got {command_delay}")
        if peer_gone_s is not None and not peer_gone_s > 0:
            raise ValueError(f"peer_gone_s must be > 0 s (or None: never), got {peer_gone_s!r}")
        if faults.bus_off_at_block >= 0 or faults.disconnect_at_block >= 0:
            raise ValueError("bus-off and disconnect are faults of the CAN and serial links, not of shared memory")
        self.plant = Plant(plant_config)
        self.rate_hz = plant_config.rate_hz
        self.pace = pace
        self.faults = faults
        self.samples = 1
        self.layout = self.plant.layout
        self.actuators = self.layout.n_actuators
        self.columns = np.array([self.plant.channel(name) for name in self.layout.link_channels], dtype=np.int64)
        self.offset_v = np.full(self.actuators, float(offset_v))
        self.slew_step_v = float(slew_v_per_s) / self.rate_hz
        self.params = np.zeros(PARAMS_SIZE, dtype=np.int64)
        p = self.params
        p[P_LOCKSTEP] = pace == "lockstep"
        p[P_PERIOD_NS] = int(round(1e9 / self.rate_hz))
        p[P_SPIN_NS] = int(spin_us * 1e3)
        p[P_SAMPLES] = -1 if samples is None else int(samples)
        p[P_DELAY] = int(command_delay)
        p[P_WATCHDOG_NS] = int(command_watchdog_s * 1e9)
        p[P_PEER_GONE_NS] = -1 if peer_gone_s is None else int(peer_gone_s * 1e9)
        p[P_DROP_EVERY], p[P_DUPLICATE_EVERY] = faults.drop_every, faults.duplicate_every
        p[P_REORDER_EVERY], p[P_CORRUPT_EVERY] = faults.reorder_every, faults.corrupt_every
        p[P_STALL_AT], p[P_STALL_NS] = faults.stall_at_block, int(faults.stall_s * 1e9)
        p[P_SPIKE_AT] = faults.spike_at_block
        if faults.spike_at_block >= 0:
            if faults.spike_channel not in self.layout.link_channels:
                raise ValueError(f"spike channel {faults.spike_channel!r} is not in the sample (channels: "
                                 f"{', '.join(self.layout.link_channels)})")
            p[P_SPIKE_COLUMN] = self.layout.link_channels.index(faults.spike_channel)
            p[P_SPIKE_BITS] = np.array([float(faults.spike_value)]).view(np.int64)[0]
        self.control = np.zeros(1, dtype=np.int64)
        self.counters = np.zeros(COUNTERS_SIZE, dtype=np.int64)
        self.counters[D_FIRST_ANSWERED] = self.counters[D_SAFE_FROM] = -1
        self.error = None
        self.peer_gone_s = peer_gone_s
        self.cpu = cpu  # pin the clock's thread to this core with SCHED_FIFO (None: as the OS schedules it)
        self.privileges = {}
        # a path another DAQ writes, or rings /dev/shm has no room for, are refused before the compile
        geometry = sl.geometry_for(self.layout, self.rate_hz, ring_seconds)
        old = sl.check_replaceable(path)
        sl.check_room(path, geometry, old.st_size if old is not None else 0)
        # compiled here, in the caller's thread, on a scratch segment-sized set of arrays: a compile on the
        # clock's thread would hold the GIL while the clock should already run
        self._warm()
        self.segment = sl.create(path, self.layout, geometry)
        self.path = self.segment.path
        self.device = self.path
        self._thread = threading.Thread(target=self._run, name="fake-daq-shm", daemon=True)

    @property
    def blocks(self):
        return None if self.params[P_SAMPLES] < 0 else int(self.params[P_SAMPLES])

    @blocks.setter
    def blocks(self, value):
        self.params[P_SAMPLES] = -1 if value is None else int(value)

    def _warm(self):
        g = sl.geometry_for(self.layout, self.rate_hz, 1.0)
        header = np.zeros(sl.HEADER_BYTES // sl.WORD, dtype=np.int64)
        ring_in = np.zeros((g.in_slots, g.in_slot_words), dtype=np.int64)
        ring_out = np.zeros((g.out_slots, g.out_slot_words), dtype=np.int64)
        sl.store_released(header, 0, 0)  # the segment's magic store, compiled before a segment exists
        params = self.params.copy()
        params[P_SAMPLES] = 0
        run_shm_daq(self.plant.kernel, self.plant.make_state(), np.zeros(len(self.plant.channels)), header, ring_in, ring_in.view(np.float64), ring_out,
                    ring_out.view(np.float64), self.columns, self.offset_v, self.slew_step_v, params,
                    np.zeros(1, dtype=np.int64), np.zeros(COUNTERS_SIZE, dtype=np.int64))

    def _run(self):
        self.started_s = time.monotonic()
        if self.cpu is not None:
            self.privileges = acquire_realtime(self.cpu)
        try:
            run_shm_daq(self.plant.kernel, self.plant.state, np.zeros(len(self.plant.channels)), *self.segment.rings(), self.columns, self.offset_v,
                        self.slew_step_v, self.params, self.control, self.counters)
        except Exception as error:  # noqa: BLE001 - reported by the test or CLI that runs the DAQ
            self.error = error
        self.elapsed_s = time.monotonic() - self.started_s

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self.control[0] = 1
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)

    def join(self, timeout=None):
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def close(self):
        """Mark the segment ended and remove it (after :meth:`stop`)."""
        self.segment.close()

    @property
    def ended(self):
        if self.error is not None:
            return "error"
        return ENDED_NAMES[int(self.counters[D_ENDED])]

    @property
    def blocks_sent(self):
        return int(self.counters[D_PUBLISHED])

    @property
    def command_blocks_received(self):
        return int(self.counters[D_COMMANDS])

    @property
    def injected(self):
        c = self.counters
        return {"dropped": int(c[D_DROPPED]), "duplicated": int(c[D_DUPLICATED]), "reordered": int(c[D_REORDERED]),
                "corrupted": int(c[D_CORRUPTED]), "stalls": int(c[D_STALLS]),
                "stalled_blocks": int(c[D_STALLED_SAMPLES]), "watchdog_trips": int(c[D_WATCHDOG_TRIPS]),
                "spikes": int(c[D_SPIKES])}

    def report(self):
        """What rt-fake-daq prints at its end (JSON-ready)."""
        c = self.counters
        return {"ended": self.ended, "blocks_sent": self.blocks_sent, "samples": int(c[D_SAMPLES]),
                "written_before_rig_pc": int(c[D_WRITTEN_BEFORE_PEER]),
                "command_blocks_received": self.command_blocks_received,
                "commands_late": int(c[D_COMMANDS_LATE]), "commands_missing": int(c[D_COMMANDS_MISSING]),
                "commands_lost": int(c[D_COMMANDS_LOST]), "first_sample_answered": int(c[D_FIRST_ANSWERED]),
                "clock_late": int(c[D_CLOCK_LATE]), "rt_privileges": self.privileges, **self.injected}
