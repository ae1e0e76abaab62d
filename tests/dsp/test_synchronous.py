"""dsp.synchronous.window_sums: per-window sums for 1X fits, against numpy sums and numpy's least squares."""

import numpy as np

from dsp.synchronous import window_sums


def test_window_sums_give_the_fit_numpy_lstsq_gives_and_leave_non_finite_samples_out_counted():
    rng = np.random.default_rng(5)
    n, channels = 3000, 3
    theta = np.cumsum(rng.uniform(0.05, 0.15, n))  # an irregular, growing angle (a run-up)
    x = 2.0 + 0.7 * np.cos(theta[:, None] + [0.3, 1.1, -2.0]) + 0.01 * rng.standard_normal((n, channels))
    x[1234, 1] = np.nan
    x[2000, 2] = np.inf
    bounds = np.array([0, 700, 1500, 2900], dtype=np.int64)
    centre = np.array([2.0, 1.9, 2.1])
    basis, moments = np.empty((3, 6)), np.empty((3, 4, channels))
    nonfinite = np.empty((3, channels), dtype=np.int64)
    window_sums(np.mod(theta, 2 * np.pi), x, centre, bounds, basis, moments, nonfinite)  # wrapped angle
    assert nonfinite.tolist() == [[0, 0, 0], [0, 1, 0], [0, 0, 1]]
    for k in range(3):
        rows = slice(bounds[k], bounds[k + 1])
        c, s = np.cos(theta[rows]), np.sin(theta[rows])
        np.testing.assert_allclose(basis[k], [c.size, c.sum(), s.sum(), (c * c).sum(), (c * s).sum(),
                                              (s * s).sum()], rtol=1e-12)
        normal = np.array([[basis[k, 0], basis[k, 1], basis[k, 2]], [basis[k, 1], basis[k, 3], basis[k, 4]],
                           [basis[k, 2], basis[k, 4], basis[k, 5]]])
        for ch in range(channels):
            if nonfinite[k, ch]:
                continue
            y = x[rows, ch] - centre[ch]
            np.testing.assert_allclose(moments[k, :, ch], [y.sum(), (y * c).sum(), (y * s).sum(), (y * y).sum()],
                                       rtol=1e-11, atol=1e-12)
            fitted = np.linalg.solve(normal, moments[k, :3, ch])
            reference, *_ = np.linalg.lstsq(np.column_stack([np.ones(c.size), c, s]), y, rcond=None)
            np.testing.assert_allclose(fitted, reference, rtol=1e-9, atol=1e-12)
    # the finite samples of a window with a NaN still sum (the caller refuses that channel's fit)
    rows = slice(bounds[1], bounds[2])
    y = x[rows, 1] - centre[1]
    assert np.isclose(moments[1, 0, 1], np.nansum(y))
