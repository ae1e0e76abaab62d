"""The safety layer between the controllers and the 1000 V stacks.

Per tick and actuator the command passes, in this order:

1. **Fault check**: an input sample the rig cannot have produced (a
   non-finite value on a channel that must be measured, or any value outside
   the channel's plausible range: :func:`screen_sample` against the limits
   of :func:`input_limits`) or a non-finite controller output latches a
   fault, with its tick index, reason and (for an input) the channel and
   value; from that same tick the target is the offset voltage. Only an
   explicit reset clears the latch. The loop holds the channel's last
   plausible value instead (rt.loop), so the bad sample never reaches a
   filter, integrator or adaptive weight.
2. **Watchdog**: no fresh input frame for ``watchdog_ticks`` ticks latches a
   stale-input fault (target: the offset). A driver's link fault (bus-off,
   disconnect, no block within its wall-clock watchdog) is latched by the
   DAQ-paced loop with :func:`latch` in the same way.
3. **Stop**: a stop request ramps every stack to the offset, then to 0 V.
4. **Window**: the controller's deviation from the offset is limited to
   +-``window_v``, then the command is clamped to [``min_v``, ``max_v``]
   (stacks must never see tension: default 0..1000 V).
5. **Slew**: the output moves at most ``slew_v_per_s`` / rate per tick
   toward the target, on every path, fault and stop included (a step of
   hundreds of volts is itself a hazard for the stack).

Reasons are the ``FAULT_*`` codes; ``FAULT_NAMES`` spells them for people.
"""

from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

from dsp._checks import finite_number, positive_number, require

FAULT_NONE = 0
FAULT_NON_FINITE_INPUT = 1
FAULT_NON_FINITE_COMMAND = 2
FAULT_STALE_INPUT = 3
FAULT_OVERRUNS = 4
FAULT_LINK = 5
FAULT_LINK_TIMEOUT = 6
FAULT_IMPLAUSIBLE_INPUT = 7
FAULT_NAMES = {
    FAULT_NONE: "none",
    FAULT_NON_FINITE_INPUT: "non-finite input sample",
    FAULT_NON_FINITE_COMMAND: "non-finite controller output",
    FAULT_STALE_INPUT: "stale input (watchdog)",
    FAULT_OVERRUNS: "consecutive overruns",
    FAULT_LINK: "link fault (the link's counters say which: bus-off, error-passive, disconnect, transmit queue "
                "full, a DAQ that ended its stream)",
    FAULT_LINK_TIMEOUT: "no input from the link within the watchdog time",
    FAULT_IMPLAUSIBLE_INPUT: "input sample outside its plausible range",
}

MODE_RUN = 0
MODE_FAULT = 1
MODE_STOPPING = 2
MODE_STOPPED = 3

# state vector layout: [latched, fault tick, fault reason, ticks since fresh, stop phase, detail a, detail b] + one
# output per actuator. The details of the fault latched (-1 and NaN: none), by reason: a bad input sample: its frame
# channel and value; stale input: the samples held in a row and the watchdog's count; no input from the link: the
# silence (ns) and the longest the loop's own thread went without running meanwhile (ns: a host stall)
_LATCHED, _TICK, _REASON, _STALE, _STOP, _DETAIL_A, _DETAIL_B = range(7)
OUTPUTS = 7  # first output column of the state

# rows of an input-limits array (3, channels): the plausible range [low, high] of each frame channel, and whether
# the channel must be measured (1: NaN is a fault; 0: NaN means the rig does not measure it, e.g. a reference)
LIMIT_LOW, LIMIT_HIGH, LIMIT_REQUIRED = range(3)

SafetyKernelParams = namedtuple("SafetyKernelParams", "min_v max_v offset_v window_v step_v watchdog_ticks "
                                                      "max_consecutive_overruns")
SafetyKernelParams.__doc__ = """The kernel's limits (floats): V, the largest step per tick (V), counts."""


@dataclass(frozen=True)
class SafetyParams:
    """Limits in V and V/s; ``watchdog_ticks`` >= 1; ``max_consecutive_overruns`` >= 1."""

    min_v: float = 0.0
    max_v: float = 1000.0
    offset_v: float = 500.0
    window_v: float = 400.0
    slew_v_per_s: float = 2.0e5
    watchdog_ticks: int = 10
    max_consecutive_overruns: int = 5
    rate_hz: float = 10_000.0

    def __post_init__(self):
        low = finite_number(self.min_v, "min_v")
        high = finite_number(self.max_v, "max_v")
        offset = finite_number(self.offset_v, "offset_v")
        require(low >= 0.0, f"min_v must be >= 0 (stacks must never see tension), got {low:g}")
        require(low < high, f"min_v must be < max_v, got {low:g} >= {high:g}")
        require(low <= offset <= high, f"offset_v must lie in [min_v, max_v] = [{low:g}, {high:g}], got {offset:g}")
        positive_number(self.window_v, "window_v")
        positive_number(self.slew_v_per_s, "slew_v_per_s")
        positive_number(self.rate_hz, "rate_hz")
        for name in ("watchdog_ticks", "max_consecutive_overruns"):
            value = getattr(self, name)
            require(isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 1,
                    f"{name} must be an integer >= 1, got {value!r}")

    def kernel_params(self):
        """The :class:`SafetyKernelParams` of these limits at ``rate_hz``."""
        return SafetyKernelParams(float(self.min_v), float(self.max_v), float(self.offset_v), float(self.window_v),
                                  self.slew_v_per_s / self.rate_hz, float(self.watchdog_ticks),
                                  float(self.max_consecutive_overruns))


def make_state(params, actuators):
    """Fresh safety state for ``actuators`` stacks: no fault, outputs at 0 V (the stacks start unpowered)."""
    state = np.zeros(OUTPUTS + int(actuators))
    state[_DETAIL_A] = -1.0
    state[_DETAIL_B] = np.nan
    return state


def input_limits(low, high, required):
    """The limits array (3, channels) :func:`screen_sample` checks, from per-channel sequences.

    ``low`` <= ``high`` (either may be infinite: unbounded on that side); ``required``: True where a
    NaN is a fault. ValueError naming the channel index and the rule otherwise.
    """
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    required = np.asarray(required, dtype=bool)
    require(low.ndim == 1 and low.shape == high.shape == required.shape,
            f"low, high and required must be 1-D of one length, got shapes {low.shape}, {high.shape}, "
            f"{required.shape}")
    for ch in range(low.shape[0]):
        require(not (np.isnan(low[ch]) or np.isnan(high[ch])) and low[ch] <= high[ch],
                f"channel {ch}: the plausible range needs low <= high, got [{low[ch]:g}, {high[ch]:g}]")
    return np.vstack([low, high, required.astype(float)])


@njit(cache=True, nogil=True, inline="always")
def screen_sample(limits, channel, value):
    """0 if ``value`` is a plausible sample of ``channel``, else the ``FAULT_*`` code it earns.

    NaN: a fault (:data:`FAULT_NON_FINITE_INPUT`) only where the channel is required; +-Inf always that
    fault; a finite value outside [low, high]: :data:`FAULT_IMPLAUSIBLE_INPUT`.
    """
    if value != value:
        return FAULT_NON_FINITE_INPUT if limits[LIMIT_REQUIRED, channel] != 0.0 else 0
    if value == np.inf or value == -np.inf:
        return FAULT_NON_FINITE_INPUT
    if value < limits[LIMIT_LOW, channel] or value > limits[LIMIT_HIGH, channel]:
        return FAULT_IMPLAUSIBLE_INPUT
    return 0


def outputs(state):
    """The view of the outputs (actuators,) V in a safety state."""
    return state[OUTPUTS:]


@njit(cache=True, nogil=True)
def reset_fault(state):
    """Clear a latched fault (the explicit reset); the outputs keep their present value."""
    state[_LATCHED] = 0.0
    state[_TICK] = 0.0
    state[_REASON] = 0.0
    state[_STALE] = 0.0
    state[_DETAIL_A] = -1.0
    state[_DETAIL_B] = np.nan


@njit(cache=True, nogil=True)
def latch(state, tick, reason):
    """Latch a fault (``FAULT_*`` code) at ``tick`` unless one is latched already (the first reason stays)."""
    if state[_LATCHED] == 0.0:
        state[_LATCHED] = 1.0
        state[_TICK] = tick
        state[_REASON] = reason


@njit(cache=True, nogil=True, inline="always")
def is_latched(state):
    """True while a fault is latched."""
    return state[_LATCHED] != 0.0


@njit(cache=True, nogil=True)
def latch_detail(state, tick, reason, a, b):
    """:func:`latch` keeping the fault's two details (see the state layout: for a bad input sample its frame
    channel index and value; for a link silence its length and the loop's longest stall meanwhile, ns)."""
    if state[_LATCHED] == 0.0:
        latch(state, tick, reason)
        state[_DETAIL_A] = a
        state[_DETAIL_B] = b


@njit(cache=True, nogil=True)
def safety_step(params, state, command_v, inputs_finite, fresh, stop, overrun_fault, tick, out):
    """One tick of the safety layer for every actuator; returns a ``MODE_*`` code.

    params: :class:`SafetyKernelParams`; state (OUTPUTS + actuators,) from
    :func:`make_state`; command_v (actuators,) controller output in V (absolute);
    inputs_finite, fresh, stop, overrun_fault: booleans of this tick; out (actuators,) V.
    """
    low = params.min_v
    high = params.max_v
    offset = params.offset_v
    window = params.window_v
    step = params.step_v
    actuators = command_v.shape[0]
    if fresh:
        state[_STALE] = 0.0
    else:
        state[_STALE] += 1.0
        if state[_STALE] >= params.watchdog_ticks:
            latch_detail(state, tick, FAULT_STALE_INPUT, state[_STALE], params.watchdog_ticks)
    if not inputs_finite:
        latch(state, tick, FAULT_NON_FINITE_INPUT)
    if overrun_fault:
        latch(state, tick, FAULT_OVERRUNS)
    for a in range(actuators):
        if not np.isfinite(command_v[a]):
            latch(state, tick, FAULT_NON_FINITE_COMMAND)

    mode = MODE_RUN
    if stop:
        mode = MODE_STOPPING
    elif state[_LATCHED] != 0.0:
        mode = MODE_FAULT

    settled = True
    for a in range(actuators):
        if mode == MODE_RUN:
            deviation = min(max(command_v[a] - offset, -window), window)
            target = min(max(offset + deviation, low), high)
        elif mode == MODE_FAULT:
            target = offset
        else:
            # stop: to the offset first, then down to 0 V (or min_v) once all are there
            target = offset if state[_STOP] == 0.0 else max(low, 0.0)
        previous = state[OUTPUTS + a]
        value = min(max(target, previous - step), previous + step)
        state[OUTPUTS + a] = value
        out[a] = value
        if value != target:
            settled = False
    if mode == MODE_STOPPING and settled:
        if state[_STOP] == 0.0:
            state[_STOP] = 1.0
        else:
            mode = MODE_STOPPED
    return mode


def fault_info(state):
    """(latched, tick, reason name) of a safety state."""
    return bool(state[_LATCHED]), int(state[_TICK]), FAULT_NAMES[int(state[_REASON])]


def fault_detail(state):
    """(reason code, detail a, detail b) of the latched fault (the details by reason: the state layout); None when
    none is latched or it has no details."""
    if not state[_LATCHED] or state[_DETAIL_A] < 0:
        return None
    return int(state[_REASON]), float(state[_DETAIL_A]), float(state[_DETAIL_B])
