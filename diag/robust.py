"""Robust statistics of complex residuals: the Tukey halfspace median of 2-D points and Huber weights.

The thesis (eqs 5.41-5.49) scales its Huber M-estimator with
sigma = median |e - T(e)|, T the complex median of the residuals. For
complex (2-D) residuals the componentwise median is not rotation invariant;
the Tukey halfspace median is: the point of greatest halfspace depth, i.e.
the point every closed half-plane containing it must contain most data of.
The residual count in diagnosis is small (sensors x speeds, tens), so an
exact O(n^4 log n) search over the candidate points is cheap.
"""

import numpy as np
from numba import njit

from dsp._checks import require

HUBER_TUNING = 1.345  # 95 % efficiency at the normal distribution
EXACT_LIMIT = 30  # points up to which the Tukey median is exact (see tukey_median)


def halfspace_depths(candidates, points, tolerance=1e-9):
    """Tukey depth of every candidate (complex (c,)) among ``points`` (complex (n,)).

    The depth of p is the smallest number of points in a closed half-plane
    whose boundary passes through p. The count changes only when the boundary
    line sweeps over a point, so it suffices to try lines just before and just
    after each point's direction from p. Points collinear with p and a data
    point (the candidates are such intersections) are handled explicitly with
    an angular ``tolerance``; points coinciding with p count on every side.
    O(c n^2) comparisons, vectorised.
    """
    candidates = np.ascontiguousarray(np.atleast_1d(np.asarray(candidates, dtype=complex)))
    points = np.ascontiguousarray(np.asarray(points, dtype=complex).ravel())
    scale = max(1.0, float(np.max(np.abs(points))))
    out = np.empty(candidates.size, dtype=np.int64)
    _depths(candidates, points, 1e-12 * scale, tolerance, out)
    return out


@njit(cache=True, nogil=True)
def _depths(candidates, points, coincide, tolerance, out):
    """Compiled body of :func:`halfspace_depths`: per candidate, sort the directions once, then count
    each boundary's sides by binary search on the doubled sorted angles. O(c n log n)."""
    n = points.shape[0]
    angles = np.empty(n)
    doubled = np.empty(2 * n)
    two_pi = 2.0 * np.pi
    for c in range(candidates.shape[0]):
        m = 0
        same_place = 0
        for t in range(n):
            offset = points[t] - candidates[c]
            if abs(offset) <= coincide:
                same_place += 1
            else:
                angles[m] = np.arctan2(offset.imag, offset.real)
                m += 1
        if m == 0:
            out[c] = same_place
            continue
        ordered = np.sort(angles[:m])
        for k in range(m):
            doubled[k] = ordered[k]
            doubled[m + k] = ordered[k] + two_pi
        window = doubled[:2 * m]
        best = m
        for s in range(m):
            base = ordered[s]
            below_tol = min(max(np.searchsorted(window, base + tolerance) - s, 0), m)           # rel < tol
            upto_half = min(max(np.searchsorted(window, base + np.pi + tolerance, side="right") - s, 0), m)
            below_half = min(max(np.searchsorted(window, base + np.pi - tolerance) - s, 0), m)  # rel < pi - tol
            upto_full = min(max(np.searchsorted(window, base + two_pi - tolerance, side="right") - s, 0), m)
            after = upto_half - below_tol
            before = below_half + (m - upto_full)
            best = min(best, after, m - after, before, m - before)
        out[c] = best + same_place


def tukey_median(points):
    """Tukey halfspace median of complex points (n,): centroid of the candidates of maximal depth.

    Candidates: the points themselves and the intersections of all lines
    through pairs of points (the deepest region is a polygon with vertices
    among these). Exact for up to ``EXACT_LIMIT`` points; above, an
    approximation (see the comment in the body).
    """
    points = np.asarray(points, dtype=complex).ravel()
    require(points.size >= 1, "tukey_median needs at least one point")
    require(bool(np.all(np.isfinite(points))), "tukey_median needs finite points")
    if points.size <= 2:
        return complex(points.mean())
    # Exact up to EXACT_LIMIT points (~1e5 candidates at 30). Beyond that the lines
    # are drawn only through the EXACT_LIMIT deepest data points: the deepest region lies among them
    # in practice, and the depth of every candidate is still counted against all points.
    anchors = points
    if points.size > EXACT_LIMIT:
        anchors = points[np.argsort(-halfspace_depths(points, points), kind="stable")[:EXACT_LIMIT]]
    n = anchors.size
    i, j = np.triu_indices(n, 1)
    p, d = anchors[i], anchors[j] - anchors[i]
    a, b = np.triu_indices(len(i), 1)
    cross = d[a].real * d[b].imag - d[a].imag * d[b].real
    ok = np.abs(cross) > 1e-12 * np.abs(d[a]) * np.abs(d[b])
    diff = p[b[ok]] - p[a[ok]]
    t = (diff.real * d[b[ok]].imag - diff.imag * d[b[ok]].real) / cross[ok]
    candidates = np.concatenate([points, p[a[ok]] + t * d[a[ok]]])
    inside = (candidates.real >= points.real.min()) & (candidates.real <= points.real.max()) & \
             (candidates.imag >= points.imag.min()) & (candidates.imag <= points.imag.max())
    candidates = candidates[inside]
    depths = halfspace_depths(candidates, points)
    deepest = candidates[depths == depths.max()]
    return complex(deepest.mean())


def huber_weights(residuals, scale, tuning=HUBER_TUNING):
    """Huber weights: 1 inside c = tuning * scale, c / |e| outside (eq. 5.45)."""
    magnitude = np.abs(residuals)
    threshold = tuning * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        weights = np.where(magnitude <= threshold, 1.0, threshold / magnitude)
    return weights


def residual_scale(residuals):
    """sigma = median |e - T(e)| with T the Tukey halfspace median (thesis eq. 5.44, 2-D form)."""
    centre = tukey_median(residuals)
    return float(np.median(np.abs(np.asarray(residuals) - centre)))
