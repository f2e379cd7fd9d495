"""Rays against triangle surfaces: every crossing of a half-line with a triangle soup.

Möller & Trumbore (1997), "Fast, minimum storage ray-triangle intersection", J. Graphics
Tools 2(1):21-28, vectorised over the triangles, one ray at a time. A triangle is only
tested when its bounding box meets the ray's (the ray clipped to ``t_max``), so a ray of a
few millimetres against a cochlea's 20 000 triangles tests a few hundred of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .._validation import as_faces, as_points, read_only
from ..errors import ConfigError

__all__ = ["RayHits", "cast_ray", "cast_rays", "wall_thickness"]

#: Relative size below which a ray counts as parallel to a triangle's plane.
_PARALLEL = 1e-12


@dataclass(frozen=True)
class RayHits:
    """Where one ray crosses a surface, nearest first.

    Attributes
    ----------
    t : (k,) float64, mm
        Distances from the ray's origin along its unit direction, ascending, all >= 0.
    faces : (k,) int64
        The triangle crossed at each distance.
    leaving : (k,) bool
        True where the ray leaves the surface's inside there (it runs along the triangle's
        normal, ``n · d > 0``): for a closed surface with outward normals, the crossings
        alternate between entering and leaving.
    """

    t: np.ndarray
    faces: np.ndarray
    leaving: np.ndarray

    def __post_init__(self) -> None:
        for name in ("t", "faces", "leaving"):
            read_only(np.asarray(getattr(self, name)))

    def __len__(self) -> int:
        return int(len(self.t))

    def first_leaving(self) -> float | None:
        """Distance (mm) of the first crossing where the ray leaves the inside, or None."""
        k = np.flatnonzero(self.leaving)
        return float(self.t[k[0]]) if k.size else None


def _hits(tri: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Möller-Trumbore for one ray and triangles ``(m, 3, 3)``: distances ``(m,)`` (NaN for a
    miss) and the sign of ``n · d`` ``(m,)``."""
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, h)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    ok = np.abs(det) > _PARALLEL * scale
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - v0
    u = inv * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    v = inv * (q @ direction)
    t = inv * np.einsum("ij,ij->i", e2, q)
    hit = ok & (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0) & (t >= 0.0)
    # det = (d × e2) · e1 = −d · (e1 × e2): negative when the ray runs along the normal.
    return np.where(hit, t, np.nan), -np.sign(det)


def _prepare(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangles ``(m, 3, 3)`` mm and their bounding boxes ``(m, 3)``, ``(m, 3)`` mm."""
    pts = as_points(points, "points")
    tri = pts[as_faces(faces, "faces", n_points=len(pts))]
    return tri, tri.min(axis=1), tri.max(axis=1)


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    norm = float(np.linalg.norm(v))
    if not norm > 0.0:
        raise ConfigError(f"{name}: expected a non-zero vector, got {v.tolist()}")
    return v / norm


def _cast(tri: np.ndarray, lo: np.ndarray, hi: np.ndarray, o: np.ndarray, d: np.ndarray,
          t_max: float) -> RayHits:
    """One unit ray against prepared triangles (see :func:`cast_ray`)."""
    if math.isfinite(t_max):  # bounding boxes of the clipped ray and of the triangles
        end = o + t_max * d
        keep = np.flatnonzero(np.all((lo <= np.maximum(o, end)) & (hi >= np.minimum(o, end)),
                                     axis=1))
    else:
        keep = np.arange(len(tri))
    t, sign = _hits(tri[keep], o, d)
    sel = np.flatnonzero(np.isfinite(t) & (t <= t_max))
    order = sel[np.argsort(t[sel], kind="stable")]
    return RayHits(t=t[order], faces=keep[order].astype(np.int64), leaving=sign[order] > 0)


def _check_t_max(t_max: object, k: int) -> np.ndarray:
    """``t_max`` as ``(k,)`` positive floats (mm), or a ConfigError naming it."""
    try:
        arr = np.broadcast_to(np.asarray(t_max, dtype=np.float64), (k,))
    except (TypeError, ValueError):
        arr = np.full(k, np.nan)
    if isinstance(t_max, bool) or np.any(np.isnan(arr)) or not np.all(arr > 0):
        raise ConfigError(f"t_max: expected positive numbers (mm), one or one per ray, got {t_max!r}")
    return arr


def cast_ray(points: np.ndarray, faces: np.ndarray, origin: np.ndarray, direction: np.ndarray,
             *, t_max: float = math.inf) -> RayHits:
    """Every crossing of the half-line ``origin + t · direction`` (0 <= t <= t_max) with a surface.

    Parameters
    ----------
    points : (n, 3) float, mm
        Vertices of the surface.
    faces : (m, 3) int
        Triangles (0-based); their orientation decides ``leaving``.
    origin : (3,) float, mm
        Start of the ray.
    direction : (3,) float
        Its direction, any non-zero length (normalised here, so ``t`` is in mm).
    t_max : float, mm
        Farthest distance looked at (default: unbounded).

    Returns
    -------
    RayHits
        The crossings, nearest first. A ray through an edge or a vertex shared by several
        triangles is reported once for each of them; a ray in a triangle's plane misses it.

    Raises
    ------
    ConfigError
        If an argument has the wrong shape, ``direction`` is zero or ``t_max`` is not > 0.
    """
    return cast_rays(points, faces, np.reshape(np.asarray(origin, dtype=np.float64), (1, -1)),
                     np.reshape(np.asarray(direction, dtype=np.float64), (1, -1)), t_max=t_max)[0]


def cast_rays(points: np.ndarray, faces: np.ndarray, origins: np.ndarray, directions: np.ndarray,
              *, t_max: float | np.ndarray = math.inf) -> list[RayHits]:
    """:func:`cast_ray` for rays ``origins (k, 3)`` mm, ``directions (k, 3)``: ``k`` RayHits.

    ``t_max`` is one distance (mm) or one per ray ``(k,)``. The triangles and their bounding
    boxes are prepared once for all the rays.
    """
    o = as_points(origins, "origins")
    d = as_points(directions, "directions", n=len(o))
    limit = _check_t_max(t_max, len(o))
    tri, lo, hi = _prepare(points, faces)
    return [_cast(tri, lo, hi, o[i], _unit(d[i], "directions"), float(limit[i]))
            for i in range(len(o))]


#: Cosine of the angle between two vertex normals above which they count as facing apart
#: (only vertices with such a neighbour within ``max_mm`` cast rays in :func:`wall_thickness`).
_FACING = -0.3
#: Hits nearer than this (mm) to a ray's origin are the origin's own triangles.
_SELF_MM = 1e-4


def wall_thickness(points: np.ndarray, faces: np.ndarray, normals: np.ndarray, *,
                   max_mm: float = 0.2) -> np.ndarray:
    """The thickness of the bodies on either side of a surface, at each vertex.

    The distance from each vertex along its normal, forwards and backwards, to the next
    crossing of the surface (the nearer of the two), or ``inf`` beyond ``max_mm``: a thin
    septum of bone between two turns of a lumen on the outside, a narrow duct on the
    inside. Only vertices with another vertex within ``max_mm`` whose normal faces the
    other way cast rays (a few hundred of a cochlea's ten thousand), each against the
    triangles within its reach.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int
    normals : (n, 3) float
        Unit vertex normals.
    max_mm : float, mm
        Farthest thickness measured (default 0.2).

    Returns
    -------
    (n,) float64, mm
    """
    pts = as_points(points, "points")
    fcs = as_faces(faces, "faces", n_points=len(pts))
    nrm = as_points(normals, "normals", n=len(pts))
    reach = float(max_mm)
    if not (math.isfinite(reach) and reach > 0):
        raise ConfigError(f"max_mm: expected a positive number of mm, got {max_mm!r}")
    out = np.full(len(pts), np.inf)
    pairs = cKDTree(pts).query_pairs(reach, output_type="ndarray")
    if not len(pairs):
        return out
    facing = np.einsum("ij,ij->i", nrm[pairs[:, 0]], nrm[pairs[:, 1]]) < _FACING
    cand = np.unique(pairs[facing])
    tri = pts[fcs]
    centre = tri.mean(axis=1)
    radius = float(np.linalg.norm(tri - centre[:, None], axis=2).max()) if len(fcs) else 0.0
    near = cKDTree(centre).query_ball_point(pts[cand], reach + radius)
    for k, idx in zip(cand, near):
        sub = tri[np.asarray(idx, dtype=np.int64)]
        for sign in (1.0, -1.0):
            d = sign * nrm[k]
            t, _ = _hits(sub, pts[k], d)
            t = t[np.isfinite(t) & (t > _SELF_MM) & (t <= reach)]
            if t.size:
                out[k] = min(out[k], float(t.min()))
    return out
