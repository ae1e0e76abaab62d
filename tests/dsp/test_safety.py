"""The safety layer on its own: clamps, window, slew, latched faults, watchdog, stop ramp."""

import numpy as np
import pytest

from dsp import safety

PARAMS = safety.SafetyParams(slew_v_per_s=1e5)  # 10 V per tick at 10 kHz
STEP_V = 10.0


def run(state, commands, finite=True, fresh=True, stop=False, overrun=False, start_tick=0):
    out = np.empty(4)
    kernel = PARAMS.kernel_params()
    outputs, modes = [], []
    for k, command in enumerate(commands):
        modes.append(safety.safety_step(kernel, state, np.asarray(command, dtype=float), finite, fresh, stop,
                                        overrun, start_tick + k, out))
        outputs.append(out.copy())
    return np.array(outputs), modes


def at_offset():
    state = safety.make_state(PARAMS, 4)
    run(state, [[500.0] * 4] * 60)  # ramp up from 0 V at the slew limit
    return state


def test_starts_at_zero_and_ramps_to_the_command_at_the_slew_limit():
    state = safety.make_state(PARAMS, 4)
    outputs, _ = run(state, [[500.0] * 4] * 60)
    assert np.all(np.abs(np.diff(outputs[:, 0], prepend=0.0)) <= STEP_V + 1e-12)
    assert outputs[49, 0] == pytest.approx(500.0) and outputs[48, 0] < 500.0


def test_window_and_clamp_hold_under_a_saturated_controller():
    state = at_offset()
    outputs, _ = run(state, [[5000.0, -5000.0, 1e9, -1e9]] * 100)
    assert np.all(outputs[:, [0, 2]] <= 900.0) and np.all(outputs[:, [1, 3]] >= 100.0)
    assert outputs[-1].tolist() == [900.0, 100.0, 900.0, 100.0]
    assert np.all(np.abs(np.diff(outputs, axis=0)) <= STEP_V + 1e-12)


def test_clamp_never_lets_a_stack_see_tension():
    params = safety.SafetyParams(offset_v=100.0, window_v=400.0)
    state = safety.make_state(params, 4)
    out = np.empty(4)
    for k in range(200):
        safety.safety_step(params.kernel_params(), state, np.full(4, -300.0), True, True, False, False, k, out)
        assert np.all(out >= 0.0)


def test_non_finite_input_latches_and_heads_to_offset_in_the_same_tick():
    state = at_offset()
    run(state, [[560.0] * 4] * 10)
    outputs, modes = run(state, [[560.0] * 4] * 10, finite=False, start_tick=1000)
    assert modes[0] == safety.MODE_FAULT
    assert outputs[0, 0] == pytest.approx(550.0)  # moving toward 500 V from the same tick
    assert outputs[-1, 0] == pytest.approx(500.0)
    assert safety.fault_info(state) == (True, 1000, "non-finite input sample")
    # the latch holds after the input is fine again, until the explicit reset
    outputs, modes = run(state, [[560.0] * 4] * 10)
    assert set(modes) == {safety.MODE_FAULT} and outputs[-1, 0] == 500.0
    safety.reset_fault(state)
    outputs, modes = run(state, [[560.0] * 4] * 10)
    assert modes[-1] == safety.MODE_RUN and outputs[-1, 0] == pytest.approx(560.0)


def test_nan_command_latches_its_own_reason():
    state = at_offset()
    run(state, [[np.nan, 500.0, 500.0, 500.0]], start_tick=7)
    assert safety.fault_info(state) == (True, 7, "non-finite controller output")


def test_stale_input_trips_the_watchdog_after_n_ticks():
    state = at_offset()
    _, modes = run(state, [[520.0] * 4] * 9, fresh=False)
    assert set(modes) == {safety.MODE_RUN}
    _, modes = run(state, [[520.0] * 4], fresh=False, start_tick=9)
    assert modes[0] == safety.MODE_FAULT and safety.fault_info(state)[2] == "stale input (watchdog)"


def test_stop_ramps_to_offset_then_to_zero_never_stepping():
    state = at_offset()
    run(state, [[700.0] * 4] * 30)
    outputs, modes = run(state, [[700.0] * 4] * 200, stop=True)
    assert np.all(np.abs(np.diff(outputs[:, 0])) <= STEP_V + 1e-12)
    first_zero = int(np.argmax(outputs[:, 0] == 0.0))
    assert outputs[first_zero - 50, 0] == pytest.approx(500.0, abs=STEP_V)  # passed through the offset
    assert modes[-1] == safety.MODE_STOPPED and np.all(outputs[-1] == 0.0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"min_v": -10.0}, "min_v must be >= 0"),
        ({"max_v": 0.0}, "min_v must be < max_v"),
        ({"offset_v": 1200.0}, r"offset_v must lie in \[min_v, max_v\]"),
        ({"slew_v_per_s": 0.0}, "slew_v_per_s must be > 0"),
        ({"watchdog_ticks": 0}, "watchdog_ticks must be an integer >= 1"),
        ({"window_v": float("nan")}, "window_v must be finite"),
    ],
)
def test_rules_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        safety.SafetyParams(**kwargs)
