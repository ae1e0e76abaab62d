"""The ring (and so a recording) carries every spec sensor as the sim's frame delivered it (a link frame carries
none: tests/drivers/test_link_drivers.py's CAN recording holds NaN there)."""

import dataclasses

import numpy as np
import pytest

from hil.config import RigConfig
from hil.plant import Plant, SensorNoise
from rt import loop
from rt.build import build

TICKS = 400


@pytest.fixture(scope="module")
def sim_run():
    config = (RigConfig().replace("loop", pace="fast", duration_s=TICKS / 10_000.0, ring_seconds=1.0)
              .replace("sim", seed=5, speed_rpm=8000.0).replace("controller", mode="off"))
    setup = build(config)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    assert lost == 0
    return setup, rows


def test_the_ring_holds_each_spec_sensor_exactly_as_the_plants_frame(sim_run):
    setup, rows = sim_run
    lay = setup.layout
    ri, fi = lay.ring, lay.frame
    names = [s.name for s in lay.sensors]
    assert list(lay.ring_columns[ri.sensors:]) == names and ri.n_sensors == 12
    # the loop's own plant, stepped again from its start with the commands the loop sent (rt.tick_parts.record)
    plant = setup.driver.plant
    state = plant.make_state()
    offset = plant.offset_v
    commands = np.ascontiguousarray(rows[:, ri.command:ri.command + ri.actuators])
    frames = np.vstack([plant.run(offset[None, :], state), plant.run(commands[:-1], state)])
    np.testing.assert_array_equal(rows[:, ri.sensors:ri.sensors + ri.n_sensors], frames[:, fi.sensors:fi.true])
    running = min(TICKS, int(np.argmax(np.any(commands != offset, axis=1))) or TICKS)  # up to the stop ramp
    assert running >= TICKS // 2
    assert np.all(np.isfinite(rows[:, ri.sensors:]))
    # each sensor at the noise the preset states: against the same plant without measurement noise (which
    # leaves the mechanics alone), the difference is that noise; 200+ samples: 10 % is over two sigma
    quiet = Plant(dataclasses.replace(setup.driver.plant_config, noise=SensorNoise.none()))
    clean = quiet.run(np.tile(offset, (TICKS, 1)))[:running, fi.sensors:fi.true]
    noise = rows[:running, ri.sensors:ri.sensors + ri.n_sensors] - clean
    stated = np.array([s.noise_rms for s in lay.sensors])
    assert set(stated) == {1e-7, 2e-9, 0.2}
    np.testing.assert_allclose(np.std(noise, axis=0), stated, rtol=0.15)
    assert np.max(np.abs(np.corrcoef(noise.T) - np.eye(ri.n_sensors))) < 0.25  # each a channel of its own

