import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from dsp import fir, iir
from tests.conftest import assert_chunked_equals_whole, assert_samples_equal

RATE_HZ = 10_000.0


@pytest.mark.parametrize("order", [1, 2, 4])
def test_highpass_equals_sosfilt(rng, order):
    sos = iir.design_highpass(corner_hz=40.0, order=order)
    x = rng.standard_normal((100_000, 2))
    assert_samples_equal(iir.filter_samples(sos, x), scipy.signal.sosfilt(sos, x, axis=0))
    assert_samples_equal(iir.filter_samples(sos, x[:, 0]), scipy.signal.sosfilt(sos, x[:, 0]))


def test_highpass_is_butterworth_at_its_corner():
    sos = iir.design_highpass(corner_hz=40.0, order=2)
    assert abs(iir.response(sos, [40.0], RATE_HZ)[0]) == pytest.approx(2**-0.5, rel=1e-9)


def test_highpass_costs_far_less_phase_than_the_fir_in_the_control_band():
    band = np.array([100.0, 200.0, 300.0])
    iir_phase = np.degrees(np.angle(iir.response(iir.design_highpass(), band, RATE_HZ)))
    fir_lag = 360.0 * band * fir.BandpassSpec().group_delay_s
    assert np.all(np.abs(iir_phase) < 45.0)
    assert np.all(fir_lag >= 360.0)


@settings(max_examples=25, deadline=None)
@given(cuts=st.lists(st.integers(min_value=0, max_value=2000), max_size=8))
def test_chunked_filtering_equals_one_pass(cuts):
    sos = iir.design_highpass(order=4)
    x = np.random.default_rng(3).standard_normal((2000, 2))
    assert_chunked_equals_whole(
        lambda chunk, state: iir.filter_samples(sos, chunk, state), lambda: iir.make_state(sos, 2), x, cuts
    )


def test_nan_is_cleared_by_reset(rng):
    sos = iir.design_highpass()
    x = rng.standard_normal(300)
    state = iir.make_state(sos)
    bad = x.copy()
    bad[5] = np.inf
    assert not np.isfinite(iir.filter_samples(sos, bad, state)[-1])
    iir.reset(state)
    np.testing.assert_array_equal(iir.filter_samples(sos, x, state), iir.filter_samples(sos, x))


def test_decaying_state_is_flushed_to_exact_zero():
    sos = iir.design_highpass()
    state = iir.make_state(sos)
    x = np.zeros(200_000)
    x[0] = 1e-250
    iir.filter_samples(sos, x, state)
    assert np.all(state == 0.0)


@pytest.mark.parametrize(
    "kwargs, rule",
    [
        ({"corner_hz": 0.0}, r"corner_hz must lie in \(0, rate_hz/2\)"),
        ({"corner_hz": 6000.0}, r"corner_hz must lie in \(0, rate_hz/2\)"),
        ({"order": 0}, r"order must be an integer in \[1, 12\]"),
        ({"order": 2.5}, r"order must be an integer in \[1, 12\]"),
        ({"rate_hz": -1.0}, "rate_hz must be > 0"),
    ],
)
def test_design_rules_are_named(kwargs, rule):
    with pytest.raises(ValueError, match=rule):
        iir.design_highpass(**kwargs)


def test_bad_sos_and_state_are_refused():
    with pytest.raises(ValueError, match=r"shape \(sections, 6\)"):
        iir.filter_samples(np.ones((2, 5)), np.zeros(3))
    with pytest.raises(ValueError, match="a0"):
        iir.filter_samples(np.array([[1.0, 0, 0, 0.0, 0, 0]]), np.zeros(3))
    sos = iir.design_highpass(order=4)
    with pytest.raises(ValueError, match="state must have shape"):
        iir.filter_samples(sos, np.zeros(3), np.zeros((1, 1, 2)))
