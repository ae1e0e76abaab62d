"""The compiled 10 kHz loop: one nogil call runs the whole run, Python only watches shared arrays.

Per tick (docs/loop.md, "One tick"): read the frame -> self-sensing per actuator
-> controllers (PPF bank and/or FxLMS, per the parameter slots) -> safety ->
command -> plant step (sim driver) -> push the tick into the ring ->
statistics -> pacing.

Two loops share the per-sample work (:func:`process_sample`): :func:`run_loop`
steps the simulated plant itself (sim driver), :func:`run_link_loop` takes
samples from an input ring that a driver's I/O thread fills from the bus and
puts the commands into an output ring the I/O thread sends (``PACE_LINK``:
paced by the DAQ's sample clock, see docs/drivers.md). Each is two compiled
functions: the public one allocates the run's scratch arrays and calls an
inner one (:func:`_sim_loop`, :func:`_link_loop`) that borrows every array it
is given (dsp.borrow: no tick counts a reference) and runs the ticks.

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
two increments of ``slots[0]``; the loop copies them only when it sees a new
even sequence number, the same before and after copying (through a staging
copy), so it never acts on a half-written set.
"""

from collections import namedtuple

import numpy as np
from numba import njit

from drivers.rings import (IN_ARRIVAL, IN_FRAME, IN_INDEX, IN_LOST, L_FAULT, L_IN_CONSUMED, L_NEXT_INDEX, L_STARTED,
                           OUT_ARRIVAL,
                           OUT_COMMAND, OUT_INDEX)
from dsp import fxlms, ppf, selfsense
from dsp.borrow import borrowed
from dsp.histogram import histogram_bin
from hil.plant import plant_step_arrays
from dsp import safety
from dsp.clock import monotonic_ns, sleep_until_ns, wait_until_ns
from rt.rings import publish, push_row

PACE_FAST = 0
PACE_REALTIME = 1
PACE_VIRTUAL = 2
PACE_LINK = 3

# timing (int64): mode, period_ns, spin_ns, ticks, stall_tick, stall_ns, virtual_compute_ns, settle_ticks,
# fxlms_on_tick (FxLMS adapts from this tick on, when its slot is on: a switch-on that is part of the run),
# inject_tick and inject_channel (test hook: that frame channel reads a bad value at that tick; -1 = never),
# backpressure (1: in PACE_FAST wait for the recorder instead of lapping it), inject_kind (what is injected:
# INJECT_NAN, INJECT_INF, or INJECT_VALUE: the float64 whose bits inject_bits holds),
# link_watchdog_ns (PACE_LINK: no input sample for this long latches a link fault),
# link_give_up_ns (PACE_LINK: no input for this long after a link fault ends the run),
# excite_tick (the tick the excitation signal's first row is added at),
# clear_tick (test hook: a fault reset requested at that tick, as K_RESET_FAULT does; -1 = never)
T_MODE, T_PERIOD, T_SPIN, T_TICKS, T_STALL_TICK, T_STALL_NS, T_VIRTUAL_NS, T_SETTLE, T_FXLMS_TICK, \
    T_INJECT_TICK, T_INJECT_CHANNEL, T_BACKPRESSURE, T_INJECT_KIND, T_LINK_WATCHDOG_NS, T_LINK_GIVE_UP_NS, \
    T_EXCITE_TICK, T_CLEAR_TICK, T_INJECT_BITS = range(18)
TIMING_SIZE = 18
INJECT_NAN, INJECT_INF, INJECT_VALUE = range(3)

# counters (int64); refused: samples with a channel the screen refused (non-finite or implausible: held instead)
C_TICKS, C_OVERRUNS, C_CONSECUTIVE, C_MAX_CONSECUTIVE, C_MODE, C_FXLMS_STATUS, C_SETTLED, C_MAX_COMPUTE, \
    C_MAX_LATE, C_DONE, C_REFUSED = range(11)
COUNTERS_SIZE = 11

# control (int64): requests from Python
K_STOP, K_RESET_FAULT = range(2)
CONTROL_SIZE = 2

# slots (float64): [sequence, fxlms_on, fxlms_mu, fxlms_gamma, ppf_gain_scale, ppf_on per actuator]
S_SEQ, S_FXLMS, S_MU, S_GAMMA, S_PPF_SCALE, S_PPF = range(6)


def slots_size(actuators):
    return S_PPF + int(actuators)



# sums (float64): the count of summed ticks, then per actuator the sums of squares of the virtual
# displacement, of the true displacement and of the command's deviation from the offset
SUM_COUNT, SUM_VIRTUAL = 0, 1


def sums_size(actuators):
    return SUM_VIRTUAL + 3 * int(actuators)


def sum_groups(actuators):
    """(virtual, true, command) slices of the sums vector, one entry per actuator each."""
    n = int(actuators)
    return tuple(slice(SUM_VIRTUAL + k * n, SUM_VIRTUAL + (k + 1) * n) for k in range(3))


# What the compiled loop takes, by name (rt.build makes them from the rig description and config).
LoopLayout = namedtuple("LoopLayout", "frame ring")
LoopLayout.__doc__ = """``frame``: the hil.layout.FrameIndex of the frames the driver delivers; ``ring``: RingIndex.

The self-sensing bank is a dsp.selfsense.SelfSensingBank (one chain per actuator)."""
PpfBank = namedtuple("PpfBank", "bank state free_stroke restarted sensor highpass sensor_state")
PpfBank.__doc__ = """The PPF filter (dsp.ppf sos, (filters, 6)), its state (actuators, filters, 2), per actuator the
free stroke (m/V, (actuators,)) taken off its input: each filter is fed the actuator's virtual displacement less
``free_stroke`` times its band-passed voltage (n d33 for a compression input, 0 for the elongation), and
``restarted`` (1,) int64: the tick the self-sensing chain last started from rest (0, or a cleared fault's).

A sensor input instead (a stack's strain gauge, gauge_*, or the spec sensor [ppf].sensors names for it):
``sensor`` (actuators,) int64, per actuator the frame column it reads (SELF_SENSED: the self-sensed input
above; FED_NOTHING: an actuator without one on a sensor-fed rig), the filter fed that reading less
``free_stroke`` times the measured voltage's deviation from the offset (a gauge's compression; 0 otherwise),
through the first-order high-pass ``highpass`` (2,) = (b0, a1) of dsp.ppf.design_dc_block; ``sensor_state``
(actuators, 3): the last finite and plausible reading (NaN before the first, and again after a cleared fault),
the high-pass's last input (NaN: start afresh at the next reading) and output. The build makes a sensor PPF
reads a required channel (hil.plausibility, ``read``)."""
SELF_SENSED, FED_NOTHING = -1, -2
PS_READING, PS_LAST_IN, PS_LAST_OUT = range(3)
FxlmsSetup = namedtuple("FxlmsSetup", "grid path_re path_im scalars harmonic weights actuators sensors")
FxlmsSetup.__doc__ = """The FxLMS kernel's table (dsp.fxlms.kernel_table), scalars, harmonic, weights (m, 2), and the
positions (int64) of its m actuators and n error sensors among the rig's actuators."""
SafetyLayer = namedtuple("SafetyLayer", "params state limits")
SafetyLayer.__doc__ = """dsp.safety.SafetyKernelParams, the safety state (dsp.safety.OUTPUTS + actuators,) and the
input limits (3, frame width) of every channel of the driver's frame (dsp.safety.input_limits; built from the
rig description by hil.plausibility)."""


@njit(cache=True, nogil=True)
def _read_slots(slots, staging, snapshot):
    """Take the slots into ``snapshot`` when their sequence moved on from the one ``snapshot`` holds, is even
    and held across the copy into ``staging``; returns True if taken. A tick with no new write compares one
    number; a read torn by a writer (LoopSetup.set_slots from another thread) leaves ``snapshot`` as it was,
    the last consistent set: the change takes effect on a later tick, never half of it (one actuator's PPF
    switched, another's not)."""
    first = slots[S_SEQ]
    if first == snapshot[S_SEQ] or int(first) % 2 == 1:
        return False
    for k in range(1, slots.shape[0]):
        staging[k] = slots[k]
    if slots[S_SEQ] != first:
        return False
    for k in range(1, slots.shape[0]):
        snapshot[k] = staging[k]
    snapshot[S_SEQ] = first
    return True


WORK_FIELDS = ("voltage current selfsensed virtual filtered ppf_out fx_error fx_out fx_live command snapshot "
               "speed_angle staging")


@njit(cache=True, nogil=True)
def make_work(fx, slots, actuators):
    """Scratch arrays of :func:`process_sample`, allocated once per run (in the order of WORK_FIELDS)."""
    return (np.zeros((1, actuators)), np.zeros((1, actuators)), np.empty((1, actuators, selfsense.OUT_SIZE)),
            np.zeros(actuators),
            np.zeros(actuators), np.zeros(actuators), np.zeros(fx.sensors.shape[0]), np.zeros(fx.actuators.shape[0]),
            fx.scalars.copy(), np.zeros(actuators), slots.copy(), np.zeros(2), slots.copy())


@njit(cache=True, nogil=True, inline="always")
def _inject(timing, frame):
    """The test hook: frame channel ``T_INJECT_CHANNEL`` reads the injected value (see the timing layout)."""
    kind = timing[T_INJECT_KIND]
    if kind == INJECT_VALUE:
        frame[timing[T_INJECT_CHANNEL]] = timing[T_INJECT_BITS:T_INJECT_BITS + 1].view(np.float64)[0]
    else:
        frame[timing[T_INJECT_CHANNEL]] = np.inf if kind == INJECT_INF else np.nan


@njit(cache=True, nogil=True, inline="always")
def _reset_chain(partial, cursors, integrators, ppf_state, fx_weights):
    """A cleared fault starts the chain afresh: self-sensing filters and integrators, PPF and FxLMS states zero
    (whatever the fault left there, the controllers converge again from rest)."""
    partial[:] = 0.0
    cursors[:] = 0
    integrators[:] = 0.0
    ppf_state[:] = 0.0
    fx_weights[:] = 0.0


@njit(cache=True, nogil=True, inline="always")
def process_sample(frame, tick, fresh, link_fault, stopping, lay, ss, pp, fx, sf, timing, counters, sums, slots,
                   excitation, control, work, out, row):
    """One sample: self-sensing -> controllers -> safety -> ring row; returns the safety mode.

    ``frame`` in the layout ``lay.frame`` (hil.layout.FrameIndex); ``fresh``: the frame is a new
    measurement (False: held over a lost sample, not summed); ``link_fault``: a ``safety.FAULT_*``
    code to latch now (0: none); ``excitation`` (n, actuators) V is added to the command from tick
    ``T_EXCITE_TICK`` on (identification runs). The ring row is written into ``row`` (the ring's
    next slot itself: no copy) in the layout ``lay.ring``, the command (V) into ``out`` (actuators,).

    ``work``: the scratch arrays of :func:`make_work` (:data:`WORK_FIELDS`). Inlined into the
    loops (``inline="always"``), which pass it borrowed arrays (dsp.borrow): binding its tuples
    and taking their arrays out then costs the tick nothing (with owned arrays that was 85 of
    the tick's 131 reference-count calls, which together took 42 % of the controller side's time).
    """
    fi, ri = lay
    charge_taps, voltage_taps, quadrature_taps, tables, ss_scalars, partial, cursors, integrators = ss
    ppf_bank, ppf_state, ppf_free_stroke, ppf_restarted, ppf_sensor, ppf_highpass, sensor_state = pp
    fx_grid, fx_path_re, fx_path_im, _, fx_harmonic, fx_weights, fx_actuators, fx_sensors = fx
    safety_params, safety_state, limits = sf
    w_voltage, w_current, selfsensed, virtual, filtered, ppf_out, fx_error, fx_out, fx_live, command, snapshot, \
        speed_angle, staging = work
    actuators = fi.actuators
    _read_slots(slots, staging, snapshot)
    if control[K_RESET_FAULT] != 0 or tick == timing[T_CLEAR_TICK]:
        if safety.is_latched(safety_state):  # a fault was latched: whatever it left in the chain goes with it
            _reset_chain(partial, cursors, integrators, ppf_state, fx_weights)
            ppf_restarted[0] = tick
            sensor_state[:, PS_READING] = np.nan  # a sensor input starts afresh at the next plausible reading
            sensor_state[:, PS_LAST_IN] = np.nan
        safety.reset_fault(safety_state)
        control[K_RESET_FAULT] = 0
    offset = safety_params.offset_v

    # Screen every channel against its plausible range (dsp.safety.screen_sample). A refused sample latches
    # the fault but never enters the chain: the channel's last plausible value is held, so filters,
    # integrators and adaptive weights only ever see what the rig can produce. While stopping it is held and
    # counted but latches nothing: the stop ramp already ignores the controllers, and its own slew (a lost
    # command doubles a step) can drive a stack current to the converter's full scale.
    # A held frame (fresh False: a lost sample) is no new measurement: only its angle, advanced by the driver,
    # is taken (when plausible); the rest stays as the last screen left it.
    refused = False
    if fresh:
        for ch in range(frame.shape[0]):
            code = safety.screen_sample(limits, ch, frame[ch])
            if code != 0:
                if not refused and not stopping:
                    safety.latch_detail(safety_state, tick, code, ch, frame[ch])
                refused = True
            elif ch == fi.speed:
                speed_angle[0] = frame[ch]
            elif ch == fi.angle:
                speed_angle[1] = frame[ch]
            elif fi.voltage <= ch < fi.voltage + actuators:
                w_voltage[0, ch - fi.voltage] = frame[ch]
            elif fi.current <= ch < fi.current + actuators:
                w_current[0, ch - fi.current] = frame[ch]
        if refused:
            counters[C_REFUSED] += 1
    elif safety.screen_sample(limits, fi.angle, frame[fi.angle]) == 0:
        speed_angle[1] = frame[fi.angle]
    if fresh:
        for a in range(actuators):  # a PPF sensor's reading, taken where finite and plausible (else held)
            if ppf_sensor[a] >= 0:
                reading = frame[ppf_sensor[a]]
                if np.isfinite(reading) and safety.screen_sample(limits, ppf_sensor[a], reading) == 0:
                    sensor_state[a, PS_READING] = reading
    finite = True
    selfsense.bank_run(charge_taps, voltage_taps, quadrature_taps, tables, ss_scalars, partial, cursors, integrators,
                       w_voltage, w_current, selfsensed)  # this tick: one row
    for a in range(actuators):
        virtual[a] = selfsensed[0, a, selfsense.OUT_DISPLACEMENT_M]
        filtered[a] = selfsensed[0, a, selfsense.OUT_FILTERED_VOLTAGE_V]
        if not np.isfinite(virtual[a]):
            finite = False

    for a in range(actuators):
        command[a] = offset
    # The bank runs even while its slots are off, so switching PPF on is bumpless (its state is warm). Its input
    # goes through ppf_out (bank_step reads a channel before it writes it). A compression input is a small
    # difference of two large signals, so it starts settle ticks after the chain started from rest (the run's
    # start or a cleared fault): before, the FIRs are still filling with the offset voltage's step, which
    # would kick a filter of its gain to the command limits.
    # A sensor input needs no settling (no FIR): its high-pass starts from the first plausible reading after the
    # run's start or a cleared fault (NaN before it: the filter is fed 0), so a sensor's static offset enters as
    # no step. (The sensor is a required channel: a NaN or implausible sample latches a fault and is not taken.)
    settled = tick - ppf_restarted[0] >= timing[T_SETTLE]
    for a in range(actuators):
        if ppf_sensor[a] >= 0:
            fed = sensor_state[a, PS_READING] - ppf_free_stroke[a] * (w_voltage[0, a] - offset)
            if not np.isfinite(fed):
                ppf_out[a] = 0.0
                continue
            if not np.isfinite(sensor_state[a, PS_LAST_IN]):
                sensor_state[a, PS_LAST_IN] = fed
                sensor_state[a, PS_LAST_OUT] = 0.0
            passed = ppf_highpass[0] * (fed - sensor_state[a, PS_LAST_IN]) - ppf_highpass[1] * sensor_state[a, PS_LAST_OUT]
            sensor_state[a, PS_LAST_IN] = fed
            sensor_state[a, PS_LAST_OUT] = passed
            ppf_out[a] = passed
        elif ppf_sensor[a] == FED_NOTHING:
            ppf_out[a] = 0.0
        elif ppf_free_stroke[a] == 0.0:
            ppf_out[a] = virtual[a]
        else:
            ppf_out[a] = virtual[a] - ppf_free_stroke[a] * filtered[a] if settled else 0.0
    ppf.bank_step(ppf_bank, ppf_state, ppf_out, ppf_out)
    for a in range(actuators):
        if snapshot[S_PPF + a] != 0.0:
            command[a] += snapshot[S_PPF_SCALE] * ppf_out[a]
    if snapshot[S_FXLMS] != 0.0 and tick >= timing[T_FXLMS_TICK]:
        for n in range(fx_sensors.shape[0]):
            fx_error[n] = virtual[fx_sensors[n]]
        fx_live[fxlms.MU] = snapshot[S_MU]
        fx_live[fxlms.LEAKAGE] = snapshot[S_GAMMA]
        counters[C_FXLMS_STATUS] = fxlms.fxlms_step(fx_grid, fx_path_re, fx_path_im, fx_live, fx_harmonic, fx_weights,
                                                    speed_angle[1], speed_angle[0] / 60.0, fx_error, fx_out)
        for m in range(fx_actuators.shape[0]):
            command[fx_actuators[m]] += fx_out[m]
    step = tick - timing[T_EXCITE_TICK]
    if 0 <= step < excitation.shape[0]:
        for a in range(actuators):
            command[a] += excitation[step, a]

    if link_fault != 0:
        safety.latch(safety_state, tick, link_fault)
    overrun_fault = counters[C_CONSECUTIVE] >= safety_params.max_consecutive_overruns
    state_mode = safety.safety_step(safety_params, safety_state, command, finite, fresh, stopping, overrun_fault, tick,
                                    out)
    counters[C_MODE] = state_mode

    row[ri.time] = frame[fi.time]
    row[ri.speed] = frame[fi.speed]
    row[ri.angle] = frame[fi.angle]
    row[ri.zero_mark] = frame[fi.zero_mark]
    for a in range(actuators):
        row[ri.virtual + a] = virtual[a]
        row[ri.true + a] = frame[fi.true + a]
        row[ri.command + a] = out[a]
        row[ri.filtered + a] = filtered[a]
        row[ri.voltage + a] = frame[fi.voltage + a]
        row[ri.current + a] = frame[fi.current + a]
    row[ri.safety_mode] = state_mode
    row[ri.input_lost] = 0.0
    # the spec sensors' readings as the frame delivered them (NaN where a link's DAQ sends none); a frame
    # without sensor columns leaves NaN
    carried = fi.true - fi.sensors == ri.n_sensors
    for s in range(ri.n_sensors):
        row[ri.sensors + s] = frame[fi.sensors + s] if carried else np.nan
    if not fresh:  # a held sample: nothing of it was measured
        row[ri.input_lost] = 1.0
        for s in range(ri.n_sensors):
            row[ri.sensors + s] = np.nan
        for a in range(actuators):
            row[ri.virtual + a] = np.nan
            row[ri.true + a] = np.nan
            row[ri.filtered + a] = np.nan
            row[ri.voltage + a] = np.nan
            row[ri.current + a] = np.nan
    if fresh and not refused and tick >= timing[T_SETTLE] and not stopping:
        true_sums = SUM_VIRTUAL + actuators
        command_sums = SUM_VIRTUAL + 2 * actuators
        for a in range(actuators):
            sums[SUM_VIRTUAL + a] += virtual[a] * virtual[a]
            sums[true_sums + a] += frame[fi.true + a] * frame[fi.true + a]
            sums[command_sums + a] += (out[a] - offset) * (out[a] - offset)
        sums[SUM_COUNT] += 1.0
    return state_mode


@njit(cache=True, nogil=True)
def _wait_for_reader(control, ring_data, ring_counter, ring_consumed):
    # The tracked reader is behind: let it catch up. One slot stays free, because a reader gives up
    # the row after the newest as possibly half-written (rt.rings) and a full ring would cost it a row.
    while ring_counter[0] - ring_consumed[0] >= ring_data.shape[0] - 1 and control[K_STOP] == 0:
        sleep_until_ns(monotonic_ns() + 200_000)


@njit(cache=True, nogil=True)
def _record_compute(histograms, counters, compute):
    histograms[0, histogram_bin(compute)] += 1
    if compute > counters[C_MAX_COMPUTE]:
        counters[C_MAX_COMPUTE] = compute


@njit(cache=True, nogil=True)
def run_loop(plant, plant_state, frame, lay, ss, pp, fx, sf, timing, counters, histograms, sums, control, slots,
             excitation, ring_data, ring_counter, ring_consumed):
    """Run until ``timing[T_TICKS]`` ticks (then the stop ramp) or a stop request; see the module docstring.

    ``plant``/``plant_state``: hil.plant.PlantKernel and PlantKernelState; ``frame``: the first frame.
    """
    actuators = lay.frame.actuators
    # the scratch arrays are this function's, held until _sim_loop returns: so _sim_loop may borrow them
    return _sim_loop(plant, plant_state, frame, lay, ss, pp, fx, sf, timing, counters, histograms, sums, control,
                     slots, excitation, ring_data, ring_counter, ring_consumed, make_work(fx, slots, actuators),
                     np.zeros(actuators))


@njit(cache=True, nogil=True)
def _sim_loop(plant, plant_state, frame, lay, ss, pp, fx, sf, timing, counters, histograms, sums, control, slots,
              excitation, ring_data, ring_counter, ring_consumed, work, out):
    """:func:`run_loop` on its scratch arrays (``work``: :func:`make_work`; ``out``: the command, (actuators,))."""
    # Every array is the caller's for the whole run: borrowed, no tick counts a reference (dsp.borrow).
    plant, plant_state, frame, ss, pp, fx, sf, work, out = borrowed((plant, plant_state, frame, ss, pp, fx, sf, work,
                                                                     out))
    timing, counters, histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed = borrowed(
        (timing, counters, histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed))
    lam, damp, gyro, b, c, residual, residual_rate, profile, radii, weights, noise_std, stacks, period_s, \
        current_offset_a, current_drift_a, current_drift_rad_s, fused_speeds, fused, plant_frame = plant
    modal, electric, clock, rng, stages, inputs, damping_now = plant_state

    mode = timing[T_MODE]
    period = timing[T_PERIOD]
    virtual_now = np.int64(0)
    start = monotonic_ns() if mode != PACE_VIRTUAL else virtual_now
    deadline = start
    stopping = False
    tick = np.int64(0)
    while True:
        began = monotonic_ns() if mode != PACE_VIRTUAL else virtual_now
        # read: the frame measured after the previous plant step
        if tick == timing[T_INJECT_TICK]:
            _inject(timing, frame)
        if tick >= timing[T_TICKS] or control[K_STOP] != 0:
            stopping = True
        if mode == PACE_FAST and timing[T_BACKPRESSURE] != 0:
            _wait_for_reader(control, ring_data, ring_counter, ring_consumed)
        state_mode = process_sample(frame, tick, True, 0, stopping, lay, ss, pp, fx, sf, timing, counters, sums,
                                    slots, excitation, control, work, out,
                                    ring_data[ring_counter[0] % ring_data.shape[0]])
        publish(ring_counter)

        # the command goes out: the plant steps with it
        plant_step_arrays(lam, damp, gyro, b, c, residual, residual_rate, profile, radii, weights, noise_std, stacks,
                          period_s, current_offset_a, current_drift_a, current_drift_rad_s, fused_speeds, fused,
                          plant_frame, modal, electric, clock, rng, stages, inputs, damping_now, out, frame)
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
        _record_compute(histograms, counters, ended - began)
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


@njit(cache=True, nogil=True)
def run_link_loop(in_data, in_counter, out_data, out_counter, link, lay, ss, pp, fx, sf, timing, counters,
                  histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed):
    """The DAQ-paced loop (``PACE_LINK``): one tick per input sample, in the order of the DAQ's sample index.

    A row marked lost is processed on the previous frame held (filters stay on the time axis), with
    its measured ring columns NaN and no command sent. No input for ``T_LINK_WATCHDOG_NS``, or a
    fault code in ``link[L_FAULT]``, latches a link fault (the commands of every later sample go to
    the offset); after ``T_LINK_GIVE_UP_NS`` without input the run ends (the peer is gone). Before the
    first sample only the give-up time applies: waiting for a DAQ to start streaming is no fault. Histogram 1 holds the time
    from a block's arrival to its command in the output ring.
    """
    actuators = lay.frame.actuators
    # the scratch arrays are this function's, held until _link_loop returns: so _link_loop may borrow them
    return _link_loop(in_data, in_counter, out_data, out_counter, link, lay, ss, pp, fx, sf, timing, counters,
                      histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed,
                      make_work(fx, slots, actuators), np.zeros(actuators), np.zeros(out_data.shape[1]),
                      np.zeros(in_data.shape[1] - IN_FRAME))


@njit(cache=True, nogil=True)
def _link_loop(in_data, in_counter, out_data, out_counter, link, lay, ss, pp, fx, sf, timing, counters, histograms,
               sums, control, slots, excitation, ring_data, ring_counter, ring_consumed, work, out, out_row, frame):
    """:func:`run_link_loop` on its scratch arrays (``work``: :func:`make_work`; ``out`` (actuators,), ``out_row``
    (output ring width,), ``frame`` (input frame width,))."""
    # Every array is the caller's for the whole run: borrowed, no tick counts a reference (dsp.borrow).
    in_data, in_counter, out_data, out_counter, link, ss, pp, fx, sf, work, out, out_row, frame = borrowed(
        (in_data, in_counter, out_data, out_counter, link, ss, pp, fx, sf, work, out, out_row, frame))
    timing, counters, histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed = borrowed(
        (timing, counters, histograms, sums, control, slots, excitation, ring_data, ring_counter, ring_consumed))
    actuators = lay.frame.actuators
    capacity = in_data.shape[0]
    position = np.int64(0)
    first_index = np.int64(-1)
    tick = np.int64(0)
    stopping = False
    state_mode = safety.MODE_RUN
    waiting_since = monotonic_ns()
    last_pass = waiting_since
    longest_pause = np.int64(0)  # since the last sample: the longest this thread went between two passes
    pending_fault = 0
    link[L_STARTED] = 1  # the rx thread syncs to the newest block from now on (drivers.link)
    while True:
        if in_counter[0] == position:
            now = monotonic_ns()
            longest_pause = max(longest_pause, now - last_pass)  # a pass should come every ~20 us: more is a stall
            last_pass = now
            if control[K_STOP] != 0 or (first_index >= 0 and tick + 1 >= timing[T_TICKS]):
                stopping = True  # a stop request, or the run's samples are all in (a replay's end)
            silent = now - waiting_since
            if first_index < 0 and link[L_FAULT] == 0:
                # no sample yet: a DAQ not streaming yet is no fault until the give-up (peer gone) time
                if stopping:
                    break
                if silent > timing[T_LINK_GIVE_UP_NS]:
                    safety.latch(sf.state, 0, safety.FAULT_LINK_TIMEOUT)
                    counters[C_MODE] = safety.MODE_FAULT
                    break
                sleep_until_ns(now + 20_000)
                continue
            if link[L_FAULT] != 0 and pending_fault == 0:
                pending_fault = safety.FAULT_LINK
            if silent > timing[T_LINK_WATCHDOG_NS] and pending_fault == 0 and not stopping:
                pending_fault = safety.FAULT_LINK_TIMEOUT
            if pending_fault != 0:
                # No sample to act on: latch now, so every command from the next sample on is safe.
                safety.latch_detail(sf.state, tick + 1 if first_index >= 0 else 0, pending_fault,
                                    silent if pending_fault == safety.FAULT_LINK_TIMEOUT else -1.0,
                                    longest_pause)
                counters[C_MODE] = safety.MODE_FAULT
                if stopping or silent > timing[T_LINK_GIVE_UP_NS]:
                    break
            elif stopping and silent > timing[T_LINK_WATCHDOG_NS]:
                break
            sleep_until_ns(now + 20_000)
            continue
        slot = position % capacity
        index = np.int64(in_data[slot, IN_INDEX])
        arrival = np.int64(in_data[slot, IN_ARRIVAL])
        lost = in_data[slot, IN_LOST] != 0.0
        if not lost:
            for ch in range(frame.shape[0]):
                frame[ch] = in_data[slot, IN_FRAME + ch]
        else:
            # held over the lost sample, on the true time axis and angle
            frame[lay.frame.time] = in_data[slot, IN_FRAME + lay.frame.time]
            frame[lay.frame.angle] = in_data[slot, IN_FRAME + lay.frame.angle]
        position += 1
        link[L_IN_CONSUMED] = position
        began = monotonic_ns()
        waiting_since = began
        last_pass = began
        longest_pause = 0
        if first_index < 0:
            first_index = index
        tick = index - first_index
        link[L_NEXT_INDEX] = index + 1
        if tick == timing[T_INJECT_TICK]:
            _inject(timing, frame)
        if tick >= timing[T_TICKS] or control[K_STOP] != 0:
            stopping = True
        fault = pending_fault
        if link[L_FAULT] != 0:
            fault = safety.FAULT_LINK
        pending_fault = 0
        state_mode = process_sample(frame, tick, not lost, fault, stopping, lay, ss, pp, fx, sf, timing, counters,
                                    sums, slots, excitation, control, work, out,
                                    ring_data[ring_counter[0] % ring_data.shape[0]])
        publish(ring_counter)
        if not lost:
            out_row[OUT_INDEX] = index
            out_row[OUT_ARRIVAL] = arrival
            for a in range(actuators):
                out_row[OUT_COMMAND + a] = out[a]
            push_row(out_data, out_counter, out_row)
        ready = monotonic_ns()  # one clock read ends both the compute time and the latency
        if not lost:
            histograms[1, histogram_bin(ready - arrival)] += 1
            if ready - arrival > counters[C_MAX_LATE]:
                counters[C_MAX_LATE] = ready - arrival
        counters[C_TICKS] = tick + 1
        _record_compute(histograms, counters, ready - began)
        if state_mode == safety.MODE_STOPPED:
            break
    link[L_STARTED] = 2  # ended: the rx thread resyncs no more (its DAQ may pause once nobody answers)
    counters[C_DONE] = 1
    return tick + 1
