"""A triangle surface as a frozen dataclass of plain arrays, with lazily cached topology.

In the style of scikit-fem's ``Mesh``: the arrays are read-only, and what is derived from
them (face areas and normals, vertex normals, unique edges, volume) is computed once, on
first use, and kept. Every stage asks the surface for these instead of re-deriving them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Mapping

import numpy as np

from .._validation import as_faces, as_points, check_positive, read_only, set_frozen
from ..errors import ConfigError
from .vtk_objects import implicit_distance

__all__ = [
    "TriSurface",
    "triangle_areas",
    "signed_volume",
    "vertex_normals",
    "unique_edges",
    "winding_numbers",
    "sample_surface",
]


def triangle_areas(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Areas of the triangles.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int

    Returns
    -------
    (m,) float, mm²
    """
    a, b, c = (points[faces[:, i]] for i in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def signed_volume(points: np.ndarray, faces: np.ndarray) -> float:
    """Signed enclosed volume (mm³) by the divergence theorem; > 0 for outward normals."""
    a, b, c = (points[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def vertex_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int

    Returns
    -------
    (n, 3) float
        The normalised sum of the (area-weighted) normals of the faces around each vertex;
        zero for a vertex no face uses.
    """
    p = points[faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n = np.zeros_like(points)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected edges of a triangle list.

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    edges : (e, 2) int64
        Every edge once, its vertex indices sorted, the edges sorted.
    counts : (e,) int64
        How many faces use each edge (2 everywhere for a closed manifold surface).
    face_edges : (m, 3) int64
        The edge of every face corner ``(0-1, 1-2, 2-0)``.
    """
    e = np.sort(np.asarray(faces)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    uniq, inv, counts = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    return uniq, counts, inv.reshape(-1, 3)


def winding_numbers(points: np.ndarray, faces: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Generalised winding number of query points with respect to an oriented surface.

    Sum of the signed solid angles of the triangles (Van Oosterom & Strackee 1983) over
    4π: about 1 inside a closed, outward-oriented surface, 0 outside.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int
    queries : (k, 3) float, mm

    Returns
    -------
    (k,) float
    """
    out = np.zeros(len(queries))
    for i, q in enumerate(queries):
        a, b, c = (points[faces[:, j]] - q for j in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("ij,ij->i", a, b) * lc
            + np.einsum("ij,ij->i", b, c) * la
            + np.einsum("ij,ij->i", c, a) * lb
        )
        out[i] = 2.0 * np.arctan2(num, den).sum() / (4.0 * np.pi)
    return out


def sample_surface(points: np.ndarray, faces: np.ndarray, spacing_mm: float = 0.06,
                   max_points: int = 200_000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points on a triangle surface about ``spacing_mm`` apart, and the normals there.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int
    spacing_mm : float, mm
        Target spacing of the samples.
    max_points : int
        Most extra points drawn on the faces.
    seed : int
        Seed of the draw: the same arguments give the same samples.

    Returns
    -------
    samples : (n + k, 3) float, mm
        The vertices, then area-weighted random points on the faces where the mesh is
        coarser than the spacing.
    normals : (n + k, 3) float
        Unit vertex normals at the vertices, the face normal at the other points.
    """
    p = points[faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = np.linalg.norm(fn, axis=1)
    good = area2 > 0
    fn = fn[good] / area2[good, None]
    p, area = p[good], 0.5 * area2[good]
    vn = vertex_normals(points, faces)
    n_extra = int(min(max_points, max(0.0, area.sum() / spacing_mm**2 - len(points))))
    if n_extra == 0:
        return points.copy(), vn
    rng = np.random.default_rng(seed)
    f = rng.choice(len(p), size=n_extra, p=area / area.sum())
    u, v = rng.random(n_extra), rng.random(n_extra)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    q = p[f, 0] + u[:, None] * (p[f, 1] - p[f, 0]) + v[:, None] * (p[f, 2] - p[f, 0])
    return np.concatenate([points, q]), np.concatenate([vn, fn[f]])


@dataclass(frozen=True, repr=False, eq=False)
class TriSurface:
    """A triangle surface.

    Attributes
    ----------
    points : (n, 3) float64, mm
        Vertex coordinates.
    faces : (m, 3) int64
        0-based vertex indices of each triangle, counter-clockwise seen from outside.
    regions : Mapping[str, (k,) int64]
        Named sets of face indices (for example ``"round_window"``).
    """

    points: np.ndarray
    faces: np.ndarray
    regions: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        pts = as_points(self.points, "points")
        fcs = as_faces(self.faces, "faces", n_points=len(pts))
        regs = {}
        for name, idx in dict(self.regions).items():
            arr = np.asarray(idx, dtype=np.int64).ravel()
            if arr.size and (arr.min() < 0 or arr.max() >= len(fcs)):
                raise ConfigError(
                    f"regions[{name!r}]: expected face indices in [0, {len(fcs)}), "
                    f"got [{arr.min()}, {arr.max()}]"
                )
            arr.setflags(write=False)
            regs[name] = arr
        set_frozen(self, points=pts, faces=fcs, regions=regs)

    def __repr__(self) -> str:
        return (
            f"TriSurface(points={len(self.points)}, faces={len(self.faces)}, "
            f"regions={sorted(self.regions)})"
        )

    # ---------------------------------------------------------------- cached measures
    @cached_property
    def face_areas(self) -> np.ndarray:
        """Area of every face ``(m,)`` mm²."""
        return read_only(triangle_areas(self.points, self.faces))

    @cached_property
    def face_normals(self) -> np.ndarray:
        """Unit normal of every face ``(m, 3)`` (zero for a degenerate face)."""
        a, b, c = (self.points[self.faces[:, i]] for i in range(3))
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return read_only(n / np.where(norm > 0, norm, 1.0))

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        """Area-weighted unit normal of every vertex ``(n, 3)`` (see :func:`vertex_normals`)."""
        return read_only(vertex_normals(self.points, self.faces))

    @property
    def area(self) -> float:
        """Total area (mm²)."""
        return float(self.face_areas.sum())

    @cached_property
    def volume(self) -> float:
        """Enclosed volume (mm³); meaningful for a closed, outward-oriented surface."""
        return signed_volume(self.points, self.faces)

    # ---------------------------------------------------------------- cached topology
    @cached_property
    def _edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(read_only(a) for a in unique_edges(self.faces))

    @property
    def edges_unique(self) -> np.ndarray:
        """Every undirected edge once ``(e, 2)`` int64, vertex indices sorted."""
        return self._edges[0]

    @property
    def edges_unique_counts(self) -> np.ndarray:
        """How many faces use each of :attr:`edges_unique` ``(e,)``."""
        return self._edges[1]

    @property
    def faces_edges(self) -> np.ndarray:
        """Index into :attr:`edges_unique` of every face corner edge ``(m, 3)``."""
        return self._edges[2]

    @property
    def boundary_edges(self) -> np.ndarray:
        """The edges used by exactly one face ``(b, 2)``."""
        return self.edges_unique[self.edges_unique_counts == 1]

    @property
    def is_closed(self) -> bool:
        """True if the surface has faces and every edge is shared by exactly two faces."""
        return bool(len(self.faces) and np.all(self.edges_unique_counts == 2))

    # ---------------------------------------------------------------- queries
    def winding_numbers(self, queries: np.ndarray) -> np.ndarray:
        """Generalised winding number ``(k,)`` of points ``(k, 3)`` mm (see
        :func:`winding_numbers`): about 1 inside, 0 outside a closed outward surface."""
        return winding_numbers(self.points, self.faces, as_points(queries, "queries"))

    def contains(self, queries: np.ndarray) -> np.ndarray:
        """Whether each point ``(k, 3)`` mm lies inside the (closed, outward) surface ``(k,)``."""
        return self.winding_numbers(queries) > 0.5

    def signed_distance(self, queries: np.ndarray) -> np.ndarray:
        """Signed distance ``(k,)`` mm of points ``(k, 3)`` mm: negative inside.

        The distance to the nearest point of the surface (VTK's
        ``vtkImplicitPolyDataDistance``), with the sign of the normal there; meaningful
        for a closed, consistently oriented surface. An inward-oriented surface is flipped
        first, so inside is negative either way.
        """
        pts = as_points(queries, "queries")
        if len(pts) == 0:
            return np.zeros(0)
        if len(self.faces) == 0:
            raise ConfigError("surface: expected a closed surface, got no faces")
        faces = self.faces if self.volume >= 0 else self.faces[:, ::-1]
        return implicit_distance(self.points, faces, pts)

    def sample(self, spacing_mm: float = 0.06, *, max_points: int = 200_000,
               seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Points about ``spacing_mm`` apart on the surface, and the normals there.

        See :func:`sample_surface`; returns ``(k, 3)`` points (mm) and ``(k, 3)`` unit normals.
        """
        check_positive(spacing_mm, "spacing_mm", unit="mm")
        return sample_surface(self.points, self.faces, spacing_mm, max_points, seed)

    def with_points(self, points: np.ndarray) -> "TriSurface":
        """Return a copy with new vertex positions and the same connectivity and regions."""
        return replace(self, points=np.asarray(points, dtype=np.float64))

    def transformed(self, matrix: np.ndarray) -> "TriSurface":
        """Return a copy moved by a 4×4 homogeneous matrix (orientation kept if det > 0)."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4):
            raise ConfigError(f"matrix: expected shape (4, 4), got {m.shape}")
        pts = self.points @ m[:3, :3].T + m[:3, 3]
        faces = self.faces if np.linalg.det(m[:3, :3]) > 0 else self.faces[:, ::-1]
        return replace(self, points=pts, faces=faces)

