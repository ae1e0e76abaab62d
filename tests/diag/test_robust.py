"""Tukey halfspace median against brute force; Huber weights."""

import numpy as np
import pytest

from diag.robust import halfspace_depths, huber_weights, residual_scale, tukey_median


def brute_depth(point, points, directions=7200):
    """Depth by sweeping many half-plane directions: min count of (x - p) . d >= 0."""
    d = np.exp(1j * np.linspace(0, 2 * np.pi, directions, endpoint=False))
    projection = np.real(np.conj(d)[:, None] * (points[None, :] - point))
    return int((projection >= -1e-12).sum(axis=1).min())


@pytest.mark.parametrize("seed", range(5))
def test_depths_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    points = rng.standard_normal(11) + 1j * rng.standard_normal(11)
    probes = np.concatenate([points, 1.5 * (rng.standard_normal(30) + 1j * rng.standard_normal(30))])
    np.testing.assert_array_equal(halfspace_depths(probes, points), [brute_depth(p, points) for p in probes])


@pytest.mark.parametrize("seed", range(5))
def test_tukey_median_is_as_deep_as_the_deepest_grid_point(seed):
    rng = np.random.default_rng(10 + seed)
    points = rng.standard_normal(9) + 1j * rng.standard_normal(9)
    median = tukey_median(points)
    grid = np.linspace(-2, 2, 121)
    probes = (grid[:, None] + 1j * grid[None, :]).ravel()
    deepest_on_grid = halfspace_depths(probes, points).max()
    assert brute_depth(median, points) >= deepest_on_grid


def test_tukey_median_of_symmetric_sets_and_its_robustness():
    polygon = np.exp(2j * np.pi * np.arange(7) / 7) + (3 - 2j)
    assert tukey_median(polygon) == pytest.approx(3 - 2j, abs=1e-9)
    clean = np.exp(2j * np.pi * np.arange(12) / 12) * 0.1
    dirty = np.concatenate([clean, [100.0 + 100j, -80 + 5j, 50j]])
    assert abs(tukey_median(dirty)) < 0.1  # three wild points out of fifteen cannot move it out of the cloud
    assert abs(np.mean(dirty)) > 3


def test_rotation_invariance_unlike_the_componentwise_median():
    rng = np.random.default_rng(3)
    points = rng.standard_normal(10) + 1j * rng.standard_normal(10)
    turn = np.exp(0.7j)
    assert tukey_median(points * turn) == pytest.approx(tukey_median(points) * turn, abs=1e-9)


def test_huber_weights_and_scale():
    residuals = np.array([0.1, -0.2, 0.05j, 5.0, -10j])
    weights = huber_weights(residuals, 1.0)
    np.testing.assert_allclose(weights, [1, 1, 1, 1.345 / 5, 1.345 / 10])
    assert residual_scale(np.array([1.0, -1.0, 1j, -1j, 0.0])) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="finite"):
        tukey_median(np.array([1.0, np.nan]))


def deepest_candidate_depth(points):
    """The maximal Tukey depth, independently: the deepest region's vertices lie on lines through two
    points, so the depth maximum is attained at a point or a pairwise line intersection."""
    n = points.size
    i, j = np.triu_indices(n, 1)
    p, d = points[i], points[j] - points[i]
    a, b = np.triu_indices(len(i), 1)
    cross = d[a].real * d[b].imag - d[a].imag * d[b].real
    ok = np.abs(cross) > 1e-12
    diff = p[b[ok]] - p[a[ok]]
    t = (diff.real * d[b[ok]].imag - diff.imag * d[b[ok]].real) / cross[ok]
    return halfspace_depths(np.concatenate([points, p[a[ok]] + t * d[a[ok]]]), points).max()


@pytest.mark.parametrize("n", [3, 4, 7, 12, 20])
@pytest.mark.parametrize("seed", range(4))
def test_tukey_median_attains_the_maximal_depth(n, seed):
    rng = np.random.default_rng(100 * n + seed)
    points = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    assert halfspace_depths(tukey_median(points), points)[0] == deepest_candidate_depth(points)


def test_tukey_median_of_degenerate_sets():
    exact_fit = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 2j, 5 + 5j])  # more than half coincide: that point
    assert abs(tukey_median(exact_fit)) < 1e-9
    on_a_line = (1 + 2j) + (3 - 1j) * np.array([0.0, 1.0, 2.0, 3.0, 10.0])
    assert tukey_median(on_a_line) == pytest.approx((1 + 2j) + (3 - 1j) * 2.0)
    assert tukey_median(np.array([2 - 1j])) == 2 - 1j
    assert tukey_median(np.array([1.0, 3.0])) == 2.0
    square = np.array([1 + 1j, -1 + 1j, -1 - 1j, 1 - 1j])  # the deepest region is the centre alone
    assert abs(tukey_median(square)) < 1e-9


def test_many_points_are_exact_too():
    rng = np.random.default_rng(42)
    points = np.concatenate([rng.standard_normal(70) + 1j * rng.standard_normal(70), [40 + 40j] * 10])
    median = tukey_median(points)
    grid = np.linspace(-1.5, 1.5, 61)
    deepest_on_grid = halfspace_depths((grid[:, None] + 1j * grid[None, :]).ravel(), points).max()
    assert brute_depth(median, points) >= deepest_on_grid
    assert abs(median) < 0.5  # the ten far points do not pull it out of the cloud
