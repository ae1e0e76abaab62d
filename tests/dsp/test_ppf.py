import numpy as np
import pytest
import scipy.signal

from dsp import ppf
from tests.conftest import assert_chunked_equals_whole, assert_samples_equal


@pytest.mark.parametrize(
    "freq_hz, damping, gain, rate_hz",
    [(120.0, 0.1, 2e5, 10_000), (240.0, 0.05, 1e6, 10_000), (1500.0, 0.3, 1e7, 10_000), (50.0, 0.02, 1e4, 2_500)],
)
def test_discrete_ppf_matches_eq_a1_at_its_frequency(freq_hz, damping, gain, rate_hz):
    spec = ppf.PpfSpec(freq_hz, damping, gain, rate_hz)
    discrete = ppf.response(spec.design(), [freq_hz], rate_hz)[0]
    continuous = spec.continuous_response([freq_hz])[0]
    assert abs(abs(discrete) / abs(continuous) - 1.0) <= 0.005
    assert abs(np.degrees(np.angle(discrete / continuous))) <= 0.5


def test_eq_a1_closed_form_at_resonance_is_minus_g_over_2j_zeta_w2():
    spec = ppf.PpfSpec(100.0, 0.1, 3.0e5)
    w = 2 * np.pi * 100.0
    expected = -3.0e5 / (2j * 0.1 * w * w)
    assert spec.continuous_response([100.0])[0] == pytest.approx(expected, rel=1e-12)


def test_discrete_ppf_is_stable():
    sos = ppf.design_ppf(4000.0, 0.01, 1.0)
    assert np.all(np.abs(np.roots(np.r_[1.0, sos[0, 4:]])) < 1.0)


def test_bank_equals_sum_of_sosfilt_rows(rng):
    bank = ppf.design_ppf_bank([(120.0, 0.1, 2e5), (260.0, 0.05, 5e5), (400.0, 0.2, 1e6)])
    x = rng.standard_normal((100_000, 2))
    reference = sum(scipy.signal.sosfilt(row[None, :], x, axis=0) for row in bank)
    assert_samples_equal(ppf.filter_samples(bank, x), reference)


def test_bank_response_is_the_sum_of_its_filters():
    filters = [(120.0, 0.1, 2e5), (260.0, 0.05, 5e5)]
    bank = ppf.design_ppf_bank(filters)
    f = np.array([80.0, 120.0, 260.0])
    single = sum(ppf.response(ppf.design_ppf(*item), f, 10_000) for item in filters)
    np.testing.assert_allclose(ppf.response(bank, f, 10_000), single, rtol=1e-12)


def test_chunked_bank_equals_one_pass(rng):
    bank = ppf.design_ppf_bank([(120.0, 0.1, 2e5), (260.0, 0.05, 5e5)])
    assert_chunked_equals_whole(
        lambda chunk, state: ppf.filter_samples(bank, chunk, state), lambda: ppf.make_state(bank),
        rng.standard_normal(5000), [1, 777],
    )


def test_single_channel_bank_equals_sosfilt(rng):
    bank = ppf.design_ppf_bank([(120.0, 0.1, 2e5)])
    x = rng.standard_normal(100_000)
    assert_samples_equal(ppf.filter_samples(bank, x), scipy.signal.sosfilt(bank, x))


def test_nan_is_cleared_by_reset(rng):
    bank = ppf.design_ppf_bank([(120.0, 0.1, 2e5)])
    state = ppf.make_state(bank)
    x = rng.standard_normal(100)
    ppf.filter_samples(bank, np.r_[np.nan, x], state)
    assert np.isnan(state).any()
    ppf.reset(state)
    np.testing.assert_array_equal(ppf.filter_samples(bank, x, state), ppf.filter_samples(bank, x))


@pytest.mark.parametrize(
    "args, rule",
    [
        ((0.0, 0.1, 1.0), r"freq_hz must lie in \(0, rate_hz/2\)"),
        ((6000.0, 0.1, 1.0), r"freq_hz must lie in \(0, rate_hz/2\)"),
        ((100.0, 0.0, 1.0), "damping must be > 0"),
        ((100.0, -0.1, 1.0), "damping must be > 0"),
        ((100.0, 20.0, 1.0), "damping must be < 10"),
        ((100.0, 0.1, float("inf")), "gain must be finite"),
    ],
)
def test_ppf_rules_are_named(args, rule):
    with pytest.raises(ValueError, match=rule):
        ppf.design_ppf(*args)


def test_bank_rules_are_named():
    with pytest.raises(ValueError, match="at least one"):
        ppf.design_ppf_bank([])
    with pytest.raises(ValueError, match=r"entry 1 must be \(freq_hz, damping, gain\)"):
        ppf.design_ppf_bank([(100.0, 0.1, 1.0), (100.0, 0.1)])
