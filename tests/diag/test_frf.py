"""FRF estimators H1-H4 and coherence against a known discrete system, scipy's coherence and bad input."""

import numpy as np
import pytest
from scipy.signal import coherence as scipy_coherence
from scipy.signal import freqz, lfilter

from diag.ident.frf import FrfInputError, estimate_frf, plot_frf

FS = 2000.0
# a resonance at 200 Hz, damping 5 %: the bilinear transform of 1 / (s^2 + 2 zeta w s + w^2), scaled
W0, ZETA = 2 * np.pi * 200.0, 0.05


def system():
    from scipy.signal import bilinear

    return bilinear([W0 ** 2], [1.0, 2 * ZETA * W0, W0 ** 2], fs=FS)


def records(n=2 ** 17, output_noise=0.0, input_noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.standard_normal(n)
    b, a = system()
    x = lfilter(b, a, p)
    return p + input_noise * rng.standard_normal(n), x + output_noise * rng.standard_normal(n)


def truth(freq):
    b, a = system()
    return freqz(b, a, worN=freq, fs=FS)[1]


def test_without_noise_every_estimator_is_the_system_and_the_coherence_is_one():
    frf = estimate_frf(*records(), FS, nperseg=1024)
    band = frf.band(20.0, 800.0)
    h = truth(frf.freq_hz[band])
    for name in ("h1", "h2", "h3", "h4"):
        assert np.max(np.abs(frf.estimator(name)[band] / h - 1)) < 0.03, name
    assert np.min(frf.coherence[band]) > 0.98  # window leakage at the resonance costs a little


def test_output_noise_leaves_h1_unbiased_and_inflates_h2():
    frf = estimate_frf(*records(output_noise=0.05), FS, nperseg=1024)
    band = frf.band(400.0, 600.0)  # above the resonance: small output, signal-to-noise ratio about 1
    h = np.abs(truth(frf.freq_hz[band]))
    assert 0.3 < np.median(frf.coherence[band]) < 0.9
    h1_ratio, h2_ratio = np.median(np.abs(frf.h1[band]) / h), np.median(np.abs(frf.h2[band]) / h)
    assert h1_ratio == pytest.approx(1.0, abs=0.05)
    assert h2_ratio > 1.15 and abs(h1_ratio - 1) < abs(h2_ratio - 1) / 3


def test_input_noise_leaves_h2_unbiased_and_shrinks_h1():
    frf = estimate_frf(*records(input_noise=0.5), FS, nperseg=1024)
    band = frf.band(150.0, 250.0)
    h = np.abs(truth(frf.freq_hz[band]))
    assert np.median(np.abs(frf.h2[band]) / h) == pytest.approx(1.0, abs=0.05)
    assert np.median(np.abs(frf.h1[band]) / h) == pytest.approx(1 / 1.25, abs=0.05)  # 1 / (1 + 0.5^2)


def test_h4_takes_h2_at_the_resonance_and_h1_far_from_it():
    frf = estimate_frf(*records(output_noise=0.01, input_noise=0.01), FS, nperseg=1024)
    peak = np.nanargmax(np.abs(frf.h3))
    assert frf.h4[peak] == pytest.approx(frf.h2[peak])
    far = frf.band(900.0, 990.0)
    kappa = np.abs(frf.h3[far]) / np.abs(frf.h3[peak])
    assert np.allclose(frf.h4[far], (1 - kappa) * frf.h1[far] + kappa * frf.h2[far])
    assert np.max(kappa) < 0.1


def test_coherence_equals_scipys_and_unrelated_signals_are_masked():
    p, x = records(output_noise=0.3)
    frf = estimate_frf(p, x, FS, nperseg=1024)
    _, reference = scipy_coherence(p, x, fs=FS, window="hann", nperseg=1024, noverlap=512)
    assert np.allclose(frf.coherence, reference, atol=1e-12)
    unrelated = estimate_frf(p, np.random.default_rng(9).standard_normal(p.size), FS, nperseg=1024)
    assert np.mean(unrelated.coherence) < 0.05
    assert np.isnan(unrelated.masked("h1", 0.5)).mean() > 0.99


@pytest.mark.parametrize("make,message", [
    (lambda p, x: (np.r_[p[:10], np.nan, p[11:]], x), "has 1 non-finite samples"),
    (lambda p, x: (p[:, None], x), r"must be one record \(n,\), got shape"),
    (lambda p, x: (p, x[:-5]), "must have the same length"),
    (lambda p, x: (np.zeros_like(p), x), "is constant: nothing excited the system"),
    (lambda p, x: (p[:20], x[:20]), "too short for segments"),
])
def test_bad_records_are_refused_with_the_reason(make, message):
    p, x = records(n=4096)
    with pytest.raises(FrfInputError, match=message):
        estimate_frf(*make(p, x), FS)


def test_bad_rate_and_coherence_threshold_are_refused():
    p, x = records(n=4096)
    with pytest.raises(FrfInputError, match="fs must be a finite sample rate"):
        estimate_frf(p, x, float("nan"))
    with pytest.raises(ValueError, match=r"min_coherence must lie in \[0, 1\]"):
        estimate_frf(p, x, FS).masked("h1", 1.5)


def test_the_plot_is_a_png(tmp_path):
    frf = estimate_frf(*records(n=8192, output_noise=0.1), FS)
    plot_frf(frf, tmp_path / "frf.png", min_coherence=0.8, title="test")
    assert (tmp_path / "frf.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_refined_extremum_is_the_vertex_of_the_parabola_through_three_bins():
    from diag.ident.frf import refined_extremum_hz

    freq = np.arange(0.0, 20.0, 0.5)
    assert refined_extremum_hz(freq, -(freq - 10.3) ** 2, 21) == pytest.approx(10.3)
    assert refined_extremum_hz(freq, (freq - 7.1) ** 2, 14) == pytest.approx(7.1)
    assert refined_extremum_hz(freq, freq, 0) == 0.0  # an edge stays unrefined
