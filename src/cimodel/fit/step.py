"""Surfaces from STEP files (B-spline CAD models, such as the MHH mean scala tympani).

The faces are sampled on a grid of their parameters (gmsh/OpenCASCADE ``getValue``) rather
than meshed: gmsh cannot mesh some periodic B-spline faces ("Impossible to mesh periodic
surface", the known pitfall of the MHH mean model). Each face becomes a grid of triangles
(planar, trimmed faces keep only the cells inside their trim), so the surface is open at
the face seams; fit it with ``allow_open=True``.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from ..errors import ConfigError, GeometryError
from ..geometry.gmsh_session import gmsh_session
from ..geometry.surface import TriSurface, triangle_areas

__all__ = ["read_step_surface"]

logger = logging.getLogger(__name__)


def read_step_surface(path: str | os.PathLike, *, n: int = 120, name: str = "step") -> TriSurface:
    """A triangle surface sampled from every face of a STEP file (mm).

    Parameters
    ----------
    path : path
        A ``.step``/``.stp`` file (any units: OpenCASCADE converts to mm).
    n : int
        Grid points per parameter direction of each face (>= 8).

    Raises
    ------
    ConfigError
        No such file or not a STEP file.
    GeometryError
        No faces could be sampled.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{name}: no file at {str(path)!r}")
    if path.suffix.lower() not in (".step", ".stp"):
        raise ConfigError(f"{name}: expected a .step or .stp file, got {str(path)!r}")
    if int(n) < 8:
        raise ConfigError(f"n: expected at least 8 grid points per direction, got {n}")
    n = int(n)
    pts_all, faces_all, offset = [], [], 0
    with gmsh_session("cimodel-step") as (gmsh, set_option):
        set_option("Geometry.OCCTargetUnit", "MM")
        try:
            gmsh.model.occ.importShapes(str(path))
        except Exception as exc:  # gmsh raises a bare Exception
            raise ConfigError(f"{name}: cannot read {str(path)!r} as STEP ({exc})") from exc
        gmsh.model.occ.synchronize()
        for _, tag in gmsh.model.getEntities(2):
            lo, hi = gmsh.model.getParametrizationBounds(2, tag)
            if min(hi[0] - lo[0], hi[1] - lo[1]) < 1e-4:
                logger.info("%s: face %d is degenerate in its parameters; skipped", name, tag)
                continue
            u, v = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n), indexing="ij")
            uv = np.column_stack([u.ravel(), v.ravel()])
            xyz = np.asarray(gmsh.model.getValue(2, tag, uv.ravel())).reshape(-1, 3)
            if gmsh.model.getType(2, tag) == "Plane":
                inside = np.array([gmsh.model.isInside(2, tag, list(p), parametric=True) > 0 for p in uv])
            else:
                inside = np.ones(len(uv), dtype=bool)
            ids = np.arange(n * n).reshape(n, n)
            a, b, c, d = ids[:-1, :-1].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel(), ids[:-1, 1:].ravel()
            ok = inside[a] & inside[b] & inside[c] & inside[d]
            tri = np.concatenate([np.column_stack([a, b, c])[ok], np.column_stack([a, c, d])[ok]])
            if not len(tri):
                continue
            pts_all.append(xyz)
            faces_all.append(tri + offset)
            offset += len(xyz)
    if not faces_all:
        raise GeometryError(f"{name}: no face of {str(path)!r} could be sampled")
    pts = np.concatenate(pts_all)
    faces = np.concatenate(faces_all)
    # drop degenerate triangles (poles of the parametrisation) and unused points
    faces = faces[2.0 * triangle_areas(pts, faces) > 1e-12]
    used, inv = np.unique(faces, return_inverse=True)
    return TriSurface(pts[used], inv.reshape(-1, 3))
