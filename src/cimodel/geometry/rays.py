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

__all__ = ["THICKNESS_SIDES", "RayHits", "cast_ray", "cast_rays", "wall_thickness", "wall_thickness_sides"]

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
    """Möller-Trumbore for triangles ``(m, 3, 3)`` against one ray (``origin`` and
    ``direction`` of shape ``(3,)``) or one ray each (``(m, 3)``): distances ``(m,)`` (NaN
    for a miss) and the sign of ``n · d`` ``(m,)``."""
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    direction = np.broadcast_to(direction, e1.shape)
    h = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, h)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    ok = np.abs(det) > _PARALLEL * scale
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - v0
    u = inv * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    v = inv * np.einsum("ij,ij->i", q, direction)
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
#: (only vertices with such a neighbour near enough cast rays in :func:`wall_thickness`).
_FACING = -0.3
#: Hits nearer than this (mm) to a ray's origin are the origin's own triangles.
_SELF_MM = 1e-4
#: The sides :func:`wall_thickness` measures: along the normal, against it, or the nearer.
THICKNESS_SIDES = ("outside", "inside", "both")


def wall_thickness(points: np.ndarray, faces: np.ndarray, normals: np.ndarray, *,
                   max_mm: float = 0.2, side: str = "both") -> np.ndarray:
    """The thickness of the bodies on either side of a surface, at each vertex.

    The distance from each vertex along its normal (``side="outside"``), against it
    (``"inside"``) or both ways (``"both"``, the nearer), to the next crossing of the
    surface, or ``inf`` beyond ``max_mm``: with outward normals, a thin septum of bone
    between two turns of a lumen is outside, a narrow duct inside. Only vertices with
    another vertex whose normal faces the other way within ``max_mm`` plus the longest edge
    cast rays (a crossing within ``max_mm`` lies on a triangle with a corner that near; a
    few hundred to a few thousand of a cochlea's ten thousand vertices), each against the
    triangles within its reach.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int
    normals : (n, 3) float
        Unit vertex normals.
    max_mm : float, mm
        Farthest thickness measured (default 0.2).
    side : {"outside", "inside", "both"}
        Which way to measure (default both).

    Returns
    -------
    (n,) float64, mm
    """
    pts, fcs, nrm, reach = _thickness_inputs(points, faces, normals, max_mm)
    if side not in THICKNESS_SIDES:
        raise ConfigError(f"side: expected one of {THICKNESS_SIDES}, got {side!r}")
    signs = {"outside": (1.0,), "inside": (-1.0,), "both": (1.0, -1.0)}[side]
    found = _thickness_by_sign(pts, fcs, nrm, reach, signs)
    return found[signs[0]] if len(signs) == 1 else np.minimum(found[1.0], found[-1.0])


def wall_thickness_sides(points: np.ndarray, faces: np.ndarray, normals: np.ndarray, *,
                         max_mm: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """:func:`wall_thickness` outside and inside at once, from one search for candidates.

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
    outside, inside : (n,) float64, mm
    """
    pts, fcs, nrm, reach = _thickness_inputs(points, faces, normals, max_mm)
    found = _thickness_by_sign(pts, fcs, nrm, reach, (1.0, -1.0))
    return found[1.0], found[-1.0]


def _thickness_inputs(points, faces, normals, max_mm):
    pts = as_points(points, "points")
    fcs = as_faces(faces, "faces", n_points=len(pts))
    nrm = as_points(normals, "normals", n=len(pts))
    reach = float(max_mm)
    if not (math.isfinite(reach) and reach > 0):
        raise ConfigError(f"max_mm: expected a positive number of mm, got {max_mm!r}")
    return pts, fcs, nrm, reach


def _thickness_by_sign(pts: np.ndarray, fcs: np.ndarray, nrm: np.ndarray, reach: float,
                       signs: tuple[float, ...]) -> dict[float, np.ndarray]:
    """The thickness ``(n,)`` along ``sign`` times each vertex normal, for each sign."""
    out = {sign: np.full(len(pts), np.inf) for sign in signs}
    if not len(fcs):
        return out
    tri = pts[fcs]
    # a crossing within reach lies on a triangle with a corner j within reach + that
    # triangle's longest edge, at most the longest edge at j
    edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
    longest = np.zeros(len(pts))
    np.maximum.at(longest, fcs.ravel(), np.repeat(edge.max(axis=1), 3))
    pairs = cKDTree(pts).query_pairs(reach + float(longest.max()), output_type="ndarray")
    if not len(pairs):
        return out
    a, b = pairs[:, 0], pairs[:, 1]
    keep = ((np.einsum("ij,ij->i", nrm[a], nrm[b]) < _FACING)
            & (np.linalg.norm(pts[a] - pts[b], axis=1) <= reach + np.maximum(longest[a], longest[b])))
    cand = np.unique(pairs[keep])
    if not len(cand):
        return out
    centre = tri.mean(axis=1)
    radius = np.linalg.norm(tri - centre[:, None], axis=2).max(axis=1)
    near = cKDTree(centre).query_ball_point(pts[cand], reach + float(radius.max()))
    counts = np.fromiter((len(idx) for idx in near), dtype=np.int64, count=len(cand))
    ray = np.repeat(cand, counts)  # every (vertex, nearby triangle) pair
    face = np.concatenate([np.asarray(idx, dtype=np.int64) for idx in near]) if counts.sum() else ray
    # only triangles the vertex's normal line passes within their radius, within reach
    w = centre[face] - pts[ray]
    along = np.einsum("ij,ij->i", w, nrm[ray])
    across = np.linalg.norm(w - along[:, None] * nrm[ray], axis=1)
    close = (across <= radius[face]) & (np.abs(along) <= reach + radius[face])
    ray, face, along = ray[close], face[close], along[close]
    for sign in signs:
        ahead = sign * along >= -radius[face]
        r, f = ray[ahead], face[ahead]
        t, _ = _hits(tri[f], pts[r], sign * nrm[r])
        ok = np.isfinite(t) & (t > _SELF_MM) & (t <= reach)
        np.minimum.at(out[sign], r[ok], t[ok])
    return out
