"""Estimators against closed forms and an independent optimiser; the thesis's Table 6.2 case in the model."""

import numpy as np
import pytest
import scipy.optimize

from diag.estimation import (actuator_influence, closed_loop_correction, estimate, huber_irls, influence, irls,
                             least_squares)
from diag.estimation import InfluenceCache
from diag.localize import localise, localise_pairs
from hil.presets import preset_path
from hil.rotor import GMM_TO_KGM, load_spec

SPEEDS = [8000.0, 9000.0, 10000.0, 11000.0, 12000.0]
STACKS = ["strain_2H", "strain_2V", "strain_3H", "strain_3V"]


@pytest.fixture(scope="module")
def rotor():
    return load_spec(preset_path())


def test_one_unknown_complex_least_squares_closed_form():
    a = np.array([1.0 + 1j, 2.0, -1j])
    u_true = 0.3 - 0.7j
    noise = np.array([0.01, -0.02j, 0.005])
    y = a * u_true + noise
    u, relative = least_squares(a, y)
    assert u == pytest.approx(np.sum(np.conj(a) * y) / np.sum(np.abs(a) ** 2))
    assert relative == pytest.approx(np.linalg.norm(y - a * u) / np.linalg.norm(y))
    u_exact, relative_exact = least_squares(a, a * u_true)
    assert u_exact == pytest.approx(u_true) and relative_exact < 1e-15


def test_fixed_scale_irls_matches_an_independent_huber_minimisation_on_real_data():
    rng = np.random.default_rng(1)
    a = rng.uniform(0.5, 2.0, 40)
    y = 1.7 * a + rng.normal(0, 0.1, 40)
    y[:6] += rng.uniform(3, 6, 6)  # outliers
    scale = 0.1

    def huber_loss(u):
        r = (y - a * u[0]) / a / scale
        return np.sum(np.where(np.abs(r) <= 1.345, 0.5 * r * r, 1.345 * np.abs(r) - 0.5 * 1.345**2) * a * a)

    reference = scipy.optimize.minimize(huber_loss, [1.0], method="Nelder-Mead", options={"xatol": 1e-10}).x[0]
    u, _, _, converged = irls(a.astype(complex), y.astype(complex), 1.0, scale=scale, tolerance=1e-12,
                              max_iterations=500)
    assert converged and u.real == pytest.approx(reference, abs=1e-6) and abs(u.imag) < 1e-12
    assert abs(least_squares(a, y)[0] - 1.7) > 5 * abs(u.real - 1.7)  # the outliers pull plain LS away


def table_6_2_observations(rotor, ring, outliers=False):
    y = np.array([[rotor.unbalance_response(ring, 100.0, 0.0, s)[n] for n in STACKS] for s in SPEEDS])
    if outliers:  # two of five operating points corrupted, as in the thesis
        y[1] *= 0.5 * np.exp(1j * np.radians(45.0))
        y[3] *= 2.0 * np.exp(1j * np.radians(135.0))
    return y.ravel()


@pytest.mark.parametrize("ring", ["ring1", "ring2", "ring3", "ring4"])
def test_table_6_2_in_the_model_ls_exact_and_wls_robust_to_outliers(rotor, ring):
    node = next(p.node for p in rotor.spec.unbalance_planes if p.name == ring)
    a = influence(rotor, node, SPEEDS, STACKS)
    clean = estimate(a, table_6_2_observations(rotor, ring), node, "ls")
    assert clean.magnitude_gmm == pytest.approx(100.0, rel=0.01) and abs(clean.phase_deg) <= 0.5
    dirty = table_6_2_observations(rotor, ring, outliers=True)
    plain = estimate(a, dirty, node, "ls")
    robust = estimate(a, dirty, node, "wls")
    assert abs(plain.magnitude_gmm - 100.0) > 10.0 or abs(plain.phase_deg) > 5.0  # large errors, as in the thesis
    assert robust.magnitude_gmm == pytest.approx(100.0, rel=0.02) and abs(robust.phase_deg) <= 1.0
    assert robust.converged


@pytest.mark.parametrize("ring", ["ring1", "ring4"])
def test_relative_residual_locates_the_ring_with_and_without_outliers(rotor, ring):
    cache = InfluenceCache(rotor)
    located = localise(rotor, table_6_2_observations(rotor, ring), SPEEDS, STACKS, influence_cache=cache)
    assert located.location == ring and located.margin > 10
    robust = localise(rotor, table_6_2_observations(rotor, ring, outliers=True), SPEEDS, STACKS, method="wls",
                      influence_cache=cache)
    assert robust.location == ring


def test_closed_loop_correction_recovers_the_unbalance_under_control(rotor):
    node = next(p.node for p in rotor.spec.unbalance_planes if p.name == "ring2")
    a = influence(rotor, node, SPEEDS, STACKS)
    h = actuator_influence(rotor, SPEEDS, STACKS)
    u_true = 100e-6 * np.exp(0.4j)
    voltages = np.random.default_rng(0).normal(0, 20, (len(SPEEDS), 4)) * np.exp(2j * np.pi * np.random.default_rng(1).random((len(SPEEDS), 4)))
    measured = a * u_true + np.concatenate([h[k * 4:(k + 1) * 4] @ voltages[k] for k in range(len(SPEEDS))])
    naive, _ = least_squares(a, measured)
    corrected, _ = least_squares(a, closed_loop_correction(measured, voltages, h))
    assert corrected == pytest.approx(u_true, rel=1e-9)
    assert abs(naive - u_true) > 0.05 * abs(u_true)


def test_bad_input_is_refused_with_the_reason(rotor):
    y = table_6_2_observations(rotor, "ring1")
    with pytest.raises(ValueError, match="at least two operating points"):
        localise(rotor, y[:4], SPEEDS[:1], STACKS)
    with pytest.raises(ValueError, match="standstill"):
        localise(rotor, y[:8], [0.0, 8000.0], STACKS)
    bad = y.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="drop NaN phasors first"):
        huber_irls(np.ones(bad.size), bad)
    with pytest.raises(ValueError, match="method must be ls or wls"):
        estimate(np.ones(3), np.ones(3), 0, "median")


def test_cached_rows_of_all_nodes_equal_the_model_response_node_by_node(rotor):
    cache = InfluenceCache(rotor, size=3)
    for node in (0, 24, rotor.shaft_nodes - 1):
        one_kg_m = 1.0 / GMM_TO_KGM
        expected = [rotor.unbalance_response(node, one_kg_m, 0.0, s)[n] for s in SPEEDS for n in STACKS]
        np.testing.assert_allclose(cache.rows([node], SPEEDS, STACKS)[0], expected, rtol=1e-10)
    assert len(cache._blocks) == 3  # least recently used speeds dropped


@pytest.mark.parametrize("method", ["ls", "wls"])
def test_batched_localisation_equals_the_estimate_at_each_node(rotor, method):
    y = table_6_2_observations(rotor, "ring3", outliers=True)
    located = localise(rotor, y, SPEEDS, STACKS, kind="nodes", method=method)
    for node in (3, 30, 47):
        single = estimate(influence(rotor, node, SPEEDS, STACKS), y, node, method)
        batched = located.estimates[node]
        assert batched.unbalance == pytest.approx(single.unbalance, rel=1e-9)
        assert batched.relative_residual == pytest.approx(single.relative_residual, rel=1e-9)
        assert batched.iterations == single.iterations


def two_unbalances(rotor, outliers=False):
    y = np.array([[rotor.unbalance_response("ring2", 100.0, 0.0, s)[n] + rotor.unbalance_response("ring4", 50.0, 90.0, s)[n]
                   for n in STACKS] for s in SPEEDS])
    if outliers:
        y[1] *= 1.3 * np.exp(1j * np.radians(20.0))
    return y.ravel()


def test_two_simultaneous_unbalances_are_found_as_a_pair(rotor):
    single = localise(rotor, two_unbalances(rotor), SPEEDS, STACKS)
    pairs = localise_pairs(rotor, two_unbalances(rotor), SPEEDS, STACKS)
    best = pairs.best
    assert best.names == ("ring2", "ring4") and best.relative_residual < 1e-9
    assert best.magnitudes_gmm == pytest.approx((100.0, 50.0), rel=1e-9)
    assert best.phases_deg == pytest.approx((0.0, 90.0), abs=1e-6)
    assert single.best.relative_residual > 0.05  # no single ring explains it
    assert pairs.skipped == 1  # rings 1 and 2 move the stacks too alike to be told apart as a pair


def test_robust_pair_estimate_resists_one_corrupted_operating_point(rotor):
    dirty = two_unbalances(rotor, outliers=True)
    plain = localise_pairs(rotor, dirty, SPEEDS, STACKS).best
    robust = localise_pairs(rotor, dirty, SPEEDS, STACKS, method="wls").best
    assert robust.names == ("ring2", "ring4") and robust.converged
    assert robust.magnitudes_gmm == pytest.approx((100.0, 50.0), rel=0.02)
    errors = [abs(m - t) / t for m, t in zip(plain.magnitudes_gmm, (100.0, 50.0))]
    assert max(errors) > 0.05


def test_pairs_refuse_what_they_cannot_estimate(rotor):
    y = two_unbalances(rotor)
    with pytest.raises(ValueError, match="separability"):
        localise_pairs(rotor, y, SPEEDS, STACKS, separability=1.5)
    with pytest.raises(ValueError, match="inseparable"):
        localise_pairs(rotor, y, SPEEDS, STACKS, separability=1e-6)


def test_candidates_are_the_specs_planes_under_either_name(rotor):
    """``planes`` (the name now) and ``rings`` (earlier versions', still read, in a config too) give the same
    candidates: the spec's unbalance planes; anything else is refused naming both accepted kinds."""
    from diag.localize import candidates
    from hil.config import ConfigError, RigConfig

    planes = tuple(p.name for p in rotor.spec.unbalance_planes)
    assert candidates(rotor, "planes")[0] == candidates(rotor, "rings")[0] == candidates(rotor)[0] == planes
    y = table_6_2_observations(rotor, "ring3")
    assert localise(rotor, y, SPEEDS, STACKS, kind="rings").location == localise(rotor, y, SPEEDS, STACKS).location
    with pytest.raises(ValueError, match="candidates must be planes or nodes, got 'discs'"):
        candidates(rotor, "discs")
    assert RigConfig().replace("diagnosis", candidates="rings").diagnosis.candidates == "planes"
    with pytest.raises(ConfigError, match=r"\[diagnosis\].candidates must be planes or nodes, got 'discs'"):
        RigConfig().replace("diagnosis", candidates="discs")
