import numpy as np
import pytest

from dsp import fxlms
from tests.dsp._secondary_path import RATE_HZ, ResonantPath, resonance, run_closed_loop

GRID_HZ = np.arange(50.0, 301.0, 5.0)
SHAFT_HZ = 8000.0 / 60.0


def reference_fxlms(params, table, angle, freq, error):
    """Plain numpy FxLMS written from eqs B.1-B.6 with complex phasors (independent of the kernel).

    A reference sin(phi) seen through S = |S| e^{j arg S} reads Im(S e^{j phi}), cos(phi) reads
    Re(S e^{j phi}); the gradient is sum over sensors of filtered reference times error.
    """
    m_count = table.actuators
    w = np.zeros((m_count, 2))
    outputs = np.zeros((angle.size, m_count))
    for k in range(angle.size):
        phi = params.harmonic * angle[k]
        x = np.array([np.sin(phi), np.cos(phi)])
        outputs[k] = w @ x
        f = params.harmonic * freq[k]
        if not table.freq_hz[0] <= f <= table.freq_hz[-1]:
            continue
        s = table.at(f)
        rotated = s * np.exp(1j * phi)
        filtered = np.stack([rotated.imag, rotated.real], axis=-1)  # (m, n, 2)
        gradient = np.einsum("mnk,n->mk", filtered, error[k])
        step = np.full(m_count, params.mu)
        if params.normalized:
            step = params.mu / (params.regularization + np.sum(np.abs(s) ** 2, axis=1))
        w = (1.0 - params.gamma) * w - step[:, None] * gradient
    return outputs, w


def two_by_two_path():
    return ResonantPath([
        [resonance(180.0, 0.05, 1e-6), resonance(220.0, 0.08, 3e-7)],
        [resonance(200.0, 0.05, 4e-7), resonance(170.0, 0.06, 1.2e-6)],
    ])


def tone(ticks, amplitudes, phases, shaft_hz=SHAFT_HZ):
    angle = 2 * np.pi * shaft_hz * np.arange(ticks) / RATE_HZ
    disturbance = np.column_stack([a * np.sin(angle + p) for a, p in zip(amplitudes, phases)])
    return angle, np.full(ticks, shaft_hz), disturbance


def attenuation_db(errors, disturbance, last=5000):
    rms = lambda x: np.sqrt(np.mean(x[-last:] ** 2, axis=0))
    return 20 * np.log10(rms(errors) / rms(disturbance))


@pytest.mark.parametrize("normalized", [False, True])
def test_kernel_equals_numpy_reference_sample_by_sample(rng, normalized):
    path = two_by_two_path()
    table = path.table(GRID_HZ)
    params = fxlms.FxlmsParams(mu=3e9 if not normalized else 0.01, gamma=1e-4, normalized=normalized)
    ticks = 3000
    freq = np.linspace(60.0, 320.0, ticks)  # sweeps through and past the table's end
    angle = np.cumsum(2 * np.pi * freq / RATE_HZ)
    error = 1e-6 * rng.standard_normal((ticks, 2))
    out, status, weights = fxlms.run_open_loop(params, table, angle, freq, error)
    ref_out, ref_weights = reference_fxlms(params, table, angle, freq, error)
    np.testing.assert_allclose(out, ref_out, rtol=1e-12, atol=1e-12 * np.abs(ref_out).max())
    np.testing.assert_allclose(weights, ref_weights, rtol=1e-12, atol=1e-12 * np.abs(ref_weights).max())
    assert set(status[freq <= 300.0]) == {fxlms.STATUS_OK}
    assert set(status[freq > 300.0]) == {fxlms.STATUS_OUT_OF_TABLE}


def test_siso_on_resonant_path_attenuates_tone_by_40_db():
    path = ResonantPath([[resonance(180.0, 0.05, 1e-6)]])
    angle, freq, disturbance = tone(30_000, [1e-6], [0.3])
    params = fxlms.FxlmsParams(mu=0.002, gamma=1e-7, normalized=True)
    errors, _, _ = run_closed_loop(path, path.table(GRID_HZ), params, disturbance, angle, freq)
    assert attenuation_db(errors, disturbance)[0] <= -40.0


def test_mimo_2x2_attenuates_both_sensors_by_40_db():
    path = two_by_two_path()
    angle, freq, disturbance = tone(30_000, [1e-6, 0.7e-6], [0.3, -1.0])
    params = fxlms.FxlmsParams(mu=0.002, gamma=1e-7, normalized=True)
    errors, _, _ = run_closed_loop(path, path.table(GRID_HZ), params, disturbance, angle, freq)
    assert np.all(attenuation_db(errors, disturbance) <= -40.0)


def test_still_converges_with_30_degree_table_phase_error():
    path = two_by_two_path()
    angle, freq, disturbance = tone(30_000, [1e-6, 0.7e-6], [0.3, -1.0])
    params = fxlms.FxlmsParams(mu=0.002, gamma=1e-7, normalized=True)
    table = path.table(GRID_HZ, phase_error_deg=30.0)
    errors, _, _ = run_closed_loop(path, table, params, disturbance, angle, freq)
    assert np.all(attenuation_db(errors, disturbance) <= -40.0)


@pytest.mark.parametrize("phase_error_deg", [100.0, 150.0])
def test_diverges_past_90_degree_table_phase_error(phase_error_deg):
    """Past 90 deg the filtered reference points uphill: cos(error) < 0 and the weights grow.

    This documents the limit, it is not a desired behaviour: the secondary-path
    table must be within +-90 deg (in practice +-45 deg for margin) of the truth.
    """
    path = ResonantPath([[resonance(180.0, 0.05, 1e-6)]])
    angle, freq, disturbance = tone(15_000, [1e-6], [0.3])
    params = fxlms.FxlmsParams(mu=0.002, gamma=1e-7, normalized=True)
    table = path.table(GRID_HZ, phase_error_deg=phase_error_deg)
    errors, _, weights = run_closed_loop(path, table, params, disturbance, angle, freq)
    assert attenuation_db(errors, disturbance, last=1000)[0] > 10.0
    norms = np.linalg.norm(weights[:, 0, :], axis=1)
    assert norms[-1] > 2 * norms[2000]  # slow near 90 deg (the weight spirals out), fast near 180


def test_leakage_bounds_the_weights_when_the_error_sensor_goes_to_zero():
    path = ResonantPath([[resonance(180.0, 0.05, 1e-6)]])
    angle, freq, disturbance = tone(20_000, [1e-6], [0.3])
    params = fxlms.FxlmsParams(mu=0.002, gamma=1e-3, normalized=True)
    dead_from = 10_000
    errors, _, weights = run_closed_loop(
        path, path.table(GRID_HZ), params, disturbance, angle, freq,
        error_override=lambda k, e: e * 0.0 if k >= dead_from else e,
    )
    norms = np.linalg.norm(weights[:, 0, :], axis=1)
    converged = norms[dead_from - 1]
    assert converged > 0
    expected = converged * (1 - params.gamma) ** np.arange(1, 20_000 - dead_from + 1)
    np.testing.assert_allclose(norms[dead_from:], expected, rtol=1e-9)


def test_decaying_weights_reach_exact_zero_never_subnormal():
    table = fxlms.SecondaryPathTable(np.array([100.0, 200.0]), np.ones((2, 1, 1)))
    params = fxlms.FxlmsParams(mu=1.0, gamma=0.5)
    weights = np.full((1, 2), 1e-190)
    ticks = 100
    fxlms.run_open_loop(params, table, np.zeros(ticks), np.full(ticks, 150.0), np.zeros((ticks, 1)), weights)
    assert np.all(weights == 0.0)


def test_non_finite_input_outputs_zero_and_protects_the_weights():
    table = fxlms.SecondaryPathTable(np.array([100.0, 200.0]), np.ones((2, 1, 1)))
    params = fxlms.FxlmsParams(mu=0.1)
    weights = np.array([[0.3, -0.2]])
    out, status, after = fxlms.run_open_loop(
        params, table, np.array([0.1, np.nan, 0.2]), np.array([150.0, 150.0, np.inf]),
        np.array([[np.nan], [0.0], [0.0]]), weights.copy(),
    )
    assert list(status) == [fxlms.STATUS_BAD_INPUT] * 3
    assert np.all(out == 0.0)
    np.testing.assert_array_equal(after, weights)


def test_outside_the_table_the_output_holds_and_adaptation_freezes():
    table = fxlms.SecondaryPathTable(np.array([100.0, 200.0]), np.ones((2, 1, 1)))
    params = fxlms.FxlmsParams(mu=0.1)
    weights = np.array([[0.3, -0.2]])
    out, status, after = fxlms.run_open_loop(
        params, table, np.array([0.5]), np.array([250.0]), np.array([[1.0]]), weights.copy()
    )
    assert status[0] == fxlms.STATUS_OUT_OF_TABLE
    assert out[0, 0] == pytest.approx(0.3 * np.sin(0.5) - 0.2 * np.cos(0.5))
    np.testing.assert_array_equal(after, weights)


def test_harmonic_references_follow_the_multiple_of_the_shaft_angle():
    table = fxlms.SecondaryPathTable(np.array([100.0, 400.0]), np.ones((2, 1, 1)))
    params = fxlms.FxlmsParams(mu=0.1, harmonic=2)
    weights = np.array([[1.0, 0.0]])
    out, _, _ = fxlms.run_open_loop(params, table, np.array([0.4]), np.array([100.0]), np.zeros((1, 1)), weights)
    assert out[0, 0] == pytest.approx(np.sin(0.8))


@pytest.mark.parametrize(
    "kwargs, rule",
    [
        ({"mu": 0.0}, "mu must be > 0"),
        ({"mu": -1.0}, "mu must be > 0"),
        ({"mu": 1.0, "gamma": 1.0}, r"gamma must lie in \[0, 1\)"),
        ({"mu": 1.0, "gamma": -0.1}, r"gamma must lie in \[0, 1\)"),
        ({"mu": 1.0, "harmonic": 0}, "harmonic must be an integer >= 1"),
        ({"mu": float("nan")}, "mu must be finite"),
    ],
)
def test_parameter_rules_are_named(kwargs, rule):
    with pytest.raises(ValueError, match=rule):
        fxlms.FxlmsParams(**kwargs)


@pytest.mark.parametrize(
    "freq, response, rule",
    [
        (np.array([100.0, 100.0]), np.ones((2, 1, 1)), "strictly increasing"),
        (np.array([200.0, 100.0]), np.ones((2, 1, 1)), "strictly increasing"),
        (np.array([100.0, np.nan]), np.ones((2, 1, 1)), "freq_hz must be finite"),
        (np.array([100.0, np.inf]), np.ones((2, 1, 1)), "freq_hz must be finite"),
        (np.array([-1.0, 100.0]), np.ones((2, 1, 1)), "freq_hz must be >= 0"),
        (np.array([100.0, 200.0]), np.ones((3, 1, 1)), "response must have shape"),
        (np.array([100.0, 200.0]), np.ones((2, 2)), "response must have shape"),
        (np.array([100.0, 200.0]), np.full((2, 1, 1), np.nan), "response must be finite"),
    ],
)
def test_table_rules_are_named(freq, response, rule):
    with pytest.raises(ValueError, match=rule):
        fxlms.SecondaryPathTable(freq, response)


def test_mismatched_shapes_are_refused():
    table = fxlms.SecondaryPathTable(np.array([100.0, 200.0]), np.ones((2, 2, 3)))
    params = fxlms.FxlmsParams(mu=0.1)
    with pytest.raises(ValueError, match=r"error \(N, 3\)"):
        fxlms.run_open_loop(params, table, np.zeros(4), np.zeros(4), np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"weights must be float64 of shape \(2, 2\)"):
        fxlms.run_open_loop(params, table, np.zeros(4), np.zeros(4), np.zeros((4, 3)), np.zeros((3, 2)))


def test_per_tick_step_equals_the_array_run(rng):
    path = two_by_two_path()
    table = path.table(GRID_HZ)
    params = fxlms.FxlmsParams(mu=0.01, gamma=1e-4, normalized=True)
    ticks = 2000
    freq = np.linspace(40.0, 320.0, ticks)
    angle = np.cumsum(2 * np.pi * freq / RATE_HZ)
    error = 1e-6 * rng.standard_normal((ticks, 2))
    error[100, 1] = np.nan
    out, status, weights = fxlms.run_open_loop(params, table, angle, freq, error)
    stepped_weights = fxlms.make_state(table)
    row = np.zeros(2)
    args = fxlms.kernel_table(table)
    for k in range(ticks):
        code = fxlms.fxlms_step(*args, params.kernel_scalars(), 1, stepped_weights, angle[k], freq[k], error[k], row)
        assert code == status[k]
        np.testing.assert_array_equal(row, out[k])
    np.testing.assert_array_equal(stepped_weights, weights)
