"""Where the fused tick's time goes: each part of :func:`rt.loop.run_loop` timed on its own, on one run's data.

One closed-loop run of the sim (the loop itself, pace fast) is recorded;
its commands replayed through a fresh plant give back every frame the loop
saw. Each part then runs over the same N ticks in its
own compiled loop, calling the very kernels the loop calls:

- ``plant``: the HIL plant step (what only the sim runs);
- ``self-sensing``: every actuator's chain;
- ``PPF`` and ``FxLMS``: the controllers;
- ``safety``: the safety layer on the recorded commands;
- ``ring row``: writing the tick's row into the ring and publishing it;
- ``statistics``: the two clock reads, the compute histogram and the RMS sums;
- ``controller side``: everything but the plant: :func:`rt.loop.run_link_loop`,
  the loop a rig PC runs, fed the recorded frames from a full input ring
  (taking each sample, self-sensing, controllers, safety, ring row, the
  command into the output ring, statistics); it also checks the harness: its
  self-sensed displacement must equal the sim loop's bit for bit;
- ``whole tick``: :func:`rt.loop.run_loop` itself.

The remainder (controller side minus its parts) is the glue: the slot read,
finite checks, copies, call boundaries. Rounds alternate the parts, each part's
number is the median over rounds of ns per tick.
"""

import copy
import statistics
import time

import numpy as np
from numba import njit

from dsp import fxlms, ppf, safety, selfsense
from dsp.clock import monotonic_ns
from hil.plant import plant_run
from hil.config import RigConfig
from rt import loop
from rt.build import build
from drivers.rings import IN_ARRIVAL, IN_FRAME, IN_INDEX, LINK_SIZE, out_width
from rt.rings import publish

PARTS = ("plant", "self-sensing", "PPF", "FxLMS", "safety", "ring row", "statistics", "controller side",
         "whole tick")
CONTROLLER_PARTS = ("self-sensing", "PPF", "FxLMS", "safety", "ring row", "statistics")


@njit(cache=True, nogil=True)
def _ppf_part(bank, state, virtual, out):
    for k in range(virtual.shape[0]):
        ppf.bank_step(bank, state, virtual[k], out)


@njit(cache=True, nogil=True)
def _fxlms_part(fx, angle, speed_rpm, virtual, out):
    error = np.empty(fx.sensors.shape[0])
    for k in range(angle.shape[0]):
        for n in range(fx.sensors.shape[0]):
            error[n] = virtual[k, fx.sensors[n]]
        fxlms.fxlms_step(fx.grid, fx.path_re, fx.path_im, fx.scalars, fx.harmonic, fx.weights, angle[k],
                         speed_rpm[k] / 60.0, error, out)


@njit(cache=True, nogil=True)
def _safety_part(sf, commands, out):
    for k in range(commands.shape[0]):
        safety.safety_step(sf.params, sf.state, commands[k], True, True, False, False, k, out)


@njit(cache=True, nogil=True)
def _ring_part(rows, ring_data, ring_counter):
    for k in range(rows.shape[0]):
        row = ring_data[ring_counter[0] % ring_data.shape[0]]
        for column in range(rows.shape[1]):
            row[column] = rows[k, column]
        publish(ring_counter)


@njit(cache=True, nogil=True)
def _statistics_part(virtual, histograms, counters, sums):
    """The loop's statistics per tick: two clock reads, the compute histogram, three RMS sums per actuator."""
    actuators = virtual.shape[1]
    true_sums = loop.SUM_VIRTUAL + actuators
    command_sums = loop.SUM_VIRTUAL + 2 * actuators
    for k in range(virtual.shape[0]):
        began = monotonic_ns()
        for a in range(actuators):
            sums[loop.SUM_VIRTUAL + a] += virtual[k, a] * virtual[k, a]
            sums[true_sums + a] += virtual[k, a] * virtual[k, a]
            sums[command_sums + a] += virtual[k, a] * virtual[k, a]
        sums[loop.SUM_COUNT] += 1.0
        loop._record_compute(histograms, counters, monotonic_ns() - began)


def _controller_side(setup, frames):
    """Arguments of :func:`rt.loop.run_link_loop` that feed it ``frames`` (sim layout) from a full input ring.

    The loop a rig PC runs, with every sample already there: it takes them in order, sends every
    command to the output ring and, one watchdog (1 us) after the last, ends.
    """
    layout, fi = setup.layout, setup.lay.frame
    link = layout.link_frame
    n, ticks = fi.actuators, frames.shape[0]
    in_data = np.zeros((ticks, IN_FRAME + link.width))
    in_data[:, IN_INDEX] = np.arange(ticks)
    in_data[:, IN_ARRIVAL] = time.monotonic_ns()
    in_data[:, IN_FRAME:] = frames  # a link frame has the sim frame's channels (hil.layout)
    timing = setup.timing.copy()
    timing[loop.T_MODE] = loop.PACE_LINK
    timing[loop.T_LINK_WATCHDOG_NS] = 1_000
    return (in_data, np.array([ticks], dtype=np.int64), np.zeros((1024, out_width(n))), np.zeros(1, dtype=np.int64),
            np.zeros(LINK_SIZE, dtype=np.int64), loop.LoopLayout(link, layout.ring), setup.ss, setup.pp, setup.fx,
            setup.sf, timing, setup.counters, setup.histograms, setup.sums, setup.control, setup.slots,
            setup.excitation.signal, setup.ring.data, setup.ring.counter, setup.ring.consumed)


def _config(ticks, speed_rpm, controller):
    return (RigConfig().replace("loop", pace="fast", duration_s=ticks / 10_000.0, ring_seconds=ticks / 10_000.0 + 0.01)
            .replace("controller", mode=controller).replace("sim", speed_rpm=speed_rpm))


def record(ticks=50_000, speed_rpm=8000.0, controller="ppf+fxlms"):
    """Run the loop once; returns (setup, frames (ticks, width) as the loop saw them, ring rows (ticks, columns))."""
    setup = build(_config(ticks, speed_rpm, controller))
    loop.run_loop(*setup.kernel_args())
    ri = setup.layout.ring
    rows = setup.ring.data[:ticks].copy()
    commands = np.ascontiguousarray(rows[:, ri.command:ri.command + ri.actuators])
    plant = setup.driver.plant
    state = plant.make_state()
    first = plant.run(plant.offset_v[None, :], state)  # the sim driver's first frame: one step at the offset
    frames = np.vstack([first, plant.run(commands[:-1], state)])
    return setup, frames, rows


def measure(ticks=50_000, rounds=7, speed_rpm=8000.0, controller="ppf+fxlms", progress=None):
    """ns per tick of every part in :data:`PARTS`: {part: [one value per round]}; checks the replay first."""
    setup, frames, rows = record(ticks, speed_rpm, controller)
    lay, ri = setup.lay, setup.layout.ring
    fi = lay.frame
    n = fi.actuators
    voltage = np.ascontiguousarray(frames[:, fi.voltage:fi.voltage + n])
    current = np.ascontiguousarray(frames[:, fi.current:fi.current + n])
    virtual = np.ascontiguousarray(rows[:, ri.virtual:ri.virtual + n])
    commands = np.ascontiguousarray(rows[:, ri.command:ri.command + n])
    angle = np.ascontiguousarray(frames[:, fi.angle])
    speed = np.ascontiguousarray(frames[:, fi.speed])

    template = build(_config(ticks, speed_rpm, controller))  # fresh states, copied for every part's run
    check = copy.deepcopy(template)
    loop.run_link_loop(*_controller_side(check, frames))
    replayed = check.ring.data[:ticks, ri.virtual:ri.virtual + n]
    if not np.array_equal(replayed, virtual, equal_nan=True):
        raise RuntimeError("tick_parts: the loop fed the replayed frames does not reproduce the sim loop's "
                           "self-sensing; the breakdown would not time the loop's data")

    def run_part(part):
        s = copy.deepcopy(template)
        plant = s.driver.plant
        if part == "plant":
            state, out = plant.make_state(), np.empty_like(frames)
            began = time.perf_counter()
            plant_run(plant.kernel, state, commands, out)
        elif part == "self-sensing":
            out = np.empty((ticks, n, selfsense.OUT_SIZE))
            began = time.perf_counter()
            selfsense.bank_run(*s.ss, voltage, current, out)
        elif part == "PPF":
            out = np.empty(n)
            began = time.perf_counter()
            _ppf_part(s.pp.bank, s.pp.state, virtual, out)
        elif part == "FxLMS":
            out = np.empty(s.fx.actuators.shape[0])
            began = time.perf_counter()
            _fxlms_part(s.fx, angle, speed, virtual, out)
        elif part == "safety":
            out = np.empty(n)
            began = time.perf_counter()
            _safety_part(s.sf, commands, out)
        elif part == "ring row":
            began = time.perf_counter()
            _ring_part(rows, s.ring.data, s.ring.counter)
        elif part == "statistics":
            began = time.perf_counter()
            _statistics_part(virtual, s.histograms, s.counters, s.sums)
        elif part == "controller side":
            args = _controller_side(s, frames)
            began = time.perf_counter()
            loop.run_link_loop(*args)
        else:
            began = time.perf_counter()
            loop.run_loop(*s.kernel_args())
        return (time.perf_counter() - began) / ticks * 1e9

    results = {part: [] for part in PARTS}
    for part in PARTS:  # compile (or load) every part once outside the timing
        run_part(part)
    for round_ in range(rounds):
        order = PARTS if round_ % 2 == 0 else PARTS[::-1]
        for part in order:
            results[part].append(run_part(part))
        if progress:
            progress(round_ + 1, rounds)
    return results


def table(results):
    """Markdown rows: part, median ns per tick, min, max, share of the whole tick."""
    median = {part: statistics.median(values) for part, values in results.items()}
    whole = median["whole tick"]
    lines = ["| part | ns per tick, median | min | max | share of the whole tick |",
             "| --- | --- | --- | --- | --- |"]
    for part in PARTS:
        values = results[part]
        lines.append(f"| {part} | {median[part]:.0f} | {min(values):.0f} | {max(values):.0f} | "
                     f"{100 * median[part] / whole:.0f} % |")
    glue = median["controller side"] - sum(median[p] for p in CONTROLLER_PARTS)
    lines.append(f"| glue (controller side minus its parts) | {glue:.0f} | | | {100 * glue / whole:.0f} % |")
    lines.append(f"| plant + controller side (against the whole tick) | "
                 f"{median['plant'] + median['controller side']:.0f} | | | "
                 f"{100 * (median['plant'] + median['controller side']) / whole:.0f} % |")
    return "\n".join(lines)
