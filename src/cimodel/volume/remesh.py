"""Isotropic remeshing of a triangle surface with gmsh, keeping its named regions.

Not called by the pipeline: the generated surfaces are meshed to size where they are made.
Kept for surfaces from elsewhere (segmentations, scans) until the meshing work decides
whether the pipeline needs it.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from scipy.spatial import cKDTree

from .._validation import check_positive, check_range
from ..errors import ConfigError, MeshingError
from ..geometry.gmsh_session import gmsh_session
from ..geometry.quality import triangle_mean_ratio
from ..geometry.surface import TriSurface, unique_edges

__all__ = ["remesh_surface"]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------
# surface remeshing
# --------------------------------------------------------------------------------------
def remesh_surface(
    surface: TriSurface,
    size: float,
    *,
    feature_angle: float = 40.0,
    keep_if_quality: float | None = None,
) -> TriSurface:
    """Remesh a triangle surface isotropically with gmsh, keeping its named regions.

    The surface triangles of the model are the interfaces of the volume mesh and bound the
    quality of the tetrahedra next to them, so a segmentation-style surface (slivers,
    fans, uneven sizes) should be remeshed first. gmsh re-parametrises the discrete
    surface (``classifySurfaces`` + ``createGeometry``: patches that can each be mapped to
    the plane, split at feature edges sharper than ``feature_angle`` and along the borders
    of the named regions) and meshes it anew at the target size.

    Parameters
    ----------
    surface : TriSurface
        The surface, typically closed; its regions are carried over.
    size : float, mm
        Target edge length.
    feature_angle : float, degrees
        Dihedral angle above which an edge is kept as a feature curve (default 40).
    keep_if_quality : float, optional
        If given and every triangle already has a quality (:func:`~cimodel.geometry.quality.triangle_mean_ratio`) of at
        least this, the surface is returned unchanged.

    Returns
    -------
    TriSurface
        The remeshed surface; every region is the set of new triangles inside the
        corresponding old region (its border is a curve of the new mesh).

    Raises
    ------
    MeshingError
        If gmsh cannot re-parametrise or mesh the surface, or the result of a closed input
        is not closed.

    Notes
    -----
    About 100 lines of code in one function, one gmsh session from start to end: it is not
    called by the pipeline and is kept as it is, not split, until the meshing work (surface
    sizing for first-time-right meshing) decides whether it, MMG or gmsh's own remeshing
    stays.
    """
    if not isinstance(surface, TriSurface):
        raise ConfigError(f"surface: expected a TriSurface, got {type(surface).__name__}")
    h = check_positive(size, "size", unit="mm")
    angle = check_range(feature_angle, "feature_angle", 0.0, 180.0, unit="degrees")
    if keep_if_quality is not None:
        check_range(keep_if_quality, "keep_if_quality", 0.0, 1.0)
        if triangle_mean_ratio(surface.points, surface.faces).min() >= keep_if_quality:
            return surface
    t0 = time.perf_counter()
    pts, fcs = surface.points, surface.faces
    names = sorted(surface.regions)
    code = np.zeros(len(fcs), dtype=np.int64)
    for i, name in enumerate(names):
        code[surface.regions[name]] |= 1 << i
    edges, counts, corner_edge = unique_edges(fcs)
    closed = bool(np.all(counts == 2))
    # border edges: the faces on either side belong to different regions
    e_face = np.repeat(np.arange(len(fcs)), 3)
    e_idx = corner_edge.ravel()
    lo = np.full(len(edges), np.iinfo(np.int64).max)
    hi = np.full(len(edges), -1)
    np.minimum.at(lo, e_idx, code[e_face])
    np.maximum.at(hi, e_idx, code[e_face])
    border = edges[(lo != hi) & (counts >= 2)]
    used = np.unique(fcs)
    with gmsh_session("cimodel_remesh", foreign=False) as (gmsh, set_option):
        gmsh.model.addDiscreteEntity(2, 1)
        gmsh.model.mesh.addNodes(2, 1, (used + 1).tolist(), pts[used].ravel().tolist())
        gmsh.model.mesh.addElementsByType(1, 2, [], (fcs + 1).ravel().tolist())
        if len(border):
            gmsh.model.addDiscreteEntity(1, 1)
            gmsh.model.mesh.addElementsByType(1, 1, [], (border + 1).ravel().tolist())
        try:
            gmsh.model.mesh.classifySurfaces(np.radians(angle), True, True, np.pi)
            gmsh.model.mesh.createGeometry()
        except Exception as exc:
            raise MeshingError(f"remesh_surface: gmsh could not re-parametrise: {exc}") from exc
        set_option("Mesh.MeshSizeMin", h)
        set_option("Mesh.MeshSizeMax", h)
        set_option("Mesh.MeshSizeFromCurvature", 0)
        set_option("Mesh.MeshSizeFromPoints", 0)
        set_option("Mesh.Algorithm", 6)
        try:
            gmsh.model.mesh.generate(2)
            gmsh.model.mesh.optimize("Relocate2D")
        except Exception as exc:
            raise MeshingError(f"remesh_surface: gmsh surface meshing failed: {exc}") from exc
        tags, coord, _ = gmsh.model.mesh.getNodes()
        tags = np.asarray(tags, dtype=np.int64)
        coord = np.asarray(coord, dtype=np.float64).reshape(-1, 3)
        order = np.argsort(tags)
        tags, coord = tags[order], coord[order]
        lookup = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
        lookup[tags] = np.arange(len(tags))
        patches = []
        for _, s in gmsh.model.getEntities(2):
            _, nt = gmsh.model.mesh.getElementsByType(2, s)
            patches.append(lookup[np.asarray(nt, dtype=np.int64).reshape(-1, 3)])
    # region and orientation of every new patch from the nearest old faces
    old_c = pts[fcs].mean(axis=1)
    old_n = np.cross(pts[fcs[:, 1]] - pts[fcs[:, 0]], pts[fcs[:, 2]] - pts[fcs[:, 0]])
    tree = cKDTree(old_c)
    new_faces, new_code = [], []
    for f in patches:
        if len(f) == 0:
            continue
        c = coord[f].mean(axis=1)
        n = np.cross(coord[f[:, 1]] - coord[f[:, 0]], coord[f[:, 2]] - coord[f[:, 0]])
        _, near = tree.query(c)
        if np.einsum("ij,ij->i", n, old_n[near]).sum() < 0:
            f = f[:, ::-1]
        vals, cnt = np.unique(code[near], return_counts=True)
        new_faces.append(f)
        new_code.append(np.full(len(f), vals[np.argmax(cnt)]))
    faces = np.concatenate(new_faces)
    fcode = np.concatenate(new_code)
    keep = np.zeros(len(coord), dtype=bool)
    keep[faces.ravel()] = True
    remap = np.cumsum(keep) - 1
    points, faces = coord[keep], remap[faces]
    if closed:
        _, c2, _ = unique_edges(faces)
        if not np.all(c2 == 2):
            raise MeshingError(
                f"remesh_surface: the remeshed surface of a closed input is not closed "
                f"({int((c2 != 2).sum())} edges not used twice)"
            )
    regions = {name: np.flatnonzero(fcode & (1 << i)) for i, name in enumerate(names)}
    out = TriSurface(points, faces, regions)
    q = triangle_mean_ratio(points, faces)
    logger.info(
        "remeshed surface: %d -> %d triangles at %.3g mm, quality min %.3f (was %.3f), %.2f s",
        len(fcs),
        len(faces),
        h,
        q.min(),
        triangle_mean_ratio(pts, fcs).min(),
        time.perf_counter() - t0,
    )
    return out
