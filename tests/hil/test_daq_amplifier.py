"""The fake DAQs' amplifier (hil.daq.slewed_v): it slews at the rig's limit, so a command that came late after a
held one is reached at that rate instead of in one jump (two slew steps in one sample draw twice the slew current,
beyond the IMS converter's +-0.98 A: a busy host's late command was refused by the rig PC as implausible).

What must hold: every command sequence the rig PC's safety layer lets out (at most one step a tick, its own
rounding) passes bit for bit, so no lockstep result moves; a jump is cut to one step a sample, towards the command;
a non-finite command holds the output.
"""

import numpy as np

from hil.config import RigConfig
from hil.daq import slewed_v
from hil.rig import model_rotor, plant_config
from drivers.fake_daq import pty_daq

STEP_V = 2.0e5 / 10_000.0  # the IMS preset's slew limit at 10 kHz: 20 V a tick


def safety_slewed(targets, start_v, step_v):
    """The rig PC's rule (docs/loop.md, Safety: min(max(target, previous - step), previous + step)), by hand."""
    out, previous = [], start_v
    for target in targets:
        previous = min(max(target, previous - step_v), previous + step_v)
        out.append(previous)
    return out


def test_every_command_the_safety_layer_lets_out_passes_bit_for_bit():
    rng = np.random.default_rng(7)
    targets = 500.0 + 400.0 * np.sin(np.arange(20_000) * 0.013) + rng.normal(0, 30, 20_000)  # often at the limit
    commands = safety_slewed(targets, 500.0, STEP_V)
    steps = np.abs(np.diff(commands))
    assert np.sum(steps >= STEP_V * (1 - 1e-12)) > 1000  # the sequence is at the slew limit often
    output = 500.0
    for command in commands:
        output = slewed_v(output, command, STEP_V)
        assert output == command


def test_a_late_command_after_a_held_one_is_reached_one_step_a_sample():
    assert slewed_v(500.0, 540.0, STEP_V) == 520.0  # two steps away: one step towards it
    assert slewed_v(520.0, 540.0, STEP_V) == 540.0
    assert slewed_v(500.0, 0.0, STEP_V) == 480.0
    assert slewed_v(500.0, 500.0 + STEP_V, STEP_V) == 500.0 + STEP_V  # one step: as commanded
    for nonsense in (np.nan, np.inf, -np.inf):  # no command to follow: held
        assert slewed_v(500.0, nonsense, STEP_V) == 500.0


def test_the_fake_daq_applies_a_late_ramp_at_its_slew_rate():
    config = RigConfig()
    daq = pty_daq(plant_config(config, model_rotor(config)), samples_per_block=5, pace="lockstep")
    try:
        step = daq.slew_step_v
        ramp = 500.0 - step * np.arange(1, 11)  # the stop ramp's commands, answering samples 0..9
        daq._answers.update({s: np.full(daq.actuators, ramp[s]) for s in (0, 1, 2, 3, 4, 8, 9)})  # 5-7 missing
        daq.applied.append(np.full((1, daq.actuators), 500.0))
        for first in (5, 10):  # samples 5..14, a block of 5 at a time, each logged as the DAQ logs what it applied
            daq.applied.append(daq._block_commands(first))
        applied = np.concatenate(daq.applied[1:])[:, 0]
    finally:
        daq.close()
    assert daq.commands_missing == 3
    # samples 5..9 apply the answers to 0..4; 10..12 hold; 13, 14 reach for the answers to 8, 9 one step a sample
    expected = list(ramp[:5]) + [ramp[4]] * 3 + [ramp[4] - step, ramp[4] - 2 * step]
    assert np.array_equal(applied, expected)
    assert np.max(np.abs(np.diff(np.concatenate(([500.0], applied))))) <= step
