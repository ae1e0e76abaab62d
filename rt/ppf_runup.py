"""PPF through a rig's first critical speed, measured in the 10 kHz sim: a run-up passive and with PPF.

Both runs go through the same build and compiled loop as `rt-loop --driver sim` (pace fast). The ring
carries the stacks' channels and the spec's own sensors, not every shaft node, so the shaft's motion is read by
replaying a run's commands (the ring's
command column: row k's command moves the plant to row k + 1's frame) through the same plant built with a
displacement sensor at every shaft node added: the plant's mechanics do not depend on its sensors, and the
replay's stack elongations equal the run's (:func:`measure` returns their largest difference: about 1e-15 m
here). From 0.1 s blocks after the chain's settle tick (the envelope sqrt(2) x a block's standard
deviation): the peak of the shaft's largest displacement (any node, y or z) and its speed, the peaks of the
stacks' elongation and compression (elongation less n d33 times the voltage deviation: -F/k), the largest
command amplitude.
"""

import dataclasses

import numpy as np

from hil.layout import command, voltage
from hil.plant import Plant
from hil.rig import plant_config, plant_rotor
from hil.rotor import RotorModel
from hil.spec import Sensor
from rt import loop
from rt.build import build

BLOCK_S = 0.1


def run(config):
    """(setup, ring rows) of one run (RuntimeError where the ring lost rows)."""
    setup = build(config)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    if lost:
        raise RuntimeError(f"the ring lost {lost} rows: give [loop] ring_seconds the run's length")
    return setup, rows


def shaft_replay(config, setup, rows, ticks):
    """(frames of the replay, the columns of its shaft sensors, the largest |elongation difference| to the
    run's ring over its first ``ticks`` rows, m): the run's commands stepped through its plant with a sensor
    at every shaft node."""
    rotor = plant_rotor(config, setup.rotor)
    names = [f"shaft_{node}_{d}" for node in range(rotor.spec.node_count) for d in "yz"]
    extra = tuple(Sensor(f"shaft_{node}_{d}", "displacement", node, d)
                  for node in range(rotor.spec.node_count) for d in "yz")
    watched = RotorModel(dataclasses.replace(rotor.spec, sensors=rotor.spec.sensors + extra))
    plant = Plant(plant_config(config, watched))
    ri = setup.layout.ring
    commands = rows[:, ri.command:ri.command + ri.actuators]
    # row k's command moves the plant to row k + 1: the first frame is the plant's step at its offsets
    frames = plant.run(np.vstack([plant.offset_v[None], commands[:-1]]))
    true_columns = [plant.channel(f"true_stack_{a}_m") for a in setup.layout.actuators]
    difference = np.abs(frames[:ticks, true_columns] - rows[:ticks, ri.true:ri.true + ri.actuators]).max()
    return frames, [plant.channel(n) for n in names], float(difference)


def envelope(values, ticks_per_block):
    """sqrt(2) x the standard deviation of each block of ``values`` (n, k) -> (blocks, k)."""
    blocks = values.shape[0] // ticks_per_block
    shaped = values[:blocks * ticks_per_block].reshape(blocks, ticks_per_block, -1)
    return np.sqrt(2.0) * shaped.std(axis=1)


def measure(config, ramp_s):
    """The run ``config`` (a sim ramp of ``ramp_s`` seconds first): dict of shaft_um (the shaft's peak, 0-peak
    um), at_rpm (its speed), elongation_um, compression_um (the stacks' peaks), command_v (the largest command
    amplitude) and replay_m (the replay's largest difference to the ring's elongations)."""
    setup, rows = run(config)
    ri, rate = setup.layout.ring, config.loop.rate_hz
    block = int(BLOCK_S * rate)
    ticks = int(ramp_s * rate)  # the ramp's rows (not the stop ramp)
    frames, shaft_columns, difference = shaft_replay(config, setup, rows, ticks)
    # from the first whole block after the chain's settle tick: its start-up (the FIRs filling) is no response
    first = -(-int(setup.timing[loop.T_SETTLE]) // block) * block
    span = slice(first, first + ((ticks - first) // block) * block)
    speed = rows[span, ri.speed].reshape(-1, block).mean(axis=1)
    shaft = envelope(frames[span][:, shaft_columns], block).max(axis=1)
    stacks = rows[span]
    elongation = stacks[:, ri.true:ri.true + ri.actuators]
    free_stroke = np.array([setup.rotor.spec.stack_of(a).n_d33_m_per_v for a in setup.layout.actuators])
    volts = stacks[:, [setup.layout.ring_column(voltage(a)) for a in setup.layout.actuators]]
    offsets = np.array([setup.rotor.spec.stack_of(a).offset_v for a in setup.layout.actuators])
    compression = elongation - free_stroke * (volts - offsets)
    commands = stacks[:, [setup.layout.ring_column(command(a)) for a in setup.layout.actuators]]
    peak = int(np.argmax(shaft))
    return {"shaft_um": 1e6 * shaft[peak], "at_rpm": speed[peak],
            "elongation_um": 1e6 * envelope(elongation, block).max(),
            "compression_um": 1e6 * envelope(compression, block).max(),
            "command_v": envelope(commands, block).max(), "replay_m": difference}
