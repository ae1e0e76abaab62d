"""The fake DAQ: the HIL plant behind a real bus endpoint, speaking the wire formats of docs/wire-formats.md.

It plays the rig's DAQ front-end: samples the simulated plant at its own
sample clock, sends blocks of samples, applies the command blocks it
receives, and injects the faults a real link has. Two clocks:

- ``lockstep``: the DAQ sends block k, then waits for the command block
  answering it (or its watchdog) before it steps the plant through block k+1.
  The run no longer depends on how fast this machine is, so a test's closed
  loop over a bus is deterministic (the lockstep mode of HIL simulators, as
  in PX4's SITL).
- ``realtime``: the sample clock is the wall clock (benchmarks, a rig PC's vcan).

The command answering input sample s acts at sample s + ``command_delay``
(default one block, the least possible; the rig's ``[driver].command_delay_ticks``
must say the same, for the FxLMS secondary path): a fixed I/O latency, as a
synchronous DAQ has. A command that has not arrived by then is counted in
``commands_missing`` and the last one is held. The amplifier slews at the
rig's slew limit (``slew_v_per_s``, :func:`slewed_v`): the commands of a rig
PC's safety layer pass unchanged, a late one after a held one is reached at
that rate, never in one jump. When no command arrives for
``command_watchdog_s`` (realtime), or the commands answering a block do not
come within it (lockstep), or the DAQ leaves the bus (bus-off), the DAQ
takes every stack to the offset voltage (at the slew limit, as the rig PC's
safety layer does) until commands come again: the DAQ side of the safe
state. Values beyond the ADC's range saturate (counted in ``saturated``).
``applied`` logs the command the plant got at every sample, ``injected``
what the injector did.
"""

import threading
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from dsp.clock import monotonic_ns
from dsp.realtime import acquire_realtime
from hil.plant import Plant, plant_run


SLEW_TOLERANCE = 1e-9  # relative: a change of one slew step, to rounding, is within the slew limit


@njit(cache=True, nogil=True)
def slewed_v(previous_v, command_v, step_v):
    """The amplifier's output (V) at the next sample: ``command_v`` where it is within one slew step ``step_v``
    of ``previous_v`` (to rounding: every command a rig PC's safety layer slew-limited passes bit for bit),
    else one step towards it; a non-finite command holds the output. A stack's current follows dU/dt, so a
    command that came late after a held one, applied in one jump of two steps, would draw twice the slew
    current (beyond the IMS converter's +-0.98 A); an amplifier reaches it at its slew rate."""
    if not np.isfinite(command_v):
        return previous_v
    change = command_v - previous_v
    if abs(change) <= step_v * (1.0 + SLEW_TOLERANCE):
        return command_v
    return previous_v + step_v if change > 0.0 else previous_v - step_v


class LineFull(OSError):
    """The line has no room for a block now (nobody reads the other end): a real-time DAQ's sample clock does
    not wait for it, the block is not sent (counted in ``FakeDaq.unsent_line_full``)."""


@dataclass(frozen=True)
class FaultPlan:
    """Faults to inject, by block number (0-based; ``*_every = k`` hits blocks k-1, 2k-1, ...; 0: never)."""

    drop_every: int = 0
    duplicate_every: int = 0
    reorder_every: int = 0  # swap that block with the next one
    corrupt_every: int = 0  # flip one byte inside the block
    stall_at_block: int = -1
    stall_s: float = 0.0
    bus_off_at_block: int = -1  # CAN: error frame "bus_off", silence for bus_off_s, then "restarted"
    bus_off_s: float = 0.5
    disconnect_at_block: int = -1  # serial: the DAQ closes the line
    # a spike: the first sample of that block reads spike_value on block channel spike_channel before the
    # converter, which then clips it to its full scale as a real one would (the wire formats carry counts)
    spike_at_block: int = -1
    spike_channel: str = ""
    spike_value: float = 0.0

    def hits(self, every, block):
        return every > 0 and (block + 1) % every == 0


class FakeDaq:
    """``FakeDaq(plant_config, endpoint, input_format, command_format, pace, faults, blocks)``; a thread.

    ``endpoint``: the DAQ's end of a bus, any object with ``send(payload)``, ``receive(timeout_s)`` (and, for
    the fault injector, ``send_corrupted`` and, on CAN, ``send_condition(name)``: an error frame): :func:`drivers.fake_daq.can_daq` and
    :func:`drivers.fake_daq.pty_daq` give it a python-can bus or a pseudo-terminal; ``blocks``: stop after that many blocks (None: until :meth:`stop`);
    ``unread_bytes``: a callable, the bytes the line holds that the rig PC has not read (a pty's): a lockstep
    DAQ offers its first block again only once the last offer was read, so a rig PC busy elsewhere (a cold
    compile holds its GIL) never finds the line full of offers, one of them cut short, whose broken message
    takes the next block (block 1) with it.
    """

    def __init__(self, plant_config, endpoint, input_format, command_format, pace="lockstep", faults=FaultPlan(),
                 blocks=None, command_watchdog_s=0.5, offset_v=500.0, slew_v_per_s=2.0e5, command_delay=None,
                 on_disconnect=None, on_close=None, peer_gone_s=None, cpu=None, unread_bytes=None):
        if pace not in ("lockstep", "realtime"):
            raise ValueError(f"pace must be lockstep or realtime, got {pace!r}")
        if input_format.samples != command_format.samples:
            raise ValueError("input and command blocks must hold the same number of samples")
        self.plant = Plant(plant_config)
        # compile the plant's step here, in the caller's thread: a numba compile holds the GIL, and in the
        # DAQ's thread it would stall the rig PC's threads of the same process mid-run (no rows: no step)
        plant_run(self.plant.kernel, self.plant.state, np.empty((0, self.plant.layout.n_actuators)),
                  np.empty((0, len(self.plant.channels))))
        slewed_v(0.0, 0.0, 1.0)  # the amplifier's too: compiled on the first answer, it held a rig PC's block 1 s
        monotonic_ns()  # and the endpoints' clock: loaded in the DAQ's thread, it raced a rig PC's numba.typeof
        self.rate_hz = plant_config.rate_hz
        self.endpoint = endpoint
        self.input_format = input_format
        self.command_format = command_format
        self.pace = pace
        self.faults = faults
        self.blocks = blocks
        self.command_watchdog_s = float(command_watchdog_s)
        if peer_gone_s is not None and not peer_gone_s > 0:
            raise ValueError(f"peer_gone_s must be > 0 s (or None: never), got {peer_gone_s!r}")
        self.peer_gone_s = peer_gone_s
        self.cpu = cpu  # pin the clock's thread to this core with SCHED_FIFO (None: as the OS schedules it)
        self.unread_bytes = unread_bytes
        self.privileges = {}
        self.peer_seen = False  # a command block has come: a rig PC is (or was) on the other end
        self.resent_before_peer = 0  # lockstep: block 0 offered again while no rig PC answered
        self.ended = None  # why the clock stopped: "blocks", "stopped", "peer_gone", "disconnect", "error"
        self._last_command_s = None
        self._last_payload = None
        self.offset_v = float(offset_v)
        self.on_disconnect = on_disconnect
        self._on_close = on_close
        self._stall_until = 0.0  # realtime: blocks due before this monotonic time are not sent
        self.samples = input_format.samples
        self.command_delay = self.samples if command_delay is None else int(command_delay)
        if self.command_delay < self.samples:
            raise ValueError(f"command_delay must be >= one block ({self.samples} samples): a command cannot act "
                             f"before its block was sent, got {self.command_delay}")
        self.slew_step_v = float(slew_v_per_s) / self.rate_hz
        self.actuators = self.plant.layout.n_actuators
        if len(command_format.channels) != self.actuators:
            raise ValueError(f"the command block holds {len(command_format.channels)} channels, the plant has "
                             f"{self.actuators} actuators ({', '.join(self.plant.layout.actuators)})")
        self._low, self._high = input_format.limits()
        self.saturated = 0  # samples x channels the ADC clipped
        self._columns = [self.plant.channel(self._plant_channel(name)) for name in input_format.names]
        self._spike_column = None
        if faults.spike_at_block >= 0:
            if faults.spike_channel not in input_format.names:
                raise ValueError(f"spike channel {faults.spike_channel!r} is not in the block (channels: "
                                 f"{', '.join(input_format.names)})")
            self._spike_column = list(input_format.names).index(faults.spike_channel)
        self.applied = []
        self.injection_log = []  # (first sample of the block, what was done to it), in order
        self.injected = {"dropped": 0, "duplicated": 0, "reordered": 0, "corrupted": 0, "stalls": 0,
                         "stalled_blocks": 0, "bus_offs": 0, "disconnects": 0, "watchdog_trips": 0, "spikes": 0}
        self.blocks_sent = 0
        self.unsent_line_full = 0  # blocks a full line (no reader) could not take: a real-time clock never waits
        self.command_blocks_received = 0
        self.safe_from_sample = None  # first sample the DAQ held at the offset because of a fault
        self.error = None
        self._commands = np.full((self.samples, self.actuators), self.offset_v)  # the block being stepped, V
        self._answers = {}  # input sample index -> the command (actuators,) V answering it
        self._newest_answer = -1
        self._safe = False
        self.commands_missing = 0
        self._held = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-daq", daemon=True)

    # -- control --------------------------------------------------------------------------------
    def _plant_channel(self, name):
        """The plant channel a block channel samples (ValueError naming the block channel if none)."""
        targets = self.plant.layout.block_target(name)
        if not targets:
            layout = self.plant.layout
            wires = [layout.wire_name(x) for x in layout.sensors]
            stacks = [c for c in layout.link_channels if c not in {x.name for x in layout.sensors}]
            raise ValueError(f"block channel {name!r} is not a channel of the plant ({', '.join(stacks + wires)})")
        return targets[0]  # a strain gauge: the stack's elongation, as the plant gives it

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=5.0)

    def close(self):
        """Release the bus endpoint (after :meth:`stop`)."""
        if self._on_close is not None:
            self._on_close()
            self._on_close = None

    def join(self, timeout=None):
        self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def applied_commands(self):
        """(samples, actuators) V: the command of every sample the plant stepped through."""
        return np.vstack(self.applied) if self.applied else np.zeros((0, self.actuators))

    # -- the sample clock -----------------------------------------------------------------------
    def _run(self):
        if self.cpu is not None:
            self.privileges = acquire_realtime(self.cpu)
        self.started_s = time.monotonic()
        try:
            block = 0
            next_time = time.monotonic()
            last_command = time.monotonic()
            while not self._stop.is_set() and (self.blocks is None or block < self.blocks):
                if self._peer_gone():
                    self.ended = "peer_gone"
                    break
                first = block * self.samples
                if self.pace == "realtime":
                    next_time += self.samples / self.rate_hz
                    delay = next_time - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    if self._drain(0.0):
                        last_command = time.monotonic()
                    elif time.monotonic() - last_command > self.command_watchdog_s:
                        self._go_safe(first, watchdog=True)
                self._commands = self._block_commands(first)
                answerable = self._step_and_send(block, first)
                if self.pace == "lockstep" and answerable:
                    while not self._await_answer(first):
                        if self._stop.is_set():
                            break
                        if self.peer_seen:
                            self._go_safe(first + self.samples, watchdog=True)
                            break
                        # no rig PC yet: the plant waits for one, and the block is offered again (a bus
                        # joined later never saw it; a pty's reader skips the copies when it syncs), on a pty
                        # once the last offer was read
                        if self.unread_bytes is None or self.unread_bytes() == 0:
                            self._send(self._last_payload)
                            self.resent_before_peer += 1
                block += 1
            if self.ended is None:
                self.ended = "stopped" if self._stop.is_set() else "blocks"
        except Exception as error:  # noqa: BLE001 - reported by the test or CLI that runs the DAQ
            self.ended = "error"
            if not (self._stop.is_set() and isinstance(error, OSError)):
                self.error = error  # an OSError once stopped is the endpoint closed under a blocked write
        self.elapsed_s = time.monotonic() - self.started_s

    def _peer_gone(self):
        """True once the rig PC that answered has been silent for ``peer_gone_s``."""
        return (self.peer_gone_s is not None and self._last_command_s is not None
                and time.monotonic() - self._last_command_s > self.peer_gone_s)

    def _go_safe(self, sample, watchdog=False):
        """From ``sample`` on, take the stacks to the offset (at the slew limit) until commands come again."""
        if watchdog and not self._safe:  # a trip is the change to the safe state, not every block spent in it
            self.injected["watchdog_trips"] += 1
        self._safe = True
        if self.safe_from_sample is None:
            self.safe_from_sample = sample

    def _block_commands(self, first):
        """(N, actuators) V for samples first.. : the command answering sample s - command_delay, else the last
        held."""
        commands = np.empty((self.samples, self.actuators))
        last = self.applied[-1][-1].copy() if self.applied else np.full(self.actuators, self.offset_v)
        for j in range(self.samples):
            answered = first + j - self.command_delay
            if self._safe:
                last = last + np.clip(self.offset_v - last, -self.slew_step_v, self.slew_step_v)
            elif answered in self._answers:
                command = self._answers.pop(answered)
                last = np.array([slewed_v(last[a], command[a], self.slew_step_v) for a in range(self.actuators)])
            elif answered >= 0:
                self.commands_missing += 1  # not received in time (or its block never reached the rig)
            commands[j] = last
        for stale in [k for k in self._answers if k < first + self.samples - self.command_delay]:
            del self._answers[stale]
        return commands

    def _step_and_send(self, block, first):
        """Step the plant through one block, send it as the fault plan says; True if the rig can answer it."""
        frames = self.plant.run(self._commands)
        self.applied.append(self._commands.copy())
        values = frames[:, self._columns]
        plan = self.faults
        if block == plan.spike_at_block:
            values[0, self._spike_column] = plan.spike_value
            self._inject("spikes", first)
        clipped = np.clip(values, self._low, self._high)  # the ADC saturates; it never wraps
        self.saturated += int(np.count_nonzero(clipped != values))
        values = clipped
        payload = self.input_format.encode(values, block & 0xFFFF, first)
        if block == plan.bus_off_at_block:
            self._bus_off(first)
            return False
        if block == plan.disconnect_at_block:
            self.injected["disconnects"] += 1
            self._go_safe(first)
            if self.on_disconnect is not None:
                self.on_disconnect()
            self.ended = "disconnect"
            self._stop.set()
            return False
        if block == plan.stall_at_block:
            self.injected["stalls"] += 1
            if self.pace == "lockstep":
                time.sleep(plan.stall_s)
            else:
                self._stall_until = time.monotonic() + plan.stall_s
        if self.pace == "realtime" and time.monotonic() < self._stall_until:
            self.injected["stalled_blocks"] += 1
            return False
        if plan.hits(plan.drop_every, block):
            self._inject("dropped", first)
            return False
        if plan.hits(plan.corrupt_every, block):
            self._inject("corrupted", first)
            try:
                self.endpoint.send_corrupted(payload)
            except LineFull:
                self.unsent_line_full += 1
            return False
        if self._held is not None:
            self._send(payload)
            self._send(self._held)  # the held block arrives after its successor: late
            self._held = None
            return True
        if plan.hits(plan.reorder_every, block):
            self._inject("reordered", first)
            self._held = payload
            return False
        self._send(payload)
        if plan.hits(plan.duplicate_every, block):
            self._inject("duplicated", first)
            self._send(payload)
        return True

    def _inject(self, kind, first):
        self.injected[kind] += 1
        self.injection_log.append((first, kind))

    def _send(self, payload):
        self._last_payload = payload
        try:
            self.endpoint.send(payload)
        except LineFull:
            self.unsent_line_full += 1
            return
        self.blocks_sent += 1

    def _bus_off(self, first):
        self.injected["bus_offs"] += 1
        self._go_safe(first)
        self.endpoint.send_condition("bus_off")
        time.sleep(self.faults.bus_off_s)
        self.endpoint.send_condition("restarted")

    # -- commands -------------------------------------------------------------------------------
    def _drain(self, timeout_s):
        """Take every command block waiting (the first wait up to ``timeout_s``); True if one came."""
        got = False
        while True:
            items = self.endpoint.receive(timeout_s)
            if not items:
                return got
            timeout_s = 0.0
            for item in items:
                if not hasattr(item, "payload"):
                    continue
                try:
                    _, first, values = self.command_format.decode(item.payload[:self.command_format.size_bytes])
                except ValueError:
                    continue
                self.command_blocks_received += 1
                self.peer_seen = True
                self._last_command_s = time.monotonic()
                for j in range(values.shape[0]):
                    self._answers[first + j] = values[j]
                self._newest_answer = max(self._newest_answer, first + values.shape[0] - 1)
                self._safe = False
                got = True

    def _await_answer(self, first):
        """Lockstep: wait until the commands answering every sample of the block from ``first`` are in."""
        deadline = time.monotonic() + self.command_watchdog_s
        while not self._stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self._drain(min(remaining, 0.05))
            if self._newest_answer >= first + self.samples - 1:
                return True
        return False
