"""The compiled 10 kHz loop: one nogil function runs the whole run, Python only watches shared arrays.

Per tick (DESIGN.md section 4): read the frame -> self-sensing per actuator
-> controllers (PPF bank and/or FxLMS, per the parameter slots) -> safety ->
command -> plant step (sim driver) -> push the tick into the ring ->
statistics -> pacing.

Pacing: ``PACE_FAST`` runs as fast as it can (sim only); ``PACE_REALTIME``
waits for absolute deadlines on CLOCK_MONOTONIC (sleep, then spin the last
``spin_ns``); ``PACE_VIRTUAL`` runs the same deadline logic on a simulated
clock (each tick costs ``virtual_compute_ns``, optionally one stall), so the
overrun policy can be tested deterministically.

Overrun policy: a tick that ends after the next deadline has overrun. The
missed periods are skipped and counted (never made up in a burst); the next
deadline stays on the original grid. ``max_consecutive_overruns`` overrunning
ticks in a row latch a safety fault.

Parameter slots (float64, sequence-locked): Python writes ``slots[1:]`` between
two increments of ``slots[0]``; the loop copies them only when it sees the
same even sequence number before and after copying, so it never acts on a
half-written set.
"""

import numpy as np
from numba import njit

from dsp import fxlms, ppf, selfsense
from hil.plant import plant_step
from rt import safety
from rt.clock import monotonic_ns, sleep_until_ns, wait_until_ns
from rt.rings import push_row

PACE_FAST = 0
PACE_REALTIME = 1
PACE_VIRTUAL = 2

# timing (int64): mode, period_ns, spin_ns, ticks, stall_tick, stall_ns, virtual_compute_ns, settle_ticks,
# fxlms_on_tick (FxLMS adapts from this tick on, when its slot is on: a switch-on that is part of the run),
# inject_tick and inject_channel (test hook: that frame channel reads NaN at that tick; -1 = never),
# backpressure (1: in PACE_FAST wait for the recorder instead of lapping it), inject_inf (1: inject +Inf)
T_MODE, T_PERIOD, T_SPIN, T_TICKS, T_STALL_TICK, T_STALL_NS, T_VIRTUAL_NS, T_SETTLE, T_FXLMS_TICK, \
    T_INJECT_TICK, T_INJECT_CHANNEL, T_BACKPRESSURE, T_INJECT_INF = range(13)
TIMING_SIZE = 13

# counters (int64)
C_TICKS, C_OVERRUNS, C_CONSECUTIVE, C_MAX_CONSECUTIVE, C_MODE, C_FXLMS_STATUS, C_SETTLED, C_MAX_COMPUTE, \
    C_MAX_LATE, C_DONE = range(10)
COUNTERS_SIZE = 10

# control (int64): requests from Python
K_STOP, K_RESET_FAULT = range(2)
CONTROL_SIZE = 2

# slots (float64): [sequence, ppf_on x4, fxlms_on, fxlms_mu, fxlms_gamma, ppf_gain_scale]
S_SEQ, S_PPF, S_FXLMS = 0, 1, 5
S_MU, S_GAMMA, S_PPF_SCALE = 6, 7, 8
SLOTS_SIZE = 9

HIST_BINS = 256
HIST_PER_OCTAVE = 8

# ring row: time, speed_rpm, angle, zero_mark, virtual x4 (m), true x4 (m), command x4 (V), filtered voltage x4 (V),
# safety mode (rt.safety.MODE_*)
RING_COLUMNS = (["time_s", "speed_rpm", "angle_rad", "zero_mark"]
                + [f"virtual_{a}_m" for a in ("2H", "2V", "3H", "3V")]
                + [f"true_{a}_m" for a in ("2H", "2V", "3H", "3V")]
                + [f"command_{a}_v" for a in ("2H", "2V", "3H", "3V")]
                + [f"filtered_voltage_{a}_v" for a in ("2H", "2V", "3H", "3V")]
                + ["safety_mode"])

# sums (float64): sums of squares of virtual x4, true x4 displacement, command deviation x4, then the count
SUMS_SIZE = 13
SUM_COUNT = 12


@njit(cache=True, nogil=True)
def histogram_bin(nanoseconds):
    """Log-binned index, 8 bins per octave of nanoseconds."""
    if nanoseconds < 1:
        return 0
    index = int(HIST_PER_OCTAVE * np.log2(float(nanoseconds)))
    return min(index, HIST_BINS - 1)


@njit(cache=True, nogil=True)
def _read_slots(slots, snapshot):
    """Copy the slots if a consistent (even, unchanged) sequence was seen; returns True if copied."""
    first = slots[S_SEQ]
    if int(first) % 2 == 1:
        return False
    for k in range(1, slots.shape[0]):
        snapshot[k] = slots[k]
    return slots[S_SEQ] == first


@njit(cache=True, nogil=True)
def run_loop(plant_args, plant_state, frame, ss_args, ss_state, ppf_args, fx_args, safety_args,
             timing, counters, histograms, sums, control, slots, ring_data, ring_counter, ring_consumed):
    """Run until ``timing[T_TICKS]`` ticks (then the stop ramp) or a stop request; see the module docstring."""
    lam, damp, gyro, b, c, residual, residual_rate, profile, pscalars, play, noise_std = plant_args
    modal, electric, clock, rng = plant_state
    charge_taps, voltage_taps, quadrature_taps, tables, ss_scalars = ss_args
    histories, cursors, integrators = ss_state
    bank, bank_state = ppf_args
    grid, path_re, path_im, fx_scalars, harmonic, weights, fx_actuators, fx_sensors = fx_args
    safety_params, safety_state = safety_args

    mode = timing[T_MODE]
    period = timing[T_PERIOD]
    offset = safety_params[2]
    true_base = frame.shape[0] - 4
    snapshot = slots.copy()
    ss_out = np.empty(selfsense.OUT_SIZE)
    virtual = np.zeros(4)
    filtered = np.zeros(4)
    ppf_out = np.zeros(4)
    fx_error = np.zeros(fx_sensors.shape[0])
    fx_out = np.zeros(fx_actuators.shape[0])
    fx_live = fx_scalars.copy()
    command = np.zeros(4)
    out = np.zeros(4)
    row = np.zeros(ring_data.shape[1])

    virtual_now = np.int64(0)
    start = monotonic_ns() if mode != PACE_VIRTUAL else virtual_now
    deadline = start
    stopping = False
    tick = np.int64(0)
    while True:
        began = monotonic_ns() if mode != PACE_VIRTUAL else virtual_now
        _read_slots(slots, snapshot)
        if control[K_RESET_FAULT] != 0:
            safety.reset_fault(safety_state)
            control[K_RESET_FAULT] = 0

        # read: the frame measured after the previous plant step
        if tick == timing[T_INJECT_TICK]:
            frame[timing[T_INJECT_CHANNEL]] = np.inf if timing[T_INJECT_INF] != 0 else np.nan
        finite = True
        for ch in range(12):
            if not np.isfinite(frame[ch]):
                finite = False

        # self-sensing per actuator
        for a in range(4):
            selfsense.selfsense_step(charge_taps[a], voltage_taps[a], quadrature_taps[a], tables[a], ss_scalars[a],
                                     histories[a], cursors[a], integrators[a], frame[4 + a], frame[8 + a], ss_out)
            virtual[a] = ss_out[selfsense.OUT_DISPLACEMENT_M]
            filtered[a] = ss_out[selfsense.OUT_FILTERED_VOLTAGE_V]
            if not np.isfinite(virtual[a]):
                finite = False

        # controllers
        for a in range(4):
            command[a] = offset
        # The bank runs even while its slots are off, so switching PPF on is bumpless (its state is warm).
        ppf.bank_step(bank, bank_state, virtual, ppf_out)
        for a in range(4):
            if snapshot[S_PPF + a] != 0.0:
                command[a] += snapshot[S_PPF_SCALE] * ppf_out[a]
        if snapshot[S_FXLMS] != 0.0 and tick >= timing[T_FXLMS_TICK]:
            for n in range(fx_sensors.shape[0]):
                fx_error[n] = virtual[fx_sensors[n]]
            fx_live[0] = snapshot[S_MU]
            fx_live[1] = snapshot[S_GAMMA]
            counters[C_FXLMS_STATUS] = fxlms.fxlms_step(grid, path_re, path_im, fx_live, harmonic, weights,
                                                        frame[2], frame[1] / 60.0, fx_error, fx_out)
            for m in range(fx_actuators.shape[0]):
                command[fx_actuators[m]] += fx_out[m]

        # safety, then the command goes out (the plant steps with it)
        if tick >= timing[T_TICKS] or control[K_STOP] != 0:
            stopping = True
        overrun_fault = counters[C_CONSECUTIVE] >= safety_params[6]
        state_mode = safety.safety_step(safety_params, safety_state, command, finite, True, stopping,
                                        overrun_fault, tick, out)
        counters[C_MODE] = state_mode

        row[0] = frame[0]
        row[1] = frame[1]
        row[2] = frame[2]
        row[3] = frame[3]
        for a in range(4):
            row[4 + a] = virtual[a]
            row[8 + a] = frame[true_base + a]
            row[12 + a] = out[a]
            row[16 + a] = filtered[a]
        row[20] = state_mode
        if mode == PACE_FAST and timing[T_BACKPRESSURE] != 0:
            # The tracked reader is behind: let it catch up. One slot stays free, because a reader gives up
            # the row after the newest as possibly half-written (rt.rings) and a full ring would cost it a row.
            while ring_counter[0] - ring_consumed[0] >= ring_data.shape[0] - 1 and control[K_STOP] == 0:
                sleep_until_ns(monotonic_ns() + 200_000)
        push_row(ring_data, ring_counter, row)
        if tick >= timing[T_SETTLE] and not stopping:
            for a in range(4):
                sums[a] += virtual[a] * virtual[a]
                sums[4 + a] += frame[true_base + a] * frame[true_base + a]
                sums[8 + a] += (out[a] - offset) * (out[a] - offset)
            sums[SUM_COUNT] += 1.0

        plant_step(lam, damp, gyro, b, c, residual, residual_rate, profile, pscalars, play, noise_std,
                   modal, electric, clock, rng, out, frame)
        tick += 1
        counters[C_TICKS] = tick

        # statistics and pacing
        if mode == PACE_VIRTUAL:
            virtual_now += timing[T_VIRTUAL_NS]
            if tick - 1 == timing[T_STALL_TICK]:
                virtual_now += timing[T_STALL_NS]
            ended = virtual_now
        else:
            ended = monotonic_ns()
        compute = ended - began
        histograms[0, histogram_bin(compute)] += 1
        if compute > counters[C_MAX_COMPUTE]:
            counters[C_MAX_COMPUTE] = compute
        if state_mode == safety.MODE_STOPPED:
            break
        if mode == PACE_FAST:
            continue
        deadline += period
        if ended > deadline:
            missed = (ended - deadline) // period + 1
            counters[C_OVERRUNS] += missed
            counters[C_CONSECUTIVE] += 1
            if counters[C_CONSECUTIVE] > counters[C_MAX_CONSECUTIVE]:
                counters[C_MAX_CONSECUTIVE] = counters[C_CONSECUTIVE]
            deadline += missed * period
            if mode == PACE_VIRTUAL:
                virtual_now = deadline
            continue
        counters[C_CONSECUTIVE] = 0
        if mode == PACE_VIRTUAL:
            woke = deadline
            virtual_now = deadline
        else:
            woke = wait_until_ns(deadline, timing[T_SPIN])
        late = woke - deadline
        histograms[1, histogram_bin(late)] += 1
        if late > counters[C_MAX_LATE]:
            counters[C_MAX_LATE] = late
    counters[C_DONE] = 1
    return tick


def percentiles_us(histogram, quantiles=(0.5, 0.99, 0.999, 0.9999)):
    """Upper bin edges (us) at the given quantiles of a log-binned histogram; None if empty."""
    total = histogram.sum()
    if total == 0:
        return [None] * len(quantiles)
    cumulative = np.cumsum(histogram) / total
    edges = 2.0 ** ((np.arange(histogram.size) + 1) / HIST_PER_OCTAVE) / 1e3
    return [float(edges[np.searchsorted(cumulative, q)]) for q in quantiles]
