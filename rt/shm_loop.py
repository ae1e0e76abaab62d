"""The DAQ-paced loop over shared memory: the compiled loop reads the DAQ's slots and writes its commands itself.

No I/O thread stands between the DAQ process and the loop (drivers.shm): per
tick it polls the input ring's publication counter, copies the next slot
(checking its stamps: drivers.shm_ring), runs :func:`rt.loop.process_sample`
and writes the command slot answering that sample. Between samples it sleeps
until shortly before the next one is due (the DAQ's last write time plus one
period, less ``T_SPIN``) and spins the rest.

Accounting, by the DAQ's sample index (the tick is the index less the first):

- start: the run begins at the newest block published (the blocks the ring
  still held are ``skipped``); when the next unread block is older than the
  watchdog (this process was stopped or descheduled, no command went out: a
  link fault, latched as a silence that long is), again the newest, the
  blocks passed over ``skipped``, indices never written between ``lost``,
  one held row marks the gap (the tick jumps);
- a gap in the index (the DAQ dropped samples, a block torn or overwritten):
  up to a watchdog's worth of samples, one held row per lost sample (filters
  stay on the time axis, no command goes out for it); longer (a stalled DAQ),
  one held row marks it and the tick jumps;
- an index already taken (a duplicate, a block reordered): dropped, counted.

No new block for ``T_LINK_WATCHDOG_NS`` latches a link fault (the commands of
every later sample go to the offset); the DAQ marking the segment ended, or
``T_LINK_GIVE_UP_NS`` of silence, ends the run. Before the first sample only
the give-up time applies. Histogram 1 and ``latency`` hold the time from the
DAQ's write of a sample to the command answering it being published (both
clocks are this machine's CLOCK_MONOTONIC); for the block a sync starts at,
from the sync (it may have waited for this process to start or come back).
"""

import numpy as np
from numba import njit

from drivers import shm_layout as sl
from drivers import shm_ring as sr
from dsp import safety
from dsp.borrow import borrowed
from dsp.clock import monotonic_ns, sleep_until_ns
from dsp.histogram import histogram_bin
from rt.loop import (C_DONE, C_MAX_LATE, C_MODE, C_TICKS, K_STOP, T_INJECT_TICK, T_LINK_GIVE_UP_NS,
                     T_LINK_WATCHDOG_NS, T_PERIOD, T_SPIN, T_TICKS, _inject, _record_compute, make_work, process_sample)
from rt.rings import publish


@njit(cache=True, nogil=True)
def _wait_for_block(due_ns, period_ns, spin_ns):
    """Between samples: sleep until ``spin_ns`` before the next one is due, spin until a period after it, then
    poll every 20 us (a DAQ late or stalled: no core burnt)."""
    now = monotonic_ns()
    if now < due_ns - spin_ns:
        sleep_until_ns(min(due_ns - spin_ns, now + 1_000_000))
    elif now > due_ns + period_ns:
        sleep_until_ns(now + 20_000)


@njit(cache=True, nogil=True)
def run_shm_loop(header, in_i64, in_f64, out_i64, out_f64, reader, sync_log, latency, lay, ss, pp, fx, sf, timing,
                 counters, histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed):
    """Run until ``T_TICKS`` samples (then the stop ramp), a stop request, the DAQ's end or its silence.

    ``header``..``out_f64``: the mapped segment (drivers.shm_layout.Segment.rings); ``reader``: the
    counters ``drivers.shm_ring.R_*``; ``sync_log`` (rows, 3) int64; ``latency``: a histogram (ns bins
    of dsp.histogram). The other arguments are :func:`rt.loop.run_link_loop`'s.
    """
    actuators = lay.frame.actuators
    channels = header[sl.H_IN_CHANNELS]
    # the scratch arrays are this function's, held until _shm_loop returns: so _shm_loop may borrow them
    return _shm_loop(header, in_i64, in_f64, out_i64, out_f64, reader, sync_log, latency, lay, ss, pp, fx, sf, timing,
                     counters, histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed,
                     make_work(fx, slots, actuators), np.zeros(actuators), np.zeros(channels), np.zeros(channels),
                     np.zeros(2, dtype=np.int64))


@njit(cache=True, nogil=True)
def _shm_loop(header, in_i64, in_f64, out_i64, out_f64, reader, sync_log, latency, lay, ss, pp, fx, sf, timing,
              counters, histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed, work, out,
              frame, values, meta):
    """:func:`run_shm_loop` on its scratch arrays (``work``: rt.loop.make_work; ``out`` (actuators,); ``frame`` and
    ``values`` (input channels,); ``meta`` (2,) int64)."""
    # Every array is the caller's for the whole run: borrowed, no tick counts a reference (dsp.borrow). The
    # segment's arrays are views of a mapping the caller keeps open until the loop returns.
    header, in_i64, in_f64, out_i64, out_f64, reader, sync_log, latency, ss, pp, fx, sf = borrowed(
        (header, in_i64, in_f64, out_i64, out_f64, reader, sync_log, latency, ss, pp, fx, sf))
    timing, counters, histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed = borrowed(
        (timing, counters, histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed))
    work, out, frame, values, meta = borrowed((work, out, frame, values, meta))
    actuators = lay.frame.actuators
    in_slots = in_i64.shape[0]
    period = timing[T_PERIOD]
    watchdog = timing[T_LINK_WATCHDOG_NS]
    watchdog_samples = max(watchdog // period, 1)
    rate_hz = 1e9 / period
    fi = lay.frame
    next_k = np.int64(0)  # the next block to read (0: not synced yet)
    expected = np.int64(-1)  # the DAQ index expected next
    first_index = np.int64(-1)
    tick = np.int64(0)
    out_k = header[sl.H_OUT_PUBLISHED]  # a second rig PC goes on counting where the first left off
    held_left = np.int64(0)  # held rows to run before the pending fresh sample
    held_index = np.int64(0)
    held_step = np.int64(1)  # samples the angle advances per held row (a bridged jump: the whole gap)
    pending = False  # a fresh sample read, waiting behind held rows
    pending_index = np.int64(0)
    pending_stamp = np.int64(0)
    resync_skipped = np.int64(-1)  # >= 0: the next fresh sample follows a resync that passed over this many blocks
    last_stamp = monotonic_ns()
    last_speed = 0.0
    last_angle = 0.0
    waiting_since = monotonic_ns()
    pending_fault = 0
    stopping = False
    syncs = np.int64(0)
    synced_ns = np.int64(-1)  # when the current sync chose its block: latency counts from then, not its write
    header[sl.H_READER_STATE] = sl.READER_RUNNING
    previous_ns = monotonic_ns()
    longest_pause = np.int64(0)  # since the last fresh sample: the longest this thread went between two passes
    pending_silent = np.int64(0)  # the silence behind a pending FAULT_LINK_TIMEOUT of a resync
    away = False
    while True:
        now = monotonic_ns()
        longest_pause = max(longest_pause, now - previous_ns)
        # this process was away (stopped, descheduled) longer than the watchdog since the last pass: a slot's
        # stamp cannot tell when the ring was lapped meanwhile (the slot holds a newer block); kept until the
        # next read of the ring
        away = away or now - previous_ns > watchdog
        previous_ns = now
        header[sl.H_READER_HEARTBEAT_NS] = now
        fresh = False
        index = np.int64(0)
        stamp = np.int64(0)
        if held_left > 0:
            index = held_index
            held_index += 1
            held_left -= 1
            last_angle = (last_angle + held_step * 2 * np.pi * last_speed / 60.0 / rate_hz) % (2 * np.pi)
            frame[fi.time] = index / rate_hz
            frame[fi.angle] = last_angle
            held_step = 1
        elif pending:
            pending = False
            fresh = True
            index = pending_index
            stamp = pending_stamp
            for ch in range(frame.shape[0]):
                frame[ch] = values[ch]
            frame[fi.time] = index / rate_hz
        else:
            newest = sr.published(header, sl.H_IN_PUBLISHED)
            if next_k == 0 and newest > 0:
                next_k = newest  # join at the newest block; what the ring held before is passed over
                synced_ns = now
                reader[sr.R_SKIPPED] += min(newest - 1, in_slots - 1)
                syncs = sr.sync_log_append(sync_log, syncs, 0, min(newest - 1, in_slots - 1), 0)
                reader[sr.R_SYNCS] = syncs
            elif first_index >= 0 and newest >= next_k and (away or now - sr.slot_stamp(in_i64, next_k) > watchdog):
                # the oldest unread block is older than the watchdog: this process was away (stopped, descheduled)
                # and no command went out meanwhile, so the DAQ is in its safe state: latch the link fault, as a
                # silence that long does, and skip to the newest block
                resync_skipped = newest - next_k
                reader[sr.R_SKIPPED] += resync_skipped
                next_k = newest
                synced_ns = now
                if not stopping:
                    pending_fault = safety.FAULT_LINK_TIMEOUT
                    pending_silent = now - waiting_since
            elif next_k > 0 and newest - next_k >= in_slots - 1:
                lapped = newest - in_slots + 2  # the oldest slot still safe to read
                reader[sr.R_OVERWRITTEN] += lapped - next_k
                next_k = lapped
            away = False
            if next_k == 0 or newest < next_k:
                # no block to read
                if control[K_STOP] != 0 or (first_index >= 0 and tick + 1 >= timing[T_TICKS]):
                    stopping = True
                silent = now - waiting_since
                ended = header[sl.H_WRITER_STATE] == sl.WRITER_ENDED
                if first_index < 0:
                    if stopping:
                        reader[sr.R_ENDED] = sr.ENDED_STOP
                        break
                    if ended or silent > timing[T_LINK_GIVE_UP_NS]:
                        safety.latch(sf.state, 0, safety.FAULT_LINK if ended else safety.FAULT_LINK_TIMEOUT)
                        counters[C_MODE] = safety.MODE_FAULT
                        reader[sr.R_ENDED] = sr.ENDED_WRITER if ended else sr.ENDED_SILENCE
                        break
                    sleep_until_ns(now + 20_000)
                    continue
                if ended and pending_fault == 0 and not stopping:
                    pending_fault = safety.FAULT_LINK
                if silent > watchdog and pending_fault == 0 and not stopping:
                    pending_fault = safety.FAULT_LINK_TIMEOUT
                if pending_fault != 0:
                    safety.latch_detail(sf.state, tick + 1, pending_fault,
                                        silent if pending_fault == safety.FAULT_LINK_TIMEOUT else -1.0, longest_pause)
                    counters[C_MODE] = safety.MODE_FAULT
                    if stopping or ended or silent > timing[T_LINK_GIVE_UP_NS]:
                        reader[sr.R_ENDED] = sr.ENDED_STOP if stopping else (
                            sr.ENDED_WRITER if ended else sr.ENDED_SILENCE)
                        break
                elif stopping and (ended or silent > watchdog):
                    reader[sr.R_ENDED] = sr.ENDED_STOP
                    break
                _wait_for_block(last_stamp + period, period, timing[T_SPIN])
                continue
            status = sr.read_slot(in_i64, in_f64, next_k, values, meta)
            next_k += 1
            if status == sr.READ_TORN:
                reader[sr.R_TORN] += 1
                continue
            if status == sr.READ_OVERWRITTEN:
                reader[sr.R_OVERWRITTEN] += 1
                continue
            index = meta[0]
            stamp = meta[1]
            last_stamp = stamp
            if synced_ns >= 0:
                stamp = max(stamp, synced_ns)  # a block that waited for this process to start or come back
                synced_ns = -1
            if expected >= 0 and index < expected:
                reader[sr.R_DUPLICATES] += 1  # a copy, or a block reordered behind its successor
                continue
            waiting_since = now
            if first_index < 0:
                first_index = index
                expected = index
                reader[sr.R_FIRST_SAMPLE] = index
                sync_log[(syncs - 1) % sync_log.shape[0], 0] = index
            lost = index - expected
            if resync_skipped >= 0:
                unwritten = max(lost - resync_skipped, 0)  # indices the DAQ never wrote while this process was away
                reader[sr.R_LOST] += unwritten
                syncs = sr.sync_log_append(sync_log, syncs, index, resync_skipped, unwritten)
                reader[sr.R_SYNCS] = syncs
                resync_skipped = -1
                if lost > 0:
                    held_left, held_index, held_step = 1, index - 1, lost
            elif lost > 0:
                reader[sr.R_GAPS] += 1
                reader[sr.R_LOST] += lost
                if lost <= watchdog_samples:
                    held_left, held_index = lost, expected
                else:  # a stalled DAQ: one row marks the gap, the tick jumps to the DAQ's index
                    reader[sr.R_JUMPS] += 1
                    held_left, held_index, held_step = 1, index - 1, lost
            expected = index + 1
            reader[sr.R_NEXT_INDEX] = expected
            reader[sr.R_RECEIVED] += 1
            if held_left > 0:  # the held rows run on the previous frame; this sample waits in ``values``
                pending = True
                pending_index = index
                pending_stamp = stamp
                continue
            for ch in range(frame.shape[0]):
                frame[ch] = values[ch]
            frame[fi.time] = index / rate_hz
            fresh = True
        began = monotonic_ns()
        tick = index - first_index
        if tick == timing[T_INJECT_TICK]:
            _inject(timing, frame)
        if tick >= timing[T_TICKS] or control[K_STOP] != 0:
            stopping = True
        fault = pending_fault
        if fault == safety.FAULT_LINK_TIMEOUT:  # a resync after this process was away: the silence it saw
            safety.latch_detail(sf.state, tick, fault, pending_silent, longest_pause)
        pending_fault = 0
        if fresh:
            longest_pause = 0
        state_mode = process_sample(frame, tick, fresh, fault, stopping, lay, ss, pp, fx, sf, timing, counters, sums,
                                    slots, excitation, control, work, out,
                                    ring_data[ring_counter[0] % ring_data.shape[0]])
        publish(ring_counter)
        if fresh:  # the plausible speed and angle the tick used (a refused sample's are not advanced from)
            last_speed = work[11][0]
            last_angle = work[11][1]
            out_k += 1
            sr.write_slot(out_i64, out_f64, out_k, index, stamp, out, True)
            sr.publish(header, sl.H_OUT_PUBLISHED, out_k)
            reader[sr.R_COMMANDS] += 1
        ready = monotonic_ns()
        if fresh:
            late = ready - stamp
            histograms[1, histogram_bin(late)] += 1
            latency[histogram_bin(late)] += 1
            if late > counters[C_MAX_LATE]:
                counters[C_MAX_LATE] = late
                reader[sr.R_LATENCY_MAX_NS] = late
        counters[C_TICKS] = tick + 1
        _record_compute(histograms, counters, ready - began)
        if state_mode == safety.MODE_STOPPED:
            reader[sr.R_ENDED] = sr.ENDED_TICKS if tick + 1 >= timing[T_TICKS] else sr.ENDED_STOP
            break
    header[sl.H_READER_STATE] = sl.READER_LEFT
    counters[C_DONE] = 1
    return tick + 1
