"""Cost of one HIL plant step (the IMS preset, all sensors and noise on); see tests/benchmarks/test_bench_dsp.py."""

import numpy as np
import pytest

from hil.plant import Plant, PlantConfig, SpeedProfile, Unbalance, residual_unbalance
from hil.presets import preset_path
from hil.rotor import load_spec

STEPS = 100_000


@pytest.fixture(scope="module")
def plant():
    rotor = load_spec(preset_path())
    config = PlantConfig(rotor, speed=SpeedProfile.ramp(4000.0, 8000.0, 18.0),
                         unbalances=(Unbalance("ring2", 100.0, 30.0),),
                         residual_unbalances=residual_unbalance(rotor, 20.0, seed=1))
    return Plant(config)


def test_plant_step(benchmark, plant):
    commands = np.full((STEPS, 4), 500.0) + np.random.default_rng(0).normal(0.0, 20.0, (STEPS, 4))
    benchmark.extra_info.update(kernel=f"plant_ims_{plant.modes_kept}modes", kind="compiled", samples=STEPS, channels=1)
    benchmark(plant.run, commands)
