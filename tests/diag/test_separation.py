"""diag.separation: the noise a location must clear, checked by Monte Carlo on the IMS model's influence rows.

Observations y = a_true u + n with circular complex Gaussian noise of known variance; the estimators are
diag.localize's; what is checked: the first-order standard deviation of a difference of residuals against
its spread over draws, the rate of locating a wrong candidate against the stated 1 %, that a clear case is
located, and the edge cases (one candidate, identical candidates, a noise-free fit).
"""

import numpy as np
import pytest

from diag.estimation import Estimate, InfluenceCache
from diag.localize import candidates, localise
from diag.pipeline import stack_sensors
from diag.separation import (CORRELATED_MIN_POINTS, FALSE_LOCATION_RATE, difference_variance, fits,
                             noise_covariance, separation)
from hil.config import RigConfig
from hil.rig import model_rotor
from hil.rotor import GMM_TO_KGM

THREE_SPEEDS = (8000.0, 10000.0, 12000.0)
EIGHT_SPEEDS = tuple(np.linspace(8000.0, 12000.0, 8))


@pytest.fixture(scope="module")
def ims():
    rotor = model_rotor(RigConfig())
    return rotor, InfluenceCache(rotor), stack_sensors(rotor), candidates(rotor, "planes")


def rows_of(ims, speeds):
    rotor, cache, sensors, (names, nodes) = ims
    return cache.rows(nodes, speeds, sensors)


def draw(rows, true, u, sigma, generator, factor=None):
    """y = rows[true] u + noise of variance sigma^2 factor per observation (circular complex)."""
    factor = np.ones(rows.shape[1]) if factor is None else factor
    noise = (generator.standard_normal(rows.shape[1]) + 1j * generator.standard_normal(rows.shape[1]))
    return rows[true] * u + noise * sigma * np.sqrt(factor / 2.0)


def test_the_first_order_deviation_of_a_residual_difference_is_its_spread_over_draws(ims):
    rows = rows_of(ims, THREE_SPEEDS)
    u = 100 * GMM_TO_KGM
    clean = rows[1] * u  # ring2
    sigma = 0.01 * np.sqrt(np.mean(np.abs(clean) ** 2))  # 1 % of the rms response
    generator = np.random.default_rng(7)
    rho2 = []
    for _ in range(4000):
        y = draw(rows, 1, u, sigma, generator)
        power = np.sum(np.abs(y) ** 2)
        rho2.append([1.0 - np.abs(np.vdot(a, y)) ** 2 / (np.vdot(a, a).real * power) for a in rows])  # LS, closed
    differences = np.array(rho2)[:, 0] - np.array(rho2)[:, 1]  # ring1's against ring2's
    # the formula at one draw's fit (what separation() has), with the known variance
    y = draw(rows, 1, u, sigma, generator)
    estimates = [Estimate(0, complex(np.vdot(a, y) / np.vdot(a, a).real), 0.0, "ls", 1, True, np.ones(y.size))
                 for a in rows]
    _, gradients, _ = fits(rows, y, estimates)
    sensors = 4
    predicted = np.sqrt(difference_variance(gradients - gradients[1], np.ones(y.size), np.eye(sensors) * sigma ** 2,
                                            None, y.size // sensors))[0]
    # 4000 draws: the sample deviation within about 1.1 % (1 / sqrt(2 n)); the one-draw gradient adds its own
    assert differences.std() == pytest.approx(predicted, rel=0.05)


def test_the_deviation_under_noise_correlated_across_sensors_and_speeds_is_its_spread_over_draws(ims):
    rows = rows_of(ims, EIGHT_SPEEDS)
    points, sensors = len(EIGHT_SPEEDS), 4
    u = 100 * GMM_TO_KGM
    sigma = 0.01 * np.sqrt(np.mean(np.abs(rows[1] * u) ** 2))
    # mostly common to the sensors (with a complex, Hermitian cross term), and an AR(1) along the speeds whose
    # phase turns 34 deg a step
    mixing = np.eye(sensors) * 0.3 + 0.7 * np.exp(0.5j * np.arange(sensors))[:, None]
    covariance = sigma ** 2 * mixing @ mixing.conj().T / np.mean(np.real(np.diag(mixing @ mixing.conj().T)))
    r = 0.7 * np.exp(0.6j)
    factor = np.repeat(np.random.default_rng(1).uniform(0.1, 0.4, points), sensors)
    generator = np.random.default_rng(11)
    chol = np.linalg.cholesky(covariance)

    def noise():
        white = (generator.standard_normal((points, sensors)) + 1j * generator.standard_normal((points, sensors)))
        innovations = white @ chol.T / np.sqrt(2.0)  # each point's E[n n^H] = covariance
        out = np.empty_like(innovations)
        out[0] = innovations[0]
        for k in range(1, points):  # n_k = r n_(k-1) + sqrt(1 - |r|^2) innovation: E[n_k conj(n_l)] = r^(k-l) S
            out[k] = r * out[k - 1] + np.sqrt(1 - abs(r) ** 2) * innovations[k]
        return (out * np.sqrt(factor.reshape(points, sensors))).ravel()

    rho2 = []
    for _ in range(4000):
        y = rows[1] * u + noise()
        power = np.sum(np.abs(y) ** 2)
        rho2.append([1.0 - np.abs(np.vdot(a, y)) ** 2 / (np.vdot(a, a).real * power) for a in rows])
    differences = np.array(rho2)[:, 0] - np.array(rho2)[:, 1]
    y = rows[1] * u + noise()
    estimates = [Estimate(0, complex(np.vdot(a, y) / np.vdot(a, a).real), 0.0, "ls", 1, True, np.ones(y.size))
                 for a in rows]
    _, gradients, _ = fits(rows, y, estimates)
    predicted = np.sqrt(difference_variance(gradients - gradients[1], factor, covariance, r, points))[0]
    independent = np.sqrt(difference_variance(gradients - gradients[1], factor, np.diag(np.diag(covariance)),
                                              None, points))[0]
    # 4000 draws: the sample deviation within about 1.1 %; the one-draw gradient adds a little
    assert differences.std() == pytest.approx(predicted, rel=0.04)
    # the correlation, its phase's sign and the covariance's orientation each matter here (-9 % and +45 % for
    # the last two): the test could fail
    assert abs(independent / predicted - 1) > 0.12
    for wrong in (difference_variance(gradients - gradients[1], factor, covariance, np.conj(r), points),
                  difference_variance(gradients - gradients[1], factor, covariance.T, r, points)):
        assert abs(np.sqrt(wrong[0]) / differences.std() - 1) > 0.06


def test_the_correlation_along_the_speeds_is_estimated_without_the_normalisation_s_bias():
    generator = np.random.default_rng(4)
    points, sensors = 400, 4
    for true in (0.5 * np.exp(0.3j), 0.8 * np.exp(-1.0j)):
        white = generator.standard_normal((points, sensors)) + 1j * generator.standard_normal((points, sensors))
        series = np.empty_like(white)
        series[0] = white[0]
        for k in range(1, points):
            series[k] = true * series[k - 1] + np.sqrt(1 - abs(true) ** 2) * white[k]
        scale = np.repeat(generator.uniform(0.5, 3.0, points), sensors)  # points of very different size
        _, r, _ = noise_covariance(series.ravel() * scale, scale ** 2, np.ones(points * sensors), points)
        # 1600 normalised products: the mean within about 0.02; the raw mean of the normalised products
        # would read 0.39 for 0.5 and 0.70 for 0.8
        assert abs(r) == pytest.approx(abs(true), abs=0.04)
        assert np.angle(r / true) == pytest.approx(0.0, abs=0.08)


def located_wrongly(ims, speeds, true, sigma_relative, draws, seed, method="ls"):
    """(fraction located at a wrong candidate, fraction located at the true one) over ``draws``."""
    rotor, cache, sensors, (names, nodes) = ims
    rows = rows_of(ims, speeds)
    u = 100 * GMM_TO_KGM * np.exp(0.7j)
    sigma = sigma_relative * np.sqrt(np.mean(np.abs(rows[true] * u) ** 2))
    generator = np.random.default_rng(seed)
    factor = np.repeat(generator.uniform(0.1, 0.4, len(speeds)), len(sensors))  # 1/n_case + 1/n_ref per point
    wrong = right = 0
    for _ in range(draws):
        y = draw(rows, true, u, sigma, generator, factor)
        found = localise(rotor, y, speeds, sensors, method=method, influence_cache=cache)
        told = separation(rows, y, found.estimates, factor, len(speeds))
        if told.located:
            best = int(np.argmin([e.relative_residual for e in found.estimates]))
            wrong += best != true
            right += best == true
    return wrong / draws, right / draws


@pytest.mark.parametrize("speeds", [THREE_SPEEDS, EIGHT_SPEEDS],
                         ids=["3 speeds: independent noise", "8 speeds: covariance across sensors and speeds"])
def test_a_wrong_candidate_is_located_at_most_at_the_stated_rate(ims, speeds):
    # ring1 holds it, ring2's rows are nearly parallel: at 30 % noise LS ranks ring2 first in about a third
    # of the draws; the test may locate ring1 or say not located, and a wrong location must stay rare
    assert (len(speeds) >= CORRELATED_MIN_POINTS) == (speeds is EIGHT_SPEEDS)
    wrong, right = located_wrongly(ims, speeds, true=0, sigma_relative=0.3, draws=1500, seed=3)
    # 1500 draws at the stated 1 %: 15 expected, 27 at the binomial's 99.9 % point
    assert wrong <= 27 / 1500, (wrong, right)
    assert right < 0.9  # the case is hard: not everything is located (else the bound above tested nothing)


def test_two_candidates_the_data_cannot_tell_apart_give_a_wrong_location_at_the_stated_rate(ims):
    # two rows that differ by 0.1 %: which one fits better is the noise's choice, and the test must let about
    # half of its false-location rate through as a wrong location; a looser rate must let more through (so
    # the bound below could fail)
    rows = rows_of(ims, THREE_SPEEDS)[[1]]
    generator = np.random.default_rng(8)
    twin = rows[0] * (1 + 1e-3 * (generator.standard_normal(rows.shape[1]) + 1j * generator.standard_normal(rows.shape[1])))
    rows = np.vstack([rows, twin])
    u = 100 * GMM_TO_KGM
    sigma = 0.01 * np.sqrt(np.mean(np.abs(rows[0] * u) ** 2))
    factor = np.ones(rows.shape[1])
    draws = 4000
    wrong = {0.01: 0, 0.05: 0}
    for _ in range(draws):
        y = draw(rows, 0, u, sigma, generator)
        estimates = [Estimate(0, complex(np.vdot(a, y) / np.vdot(a, a).real), 0.0, "ls", 1, True, np.ones(y.size))
                     for a in rows]
        for rate in wrong:
            told = separation(rows, y, estimates, factor, len(THREE_SPEEDS), false_location_rate=rate)
            wrong[rate] += bool(told.located) and told.runner_up == 0  # located, at the twin
    # at 1 %: about 0.5 % expected (20 of 4000), 1.0 % at most (the binomial's 99.9 % point is 35)
    assert wrong[0.01] / draws <= 0.01, wrong
    assert wrong[0.05] / draws >= 0.015, wrong  # at 5 %: about 2.5 %


def test_a_clear_case_is_located(ims):
    wrong, right = located_wrongly(ims, THREE_SPEEDS, true=1, sigma_relative=0.002, draws=200, seed=5)
    assert wrong == 0 and right == 1.0
    wrong, right = located_wrongly(ims, EIGHT_SPEEDS, true=3, sigma_relative=0.002, draws=200, seed=6, method="wls")
    assert wrong == 0 and right == 1.0


def test_edge_cases_say_what_they_can(ims):
    rows = rows_of(ims, THREE_SPEEDS)
    y = rows[2] * 1e-5
    one = [Estimate(0, 1e-5, 0.0, "ls", 1, True, np.ones(y.size))]
    assert separation(rows[2:3], y, one, np.ones(y.size), 3).located is True  # nothing to tell apart from
    twins = [Estimate(0, 1e-5, 0.0, "ls", 1, True, np.ones(y.size))] * 2
    assert separation(np.stack([rows[2], rows[2]]), y, twins, np.ones(y.size), 3).located is False
    exact = [Estimate(0, complex(np.vdot(a, y) / np.vdot(a, a).real), 0.0, "ls", 1, True, np.ones(y.size))
             for a in rows]
    told = separation(rows, y, exact, np.ones(y.size), 3)  # a noise-free fit: every other candidate is worse
    assert told.located is True and told.z[2] == 0.0
    few = [Estimate(0, e.unbalance, 0.0, "wls", 1, True, np.full(y.size, 1.0 / y.size)) for e in exact]
    assert separation(rows, y, few, np.ones(y.size), 3).located is None  # one observation's weight in all
    assert FALSE_LOCATION_RATE == 0.01  # the rate docs/diagnosis.md states


def test_the_words_say_located_or_not_as_the_test_found():
    from diag.separation import location_words, separation_line
    from rt.cli import diagnosis_brief

    result = {"location": "ring2", "margin": 1.02, "located": False, "operating_points": [{}] * 20,
              "separation": {"runner_up": "ring1", "z": 0.4, "threshold": 3.04, "false_location_rate": 0.01,
                             "correlation": 0.76}}
    assert location_words(result) == "not located (best ring2, margin 1.02)"
    assert separation_line(result).startswith("not located: ring1 explains the data about as well as ring2: 0.40 "
                                              "standard deviations of the noise apart (the noise estimated across "
                                              "sensors and speeds, r = 0.76), 3.04 needed")
    live = {**result, "reference": "r.json", "status": "estimated", "detected": True, "magnitude_gmm": 97.4,
            "phase_deg": 0.4}
    assert "not located (ring2?) 97.4 g mm" in diagnosis_brief(live)
    located = {**result, "located": True, "separation": {**result["separation"], "z": 9.0, "correlation": None}}
    assert location_words(located) == "location ring2 (margin 1.02)"
    assert separation_line(located) == ("located: ring2 told apart from ring1 by 9.00 standard deviations of the "
                                        "noise; 3.04 needed for a 1 % false-location rate")
    assert "diag EVENT ring2 97.4" in diagnosis_brief({**live, "located": True})
    assert separation_line({**result, "located": None}).startswith("location not tested")
    alone = {**located, "separation": {**located["separation"], "runner_up": "ring2"}}
    assert separation_line(alone) == "located: ring2 is the only candidate"
