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


def test_beyond_the_exact_limit_the_median_is_still_among_the_deepest_points():
    rng = np.random.default_rng(42)
    points = np.concatenate([rng.standard_normal(70) + 1j * rng.standard_normal(70), [40 + 40j] * 10])
    median = tukey_median(points)
    grid = np.linspace(-1.5, 1.5, 61)
    deepest_on_grid = halfspace_depths((grid[:, None] + 1j * grid[None, :]).ravel(), points).max()
    assert brute_depth(median, points) >= 0.95 * deepest_on_grid
    assert abs(median) < 0.5  # the ten far points do not pull it out of the cloud
