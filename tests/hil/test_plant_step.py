"""The plant's RK4 step as one matrix at a held speed equals the four-stage step, which the physics tests check."""

import numpy as np
import pytest

from hil.plant import (Plant, PlantConfig, SensorNoise, SpeedProfile, Unbalance, _fused_entry, _rk4_step, _speed,
                       fused_rk4, held_speeds_rad_s, plant_run)
from hil.presets import preset_path
from hil.rotor import RPM_TO_RAD_S, load_spec

RATE_HZ = 10_000.0


@pytest.fixture(scope="module")
def rotor():
    return load_spec(preset_path())


def staged_only(plant):
    """The same plant with no fused matrix: every tick takes the four stages."""
    k = plant.kernel
    return k._replace(fused_speeds=np.zeros(0), fused=np.zeros((0,) + k.fused.shape[1:]))


def test_the_fused_matrix_applied_to_any_state_and_inputs_is_the_staged_step(rotor):
    plant = Plant(PlantConfig(rotor, speed=SpeedProfile.constant(9000.0), noise=SensorNoise.none()))
    k = plant.kernel
    n, inputs = k.modal_stiffness.shape[0], k.modal_input.shape[1]
    omega = 9000.0 * RPM_TO_RAD_S
    fused = fused_rk4(k.modal_stiffness, k.modal_damping, k.modal_gyroscopic, k.modal_input, omega, k.period_s)
    assert fused.shape == (2 * n + 3 * inputs, 2 * n)
    rng = np.random.default_rng(4)
    for _ in range(5):
        eta, eta_dot = 1e-6 * rng.standard_normal(n), 1e-3 * rng.standard_normal(n)
        u = rng.standard_normal((3, inputs)) * 50.0
        expected_eta, expected_rate = eta.copy(), eta_dot.copy()
        _rk4_step(k.modal_stiffness, k.modal_damping, k.modal_gyroscopic, k.modal_input, omega, omega, omega,
                  k.period_s, np.array([0.0, 0.0, 0.0, np.nan, np.nan, 1.0, 0.0]), np.zeros((n, n)).T,
                  expected_eta, expected_rate, u[0], u[1], u[2], np.zeros((6, n)))
        stepped = fused.T @ np.concatenate([eta, eta_dot, u.ravel()])
        np.testing.assert_allclose(stepped[:n], expected_eta, rtol=0, atol=1e-12 * np.abs(expected_eta).max())
        np.testing.assert_allclose(stepped[n:], expected_rate, rtol=0, atol=1e-12 * np.abs(expected_rate).max())


@pytest.mark.parametrize("profile", [SpeedProfile.constant(8000.0),
                                     SpeedProfile.steps([(0.0, 7000.0), (0.05, 9000.0)]),
                                     SpeedProfile.ramp(6000.0, 9000.0, 0.05, hold_s=0.02)],
                         ids=["constant", "steps", "hold-ramp-hold"])
def test_a_run_with_the_fused_step_equals_the_staged_run_to_rounding(rotor, profile):
    config = PlantConfig(rotor, speed=profile, unbalances=(Unbalance("ring2", 100.0, 30.0),), seed=5)
    plant = Plant(config)
    ticks = 1500  # 0.15 s: every stretch of each profile, the ramp's end included
    commands = np.tile(plant.offset_v, (ticks, 1)) + 30.0 * np.sin(np.arange(ticks) / 11.0)[:, None]
    fused = plant.run(commands, plant.make_state())
    staged = np.empty_like(fused)
    plant_run(staged_only(plant), plant.make_state(), commands, staged)
    scale = np.max(np.abs(staged), axis=0)
    scale[scale == 0] = 1.0
    assert np.max(np.abs(fused - staged) / scale) <= 1e-13  # 2e-14 measured
    # every tick that starts with a zero slope found its fused matrix (so none fell back to the stages)
    table, k = plant.kernel.profile, plant.kernel
    for t in np.arange(ticks) / RATE_HZ:
        omega, alpha = _speed(table, t)
        if alpha == 0.0:
            assert _fused_entry(k.fused_speeds, omega) >= 0, t


@pytest.mark.parametrize("profile, rpm, times_s", [
    (SpeedProfile.constant(8000.0), [8000.0], [0.0, 1.0, 100.0]),
    (SpeedProfile.steps([(0.0, 7000.0), (2.0, 9000.0), (4.0, 7000.0)]), [7000.0, 9000.0], [0.0, 1.9, 2.0, 3.5, 4.0, 9.0]),
    (SpeedProfile.ramp(8000.0, 12000.0, 10.0), [12000.0], [10.0, 11.0]),  # held after the end only
    (SpeedProfile.ramp(8000.0, 12000.0, 10.0, hold_s=1.0), [8000.0, 12000.0], [0.0, 0.5, 11.0, 20.0]),
])
def test_held_speeds_are_exactly_what_the_step_reads_while_the_speed_rests(profile, rpm, times_s):
    table = profile.kernel_table()
    held = held_speeds_rad_s(table)
    np.testing.assert_allclose(sorted(held / RPM_TO_RAD_S), rpm, rtol=1e-15)
    for t in times_s:  # the step finds its matrix by equality: the value must be _speed's, bit for bit
        omega, alpha = _speed(table, t)
        assert alpha == 0.0 and omega in held, t
    if len(table[0]) > 1 and table[1, 0] != table[1, -1]:  # inside a ramp the slope is not zero
        assert _speed(table, 0.5 * (table[0, -2] + table[0, -1]))[1] != 0.0
