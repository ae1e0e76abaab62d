"""The plant's charge-driven stack force (``[sim] stack_force = "charge"``, hil.plant.STACK_FORCES).

A real stack's stroke follows its charge, not its voltage: the force is the linear force of the voltage
u_q = q_pol / C, q_pol = C x + sum_j w_j p_j(x) the stack's polarisation charge (linear capacitance and play
operators; the leakage's charge passes through without straining it), x the voltage's deviation from the offset.

What must hold, each against a reference the plant's code does not share:
- with an amplifier so fast that each step's voltage is its command, the charge-driven plant driven by x is the
  voltage-driven plant driven by u_q, u_q computed here sample by sample (leakage stated and left out);
- a sine that moves the plays: the 1X of the stack's elongation, charge-driven over voltage-driven, is
  1 + sum_j (w_j / C) N(r_j / A), N the play operator's describing function in closed form at the amplitude A
  of the stack's voltage (the amplifier's lag included), on the IMS and HP-rotor stacks (the latter's reduction
  couples its truncated modes, so the stages' input rates carry the charge's gain too);
- below every play radius the two forces are the same (the default's small-signal physics);
- the setting is checked where a user gives it.
"""

import math

import numpy as np
import pytest

from hil.config import ConfigError, RigConfig
from hil.plant import Plant, PlantConfig, SensorNoise
from hil.rig import model_rotor, plant_config
from hil.rotor import RotorModel
from hil.spec import parse_spec
from tests.hil.test_active_bearings import bearing, shaft_with

RATE_HZ = 10_000.0
PLAY_RADII_V = (2.0, 6.0)
PLAY_WEIGHTS_F = (2.0e-7, 1.0e-7)
CAPACITANCE_F = 2.0e-6
# a 1e7 Hz amplifier decays by exp(-pi 1e3) over half a step: every stage's voltage is the held command
FAST_ELECTRICS = {"capacitance_f": CAPACITANCE_F, "play_radii_v": list(PLAY_RADII_V),
                  "play_weights_f": list(PLAY_WEIGHTS_F), "leak_conductance_s": 3.0e-5,
                  "amplifier_bandwidth_hz": 1.0e7}
ELEMENTS_END = 12  # tests.hil.test_active_bearings.ELEMENTS: the shaft's free end, where the stacks carry it


def polarisation_voltage(x_v, radii_v, weights_f, capacitance_f):
    """u_q = (C x + sum_j w_j p_j) / C sample by sample, the plays from rest (the reference, by hand)."""
    plays = np.zeros(len(radii_v))
    out = np.empty_like(x_v)
    for k, x in enumerate(x_v):
        for j, radius in enumerate(radii_v):
            plays[j] = min(max(plays[j], x - radius), x + radius)
        out[k] = (capacitance_f * x + float(np.dot(weights_f, plays))) / capacitance_f
    return out


def play_describing_function(radius_v, amplitude_v):
    """First harmonic of a play operator's output over its input's, for a sine of ``amplitude_v`` (closed form:
    the output sticks for an angle of acos(1 - 2 r / A) at each turn)."""
    if amplitude_v <= radius_v:
        return 0.0 + 0.0j
    d = radius_v / amplitude_v
    real = (math.pi / 2 + math.asin(1 - 2 * d) + 2 * (1 - 2 * d) * math.sqrt(d * (1 - d))) / math.pi
    return complex(real, -4.0 / math.pi * d * (1 - d))


def phasor(signal, freq_hz, rate_hz=RATE_HZ):
    """1X of a signal over whole periods (its samples at t = k / rate)."""
    t = np.arange(signal.shape[0]) / rate_hz
    return 2.0 * np.mean(signal * np.exp(-2j * np.pi * freq_hz * t))


def fast_plant(stack_force):
    data = shaft_with([bearing([ELEMENTS_END], [("sy", ELEMENTS_END, "y"), ("sz", ELEMENTS_END, "z")])])
    data["stack_electrics"] = dict(FAST_ELECTRICS)
    spec = parse_spec(data)
    return Plant(PlantConfig(RotorModel(spec), noise=SensorNoise.none(), stack_force=stack_force))


def test_the_charge_driven_force_is_the_voltage_force_of_the_polarisation_charge():
    charge, voltage = fast_plant("charge"), fast_plant("voltage")
    rng = np.random.default_rng(3)
    ticks = 6000
    t = np.arange(ticks) / RATE_HZ
    # both directions, reversals inside and outside every play, amplitudes from 0.5 to 15 V
    x = np.column_stack([12.0 * np.sin(2 * np.pi * 37.0 * t) * np.sin(2 * np.pi * 3.0 * t)
                         + np.cumsum(rng.normal(0.0, 0.05, ticks)),
                         4.0 * np.sin(2 * np.pi * 91.0 * t) + 3.0 * np.sin(2 * np.pi * 13.0 * t)])
    offset = charge.offset_v
    driven = charge.run(offset + x)
    u_q = np.column_stack([polarisation_voltage(x[:, a], PLAY_RADII_V, PLAY_WEIGHTS_F, CAPACITANCE_F)
                           for a in range(2)])
    assert np.max(np.abs(u_q - x)) > 1.0  # the plays move the force by more than a volt's worth
    reference = voltage.run(offset + u_q)
    frame = charge.layout.frame
    mechanical = slice(frame.sensors, frame.sensors + charge.kernel.modal_output.shape[0])
    scale = np.max(np.abs(reference[:, mechanical]), axis=0)
    assert np.all(scale > 0)
    np.testing.assert_allclose(driven[:, mechanical] / scale, reference[:, mechanical] / scale, rtol=0, atol=1e-10)
    # the stack's own voltage is the command: what drives the force is not what the DAQ samples
    np.testing.assert_allclose(driven[:, frame.voltage:frame.voltage + 2], offset + x, rtol=0, atol=1e-9)


@pytest.fixture(scope="module", params=["ims_testbench", "hp_rotor"])
def sine_runs(request):
    """A preset's plant at standstill, no unbalance, no noise; its first stack driven by a 40 Hz sine of 30 V,
    the others at their offsets: (plant, {stack_force: frames over the last 0.5 s of 1.5 s, 20 whole periods}).
    The HP rotor's reduction couples its truncated modes (squeeze-film dampers): the stages' u' carry the
    charge's gain there."""
    rotor = model_rotor(RigConfig().replace("model", spec=request.param))
    runs = {}
    for stack_force in ("voltage", "charge"):
        plant = Plant(PlantConfig(rotor, noise=SensorNoise.none(), stack_force=stack_force))
        t = np.arange(15_000) / RATE_HZ
        commands = np.tile(plant.offset_v, (t.shape[0], 1))
        commands[:, 0] += 30.0 * np.sin(2 * np.pi * 40.0 * t)
        runs[stack_force] = plant.run(commands)[-5000:]
    assert plant.reduced.coupled == (request.param == "hp_rotor")
    return plant, runs


def test_a_stroke_that_moves_the_plays_carries_their_describing_function(sine_runs):
    plant, runs = sine_runs
    frame = plant.layout.frame
    electrics = plant.config.rotor.spec.actuators[0].electrics
    amplitude_v = abs(phasor(runs["charge"][:, frame.voltage] - plant.offset_v[0], 40.0))
    assert 29.0 < amplitude_v < 30.0  # the amplifier's lag at 40 Hz of 5 kHz, and the sampling: the 5 V and 15 V plays move
    expected = 1.0 + sum(w / electrics.capacitance_f * play_describing_function(r, amplitude_v)
                         for r, w in zip(electrics.play_radii_v, electrics.play_weights_f))
    ratio = phasor(runs["charge"][:, frame.true], 40.0) / phasor(runs["voltage"][:, frame.true], 40.0)
    # docs/rotor-model.md: "a 30 V sine at 40 Hz strokes 9.7 % more, 1.7 deg later" (the closed form here)
    assert round(100 * (abs(expected) - 1.0), 1) == 9.7 and round(np.degrees(np.angle(expected)), 1) == -1.7
    # the plays sampled 250 times a period against the continuous describing function (3.5e-6 on the IMS stack;
    # 4.6e-5 with the rates' gain left at 1)
    assert abs(ratio / expected - 1.0) < 2e-5, (ratio, expected)


def test_below_every_play_radius_the_two_forces_are_the_same():
    rotor = model_rotor(RigConfig())
    t = np.arange(4000) / RATE_HZ
    frames = {}
    for stack_force in ("voltage", "charge"):
        plant = Plant(PlantConfig(rotor, noise=SensorNoise.none(), stack_force=stack_force))
        commands = plant.offset_v + 4.0 * np.sin(2 * np.pi * 133.0 * t)[:, None]  # the IMS plays start at 5 V
        frames[stack_force] = plant.run(commands)
    scale = np.max(np.abs(frames["voltage"]), axis=0)  # a current is a difference of charges: its rounding is theirs
    np.testing.assert_allclose(frames["charge"] / np.where(scale > 0, scale, 1.0),
                               frames["voltage"] / np.where(scale > 0, scale, 1.0), rtol=0, atol=1e-12)


def test_the_setting_is_checked_where_it_is_given():
    with pytest.raises(ConfigError, match=r"\[sim\].stack_force must be voltage .* or charge .*got 'current'"):
        RigConfig().replace("sim", stack_force="current")
    rotor = model_rotor(RigConfig())
    with pytest.raises(ValueError, match="stack_force must be one of voltage, charge, got 'Charge'"):
        PlantConfig(rotor, stack_force="Charge")
    config = RigConfig().replace("sim", stack_force="charge")
    assert plant_config(config, rotor).stack_force == "charge"
    assert plant_config(RigConfig(), rotor).stack_force == "voltage"
