import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from dsp import fir
from tests.conftest import assert_chunked_equals_whole, assert_samples_equal

RATE_HZ = 10_000.0
TAPS = fir.design_bandpass()


def test_default_design_is_linear_phase_with_order_plus_one_taps():
    assert TAPS.shape == (201,)
    np.testing.assert_allclose(TAPS, TAPS[::-1], rtol=0, atol=1e-15)
    assert fir.BandpassSpec().group_delay_s == pytest.approx(0.010)


@pytest.mark.parametrize("method", fir.METHODS)
def test_every_design_has_exactly_zero_dc_gain(method):
    taps = fir.design_bandpass(method=method)
    assert abs(taps.sum()) < 1e-15


def test_equiripple_keeps_100_to_300_hz_flat_within_one_percent():
    band = np.linspace(100.0, 300.0, 401)
    magnitude = np.abs(fir.response(TAPS, band, RATE_HZ))
    assert np.max(np.abs(magnitude - 1.0)) <= 0.01


def test_equiripple_suppresses_drift_below_10_hz():
    low = np.abs(fir.response(TAPS, [0.5, 1.0, 5.0, 10.0], RATE_HZ))
    assert low[0] < 1e-4 and low[1] < 5e-4 and low[2] < 0.01 and low[3] < 0.04


def test_window_design_is_not_flat_at_100_hz_which_is_why_it_is_not_the_default():
    taps = fir.design_bandpass(method="window")
    assert abs(fir.response(taps, [100.0], RATE_HZ)[0]) < 0.97


def test_constant_and_ramp_inputs_are_removed_exactly_after_start_up():
    n = np.arange(3000, dtype=float)
    drift = 3.0 + 1e-3 * n
    y = fir.filter_samples(TAPS, drift)
    assert np.max(np.abs(y[TAPS.size :])) < 1e-12 * np.max(drift)


def test_single_channel_equals_lfilter(rng):
    x = rng.standard_normal(100_000)
    assert_samples_equal(fir.filter_samples(TAPS, x), scipy.signal.lfilter(TAPS, 1.0, x))


def test_multichannel_equals_lfilter_per_channel(rng):
    x = rng.standard_normal((100_000, 3)) * np.array([1.0, 1e-3, 1e3])
    y = fir.filter_samples(TAPS, x)
    for channel in range(3):
        assert_samples_equal(y[:, channel], scipy.signal.lfilter(TAPS, 1.0, x[:, channel]))


@settings(max_examples=25, deadline=None)
@given(cuts=st.lists(st.integers(min_value=0, max_value=3000), max_size=8))
def test_chunked_filtering_equals_one_pass(cuts):
    x = np.random.default_rng(7).standard_normal((3000, 2))
    assert_chunked_equals_whole(
        lambda chunk, state: fir.filter_samples(TAPS, chunk, state), lambda: fir.make_state(TAPS, 2), x, cuts
    )


def test_nan_leaves_the_fir_after_its_length_and_reset_cleans_at_once(rng):
    x = rng.standard_normal(500)
    bad = x.copy()
    bad[10] = np.nan
    y = fir.filter_samples(TAPS, bad)
    assert np.all(np.isnan(y[10 : 10 + TAPS.size])) and np.all(np.isfinite(y[10 + TAPS.size :]))
    state = fir.make_state(TAPS)
    fir.filter_samples(TAPS, bad[:20], state)
    assert np.isnan(state.partial).any()
    fir.reset(state)
    np.testing.assert_array_equal(fir.filter_samples(TAPS, x, state), fir.filter_samples(TAPS, x))


def test_quadrature_lags_by_90_degrees_with_the_same_delay():
    quadrature = fir.quadrature_taps(TAPS)
    np.testing.assert_allclose(quadrature, -quadrature[::-1], atol=1e-15)
    band = np.linspace(100.0, 300.0, 201)
    ratio = fir.response(quadrature, band, RATE_HZ) / fir.response(TAPS, band, RATE_HZ)
    np.testing.assert_allclose(np.angle(ratio, deg=True), -90.0, atol=1e-9)
    assert np.max(np.abs(np.abs(ratio) - 1.0)) < 0.015


@pytest.mark.parametrize(
    "kwargs, rule",
    [
        ({"order": 201}, "order must be even"),
        ({"order": 2}, r"order must lie in \[4, 20000\]"),
        ({"order": 200.0}, "order must be an integer"),
        ({"pass_lo_hz": 0.0}, r"pass_lo_hz must lie in \(0, rate_hz/2\)"),
        ({"pass_hi_hz": 5000.0}, r"pass_hi_hz must lie in \(0, rate_hz/2\)"),
        ({"pass_lo_hz": -5.0}, r"pass_lo_hz must lie in \(0, rate_hz/2\)"),
        ({"pass_lo_hz": float("nan")}, "pass_lo_hz must be finite"),
        ({"pass_lo_hz": 900.0, "pass_hi_hz": 800.0}, "pass_lo_hz must be < pass_hi_hz"),
        ({"pass_lo_hz": 400.0, "pass_hi_hz": 800.0}, "pass band .* is empty"),
        ({"pass_hi_hz": 4800.0}, "upper stop edge"),
        ({"rate_hz": 0.0}, "rate_hz must be > 0"),
        ({"method": "magic"}, "method must be one of"),
    ],
)
def test_design_rules_are_named(kwargs, rule):
    with pytest.raises(ValueError, match=rule):
        fir.design_bandpass(**kwargs)


@pytest.mark.parametrize(
    "x, rule",
    [
        (np.zeros(0), "at least 1 sample"),
        (np.zeros((10, 2, 2)), "must have 1 or 2 dimension"),
        (np.array(["a", "b"]), "real numeric array"),
    ],
)
def test_bad_signals_are_refused(x, rule):
    with pytest.raises(ValueError, match=rule):
        fir.filter_samples(TAPS, x)


def test_state_of_wrong_shape_is_refused():
    with pytest.raises(ValueError, match="state was made for 1 channel"):
        fir.filter_samples(TAPS, np.zeros((10, 2)), fir.make_state(TAPS, 1))


def test_non_finite_taps_are_refused():
    with pytest.raises(ValueError, match="taps must be finite"):
        fir.filter_samples(np.array([1.0, np.inf, 1.0]), np.zeros(4))


def test_tiny_inputs_are_flushed_not_subnormal():
    x = np.full(1000, 1e-300)
    state = fir.make_state(TAPS)
    y = fir.filter_samples(TAPS, x, state)
    assert np.all(y == 0.0)
    assert np.all(state.partial == 0.0)
