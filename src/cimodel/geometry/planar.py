"""Planar geometry: a basis of a plane, and points inside a polygon."""

from __future__ import annotations

import numpy as np

__all__ = ["plane_basis", "points_in_polygon"]


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """Two unit vectors ``(2, 3)`` spanning the plane orthogonal to ``normal``."""
    ref = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(normal, ref)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(normal, u)])


def points_in_polygon(pts2: np.ndarray, poly2: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test ``(k,) bool`` for 2D points against a closed polygon."""
    x, y = pts2[:, 0:1], pts2[:, 1:2]
    x0, y0 = poly2[:, 0][None, :], poly2[:, 1][None, :]
    x1, y1 = np.roll(poly2[:, 0], -1)[None, :], np.roll(poly2[:, 1], -1)[None, :]
    cond = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (np.count_nonzero(cond & (x < xc), axis=1) % 2) == 1
