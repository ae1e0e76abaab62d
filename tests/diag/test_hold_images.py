"""The closed-loop correction's model of a DAQ that holds each command over a sample and samples at the end of
the hold ([driver] sampling "held"): the hold's images aliased onto the 1X (hil.rig.hold_images), against the
closed form of the held voltage itself and against the plant stepped finer than the hold."""

import numpy as np
import pytest

from diag.estimation import actuator_influence
from hil.config import RigConfig
from hil.plant import Plant, PlantConfig, SensorNoise, SpeedProfile, default_max_mode_hz
from hil.rig import command_path, hold_images, measured_voltage_path, model_rotor

FREQ_HZ = 10_000.0 / 60.0
AMPLIFIER_HZ = 5000.0


@pytest.mark.parametrize("rate_hz", [10_000.0, 5_000.0, 2_000.0])
def test_the_images_of_the_voltage_itself_sum_to_its_end_of_hold_samples_closed_form(rate_hz):
    # Poisson's sum: the samples of the held command through the amplifier are u[k+1] = a u[k] + (1 - a) c[k]
    # (hil.rig.measured_voltage_path); the images of a channel that is the voltage (H = 1) must sum to that
    _, weights = hold_images(FREQ_HZ, rate_hz, [AMPLIFIER_HZ], images=40_000)  # its tail falls as 1 / images
    closed_form = measured_voltage_path(FREQ_HZ, rate_hz, AMPLIFIER_HZ)
    assert abs(weights.sum() / closed_form - 1.0) < 1e-4
    assert abs(np.angle(closed_form, deg=True)) > 1.0  # the end-of-hold lag this reproduces


def plant_per_volt(rotor, outer_hz, inner_hz, channels):
    """Phasors per volt of 2H's voltage fundamental (as hil.rig.command_path models it) of ``channels`` sampled at
    the end of each hold of a ``outer_hz`` command at the 1X, from the plant stepped at ``inner_hz`` (the hold
    repeated), spinning at 10000 rpm without unbalance, noise off."""
    plant = Plant(PlantConfig(rotor, speed=SpeedProfile.constant(60.0 * FREQ_HZ), noise=SensorNoise.none(),
                              rate_hz=inner_hz,
                              max_mode_hz=default_max_mode_hz(inner_hz), unbalances=(), residual_unbalances=()))
    repeat = int(inner_hz / outer_hz)
    n = int(1.2 * outer_hz)
    k = np.arange(n)
    command = 10.0 * np.cos(2 * np.pi * FREQ_HZ * k / outer_hz)
    held = np.tile(plant.offset_v, (n * repeat, 1))
    held[:, 0] += np.repeat(command, repeat)
    frames = plant.run(held)[repeat - 1::repeat]  # the end of each outer hold
    last = slice(n - int(round(int(0.5 * FREQ_HZ) * outer_hz / FREQ_HZ)), n)
    transport, lag = command_path(FREQ_HZ, outer_hz, 1, AMPLIFIER_HZ)
    fundamental = 2 * np.mean(command[last] * np.exp(-2j * np.pi * FREQ_HZ * k[last] / outer_hz)) * transport * lag
    turn = np.exp(-2j * np.pi * FREQ_HZ * frames[last, plant.channel("time_s")])
    return np.array([2 * np.mean((frames[last, plant.channel(c)] - frames[last, plant.channel(c)].mean()) * turn)
                     for c in channels]) / fundamental


def test_a_stacks_own_elongation_sampled_at_the_end_of_each_2_khz_hold_reads_as_its_images_sum():
    """At 2 kHz the stack's elongation follows its held voltage within a sample: 9 deg behind its FRF, which the
    images' sum gives, as for its neighbour 3H and the shaft's eddy-current probe."""
    rotor = model_rotor(RigConfig())
    outputs = ("stack:2H", "stack:3H", "eddy_a_y")
    plant = plant_per_volt(rotor, 2000.0, 20_000.0, ("true_stack_2H_m", "true_stack_3H_m", "eddy_a_y"))
    held = actuator_influence(rotor, [60.0 * FREQ_HZ], outputs, actuators=("2H",), held_at_hz=2000.0)[:, 0]
    plain = actuator_influence(rotor, [60.0 * FREQ_HZ], outputs, actuators=("2H",))[:, 0]
    assert abs(np.angle(plant[0] / plain[0], deg=True)) > 8.0  # what the images take out on 2H
    # within 0.1 deg (1 % of the 9 deg): the plant keeps its modes to 2.5 kHz, the model all of them
    np.testing.assert_allclose(np.angle(plant / held, deg=True), 0.0, atol=0.1)
    # magnitude within 2e-3: the images move 3H's by 3.4 % and the probe's by 1.9 %, 2H's by 0.09 %
    np.testing.assert_allclose(np.abs(plant / held), 1.0, atol=2e-3)


def test_a_cache_keeps_each_speeds_images_for_the_next_diagnosis_of_its_model():
    """The live diagnosis passes its InfluenceCache: a second call at a speed within the same whole rpm takes the
    images it kept (the same numbers, nothing solved again), and a cache of another model is refused."""
    from diag.estimation import InfluenceCache

    rotor = model_rotor(RigConfig())
    outputs = ("stack:2H", "eddy_a_y")
    cache = InfluenceCache(rotor)
    first = actuator_influence(rotor, [10_000.0], outputs, held_at_hz=5000.0, cache=cache)
    kept = dict(cache._images)
    assert len(kept) == 1
    again = actuator_influence(rotor, [10_000.2], outputs, held_at_hz=5000.0, cache=cache)
    assert cache._images.keys() == kept.keys()  # 10000.2 rpm reads the 10000 rpm images: the same block, kept
    assert all(cache._images[key] is block for key, block in kept.items())
    alone = actuator_influence(rotor, [10_000.0], outputs, held_at_hz=5000.0)
    np.testing.assert_array_equal(first, alone)
    assert np.max(np.abs(again / first - 1.0)) < 1e-4  # only the 1X's own term moved with the 0.2 rpm
    with pytest.raises(ValueError, match="cache must be an InfluenceCache of this rotor"):
        actuator_influence(model_rotor(RigConfig()), [10_000.0], outputs, held_at_hz=5000.0, cache=cache)
