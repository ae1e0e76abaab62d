import numpy as np
import pytest

from dsp import hysteresis as hy
from dsp import selfsense
from tests.conftest import assert_samples_equal

RATE_HZ = 10_000.0
CAPACITANCE_F = 2.0e-6
LOSS_RAD = 0.04
GAIN_M_PER_C = 1e-6 / 1.4e-5  # 1.4e-5 C of mechanical charge per um (n d33 k_act, docs/rotor-model.md's rig table)
TONES_HZ = np.array([50.0, 80.0, 110.0, 160.0, 220.0, 300.0])


def synthetic_actuator(seed, capacitance_f=CAPACITANCE_F, loss_rad=LOSS_RAD, seconds=4.0):
    """Known displacement + known lossy electrical charge + drift and offset on the current.

    Returns (voltage_v, current_a, displacement phasors (m), time_s).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * RATE_HZ)) / RATE_HZ
    omega = 2 * np.pi * TONES_HZ
    displacement = 1e-6 * (0.5 + rng.random(TONES_HZ.size)) * np.exp(2j * np.pi * rng.random(TONES_HZ.size))
    voltage_ac = 40.0 * (0.5 + rng.random(TONES_HZ.size)) * np.exp(2j * np.pi * rng.random(TONES_HZ.size))
    charge = capacitance_f * (1 - 1j * np.tan(loss_rad)) * voltage_ac + displacement / GAIN_M_PER_C
    basis = np.exp(1j * np.outer(t, omega))
    voltage = 500.0 + np.real(basis @ voltage_ac)
    drift = 2e-3 + 1e-3 * t + 5e-4 * np.sin(2 * np.pi * 0.3 * t)
    current = np.real(basis @ (1j * omega * charge)) + drift
    return voltage, current, displacement, t


def tone_phasors(signal, t, skip):
    """Least-squares phasors of TONES_HZ (plus a constant) after ``skip`` samples."""
    omega = 2 * np.pi * TONES_HZ
    tt = t[skip:]
    columns = [np.ones_like(tt)] + [f(w * tt) for w in omega for f in (np.cos, np.sin)]
    coeffs, *_ = np.linalg.lstsq(np.column_stack(columns), signal[skip:], rcond=None)
    return coeffs[1::2] - 1j * coeffs[2::2]


def ellipse_params(**kwargs):
    """The synthetic actuator's currents are instantaneous derivatives, so that is the default here."""
    table = hy.HysteresisTable(np.array([10.0, 100.0]), np.full(2, CAPACITANCE_F), np.full(2, LOSS_RAD))
    kwargs.setdefault("current_sampling", "instantaneous")
    return selfsense.SelfSensingParams.design(table, GAIN_M_PER_C, **kwargs)


@pytest.mark.parametrize("seed", [0, 1])
def test_reconstruction_within_2_percent_and_2_degrees_over_50_to_300_hz(seed):
    voltage, current, displacement, t = synthetic_actuator(seed)
    params = ellipse_params()
    estimate = tone_phasors(selfsense.reconstruct(voltage, current, params), t, skip=5000)
    expected = displacement * selfsense.chain_response(params, TONES_HZ)
    ratio = estimate / expected
    assert np.max(np.abs(np.abs(ratio) - 1.0)) <= 0.02
    assert np.max(np.abs(np.angle(ratio, deg=True))) <= 2.0


def test_mean_currents_from_an_integrating_converter_reconstruct_as_well():
    voltage, _, displacement, t = synthetic_actuator(6)
    omega = 2 * np.pi * TONES_HZ
    basis = np.exp(1j * np.outer(t, omega))
    rng = np.random.default_rng(6)
    rng.random(TONES_HZ.size), rng.random(TONES_HZ.size)
    voltage_ac = 40.0 * (0.5 + rng.random(TONES_HZ.size)) * np.exp(2j * np.pi * rng.random(TONES_HZ.size))
    charge = np.real(basis @ (CAPACITANCE_F * (1 - 1j * np.tan(LOSS_RAD)) * voltage_ac + displacement / GAIN_M_PER_C))
    voltage = 500.0 + np.real(basis @ voltage_ac)
    mean_current = np.diff(charge, prepend=charge[0]) * RATE_HZ + 2e-3  # charge per period, plus an offset
    params = ellipse_params(current_sampling="average")
    estimate = tone_phasors(selfsense.reconstruct(voltage, mean_current, params), t, skip=5000)
    ratio = estimate / (displacement * selfsense.chain_response(params, TONES_HZ))
    assert np.max(np.abs(np.abs(ratio) - 1.0)) <= 0.02
    assert np.max(np.abs(np.angle(ratio, deg=True))) <= 2.0
    with pytest.raises(ValueError, match="current_sampling must be one of"):
        ellipse_params(current_sampling="peak")


def test_chain_response_is_the_bandpass_delayed_by_order_over_2_plus_1():
    params = ellipse_params()
    assert params.delay_samples == 101
    response = selfsense.chain_response(params, [200.0])[0]
    lag_deg = -np.degrees(np.angle(response * np.exp(2j * np.pi * 200.0 * 101 / RATE_HZ)))
    assert abs(lag_deg) < 1e-6 and abs(abs(response) - 1) < 0.01


def test_ignoring_the_loss_costs_accuracy_which_the_ellipse_model_recovers():
    voltage, current, displacement, t = synthetic_actuator(0)
    linear = selfsense.SelfSensingParams.design(hy.HysteresisTable.linear(CAPACITANCE_F), GAIN_M_PER_C,
                                                current_sampling="instantaneous")
    estimate = tone_phasors(selfsense.reconstruct(voltage, current, linear), t, skip=5000)
    ratio = estimate / (displacement * selfsense.chain_response(linear, TONES_HZ))
    assert np.max(np.abs(ratio - 1.0)) > 0.05


def test_filtered_voltage_shares_the_displacement_time_reference():
    voltage, current, _, t = synthetic_actuator(2)
    params = ellipse_params()
    rows = selfsense.reconstruct_all(voltage, current, params)
    true_voltage = tone_phasors(voltage, t, skip=0)
    filtered = tone_phasors(rows[:, selfsense.OUT_FILTERED_VOLTAGE_V], t, skip=5000)
    np.testing.assert_allclose(filtered, true_voltage * selfsense.chain_response(params, TONES_HZ), rtol=1e-6)


def test_chunked_stream_equals_one_pass():
    voltage, current, _, _ = synthetic_actuator(3, seconds=0.5)
    params = ellipse_params()
    state = selfsense.make_bank([params])
    pieces = [selfsense.reconstruct(voltage[a:b], current[a:b], params, state)
              for a, b in [(0, 1), (1, 999), (999, 5000)]]
    np.testing.assert_array_equal(np.concatenate(pieces), selfsense.reconstruct(voltage, current, params))


def test_nan_current_poisons_the_integrator_until_reset():
    voltage, current, _, _ = synthetic_actuator(4, seconds=0.2)
    params = ellipse_params()
    state = selfsense.make_bank([params])
    bad = current.copy()
    bad[100] = np.nan
    assert np.isnan(selfsense.reconstruct(voltage, bad, params, state)[-1])
    selfsense.reset(state)
    np.testing.assert_array_equal(
        selfsense.reconstruct(voltage, current, params, state), selfsense.reconstruct(voltage, current, params)
    )


def test_bad_inputs_are_refused():
    params = ellipse_params()
    with pytest.raises(ValueError, match="same shape"):
        selfsense.reconstruct(np.zeros(10), np.zeros(11), params)
    with pytest.raises(ValueError, match="gain_m_per_c must be non-zero"):
        selfsense.SelfSensingParams(params.bandpass_taps, params.hysteresis, 0.0)
    with pytest.raises(ValueError, match="symmetric"):
        selfsense.SelfSensingParams(np.arange(7.0), params.hysteresis, 1.0)
    with pytest.raises(ValueError, match="hysteresis must be a HysteresisTable"):
        selfsense.SelfSensingParams(params.bandpass_taps, 2e-6, 1.0)
    with pytest.raises(ValueError, match="state was made for other params"):
        other = ellipse_params(order=100)
        selfsense.reconstruct(np.zeros(5), np.zeros(5), params, selfsense.make_bank([other]))


def numpy_chain(voltage, current, params):
    """The chain of the module docstring written with numpy alone: trapezoid or mean-current integral,
    np.convolve with each FIR, the ellipse model of HysteresisTable.electrical_charge_c."""
    period = 1.0 / params.rate_hz
    if params.current_sampling == "instantaneous":
        charge = np.cumsum(period * 0.5 * (current + np.concatenate([[0.0], current[:-1]])))
    else:
        charge = np.cumsum(period * current)
    n = voltage.size
    charge_f = np.convolve(charge, params.charge_taps)[:n]
    voltage_f = np.convolve(voltage, params.voltage_taps)[:n]
    voltage_q = np.convolve(voltage, params.quadrature_taps)[:n]
    mechanical = charge_f - params.hysteresis.electrical_charge_c(voltage_f, voltage_q)
    return params.gain_m_per_c * mechanical, voltage_f


@pytest.mark.parametrize("sampling", ["instantaneous", "average"])
def test_the_compiled_chain_equals_the_chain_written_with_numpy(sampling):
    voltage, current, _, _ = synthetic_actuator(5, seconds=0.3)
    params = ellipse_params(current_sampling=sampling)
    rows = selfsense.reconstruct_all(voltage, current, params)
    displacement, filtered = numpy_chain(voltage, current, params)
    assert_samples_equal(rows[:, selfsense.OUT_DISPLACEMENT_M], displacement, rtol=1e-10)
    assert_samples_equal(rows[:, selfsense.OUT_FILTERED_VOLTAGE_V], filtered, rtol=1e-12)


def test_a_bank_of_chains_with_their_own_filters_equals_each_chain_alone():
    chains = [ellipse_params(order=200), ellipse_params(order=200, pass_lo_hz=60.0),
              ellipse_params(order=200, pass_hi_hz=800.0)]
    bank = selfsense.make_bank(chains)
    assert bank.charge_taps.shape == (3, chains[0].charge_taps.size)  # not shared: each its own
    signals = [synthetic_actuator(seed, seconds=0.2) for seed in (7, 8, 9)]
    voltage = np.column_stack([s[0] for s in signals])
    current = np.column_stack([s[1] for s in signals])
    out = np.empty((voltage.shape[0], 3, selfsense.OUT_SIZE))
    selfsense.bank_run(*bank, voltage, current, out)
    for a, chain in enumerate(chains):
        np.testing.assert_array_equal(out[:, a], selfsense.reconstruct_all(voltage[:, a], current[:, a], chain))
    shared = selfsense.make_bank([chains[0], chains[0]])
    assert shared.charge_taps.shape == (1, chains[0].charge_taps.size)


def test_a_bank_refuses_chains_of_different_lengths():
    with pytest.raises(ValueError, match="must share the shape of their charge_taps"):
        selfsense.make_bank([ellipse_params(order=200), ellipse_params(order=100)])
    with pytest.raises(ValueError, match="at least one"):
        selfsense.make_bank([])


def test_a_state_at_an_impossible_position_is_refused():
    params = ellipse_params()
    state = selfsense.make_bank([params])
    state.cursors[0] = params.charge_taps.size
    with pytest.raises(ValueError, match="valid position"):
        selfsense.reconstruct(np.zeros(5), np.zeros(5), params, state)
