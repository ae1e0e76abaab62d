"""The compiled loop with the sim driver: determinism, faults, overrun policy, closed-loop FxLMS."""

import sys
import time

import numpy as np
import pytest
from numba.core.runtime import _nrt_python, rtsys

from dsp import safety
from rt import loop
from rt.build import build
from rt.links import one_x_amplitude as one_x
from hil.config import RigConfig
from rt.runner import LoopRun
from rt.session import RunResult

RATE_HZ = 10_000.0


def config(**sections):
    cfg = RigConfig().replace("loop", duration_s=0.5, pace="fast")
    for section, changes in sections.items():
        cfg = cfg.replace(section, **changes)
    return cfg


def run(cfg, **build_kwargs):
    setup = build(cfg, **build_kwargs)
    loop.run_loop(*setup.kernel_args())
    rows, _ = setup.ring.reader().read()  # the ring keeps the last 4 s
    return setup, rows


def test_same_seed_gives_bit_identical_runs_and_another_seed_does_not():
    _, first = run(config(sim={"seed": 5}))
    _, second = run(config(sim={"seed": 5}))
    _, other = run(config(sim={"seed": 6}))
    np.testing.assert_array_equal(first, second)
    virtual = slice(4, 8)
    assert not np.array_equal(first[:, virtual], other[:, virtual])


def test_nan_in_a_current_channel_latches_at_that_tick_and_heads_to_offset():
    setup, rows = run(config(controller={"mode": "fxlms"}), inject_nan=(1500, "current_2V_a"))
    latched, tick, reason = safety.fault_info(setup.sf.state)
    assert (latched, tick, reason) == (True, 1500, "non-finite input sample")
    command = rows[:, 12:16]
    before, after = command[1499], command[1500]
    step = setup.sf.params.step_v
    for a in range(4):  # from the faulting tick on, every command moves toward the offset (or sits on it)
        assert abs(after[a] - 500.0) <= max(abs(before[a] - 500.0) - step, 0.0) + 1e-9
    assert np.all(np.abs(command[1600:5000] - 500.0) < 1e-9)  # until the stop ramp at the end (tick 5000)


def test_a_350_us_stall_counts_exactly_three_overruns_and_rephases_without_a_burst():
    cfg = config(loop={"duration_s": 0.2})
    setup, rows = run(cfg, pace="virtual", stall_tick=1000, stall_ns=350_000, virtual_compute_ns=5_000)
    assert setup.counters[loop.C_OVERRUNS] == 3
    assert setup.counters[loop.C_MAX_CONSECUTIVE] == 1
    assert safety.fault_info(setup.sf.state)[0] is False
    # lateness histogram: every on-time tick woke exactly at its deadline on the virtual clock
    assert setup.histograms[1].sum() == setup.counters[loop.C_TICKS] - 1 - 1


def test_consecutive_overruns_latch_a_fault():
    cfg = config(loop={"duration_s": 0.05})
    setup, _ = run(cfg, pace="virtual", virtual_compute_ns=150_000)  # every tick takes 1.5 periods
    assert safety.fault_info(setup.sf.state)[2] == "consecutive overruns"


def test_fxlms_switched_on_reduces_the_1x_bearing_displacement_by_90_percent_within_8_s():
    """Thesis Fig 4.13 situation: FxLMS on 2H/2V with the virtual (self-sensed) displacement as its only sensor."""
    speed = 8000.0
    cfg = dict(loop={"duration_s": 9.0}, sim={"speed_rpm": speed})
    _, active = run(config(controller={"mode": "fxlms", "fxlms_on_s": 1.0}, **cfg))
    _, passive = run(config(**cfg))
    window = slice(-10200, -200)  # 8.0 s .. 9.0 s: up to 8 s after switch-on, before the stop ramp
    for column in (8, 9):  # true displacement at 2H and 2V
        reduction = 1 - one_x(active[window], column, speed) / one_x(passive[window], column, speed)
        assert reduction >= 0.9, (column, reduction)
    assert np.max(np.abs(active[window, 12:14] - 500.0)) <= 400.0


def test_runner_summary_has_the_documented_keys():
    setup = build(config())
    run_ = LoopRun(setup, realtime=False).start()
    run_.wait(60)
    summary = run_.summary()
    for key in ("ticks", "sim_time_s", "wall_time_s", "realtime_factor", "overruns", "compute_time_us",
                "lateness_us", "faults", "rt_privileges", "actuators"):
        assert key in summary
    assert set(summary["compute_time_us"]) >= {"p50", "p99", "p99_9", "max"}
    assert summary["actuators"]["2H"]["displacement_rms_um"]["virtual"] > 0
    assert summary["ticks"] >= 5000


def test_slots_are_not_read_while_a_write_is_in_progress():
    slots = np.zeros(loop.slots_size(4))
    snapshot, staging = slots.copy(), slots.copy()
    assert loop._read_slots(slots, staging, snapshot) is False  # nothing written since: nothing to take
    slots[loop.S_SEQ] = 3  # odd: a writer is mid-update
    slots[loop.S_MU] = 9.0
    assert loop._read_slots(slots, staging, snapshot) is False
    assert snapshot[loop.S_MU] == 0.0  # nothing copied from a half-written set
    slots[loop.S_SEQ] = 4
    assert loop._read_slots(slots, staging, snapshot) and snapshot[loop.S_MU] == 9.0
    slots[loop.S_MU] = 5.0  # changed without a sequence step (no writer does): not taken, nothing new was said
    assert loop._read_slots(slots, staging, snapshot) is False and snapshot[loop.S_MU] == 9.0


class _WrittenDuringTheCopy(np.ndarray):
    """Slots a writer changes while the reader copies them: reading element ``at`` begins a new write (the
    sequence goes odd, then even again, and the PPF switches move), as LoopSetup.set_slots from another
    thread can between two of the kernel's reads."""

    at = 0

    def __getitem__(self, key):
        value = super().__getitem__(key)
        if key == self.at:
            base = self.view(np.ndarray)
            base[loop.S_SEQ] += 2
            base[loop.S_PPF:loop.S_PPF + 4] = 1.0
        return value


def test_a_read_torn_by_a_writer_keeps_the_last_consistent_slots():
    """The kernel's logic run as Python (py_func) on slots written to mid-copy: the snapshot keeps the set it
    had, all four PPF switches off, rather than a half of the new one; the next clean read takes it whole."""
    plain = np.zeros(loop.slots_size(4))
    plain[loop.S_SEQ] = 2
    slots = plain.view(_WrittenDuringTheCopy)
    slots.at = loop.S_PPF + 2  # after two of the four switches were copied
    snapshot, staging = np.zeros_like(plain), plain.copy()  # the last set taken: sequence 0
    assert loop._read_slots.py_func(slots, staging, snapshot) is False
    np.testing.assert_array_equal(snapshot[loop.S_PPF:loop.S_PPF + 4], 0.0)
    slots.at = -1
    assert loop._read_slots.py_func(slots, staging, snapshot) is True
    np.testing.assert_array_equal(snapshot[loop.S_PPF:loop.S_PPF + 4], 1.0)


def test_ppf_on_the_run_up_cuts_the_first_resonance_peak_by_a_third():
    """Thesis Fig 4.12 situation: 4000 -> 8000 rpm in 18 s, PPF on all four virtual displacements."""
    cfg = dict(loop={"duration_s": 18.0, "ring_seconds": 18.5}, sim={"ramp_rpm": (4000.0, 8000.0, 18.0)})
    _, passive = run(config(**cfg))
    _, active = run(config(controller={"mode": "ppf"}, **cfg))

    def peak(rows, column):
        blocks = rows[:180000, column].reshape(-1, 1000)  # 0.1 s envelope blocks
        return np.sqrt(2) * blocks.std(axis=1)[5:].max()  # after the filters' start-up

    for column in (8, 9):
        assert 1 - peak(active, column) / peak(passive, column) >= 0.33
    assert peak(active, 12) <= 100.0  # volts at 2H


def test_inf_in_the_encoder_angle_latches_a_fault():
    setup, _ = run(config(controller={"mode": "fxlms"}), inject_inf=(777, "angle_rad"))
    assert safety.fault_info(setup.sf.state) == (True, 777, "non-finite input sample")


def test_ppf_switched_on_through_the_slots_while_the_loop_runs():
    """Real-time pacing gives the Python side most of a second to flip the slot (no speed is asserted)."""
    import time

    setup = build(config(loop={"duration_s": 1.5, "pace": "realtime"}))
    running = LoopRun(setup, realtime=False).start()
    while setup.counters[loop.C_TICKS] < 2000:
        time.sleep(0.001)
    setup.set_slots(ppf_on=[True] * 4)
    switched_at = int(setup.counters[loop.C_TICKS])
    running.wait(60)
    assert switched_at < 12_000, "the test thread was held off for over a second"
    rows, _ = setup.ring.reader().read()
    command = rows[:, 12] - 500.0
    assert np.all(command[:2000] == 0.0)
    assert np.std(command[switched_at + 500:14_900]) > 1.0


@pytest.fixture(scope="module")
def ten_seconds_at_8000():
    """(config of 10 s of FxLMS from the start, the run of it without a glitch, the run without control)."""
    cfg = config(loop={"duration_s": 10.0, "ring_seconds": 10.5}, sim={"speed_rpm": 8000.0},
                 controller={"mode": "fxlms", "fxlms_on_s": 0.0})
    return cfg, run(cfg)[1], run(config(loop={"duration_s": 10.0, "ring_seconds": 10.5}, sim={"speed_rpm": 8000.0}))[1]


# One bad sample of each kind that feeds the chain or the controllers: NaN, and finite values at 10x and 1e6x the
# channel's plausible range (the IMS preset's: 0.983 A of its [adc] coding, 1050 V, 17700 rpm of its [limits]; the
# angle's one turn).
GLITCHES = [("current_2V_a", np.nan), ("angle_rad", np.nan), ("current_2V_a", 9.83), ("current_2V_a", 0.983e6),
            ("voltage_2V_v", 10_500.0), ("voltage_2V_v", -1.05e9), ("speed_rpm", 177_000.0), ("speed_rpm", 1.77e10),
            ("angle_rad", 62.8), ("angle_rad", -6.28e6)]


@pytest.mark.parametrize("channel, value", GLITCHES)
def test_after_a_bad_sample_and_a_clear_the_channel_recovers_and_fxlms_converges_again(ten_seconds_at_8000, channel,
                                                                                      value):
    """A DAQ glitch (one bad sample: a stack voltage or current, which feed the self-sensing chain, the speed or
    the encoder angle, which feed FxLMS) while FxLMS acts: the fault latches in that tick and the commands go to
    the offset; after the clear (0.1 s later) the self-sensed channel is finite and FxLMS cuts the 1X by 90 %
    again, as in the run without the glitch, its residual 1X within 5 % of that run's."""
    speed = 8000.0
    cfg, clean, passive = ten_seconds_at_8000
    injection = {"inject_nan": (20_000, channel)} if np.isnan(value) else {"inject_value": (20_000, channel, value)}
    setup, glitched = run(cfg, clear_tick=21_000, **injection)
    ri = setup.layout.ring
    virtual_2v, command = ri.virtual + 1, slice(ri.command, ri.command + 4)
    assert glitched[19_999, ri.safety_mode] == safety.MODE_RUN and glitched[20_000, ri.safety_mode] == safety.MODE_FAULT
    recorded = {"current_2V_a": ri.current + 1, "voltage_2V_v": ri.voltage + 1, "speed_rpm": ri.speed,
                "angle_rad": ri.angle}[channel]
    np.testing.assert_array_equal(glitched[20_000, recorded], value)  # the recorded raw sample is the glitch itself
    assert setup.counters[loop.C_REFUSED] == 1
    assert np.all(np.abs(glitched[20_200:21_000, command] - 500.0) < 1e-9)  # at the offset until the clear
    assert np.all(np.isfinite(glitched[20_000:, virtual_2v]))  # the chain never took the NaN in
    # nor a finite spike: 9.83 A for one tick would put some 70 um on the virtual displacement (9 A x 0.1 ms of charge
    # x 1 / (n d33 k_stack) = 0.071 m/C); held instead, it stays within the uncontrolled rotor's own vibration
    faulted = slice(20_000, 21_000)
    assert np.max(np.abs(glitched[faulted, virtual_2v])) <= 2.0 * np.max(np.abs(passive[faulted, virtual_2v]))
    assert glitched[21_000, ri.safety_mode] == safety.MODE_RUN and safety.fault_info(setup.sf.state)[0] is False
    window = slice(-10_200, -200)  # the last second before the stop ramp: 9 s after the clear
    for column in (ri.true, ri.true + 1):  # true displacement at 2H and 2V
        reduction = 1 - one_x(glitched[window], column, speed) / one_x(passive[window], column, speed)
        clean_reduction = 1 - one_x(clean[window], column, speed) / one_x(passive[window], column, speed)
        assert reduction >= 0.9 and abs(reduction - clean_reduction) <= 0.02, (column, reduction, clean_reduction)
        residual, clean_residual = one_x(glitched[window], column, speed), one_x(clean[window], column, speed)
        assert abs(residual - clean_residual) <= 0.05 * clean_residual, (column, residual, clean_residual)
    # the virtual displacement agrees with the true one as in the clean run
    agreement = one_x(glitched[window], virtual_2v, speed) / one_x(glitched[window], ri.true + 1, speed)
    clean_agreement = one_x(clean[window], virtual_2v, speed) / one_x(clean[window], ri.true + 1, speed)
    assert abs(agreement - clean_agreement) <= 0.02 * clean_agreement, (agreement, clean_agreement)


def test_clear_fault_clears_a_latched_fault_and_the_summary_keeps_it_marked_cleared():
    setup = build(config(loop={"duration_s": 1.5, "pace": "realtime"}), inject_nan=(2000, "current_2H_a"))
    running = LoopRun(setup, realtime=False).start()
    while running.running and not safety.fault_info(setup.sf.state)[0]:
        time.sleep(0.01)
    cleared = running.clear_fault()
    running.wait(60)
    assert cleared == {"tick": 2000, "time_s": 0.2, "reason": "non-finite input sample: current_2H_a = nan A",
                       "cleared": True}
    summary = running.summary()
    assert summary["faults"] == [cleared]  # nothing latched at the end
    assert RunResult(summary=summary, reference={}, privileges={}).exit_status == 0


def test_the_loop_on_borrowed_arrays_leaks_nothing_and_keeps_every_reference():
    # A safety net around the borrowing (dsp.borrow; tests/dsp/test_borrow.py shows the borrowing
    # itself): whatever run_loop allocates is still freed exactly once, and no array passed in
    # loses or gains a Python reference (a borrowed member handed back counted would)
    setup = build(config(loop={"duration_s": 0.05}, controller={"mode": "ppf+fxlms"}))
    loop.run_loop(*build(config(loop={"duration_s": 0.001})).kernel_args())  # compiled outside the counts
    args = setup.kernel_args()
    references = [sys.getrefcount(a) for a in (setup.ring.data, setup.counters, setup.sums)]
    _nrt_python.memsys_enable_stats()
    try:
        before = rtsys.get_allocation_stats()
        ticks = loop.run_loop(*args)
        after = rtsys.get_allocation_stats()
    finally:
        _nrt_python.memsys_disable_stats()
    assert ticks >= 500 and setup.counters[loop.C_DONE] == 1
    allocated, freed = after.alloc - before.alloc, after.free - before.free
    assert allocated > 0 and allocated == freed
    assert after.mi_alloc - before.mi_alloc == after.mi_free - before.mi_free
    assert [sys.getrefcount(a) for a in (setup.ring.data, setup.counters, setup.sums)] == references
