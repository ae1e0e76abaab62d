import numpy as np
import pytest

from dsp import hysteresis as hy

RATE_HZ = 10_000.0
CAPACITANCE_F = 2.0e-6
LOSS_RAD = 0.04


def lossy_capacitor(amplitude_v, capacitance_f=CAPACITANCE_F, loss_rad=LOSS_RAD, freq_hz=110.0,
                    samples=5000, noise=0.0, seed=0):
    """Voltage and charge of a capacitor with complex capacitance C'(1 - j tan(loss)) around 500 V."""
    rng = np.random.default_rng(seed)
    t = np.arange(samples) / RATE_HZ
    phase = 2 * np.pi * freq_hz * t + 0.3
    voltage = 500.0 + amplitude_v * np.cos(phase)
    charge = 1e-3 + capacitance_f * amplitude_v * (np.cos(phase) + np.tan(loss_rad) * np.sin(phase))
    voltage = voltage + rng.normal(0.0, noise * amplitude_v, samples)
    charge = charge + rng.normal(0.0, noise * amplitude_v * capacitance_f, samples)
    return voltage, charge


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_harmonic_fit_recovers_capacitance_and_loss_angle_with_noise(seed):
    voltage, charge = lossy_capacitor(150.0, noise=1e-3, seed=seed)
    fit = hy.fit_ellipse(voltage, charge)
    assert fit.capacitance_f == pytest.approx(CAPACITANCE_F, rel=0.005)
    assert fit.loss_angle_rad == pytest.approx(LOSS_RAD, rel=0.005)
    assert fit.centre_voltage_v == pytest.approx(500.0, abs=0.05)
    assert fit.amplitude_voltage_v == pytest.approx(150.0, rel=1e-3)


def test_conic_fit_recovers_a_clean_loop_and_its_geometry():
    voltage, charge = lossy_capacitor(100.0, noise=1e-4)
    fit = hy.fit_ellipse(voltage, charge, method="conic")
    assert fit.capacitance_f == pytest.approx(CAPACITANCE_F, rel=0.005)
    assert fit.loss_angle_rad == pytest.approx(LOSS_RAD, rel=0.005)
    # Closed form in the (u, q/C') plane: x = A cos, y = A (cos + t sin), t = tan(loss).
    # Its quadratic form has eigenvalues of [[1, 1], [1, 1 + t^2]] A^2 as squared semi-axes.
    t = np.tan(LOSS_RAD)
    eig = np.linalg.eigvalsh(np.array([[1.0, 1.0], [1.0, 1.0 + t * t]]) * 100.0**2)
    assert fit.semi_major_v == pytest.approx(np.sqrt(eig[1]), rel=1e-3)
    assert fit.semi_minor_v == pytest.approx(np.sqrt(eig[0]), rel=1e-2)
    assert fit.tilt_rad == pytest.approx(np.arctan2(1.0, 1.0), abs=0.01)


def test_loss_angle_sign_follows_the_direction_of_traversal():
    voltage, charge = lossy_capacitor(100.0)
    assert hy.fit_ellipse(voltage, charge).loss_angle_rad > 0
    assert hy.fit_ellipse(voltage[::-1], charge[::-1]).loss_angle_rad < 0
    assert hy.fit_ellipse(voltage[::-1], charge[::-1], method="conic").loss_angle_rad < 0


def test_residual_states_how_far_a_loop_is_from_an_ellipse():
    voltage, charge = lossy_capacitor(100.0)
    clean = hy.fit_ellipse(voltage, charge)
    distorted = hy.fit_ellipse(voltage, charge + 0.05 * CAPACITANCE_F * (voltage - 500.0) ** 2 / 100.0)
    assert clean.residual_rms_c < 1e-12
    assert distorted.residual_rms_c > 1e-6


def test_table_over_amplitudes_is_sorted_and_interpolates():
    runs = [lossy_capacitor(a, capacitance_f=c, loss_rad=d) for a, c, d in
            [(150.0, 2.2e-6, 0.05), (50.0, 1.8e-6, 0.03), (100.0, 2.0e-6, 0.04)]]
    table, fits = hy.fit_table(runs)
    np.testing.assert_allclose(table.amplitude_v, [50.0, 100.0, 150.0], rtol=1e-6)
    np.testing.assert_allclose(table.capacitance_f, [1.8e-6, 2.0e-6, 2.2e-6], rtol=1e-6)
    assert [round(f.amplitude_voltage_v) for f in fits] == [50, 100, 150]
    kernel = table.kernel_table()
    for voltage, quadrature in [(30.0, 0.0), (60.0, 40.0), (-120.0, 50.0), (400.0, 1.0)]:
        assert hy.electrical_charge(kernel, voltage, quadrature) == pytest.approx(
            table.electrical_charge_c(voltage, quadrature), rel=1e-12
        )


def test_linear_variant_is_a_plain_capacitor():
    kernel = hy.HysteresisTable.linear(2e-6).kernel_table()
    assert hy.electrical_charge(kernel, 10.0, 7.0) == pytest.approx(2e-5, rel=1e-15)


@pytest.mark.parametrize(
    "args, rule",
    [
        (([1.0, 2.0], [1e-6, -1e-6], [0.0, 0.0]), "negative capacitance is unphysical"),
        (([2.0, 1.0], [1e-6, 1e-6], [0.0, 0.0]), "strictly increasing"),
        (([0.0, 1.0], [1e-6, 1e-6], [0.0, 0.0]), "amplitude_v must be > 0"),
        (([1.0], [1e-6], [2.0]), r"loss_angle_rad must lie in \[0, pi/2\)"),
        (([1.0, 2.0], [1e-6], [0.0]), "equal lengths"),
        (([1.0], [np.nan], [0.0]), "capacitance_f must be finite"),
    ],
)
def test_table_rules_are_named(args, rule):
    with pytest.raises(ValueError, match=rule):
        hy.HysteresisTable(*map(np.array, args))


def test_linear_variant_refuses_negative_capacitance():
    with pytest.raises(ValueError, match="capacitance_f must be > 0"):
        hy.HysteresisTable.linear(-1e-6)


@pytest.mark.parametrize(
    "voltage, charge, rule",
    [
        (np.ones(100), np.arange(100.0), "voltage_v must vary"),
        (np.arange(100.0), np.ones(100), "charge_c must vary"),
        (np.arange(10.0), np.arange(11.0), "same shape"),
        (np.arange(3.0), np.arange(3.0), "at least 6"),
        (np.r_[np.nan, np.arange(9.0)], np.arange(10.0), "voltage_v must be finite"),
    ],
)
def test_fit_rules_are_named(voltage, charge, rule):
    with pytest.raises(ValueError, match=rule):
        hy.fit_ellipse(voltage, charge)


def test_fit_refuses_opposite_sign_convention_and_too_short_records():
    voltage, charge = lossy_capacitor(100.0)
    with pytest.raises(ValueError, match="same sign convention"):
        hy.fit_ellipse(voltage, -charge)
    with pytest.raises(ValueError, match="at least 2 periods"):
        hy.fit_ellipse(voltage[:100], charge[:100])
    with pytest.raises(ValueError, match="method must be one of"):
        hy.fit_ellipse(voltage, charge, method="spline")


def test_conic_fit_reads_the_loss_angle_high_under_noise_where_the_harmonic_fit_does_not():
    """The reason "harmonic" is the default (dsp/hysteresis.py): 0.2 V noise on a 150 V loop (0.13 %)."""
    conic, harmonic = [], []
    for seed in range(8):
        voltage, charge = lossy_capacitor(150.0, noise=0.2 / 150.0, seed=seed, samples=10000)
        conic.append(hy.fit_ellipse(voltage, charge, method="conic").loss_angle_rad / LOSS_RAD - 1)
        harmonic.append(hy.fit_ellipse(voltage, charge).loss_angle_rad / LOSS_RAD - 1)
    assert np.mean(conic) > 0.005  # biased high by ~0.8 %
    assert abs(np.mean(harmonic)) < 0.002
