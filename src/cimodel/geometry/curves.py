"""Polylines in 3-D: arc length, resampling, tangents and nearest-point queries.

A curve is an ordered ``(n, 3) float64`` array of vertices in mm, joined by straight
segments. Its arc length ``s`` is measured along the segments from the first vertex, so
``s[0] = 0`` and ``s[-1]`` is the length of the polyline.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from .._validation import as_points
from ..errors import ConfigError, GeometryError

__all__ = [
    "as_curve",
    "segment_lengths",
    "arc_length",
    "curve_length",
    "resample_at",
    "resample_uniform",
    "point_at",
    "tangents",
    "NearestOnPolyline",
    "nearest_on_polyline",
]

logger = logging.getLogger(__name__)

ResampleMethod = Literal["linear", "cubic"]
_METHODS = ("cubic", "linear")

#: Segments shorter than this (mm) count as repeated points. It is far below any length
#: that matters anatomically (the finest CT voxels are ~10 µm) and far above rounding.
MIN_SEGMENT_MM = 1e-12

#: Below this many segments the nearest-point query compares every point with every
#: segment; above it a k-d tree of segment midpoints prunes the candidates.
_DENSE_MAX_SEGMENTS = 32
#: Nearest segment midpoints examined per query before the exactness check.
_TREE_CANDIDATES = 8
#: Upper bound on the number of (query, segment) pairs evaluated at once.
_CHUNK_PAIRS = 1 << 20


def as_curve(value: object, name: str, *, min_points: int = 2) -> np.ndarray:
    """Return ``value`` as an ``(n, 3) float64`` polyline with distinct consecutive vertices.

    Parameters
    ----------
    value : (n, 3) array_like, mm
        The candidate vertices.
    name : str
        The parameter name, used in error messages.
    min_points : int
        The smallest acceptable ``n``.

    Returns
    -------
    (n, 3) float64, mm

    Raises
    ------
    ConfigError
        If the shape is wrong, a value is not finite, there are fewer than ``min_points``
        vertices, or two consecutive vertices coincide (a zero-length segment).
    """
    arr = as_points(value, name)
    if len(arr) < min_points:
        raise ConfigError(f"{name}: expected at least {min_points} points, got {len(arr)}")
    if len(arr) > 1:
        seg = np.linalg.norm(np.diff(arr, axis=0), axis=1)
        bad = np.flatnonzero(seg <= MIN_SEGMENT_MM)
        if bad.size:
            raise ConfigError(
                f"{name}: expected distinct consecutive points, got a zero-length segment "
                f"between points {bad[0]} and {bad[0] + 1} ({bad.size} in total)"
            )
    return arr


def _as_arc_values(value: object, name: str) -> tuple[np.ndarray, bool]:
    """Return ``value`` as a finite 1-D float array and whether it was a scalar."""
    arr = np.asarray(value, dtype=np.float64)
    scalar = arr.ndim == 0
    if arr.ndim > 1:
        raise ConfigError(f"{name}: expected a number or a 1-D array, got shape {arr.shape}")
    arr = np.atleast_1d(arr)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: expected finite values, got NaN or infinity")
    return arr, scalar


def segment_lengths(curve: np.ndarray) -> np.ndarray:
    """Lengths of the segments of a polyline.

    Parameters
    ----------
    curve : (n, 3) float, mm

    Returns
    -------
    (n - 1,) float, mm
    """
    c = as_points(curve, "curve")
    return np.linalg.norm(np.diff(c, axis=0), axis=1)


def arc_length(curve: np.ndarray) -> np.ndarray:
    """Cumulative arc length at every vertex, starting at 0.

    Parameters
    ----------
    curve : (n, 3) float, mm

    Returns
    -------
    (n,) float, mm
        ``s[i]`` is the length of the polyline from vertex 0 to vertex ``i``.
    """
    seg = segment_lengths(curve)
    return np.concatenate(([0.0], np.cumsum(seg)))


def curve_length(curve: np.ndarray) -> float:
    """Total length (mm) of a polyline."""
    return float(segment_lengths(curve).sum())


def resample_at(
    curve: np.ndarray,
    s: np.ndarray | float,
    *,
    method: ResampleMethod = "linear",
    extrapolate: bool = False,
) -> np.ndarray:
    """Points of a polyline at given arc lengths.

    Parameters
    ----------
    curve : (n, 3) float, mm
        The polyline, with distinct consecutive vertices.
    s : (m,) float or float, mm
        Arc lengths from the first vertex.
    method : {'linear', 'cubic'}
        ``'linear'`` interpolates along the segments, so the result lies on the polyline.
        ``'cubic'`` evaluates a not-a-knot cubic spline through the vertices, parametrised
        by the polyline's arc length (:class:`scipy.interpolate.CubicSpline`). The spline's
        parameter is then the chord length, not its own arc length: the two agree to
        second order in the vertex spacing.
    extrapolate : bool
        If True, arc lengths outside ``[0, length]`` continue straight along the first or
        last segment (``'linear'``) or along the spline's end tangent (``'cubic'``).
        If False (the default) they raise.

    Returns
    -------
    (m, 3) float or (3,) float, mm
        One point per value of ``s``; a single point if ``s`` is a scalar.

    Raises
    ------
    ConfigError
        If ``method`` is unknown, or ``s`` is out of range and ``extrapolate`` is False.
    """
    c = as_curve(curve, "curve")
    q, scalar = _as_arc_values(s, "s")
    if method not in _METHODS:
        raise ConfigError(f"method: expected one of {list(_METHODS)}, got {method!r}")
    arc = arc_length(c)
    total = arc[-1]
    if not extrapolate:
        tol = 1e-9 * max(total, 1.0)
        out = (q < -tol) | (q > total + tol)
        if np.any(out):
            first = float(q[np.flatnonzero(out)[0]])
            raise ConfigError(
                f"s: expected arc lengths in [0, {total:.6g}] mm (the curve length), "
                f"got {first!r} ({int(out.sum())} out of range); pass extrapolate=True "
                "to continue the curve straight"
            )
        q = np.clip(q, 0.0, total)

    if method == "linear":
        idx = np.clip(np.searchsorted(arc, q, side="right") - 1, 0, len(c) - 2)
        t = (q - arc[idx]) / (arc[idx + 1] - arc[idx])
        # t < 0 or t > 1 only when extrapolating: straight along the end segment.
        pts = c[idx] + t[:, None] * (c[idx + 1] - c[idx])
    else:
        spline = CubicSpline(arc, c, axis=0, bc_type="not-a-knot")
        inside = np.clip(q, 0.0, total)
        pts = spline(inside)
        for end, mask in ((0.0, q < 0.0), (total, q > total)):
            if np.any(mask):
                d = spline(end, 1)
                d = d / np.linalg.norm(d)
                pts[mask] = spline(end) + (q[mask] - end)[:, None] * d
    return pts[0] if scalar else pts


def point_at(
    curve: np.ndarray,
    s: float,
    *,
    method: ResampleMethod = "linear",
    extrapolate: bool = False,
) -> np.ndarray:
    """The point of a polyline at arc length ``s``.

    Parameters
    ----------
    curve : (n, 3) float, mm
    s : float, mm
        Arc length from the first vertex.
    method : {'linear', 'cubic'}
        See :func:`resample_at`.
    extrapolate : bool
        See :func:`resample_at`.

    Returns
    -------
    (3,) float, mm
    """
    arr = np.asarray(s, dtype=np.float64)
    if arr.ndim != 0:
        raise ConfigError(f"s: expected a single number, got shape {arr.shape}")
    return resample_at(curve, float(arr), method=method, extrapolate=extrapolate)


def resample_uniform(
    curve: np.ndarray,
    n: int | None = None,
    *,
    spacing: float | None = None,
    method: ResampleMethod = "linear",
) -> np.ndarray:
    """Resample a polyline at equal arc-length steps, keeping both end points.

    Parameters
    ----------
    curve : (k, 3) float, mm
    n : int, optional
        The number of points of the result (>= 2).
    spacing : float, optional, mm
        The largest acceptable step; the result has ``ceil(length / spacing) + 1`` points.
        Give exactly one of ``n`` and ``spacing``.
    method : {'linear', 'cubic'}
        See :func:`resample_at`.

    Returns
    -------
    (n, 3) float, mm
    """
    if (n is None) == (spacing is None):
        raise ConfigError(
            f"n, spacing: expected exactly one of them, got n={n!r}, spacing={spacing!r}"
        )
    total = curve_length(as_curve(curve, "curve"))
    if spacing is not None:
        sp = float(spacing)
        if not np.isfinite(sp) or sp <= 0:
            raise ConfigError(f"spacing: expected a positive number (mm), got {spacing!r}")
        n = int(np.ceil(total / sp - 1e-12)) + 1
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ConfigError(f"n: expected an integer >= 2, got {n!r}")
    return resample_at(curve, np.linspace(0.0, total, int(n)), method=method)


def tangents(curve: np.ndarray, *, closed: bool = False) -> np.ndarray:
    """Unit tangents at the vertices of a polyline.

    The derivative with respect to arc length is estimated by the three-point formula for
    unequal spacing, which is second-order accurate (:func:`numpy.gradient`). The end points
    of an open curve use the second-order one-sided formula (first order if ``n == 2``).

    Parameters
    ----------
    curve : (n, 3) float, mm
        The vertices, with distinct consecutive points.
    closed : bool
        If True the curve is a loop: the last vertex is joined back to the first (which must
        not be repeated at the end) and every tangent uses centred differences.

    Returns
    -------
    (n, 3) float
        Unit vectors pointing in the direction of increasing arc length.

    Raises
    ------
    GeometryError
        If the curve doubles back on itself so that a tangent vanishes.
    """
    c = as_curve(curve, "curve", min_points=3 if closed else 2)
    if closed:
        if np.linalg.norm(c[0] - c[-1]) <= MIN_SEGMENT_MM:
            raise ConfigError("curve: a closed curve must not repeat its first point at the end")
        prev, nxt = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
        hp = np.linalg.norm(c - prev, axis=1)[:, None]
        hn = np.linalg.norm(nxt - c, axis=1)[:, None]
        d = (hp**2 * nxt - hn**2 * prev + (hn**2 - hp**2) * c) / (hp * hn * (hp + hn))
    else:
        arc = arc_length(c)
        d = np.gradient(c, arc, axis=0, edge_order=2 if len(c) >= 3 else 1)
    norm = np.linalg.norm(d, axis=1)
    bad = np.flatnonzero(norm <= 1e-12)
    if bad.size:
        raise GeometryError(
            f"curve: the tangent vanishes at vertex {bad[0]} (the curve doubles back)"
        )
    return d / norm[:, None]


@dataclass(frozen=True, repr=False)
class NearestOnPolyline:
    """The nearest points of a polyline to a set of query points.

    Attributes
    ----------
    points : (m, 3) float64, mm
        The nearest point on the polyline of each query point.
    segment : (m,) int64
        Index ``i`` of the segment (from vertex ``i`` to ``i + 1``) holding it.
    t : (m,) float64
        Its parameter on that segment, in ``[0, 1]``.
    s : (m,) float64, mm
        Its arc length along the polyline (or along the vertex arc lengths given).
    distance : (m,) float64, mm
        The distance from the query point.
    """

    points: np.ndarray
    segment: np.ndarray
    t: np.ndarray
    s: np.ndarray
    distance: np.ndarray

    def __post_init__(self) -> None:
        for name in ("points", "segment", "t", "s", "distance"):
            getattr(self, name).setflags(write=False)

    def __repr__(self) -> str:
        return f"NearestOnPolyline(n={len(self.points)})"


def _project(q: np.ndarray, a: np.ndarray, d: np.ndarray, dd: np.ndarray):
    """Clamped projection of ``q`` onto segments ``a + t d``; all arrays broadcast."""
    w = q - a
    t = np.clip(np.einsum("...k,...k->...", w, d) / dd, 0.0, 1.0)
    diff = w - t[..., None] * d
    return t, np.einsum("...k,...k->...", diff, diff)


def _nearest_dense(q, a, d, dd):
    """Exhaustive nearest segment for each row of ``q`` (chunked to bound memory)."""
    m = len(q)
    seg = np.zeros(m, dtype=np.int64)
    t = np.zeros(m)
    d2 = np.zeros(m)
    step = max(1, _CHUNK_PAIRS // max(len(a), 1))
    rows = np.arange(step)
    for lo in range(0, m, step):
        hi = min(lo + step, m)
        tt, dist2 = _project(q[lo:hi, None, :], a[None], d[None], dd[None])
        j = np.argmin(dist2, axis=1)
        r = rows[: hi - lo]
        seg[lo:hi], t[lo:hi], d2[lo:hi] = j, tt[r, j], dist2[r, j]
    return seg, t, d2


def nearest_on_polyline(
    curve: np.ndarray, query: np.ndarray, *, s: np.ndarray | None = None
) -> NearestOnPolyline:
    """Nearest point of a polyline to each query point (vectorised).

    Parameters
    ----------
    curve : (n, 3) float, mm
        The polyline, with distinct consecutive vertices.
    query : (m, 3) float, mm
        The query points.
    s : (n,) float, optional, mm
        Arc-length labels of the vertices, strictly increasing. They replace the polyline's
        own arc length in the result (for example the arc length of an array centreline
        measured from its tip); between vertices they are interpolated linearly.

    Returns
    -------
    NearestOnPolyline
        Nearest points ``(m, 3)``, segment indices, segment parameters, arc lengths and
        distances ``(m,)``.

    Notes
    -----
    For more than a few dozen segments a :class:`scipy.spatial.cKDTree` of the segment
    midpoints prunes the search. The distance to a segment of half-length ``h`` whose
    midpoint is at distance ``D`` is at least ``D - h``, so the answer among the nearest
    ``k`` midpoints is proven exact when the ``k``-th midpoint distance minus the largest
    half-length is not smaller than it; the few queries that fail this check are compared
    with every segment.
    """
    c = as_curve(curve, "curve")
    qp = as_points(query, "query")
    arc = arc_length(c)
    if s is not None:
        sv = np.asarray(s, dtype=np.float64)
        if sv.shape != (len(c),):
            raise ConfigError(
                f"s: expected shape ({len(c)},) (one value per vertex), got {sv.shape}"
            )
        if not np.all(np.isfinite(sv)) or np.any(np.diff(sv) <= 0):
            raise ConfigError("s: expected finite, strictly increasing arc lengths")
        arc = sv
    a = c[:-1]
    d = np.diff(c, axis=0)
    dd = np.einsum("ij,ij->i", d, d)
    nseg = len(a)

    if nseg <= _DENSE_MAX_SEGMENTS or len(qp) == 0:
        seg, t, d2 = _nearest_dense(qp, a, d, dd)
    else:
        tree = cKDTree(a + 0.5 * d)
        half_max = 0.5 * float(np.sqrt(dd.max()))
        k = min(_TREE_CANDIDATES, nseg)
        dmid, cand = tree.query(qp, k=k)
        tt, dist2 = _project(qp[:, None, :], a[cand], d[cand], dd[cand])
        j = np.argmin(dist2, axis=1)
        rows = np.arange(len(qp))
        seg, t, d2 = cand[rows, j], tt[rows, j], dist2[rows, j]
        if k < nseg:
            # Exact unless a segment beyond the k nearest midpoints could be closer.
            unsure = np.flatnonzero(dmid[:, -1] - half_max < np.sqrt(d2))
            if unsure.size:
                seg[unsure], t[unsure], d2[unsure] = _nearest_dense(qp[unsure], a, d, dd)
            logger.debug(
                "nearest_on_polyline: %d of %d queries needed the exhaustive search",
                unsure.size,
                len(qp),
            )

    pts = a[seg] + t[:, None] * d[seg]
    s_out = arc[seg] + t * (arc[seg + 1] - arc[seg])
    return NearestOnPolyline(
        points=pts,
        segment=seg.astype(np.int64),
        t=t,
        s=s_out,
        distance=np.sqrt(d2),
    )
