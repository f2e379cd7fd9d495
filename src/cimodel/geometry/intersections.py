"""Triangle/triangle intersection of a surface soup (self-intersections included).

Used to check a shape-model instance before it becomes a patient
(:meth:`cimodel.ssm.ShapeModel.sample`) and the volume model's surface soup before
it is meshed (:mod:`cimodel.volume.surfaces`).

References
----------
.. [1] T. Möller, B. Trumbore, "Fast, minimum storage ray-triangle intersection",
   J. Graphics Tools 2 (1997).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .._validation import as_faces, as_points

__all__ = ["IntersectionReport", "find_intersections"]


@dataclass(frozen=True)
class IntersectionReport:
    """Result of the triangle/triangle intersection check of a surface soup.

    Attributes
    ----------
    n_triangles : int
        Triangles checked (the bone box is excluded: it is built around everything).
    n_candidates : int
        Pairs whose bounding boxes overlap and that share no vertex (the narrow phase).
    pairs : (k, 2) int64
        Face indices (into the soup) of the intersecting pairs.
    seconds : float
        Wall-clock time of the check.
    """

    n_triangles: int
    n_candidates: int
    pairs: np.ndarray
    seconds: float

    @property
    def ok(self) -> bool:
        """True if no two triangles intersect."""
        return len(self.pairs) == 0


def _candidate_pairs(lo: np.ndarray, hi: np.ndarray, cell: float) -> np.ndarray:
    """Pairs ``(k, 2)`` (i < j) of boxes that share a cell of a uniform grid."""
    m = len(lo)
    origin = lo.min(axis=0)
    ilo = np.floor((lo - origin) / cell).astype(np.int64)
    ihi = np.floor((hi - origin) / cell).astype(np.int64)
    ext = ihi - ilo + 1
    cnt = ext.prod(axis=1)
    tri = np.repeat(np.arange(m), cnt)
    k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ex = ext[tri]
    ox = k % ex[:, 0]
    oy = (k // ex[:, 0]) % ex[:, 1]
    oz = k // (ex[:, 0] * ex[:, 1])
    dims = ihi.max(axis=0) + 1
    key = ((ilo[tri, 0] + ox) * dims[1] + (ilo[tri, 1] + oy)) * dims[2] + (ilo[tri, 2] + oz)
    order = np.lexsort((tri, key))
    key, tri = key[order], tri[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    sizes = np.diff(np.r_[starts, len(key)])
    pos = np.arange(len(key))
    npart = np.repeat(starts + sizes, sizes) - pos - 1
    first = np.repeat(pos, npart)
    second = first + 1 + np.arange(int(npart.sum())) - np.repeat(np.cumsum(npart) - npart, npart)
    a, b = tri[first], tri[second]
    code = np.unique(np.minimum(a, b) * m + np.maximum(a, b))
    return np.column_stack([code // m, code % m])


def _segment_hits(p, q, v0, v1, v2) -> np.ndarray:
    """Möller-Trumbore: does segment ``p q`` meet triangle ``v0 v1 v2`` (closed)? ``(k,)``."""
    d = q - p
    e1, e2 = v1 - v0, v2 - v0
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    scale = np.linalg.norm(d, axis=1) * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    ok = np.abs(det) > 1e-12 * scale
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - v0
    u = inv * np.einsum("ij,ij->i", s, h)
    qv = np.cross(s, e1)
    v = inv * np.einsum("ij,ij->i", d, qv)
    t = inv * np.einsum("ij,ij->i", e2, qv)
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def _coplanar_overlap(ta: np.ndarray, tb: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Do coplanar triangles ``(k, 3, 3)`` overlap (proper edge crossing or containment)?"""
    drop = np.argmax(np.abs(normal), axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[drop]
    idx = np.broadcast_to(keep[:, None, :], (len(ta), 3, 2))
    a2 = np.take_along_axis(ta, idx, axis=2)
    b2 = np.take_along_axis(tb, idx, axis=2)

    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    hit = np.zeros(len(ta), dtype=bool)
    for i in range(3):
        p, q = a2[:, i], a2[:, (i + 1) % 3]
        for j in range(3):
            r, s = b2[:, j], b2[:, (j + 1) % 3]
            o1, o2 = orient(p, q, r), orient(p, q, s)
            o3, o4 = orient(r, s, p), orient(r, s, q)
            hit |= (o1 * o2 < 0) & (o3 * o4 < 0)

    def inside(x, tri):
        o = np.stack([orient(tri[:, k], tri[:, (k + 1) % 3], x) for k in range(3)], axis=1)
        return np.all(o > 0, axis=1) | np.all(o < 0, axis=1)

    for i in range(3):
        hit |= inside(a2[:, i], b2) | inside(b2[:, i], a2)
    return hit


def find_intersections(
    points: np.ndarray, faces: np.ndarray, *, chunk: int = 200_000
) -> IntersectionReport:
    """Find pairs of intersecting triangles in a soup, ignoring pairs that share a vertex.

    Covers self-intersections of one surface and intersections between surfaces alike.
    Broad phase: axis-aligned boxes on a uniform grid (cell = the median box size). Narrow
    phase: every edge of one triangle against the other (Möller & Trumbore, closed
    triangles, so touching counts), and a 2D overlap test for coplanar pairs.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int
    chunk : int
        Pairs tested at once (memory bound).

    Returns
    -------
    IntersectionReport
    """
    t0 = time.perf_counter()
    pts = as_points(points, "points")
    fcs = as_faces(faces, "faces", n_points=len(pts))
    if len(fcs) < 2:
        return IntersectionReport(len(fcs), 0, np.zeros((0, 2), np.int64), 0.0)
    tri = pts[fcs]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    size = (hi - lo).max(axis=1)
    cell = max(float(np.median(size)), 1e-9)
    pairs = _candidate_pairs(lo, hi, cell)
    a, b = pairs[:, 0], pairs[:, 1]
    fa, fb = fcs[a], fcs[b]
    share = np.zeros(len(pairs), dtype=bool)
    for i in range(3):
        for j in range(3):
            share |= fa[:, i] == fb[:, j]
    overlap = np.all(lo[a] <= hi[b], axis=1) & np.all(lo[b] <= hi[a], axis=1)
    pairs = pairs[overlap & ~share]
    found = []
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nlen = np.linalg.norm(normals, axis=1)
    unit = normals / np.maximum(nlen, 1e-300)[:, None]
    for s in range(0, len(pairs), chunk):
        pa, pb = pairs[s : s + chunk, 0], pairs[s : s + chunk, 1]
        ta, tb = tri[pa], tri[pb]
        hit = np.zeros(len(pa), dtype=bool)
        for x, y in ((ta, tb), (tb, ta)):
            for i in range(3):
                hit |= _segment_hits(x[:, i], x[:, (i + 1) % 3], y[:, 0], y[:, 1], y[:, 2])
        # coplanar pairs: every vertex of b within a tiny distance of the plane of a
        tol = 1e-9 * np.maximum(size[pa], size[pb])
        dist = np.abs(np.einsum("ikj,ij->ik", tb - ta[:, :1], unit[pa]))
        cop = ~hit & np.all(dist <= tol[:, None], axis=1)
        if np.any(cop):
            hit[cop] = _coplanar_overlap(ta[cop], tb[cop], unit[pa][cop])
        found.append(np.column_stack([pa[hit], pb[hit]]))
    out = np.concatenate(found) if found else np.zeros((0, 2), np.int64)
    return IntersectionReport(len(fcs), len(pairs), out.astype(np.int64), time.perf_counter() - t0)
