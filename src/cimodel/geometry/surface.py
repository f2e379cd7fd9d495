"""A triangle surface as a frozen dataclass of plain arrays."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .._validation import as_faces, as_points
from ..errors import ConfigError

__all__ = ["TriSurface", "triangle_areas", "signed_volume"]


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


@dataclass(frozen=True, repr=False)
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
        pts.setflags(write=False)
        fcs.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "faces", fcs)
        object.__setattr__(self, "regions", MappingProxyType(regs))

    def __repr__(self) -> str:
        return (
            f"TriSurface(points={len(self.points)}, faces={len(self.faces)}, "
            f"regions={sorted(self.regions)})"
        )

    @property
    def area(self) -> float:
        """Total area (mm²)."""
        return float(triangle_areas(self.points, self.faces).sum())

    @property
    def volume(self) -> float:
        """Enclosed volume (mm³); meaningful for a closed, outward-oriented surface."""
        return signed_volume(self.points, self.faces)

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

    def edges_unique(self) -> tuple[np.ndarray, np.ndarray]:
        """Unique undirected edges ``(e, 2)`` and how many faces use each ``(e,)``."""
        e = np.sort(self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        uniq, counts = np.unique(e, axis=0, return_counts=True)
        return uniq, counts
