"""Centrelines of electrode arrays: the exact design axis, or a heat-diffusion parametrisation.

Mangado et al. (section 2.2.2) parametrise the array mesh by a *linear heat diffusion* along
its length: the steady temperature ``u`` on the surface with ``u = 0`` at the tip and
``u = 1`` at the base (a Laplace problem) has level sets that are rings around the array, and
the ring centroids form the centreline that is later matched to the insertion trajectory.
:func:`heat_centreline` implements this on a triangle surface with the cotangent Laplacian.

For the parametric arrays of :mod:`cimodel.electrode.designs` the axis is known exactly: the
centreline is ``(0, 0, s)`` for ``0 <= s <= length_mm`` (:func:`design_centreline`). That is
the default of :func:`cimodel.electrode.mesh_electrode`: it is exact, costs nothing, gives
``s`` as true arc length and contact positions with no discretisation error. The heat method
is kept for surfaces without a known axis (imported or deformed arrays) and as a check: on
the FLEX28 mesh it agrees with the exact axis to about 0.01 mm (see the tests).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._validation import as_faces, as_points, check_positive
from ..errors import ConfigError, GeometryError
from ..geometry.curves import arc_length
from ..geometry.surface import TriSurface, triangle_areas

__all__ = [
    "cotangent_laplacian",
    "harmonic_coordinate",
    "heat_centreline",
    "design_centreline",
    "project_onto_centreline",
]

logger = logging.getLogger(__name__)


def cotangent_laplacian(points: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """The cotangent Laplacian (stiffness matrix of linear elements) of a triangle surface.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
        Symmetric positive semi-definite ``L`` with ``L[i, j] = -(cot α_ij + cot β_ij) / 2``
        for an edge ``ij`` and zero row sums; ``uᵀ L u`` is the Dirichlet energy of ``u``.
    """
    pts = as_points(points, "points")
    fcs = as_faces(faces, "faces", n_points=len(pts))
    n = len(pts)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, m = fcs[:, k], fcs[:, (k + 1) % 3], fcs[:, (k + 2) % 3]
        # cotangent of the angle at vertex i, opposite the edge (j, m)
        u, v = pts[j] - pts[i], pts[m] - pts[i]
        cross = np.linalg.norm(np.cross(u, v), axis=1)
        cot = np.einsum("ij,ij->i", u, v) / np.maximum(cross, 1e-300)
        w = 0.5 * cot
        rows += [j, m]
        cols += [m, j]
        vals += [-w, -w]
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(vals)
    off = sp.coo_matrix((v, (r, c)), shape=(n, n)).tocsr()
    diag = -np.asarray(off.sum(axis=1)).ravel()
    return (off + sp.diags(diag)).tocsr()


def _vertex_areas(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    area = triangle_areas(points, faces)
    out = np.zeros(len(points))
    for k in range(3):
        np.add.at(out, faces[:, k], area / 3.0)
    return out


def _as_vertex_set(value: Any, name: str, n: int) -> np.ndarray:
    arr = np.unique(np.asarray(value, dtype=np.int64).ravel())
    if arr.size == 0:
        raise ConfigError(f"{name}: expected at least one vertex index, got none")
    if arr.min() < 0 or arr.max() >= n:
        raise ConfigError(
            f"{name}: expected vertex indices in [0, {n}), got [{arr.min()}, {arr.max()}]"
        )
    return arr


def harmonic_coordinate(surface: TriSurface, tip_vertices: Any, base_vertices: Any) -> np.ndarray:
    """Steady heat ``u`` on a surface: ``Δu = 0``, ``u = 0`` at the tip, ``u = 1`` at the base.

    Parameters
    ----------
    surface : TriSurface
        A connected triangle surface (closed or open).
    tip_vertices, base_vertices : (k,) int
        Vertex indices with the Dirichlet values 0 and 1 (disjoint, non-empty).

    Returns
    -------
    (n,) float
        ``u`` at every vertex, in ``[0, 1]`` up to the discrete maximum principle (which holds
        for meshes without obtuse angles). Vertices used by no face get ``NaN``.

    Raises
    ------
    ConfigError
        Empty or overlapping vertex sets.
    GeometryError
        Part of the surface is not connected to either boundary set.
    """
    pts, fcs = surface.points, surface.faces
    n = len(pts)
    tip = _as_vertex_set(tip_vertices, "tip_vertices", n)
    base = _as_vertex_set(base_vertices, "base_vertices", n)
    if np.intersect1d(tip, base).size:
        raise ConfigError(
            "tip_vertices, base_vertices: expected disjoint sets, got common vertices")
    used = np.zeros(n, dtype=bool)
    used[fcs.ravel()] = True
    L = cotangent_laplacian(pts, fcs)
    fixed = np.zeros(n, dtype=bool)
    fixed[tip] = True
    fixed[base] = True
    free = np.flatnonzero(used & ~fixed)
    u = np.full(n, np.nan)
    u[tip] = 0.0
    u[base] = 1.0
    if free.size:
        A = L[free][:, free].tocsc()
        rhs = -(L[free][:, base] @ np.ones(base.size))
        try:
            u[free] = spla.spsolve(A, rhs)
        except RuntimeError as exc:  # singular: a component without Dirichlet vertices
            raise GeometryError(
                f"harmonic_coordinate: the Laplace system is singular ({exc})") from exc
        if not np.all(np.isfinite(u[free])):
            raise GeometryError(
                "harmonic_coordinate: the solution is not finite; is every part of the surface "
                "connected to the tip or the base vertices?"
            )
    return u


def _level_centroids(points: np.ndarray, faces: np.ndarray, u: np.ndarray,
                     levels: np.ndarray) -> np.ndarray:
    """Length-weighted centroid of the iso-contour ``u = c`` for each level ``c``."""
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 3, 2)
    ui, uj = u[e[..., 0]], u[e[..., 1]]
    xi, xj = points[e[..., 0]], points[e[..., 1]]
    out = np.full((len(levels), 3), np.nan)
    for k, c in enumerate(levels):
        cr = (ui >= c) != (uj >= c)  # (m, 3); a crossing triangle has exactly two such edges
        tri = np.flatnonzero(cr.sum(axis=1) == 2)
        if tri.size == 0:
            continue
        sel = cr[tri]
        first = np.argmax(sel, axis=1)
        second = 2 - np.argmax(sel[:, ::-1], axis=1)
        pts2 = []
        for col in (first, second):
            a, b = ui[tri, col], uj[tri, col]
            t = (c - a) / (b - a)
            pts2.append(xi[tri, col] + t[:, None] * (xj[tri, col] - xi[tri, col]))
        length = np.linalg.norm(pts2[1] - pts2[0], axis=1)
        if length.sum() <= 0:
            continue
        mid = 0.5 * (pts2[0] + pts2[1])
        out[k] = (length[:, None] * mid).sum(axis=0) / length.sum()
    return out


def heat_centreline(surface: TriSurface, tip_vertices: Any, base_vertices: Any, *,
                    n: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Centreline of a tubular surface from the level sets of a harmonic coordinate.

    Solves :func:`harmonic_coordinate` (``u = 0`` at the tip vertices, ``1`` at the base
    vertices), extracts the iso-contours (rings) ``u = (i + ½)/n`` for ``i = 0 … n-1`` and
    takes the length-weighted centroid of each ring. The centroids of the tip and base vertex
    sets (weighted by vertex area) close the line at both ends.

    Parameters
    ----------
    surface : TriSurface
        The surface of the array, e.g. :meth:`ElectrodeMesh.outer_surface`.
    tip_vertices, base_vertices : (k,) int
        Vertex indices of the tip (e.g. the apex vertex) and of the base (e.g. the basal disk).
    n : int
        Number of iso-levels (>= 2).

    Returns
    -------
    points : (n + 2, 3) float, mm
        The centreline, tip first (rings whose contour is empty are skipped, so there may be
        fewer points).
    s : (n + 2,) float, mm
        Cumulative arc length along ``points``, 0 at the tip.

    Notes
    -----
    On a straight tube symmetric under ``x → -x`` and ``y → -y`` every ring centroid lies on
    the axis, so the error is only the discretisation of the mesh. Arc length measured along
    the centroid polyline slightly overestimates the true length when the centroids jitter.
    """
    if isinstance(n, bool) or int(n) != n or n < 2:
        raise ConfigError(f"n: expected an integer >= 2, got {n!r}")
    n = int(n)
    u = harmonic_coordinate(surface, tip_vertices, base_vertices)
    pts, fcs = surface.points, surface.faces
    levels = (np.arange(n) + 0.5) / n
    rings = _level_centroids(pts, fcs, np.nan_to_num(u, nan=-1.0), levels)
    good = np.all(np.isfinite(rings), axis=1)
    if good.sum() < n:
        logger.debug("heat_centreline: %d of %d iso-levels have no contour", n - good.sum(), n)
    area = _vertex_areas(pts, fcs)
    ends = []
    for idx in (np.unique(np.asarray(tip_vertices).ravel()),
                np.unique(np.asarray(base_vertices).ravel())):
        w = area[idx]
        w = w if w.sum() > 0 else np.ones_like(w)
        ends.append((w[:, None] * pts[idx]).sum(axis=0) / w.sum())
    line = np.vstack([ends[0], rings[good], ends[1]])
    s = arc_length(line)
    return line, s


def design_centreline(length_mm: float, *,
                      spacing_mm: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """The exact axis of a straight parametric array: ``(0, 0, s)`` for ``0 <= s <= length_mm``.

    Parameters
    ----------
    length_mm : float
        Array length (mm).
    spacing_mm : float
        Largest sample spacing along the axis (mm).

    Returns
    -------
    points : (k, 3) float, mm
    s : (k,) float, mm
        Evenly spaced, ``s[0] = 0`` and ``s[-1] = length_mm``.
    """
    length = check_positive(length_mm, "length_mm", unit="mm")
    h = check_positive(spacing_mm, "spacing_mm", unit="mm")
    k = int(np.ceil(length / h - 1e-9)) + 1
    s = np.linspace(0.0, length, max(k, 2))
    pts = np.zeros((len(s), 3))
    pts[:, 2] = s
    return pts, s


def project_onto_centreline(query: Any, centreline: Any, s: Any) -> np.ndarray:
    """Arc length of the closest point of a polyline to each query point.

    Parameters
    ----------
    query : (q, 3) float, mm
    centreline : (k, 3) float, mm
        Polyline, ``k >= 2``.
    s : (k,) float, mm
        Arc length at the polyline vertices (non-decreasing).

    Returns
    -------
    (q,) float, mm
    """
    q = as_points(query, "query")
    c = as_points(centreline, "centreline")
    s = np.asarray(s, dtype=np.float64).ravel()
    if len(c) < 2 or s.shape != (len(c),):
        raise ConfigError(
            f"centreline, s: expected k >= 2 points and s of shape (k,), got {c.shape} and "
            f"{s.shape}"
        )
    a, b = c[:-1], c[1:]
    d = b - a
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    t = np.clip(np.einsum("qij,ij->qi", q[:, None, :] - a[None], d) / dd, 0.0, 1.0)  # (q, k-1)
    p = a[None] + t[..., None] * d[None]
    dist = np.linalg.norm(q[:, None, :] - p, axis=2)
    j = np.argmin(dist, axis=1)
    return s[j] + t[np.arange(len(q)), j] * (s[j + 1] - s[j])
