"""The discrete HIL plant against the frequency-domain FE model, and its sensors, noise and speed."""

import numpy as np
import pytest

from dsp import hysteresis
from hil.spec import StackElectrics
from hil.plant import (Perturbation, Plant, PlantConfig, SensorNoise, SpeedProfile,
                       Unbalance)
from hil.presets import preset_path
from hil.rotor import load_spec

RATE_HZ = 10_000.0


@pytest.fixture(scope="module")
def rotor():
    return load_spec(preset_path())


def quiet_plant(rotor, **kwargs):
    kwargs.setdefault("noise", SensorNoise.none())
    return Plant(PlantConfig(rotor, **kwargs))


def phasor(signal, time_s, freq_hz):
    omega = 2 * np.pi * freq_hz
    basis = np.column_stack([np.cos(omega * time_s), np.sin(omega * time_s), np.ones_like(time_s)])
    coeffs, *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return coeffs[0] - 1j * coeffs[1]


@pytest.mark.parametrize("speed_rpm", [8000.0, 10000.0])
def test_settles_to_the_dynamic_stiffness_response_at_every_sensor(rotor, speed_rpm):
    unbalances = (Unbalance("ring2", 100.0, 30.0), Unbalance("ring4", 40.0, -120.0))
    plant = quiet_plant(rotor, speed=SpeedProfile.constant(speed_rpm), unbalances=unbalances)
    frames = plant.run_constant(int(2.0 * RATE_HZ))[-5000:]
    expected = {name: 0j for name in rotor.sensor_names()}
    for item in unbalances:
        for name, value in rotor.unbalance_response(item.plane, item.unbalance_gmm, item.phase_deg, speed_rpm).items():
            expected[name] += value
    for name, value in expected.items():
        measured = phasor(frames[:, plant.channel(name)], frames[:, 0], speed_rpm / 60.0)
        assert abs(measured) == pytest.approx(abs(value), rel=0.01), name
        assert abs(np.degrees(np.angle(measured / value))) <= 1.0, name


@pytest.fixture(scope="module")
def hp_rotor():
    return load_spec(preset_path("hp_rotor"))


def test_the_hp_rotor_plant_settles_to_the_full_model_at_its_stacks(hp_rotor):
    """Variant (1), stacks in series with the front SFD, 1000 g mm at stage 8, 9500 rpm held (the fused step)
    and the same speed within a ramp of 1e-6 rpm over 10 s (the four-stage step; its slope terms are
    negligible here, the fast run-up below tests them): every sensor and both stacks' true elongation within
    0.2 % and 0.2 deg of the full model's synchronous response (docs/rotor-model.md; measured 0.17 % and
    0.03 deg; the static correction alone puts the stacks 3.4 % and 3.3 deg off here), and the two steps
    within 1e-6 of each other (the ramp's angle runs 5e-8 rad ahead at 3 s)."""
    unbalance = (Unbalance("stage8", 1000.0, 30.0),)
    expected = dict(hp_rotor.unbalance_response("stage8", 1000.0, 30.0, 9500.0))
    for actuator in hp_rotor.actuator_names:
        expected[f"true_stack_{actuator}_m"] = 1000.0 * np.exp(1j * np.radians(30.0)) * hp_rotor.frf(
            "unbalance:stage8", f"stack:{actuator}", [9500.0 / 60.0])[0]
    measured = {}
    profiles = (("held", SpeedProfile.constant(9500.0)), ("ramp", SpeedProfile.ramp(9500.0, 9500.000001, 10.0)))
    for label, speed in profiles:
        plant = quiet_plant(hp_rotor, speed=speed, unbalances=unbalance)
        assert plant.reduced.coupled  # auto: the spec has connection damping
        frames = plant.run_constant(int(3.0 * RATE_HZ))[-10000:]
        measured[label] = {name: phasor(frames[:, plant.channel(name)], frames[:, 0], 9500.0 / 60.0)
                           for name in expected}
    for name, value in expected.items():
        held, ramp = measured["held"][name], measured["ramp"][name]
        assert abs(held) == pytest.approx(abs(value), rel=0.002), name
        assert abs(np.degrees(np.angle(held / value))) <= 0.2, name
        assert abs(ramp - held) <= 1e-6 * abs(held), name


def crank_nicolson_full_model(rotor, plane, gmm, deg, start_rpm, end_rpm, duration_s, outputs, substeps=2):
    """The full FE model (every DOF) driven by one unbalance through a linear ramp, by the trapezoidal rule on
    its first-order form E x' = A(Omega(t)) x + f(t), ``substeps`` steps per 10 kHz tick: (ticks, outputs)
    at the ends of the ticks. An independent reference for the plant: no modes, no reduction."""
    import scipy.linalg

    n = rotor.n_dof
    pattern = rotor.unbalance_force(plane, gmm, deg, omega_rad_s=1.0)  # complex, per (rad/s)^2
    omega0 = start_rpm * 2 * np.pi / 60
    alpha = (end_rpm - start_rpm) * 2 * np.pi / 60 / duration_s

    def force(t):  # Re(F e^(i theta) (Omega^2 - i Omega')): the rotating force with its Omega' term
        omega, theta = omega0 + alpha * t, omega0 * t + 0.5 * alpha * t * t
        return np.real(pattern * np.exp(1j * theta) * (omega * omega - 1j * alpha)), omega

    def system(omega):
        return np.block([[np.zeros((n, n)), np.eye(n)], [-rotor.K, -(rotor.D + omega * rotor.G0)]])

    mass = scipy.linalg.block_diag(np.eye(n), rotor.M)
    rows = np.vstack([rotor.output_row(name) for name in outputs])
    dt = 1.0 / RATE_HZ / substeps
    x, t = np.zeros(2 * n), 0.0
    f0, omega = force(0.0)
    a0 = system(omega)
    out = []
    for _ in range(int(round(duration_s * RATE_HZ))):
        for _ in range(substeps):
            f1, omega = force(t + dt)
            a1 = system(omega)
            rhs = (mass + 0.5 * dt * a0) @ x
            rhs[n:] += 0.5 * dt * (f0 + f1)
            x = np.linalg.solve(mass - 0.5 * dt * a1, rhs)
            t, f0, a0 = t + dt, f1, a1
        out.append(rows @ x[:n])
    return np.array(out)


def test_a_fast_hp_run_up_through_its_criticals_follows_the_full_model(hp_rotor):
    """2000 -> 14500 rpm in 0.25 s (Omega' = 5236 rad/s^2, through three critical speeds), 1000 g mm at stage 6:
    every output of the plant (the four-stage step with the slope's terms in u', g_A' = 3 Omega Omega' cos -
    Omega^3 sin) against the full model stepped by the trapezoidal rule at 20 kHz, over the last three quarters
    of the run (the start from rest rings down first): the coupled reduction within 0.2 % rms of each output's
    rms (measured 0.02-0.06 %, part of it the reference's own step), the static correction alone over 0.5 %
    at the stacks (1.1 %)."""
    duration_s, ticks = 0.25, 2500
    unbalance = (Unbalance("stage6", 1000.0, 40.0),)
    errors = {}
    for truncated_modes in ("auto", "static"):
        plant = quiet_plant(hp_rotor, speed=SpeedProfile.ramp(2000.0, 14500.0, duration_s), unbalances=unbalance,
                            truncated_modes=truncated_modes)
        names = plant.reduced.output_names
        base = plant.kernel.frame.sensors
        frames = plant.run_constant(ticks)[:, base:base + len(names)]
        if truncated_modes == "auto":
            reference = crank_nicolson_full_model(hp_rotor, "stage6", 1000.0, 40.0, 2000.0, 14500.0, duration_s, names)
        tail = slice(ticks // 4, None)
        rms = np.sqrt(np.mean(reference[tail] ** 2, axis=0))
        errors[truncated_modes] = np.sqrt(np.mean((frames[tail] - reference[tail]) ** 2, axis=0)) / rms
    assert np.all(errors["auto"] <= 2e-3), dict(zip(names, errors["auto"]))
    stacks = [i for i, name in enumerate(names) if name.startswith("stack:")]
    assert np.all(errors["static"][stacks] > 5e-3), dict(zip(names, errors["static"]))


def test_a_stack_voltage_drives_the_hp_rotor_plant_as_the_full_model(hp_rotor):
    """A 150 Hz sine on F_y at 9000 rpm: its own stack and the other (the cross path, through the gyroscopics
    only) respond as the full model's FRF from the sampled voltage, within 0.2 % (measured 0.04 % and 0.09 %),
    and in phase within the amplifier's lag (5 kHz bandwidth: 1.7 deg at 150 Hz; measured 0.8 and 1.2 deg)."""
    plant = quiet_plant(hp_rotor, speed=SpeedProfile.constant(9000.0))
    ticks = int(3.0 * RATE_HZ)
    t = np.arange(ticks) / RATE_HZ
    commands = np.tile(plant.offset_v, (ticks, 1))
    commands[:, 0] += 100.0 * np.sin(2 * np.pi * 150.0 * t)
    frames = plant.run(commands)[-10000:]
    voltage = phasor(frames[:, plant.channel("voltage_F_y_v")] - plant.offset_v[0], frames[:, 0], 150.0)
    for actuator in hp_rotor.actuator_names:
        response = phasor(frames[:, plant.channel(f"true_stack_{actuator}_m")], frames[:, 0], 150.0) / voltage
        model = hp_rotor.frf("voltage:F_y", f"stack:{actuator}", [150.0], 9000.0)[0]
        assert abs(response) == pytest.approx(abs(model), rel=0.002), actuator
        assert abs(np.degrees(np.angle(response / model))) <= 1.7, actuator


def test_a_coupled_mode_pushed_past_what_the_step_takes_is_refused(hp_rotor):
    """The coupled coordinates' frequencies sit a little above their undamped modes' (Mr < I): the HP rotor's
    2496.77 Hz mode moves to 2496.84 Hz, so a rate whose 0.4 x lies between them takes the undamped mode (the
    config's check passes) but not the coupled one."""
    with pytest.raises(ValueError, match=r"puts its highest kept mode at 2496\.8\d* Hz, above 0\.4 x rate_hz = "
                                         r"2496\.8 Hz that the RK4 step takes: lower max_mode_hz"):
        Plant(PlantConfig(hp_rotor, max_mode_hz=2496.8, rate_hz=2496.8 / 0.4))
    assert Plant(PlantConfig(hp_rotor, max_mode_hz=2496.8, rate_hz=2496.9 / 0.4)).modes_kept == 32


def test_reduced_model_frfs_within_1_percent_up_to_400_hz(rotor):
    plant = quiet_plant(rotor)
    freq = np.arange(5.0, 401.0, 1.0)
    pairs = [("voltage:2H", "strain_2H", "voltage:2H"), ("voltage:2H", "eddy_a_y", "voltage:2H"),
             ("voltage:3V", "force_3V", "voltage:3V"), ("voltage:2V", "strain_3V", "voltage:2V"),
             ("unbalance:ring4:y", "force_2H", "force:46:y"), ("unbalance:ring1:z", "eddy_b_z", "force:12:z")]
    for plant_input, output, model_input in pairs:
        reduced = plant.reduced_frf(plant_input, output, freq)
        full = rotor.frf(model_input, output, freq)
        assert np.max(np.abs(reduced - full) / np.abs(full)) <= 0.01, (plant_input, output)
    assert plant.modes_kept == 18


def test_chirp_from_2h_to_its_strain_gauge_gives_the_model_frf(rotor):
    plant = quiet_plant(rotor)
    period = int(RATE_HZ)  # a 1 s periodic chirp: its FFT is exact on the 1 Hz grid
    t = np.arange(period) / RATE_HZ
    chirp = 50.0 * np.sin(2 * np.pi * (40.0 * t + 140.0 * t * t))  # 40 -> 320 Hz
    commands = np.full((3 * period, 4), 500.0)
    commands[:, 0] += np.tile(chirp, 3)
    last = plant.run(commands)[-period:]
    freq = np.fft.rfftfreq(period, 1 / RATE_HZ)
    band = (freq >= 50) & (freq <= 300)
    voltage = np.fft.rfft(last[:, plant.channel("voltage_2H_v")] - 500.0)[band]
    strain = np.fft.rfft(last[:, plant.channel("strain_2H")])[band]
    model = rotor.frf("voltage:2H", "strain_2H", freq[band])
    ratio = strain / voltage / model
    assert np.max(np.abs(np.abs(ratio) - 1)) <= 0.02
    # the sampled voltage leads the force it produced by the amplifier lag within the sample period
    assert np.max(np.abs(np.angle(ratio, deg=True))) <= 3.0


def test_ten_seconds_at_top_speed_stay_bounded(rotor):
    plant = quiet_plant(rotor, speed=SpeedProfile.constant(17700.0), unbalances=(Unbalance("ring3", 100.0),))
    frames = plant.run_constant(int(10 * RATE_HZ))
    eddy = frames[:, plant.channel("eddy_a_y")]
    steady = abs(rotor.unbalance_response("ring3", 100.0, 0.0, 17700.0)["eddy_a_y"])
    assert np.all(np.isfinite(frames))
    # the start from rest at full speed rings down; after that the orbit is the steady one, not growing
    assert np.max(np.abs(eddy[-10000:])) == pytest.approx(steady, rel=0.02)
    assert np.max(np.abs(eddy[50000:60000])) == pytest.approx(steady, rel=0.02)


def test_run_up_integrates_the_angle_and_marks_every_revolution(rotor):
    plant = quiet_plant(rotor, speed=SpeedProfile.ramp(4000.0, 8000.0, 18.0))
    frames = plant.run_constant(int(18 * RATE_HZ))
    revolutions = (4000.0 + 8000.0) / 2 / 60 * 18
    assert frames[:, plant.channel("zero_mark")].sum() == pytest.approx(revolutions, abs=1)
    assert frames[-1, plant.channel("speed_rpm")] == pytest.approx(8000.0, abs=0.1)
    assert np.all((frames[:, 2] >= 0) & (frames[:, 2] < 2 * np.pi))


def test_speed_steps_jump(rotor):
    profile = SpeedProfile.steps([(0.0, 1000.0), (0.05, 3000.0)])
    frames = quiet_plant(rotor, speed=profile).run_constant(1000)
    assert frames[300, 1] == pytest.approx(1000.0) and frames[700, 1] == pytest.approx(3000.0)


def test_seed_makes_runs_identical_and_another_seed_changes_every_noise_source(rotor):
    config = dict(speed=SpeedProfile.constant(8000.0), unbalances=(Unbalance("ring1", 50.0),))
    a = Plant(PlantConfig(rotor, seed=1, **config)).run_constant(2000)
    b = Plant(PlantConfig(rotor, seed=1, **config)).run_constant(2000)
    c = Plant(PlantConfig(rotor, seed=2, **config)).run_constant(2000)
    np.testing.assert_array_equal(a, b)
    plant = Plant(PlantConfig(rotor, seed=1, **config))
    noisy = [i for i, s in enumerate(plant.noise_std) if s > 0]
    assert len(noisy) == 4 + 4 + len(rotor.sensor_names())
    for column in noisy:
        # white noise differs fully (the currents' drift phase differs too, so they differ more)
        difference = np.std(a[:, column] - c[:, column])
        assert difference >= 0.9 * np.sqrt(2) * plant.noise_std[column], plant.channels[column]


def test_current_carries_its_offset_and_slow_drift(rotor):
    noise = SensorNoise(0.0, 0.0, current_offset_a=2e-3, current_drift_a=1e-3, current_drift_hz=0.5,
                        strain_m=0.0, force_n=0.0, displacement_m=0.0)
    frames = quiet_plant(rotor, noise=noise).run_constant(int(2 * RATE_HZ))  # one drift period
    current = frames[:, 8]
    assert current.mean() == pytest.approx(2e-3, abs=1e-5)
    assert np.ptp(current) == pytest.approx(2e-3, rel=0.05)  # 0.5 Hz drift of +-1 mA over a full period


def test_stack_hysteresis_is_an_about_2_uf_loop_richer_than_an_ellipse(rotor):
    plant = quiet_plant(rotor)
    t = np.arange(int(0.5 * RATE_HZ)) / RATE_HZ
    commands = np.full((t.size, 4), 500.0)
    commands[:, 0] += 150.0 * np.sin(2 * np.pi * 110.0 * t)
    frames = plant.run(commands)
    voltage = frames[1000:, plant.channel("voltage_2H_v")]
    charge = np.cumsum(frames[:, plant.channel("current_2H_a")])[1000:] / RATE_HZ
    fit = hysteresis.fit_ellipse(voltage, charge)
    assert 1.6e-6 < fit.capacitance_f < 2.4e-6
    assert fit.loss_angle_rad > 0.005
    assert fit.residual_rms_c > 1e-3 * fit.amplitude_charge_c


def test_perturbation_shifts_the_plant_away_from_the_reference(rotor):
    stiff = quiet_plant(rotor, perturb=Perturbation(stiffness=0.10))
    nominal = quiet_plant(rotor)
    ratio = stiff.mode_frequencies_hz[0] / nominal.mode_frequencies_hz[0]
    assert ratio == pytest.approx(np.sqrt(1.10), rel=1e-6)


def test_nan_command_holds_the_offset(rotor):
    plant = quiet_plant(rotor)
    frames = plant.run(np.full((50, 4), np.nan))
    np.testing.assert_allclose(frames[:, 4:8], 500.0)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda r: PlantConfig(r, unbalances=(Unbalance("ring9", 1.0),)), "plane 'ring9' is not in the spec"),
        (lambda r: Unbalance("ring1", -1.0), "unbalance_gmm must be >= 0"),
        (lambda r: SpeedProfile((0.0, 2.0, 1.0), (0.0, 1.0, 2.0)), "non-decreasing"),
        (lambda r: SpeedProfile((1.0,), (0.0,)), "must start at 0"),
        (lambda r: SpeedProfile.constant(-5.0), "speeds_rpm must be >= 0"),
        (lambda r: Perturbation(stiffness=-1.5), "perturb stiffness must be > -1"),
        (lambda r: StackElectrics(-1e-6, (), (), 0.0, 5000.0), "capacitance_f must be > 0"),
        (lambda r: PlantConfig(r, max_mode_hz=1.0).rotor and Plant(PlantConfig(r, max_mode_hz=1.0)), "no mode lies below"),
    ],
)
def test_bad_configuration_is_refused(rotor, make, message):
    with pytest.raises(ValueError, match=message):
        make(rotor)


def test_residual_unbalance_adds_to_the_test_unbalance_linearly(rotor):
    from hil.plant import residual_unbalance

    residual = residual_unbalance(rotor, 20.0, seed=3)
    assert len(residual) == rotor.shaft_nodes
    speed = SpeedProfile.constant(9000.0)
    test = (Unbalance("ring1", 100.0, 45.0),)
    both = quiet_plant(rotor, speed=speed, unbalances=test, residual_unbalances=residual).run_constant(20000)
    alone = quiet_plant(rotor, speed=speed, unbalances=test).run_constant(20000)
    only = quiet_plant(rotor, speed=speed, residual_unbalances=residual).run_constant(20000)
    column = 12  # first spec sensor
    np.testing.assert_allclose(both[:, column], alone[:, column] + only[:, column], atol=1e-12)
    with pytest.raises(ValueError, match="node must be an integer"):
        PlantConfig(rotor, unbalances=(Unbalance("node:99", 1.0),))
