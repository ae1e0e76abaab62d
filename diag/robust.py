"""Robust statistics of complex residuals: the Tukey halfspace median of 2-D points and Huber weights.

The thesis (eqs 5.41-5.49) scales its Huber M-estimator with
sigma = median |e - T(e)|, T the complex median of the residuals. For
complex (2-D) residuals the componentwise median is not rotation invariant;
the Tukey halfspace median is: the point of greatest halfspace depth, i.e.
the point every closed half-plane containing it must contain most data of.
The residual count in diagnosis is small (sensors x speeds, tens to a few
hundred); the median here is exact for any count (see tukey_median).
"""

import numpy as np
from numba import njit

from dsp._checks import require

HUBER_TUNING = 1.345  # 95 % efficiency at the normal distribution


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
    """Tukey halfspace median of complex points (n,): the centroid of the deepest depth region. Exact.

    The region of depth >= k is the intersection of the closed half-planes
    that contain at least n - k + 1 points, and it suffices to take those
    bounded by lines through two data points (Rousseeuw & Ruts 1998). So:
    count every pair-line's sides once; clip a box by the half-planes that
    define D_k for k = ceil(n/3) (never empty: the centerpoint theorem), then
    clip by one more count level at a time until the region vanishes; the
    median is the area centroid of the last non-empty region (its vertex mean where it has shrunk
    to a segment or a point, e.g. when more than half of the points
    coincide). Collinear data reduce to the ordinary median along their line.
    O(n^3) to count, O(n^2) clips; compiled.
    """
    points = np.asarray(points, dtype=complex).ravel()
    require(points.size >= 1, "tukey_median needs at least one point")
    require(bool(np.all(np.isfinite(points))), "tukey_median needs finite points")
    return complex(_tukey_median(np.ascontiguousarray(points)))


@njit(cache=True, nogil=True)
def _tukey_median(points):
    """Compiled body of :func:`tukey_median` (points finite, n >= 1)."""
    n = points.shape[0]
    centre = points.mean()
    scale = 0.0
    for t in range(n):
        scale = max(scale, abs(points[t] - centre))
    if n <= 2 or scale == 0.0:
        return centre
    z = (points - centre) / scale  # unit scale: the tolerances below are relative
    on_line = 1e-10
    pairs = n * (n - 1) // 2
    origin = np.empty(pairs, dtype=np.complex128)
    direction = np.empty(pairs, dtype=np.complex128)
    left_closed = np.empty(pairs, dtype=np.int64)
    right_closed = np.empty(pairs, dtype=np.int64)
    lines = 0
    for i in range(n):
        for j in range(i + 1, n):
            d = z[j] - z[i]
            length = abs(d)
            if length <= on_line:
                continue  # coincident points define no line
            d = d / length
            left = 0
            right = 0
            for t in range(n):
                side = d.real * (z[t] - z[i]).imag - d.imag * (z[t] - z[i]).real
                if side > on_line:
                    left += 1
                elif side < -on_line:
                    right += 1
            origin[lines] = z[i]
            direction[lines] = d
            left_closed[lines] = n - right
            right_closed[lines] = n - left
            lines += 1
    collinear = True
    for m in range(lines):
        if left_closed[m] < n or right_closed[m] < n:
            collinear = False
            break
    if collinear:  # all points on one line (or coincident): the median along it
        d = direction[0]
        along = np.empty(n)
        for t in range(n):
            along[t] = ((z[t] - z[0]) * np.conj(d)).real
        return centre + scale * (z[0] + np.median(along) * d)
    held = np.concatenate((left_closed[:lines], right_closed[:lines]))
    order = np.argsort(held, kind="mergesort")  # most restrictive half-planes first: the polygon shrinks fast
    capacity = 2 * lines + 8
    polygon = np.empty(capacity, dtype=np.complex128)
    spare = np.empty(capacity, dtype=np.complex128)
    # D_k for k = ceil(n / 3) is never empty (the centerpoint theorem): clip a box by every half-plane
    # holding > n - k points, then deepen one level at a time, clipping only by that level's half-planes.
    k = (n + 2) // 3
    count = _depth_region(polygon, spare, origin, direction, held, order, lines, n - k + 1, n)
    if count == 0:  # only numerically possible: start from the hull instead
        k = 1
        count = _depth_region(polygon, spare, origin, direction, held, order, lines, n, n)
    while k < n:
        previous = polygon[:count].copy()
        count = _depth_region(polygon, spare, origin, direction, held, order, lines, n - k, n - k, count)
        if count == 0:
            return centre + scale * _centroid(previous)
        k += 1
    return centre + scale * _centroid(polygon[:count])


@njit(cache=True, nogil=True)
def _depth_region(polygon, spare, origin, direction, held, order, lines, fewest, most, count=0):
    """Clip ``polygon`` (its first ``count`` vertices; a box around the unit disk if 0) by every
    half-plane holding between ``fewest`` and ``most`` points; in place, returns the new vertex count."""
    if count == 0:
        polygon[0] = -2.0 - 2.0j
        polygon[1] = 2.0 - 2.0j
        polygon[2] = 2.0 + 2.0j
        polygon[3] = -2.0 + 2.0j
        count = 4
    slack = 1e-10
    for h in order:
        if held[h] < fewest or held[h] > most:
            continue
        m = h % lines
        sign = 1.0 if h < lines else -1.0
        d = direction[m]
        o = origin[m]
        first = sign * (d.real * (polygon[0] - o).imag - d.imag * (polygon[0] - o).real)
        sp = first
        kept = 0
        cut = False
        for v in range(count):  # keep sign * cross(direction, q - origin) >= -slack
            p = polygon[v]
            q = polygon[v + 1] if v + 1 < count else polygon[0]
            sq = sign * (d.real * (q - o).imag - d.imag * (q - o).real) if v + 1 < count else first
            if sp >= -slack:
                spare[kept] = p
                kept += 1
            else:
                cut = True
            if (sp >= -slack) != (sq >= -slack):
                spare[kept] = p + (q - p) * ((-slack - sp) / (sq - sp))
                kept += 1
            sp = sq
        if not cut:
            continue  # the half-plane holds the whole polygon
        polygon[:kept] = spare[:kept]
        count = kept
        if count == 0:
            return 0
    return count


@njit(cache=True, nogil=True)
def _centroid(vertices):
    """Area centroid of a convex polygon (vertices in order); the vertex mean if it has no area."""
    area = 0.0
    cx = 0.0
    cy = 0.0
    n = vertices.shape[0]
    base = vertices[0]
    for v in range(1, n - 1):
        a = vertices[v] - base
        b = vertices[v + 1] - base
        twice = a.real * b.imag - a.imag * b.real
        area += twice
        cx += twice * (a.real + b.real) / 3.0
        cy += twice * (a.imag + b.imag) / 3.0
    if abs(area) <= 1e-18:
        return vertices.mean()
    return base + complex(cx / area, cy / area)


def huber_weights(residuals, scale, tuning=HUBER_TUNING):
    """Huber weights: 1 inside c = tuning * scale, c / |e| outside (eq. 5.45); ``scale`` > 0."""
    residuals = np.ascontiguousarray(np.asarray(residuals, dtype=complex).ravel())
    require(scale > 0, f"scale must be > 0, got {scale}")
    weights = np.empty(residuals.size)
    _weights(residuals, float(scale), 1.0, tuning, weights)
    return weights


def residual_scale(residuals):
    """sigma = median |e - T(e)| with T the Tukey halfspace median (thesis eq. 5.47, 2-D form)."""
    residuals = np.asarray(residuals, dtype=complex).ravel()
    require(residuals.size >= 1 and bool(np.all(np.isfinite(residuals))), "residual_scale needs finite residuals")
    return float(_residual_scale(np.ascontiguousarray(residuals)))


@njit(cache=True, nogil=True)
def _residual_scale(residuals):
    return np.median(np.abs(residuals - _tukey_median(residuals)))


@njit(cache=True, nogil=True)
def _weights(residuals, scale, size, tuning, weights):
    """Fill ``weights`` with the Huber weights of ``residuals`` at ``scale``. A zero scale means more than
    half of the data fit exactly: those (|e| <= 1e-9 ``size``, size = the estimate's magnitude) are the inliers."""
    threshold = tuning * scale
    for i in range(residuals.shape[0]):
        magnitude = abs(residuals[i])
        if scale == 0.0:
            weights[i] = 1.0 if magnitude <= 1e-9 * max(size, 1e-300) else 0.0
        else:
            weights[i] = 1.0 if magnitude <= threshold else threshold / magnitude
