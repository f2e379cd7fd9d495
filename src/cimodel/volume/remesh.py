"""Surface remeshing before the volume mesh, keeping named regions.

- :func:`remesh_seams` (MMG's surface remesher, ``mmgpy``): remeshes a surface everywhere
  except on the triangles it shares with a fixed surface. The pipeline calls it on the
  labyrinth, whose boolean seams leave slivers, keeping the cochlea's own triangles.
- :func:`remesh_surface` (gmsh): isotropic remeshing of a whole surface. Not called by the
  pipeline: on the labyrinth it left 201 triangles of mean ratio below 0.3 and a minimum of
  0.000 at its re-parametrisation patch borders (``BENCHMARKS.md``); kept for surfaces from
  elsewhere (segmentations, scans).
"""

from __future__ import annotations

import logging
import time
from typing import Sequence

import mmgpy
import numpy as np
from scipy.spatial import cKDTree

from .._validation import check_positive, check_range
from ..errors import ConfigError, MeshingError
from ..geometry.gmsh_session import gmsh_session
from ..geometry.quality import triangle_mean_ratio
from ..geometry.surface import TriSurface, unique_edges

__all__ = ["remesh_seams", "remesh_surface"]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------
# seam remeshing (MMG)
# --------------------------------------------------------------------------------------
#: Factors on ``hausdorff`` tried in turn while the result stays below its target quality
#: (the best result is kept).
HAUSDORFF_FACTORS = (1.0, 0.5, 2.0)


def remesh_seams(
    surface: TriSurface,
    fixed: TriSurface,
    *,
    size: float = 0.25,
    min_size: float = 0.06,
    hausdorff: float = 0.03,
    rings: int = 2,
    min_quality: float = 0.3,
    regions: Sequence[str] | None = None,
    keep: Sequence[str] = (),
) -> TriSurface:
    """Remesh a closed surface except where it keeps the triangles of ``fixed``.

    A boolean union of meshed parts (the labyrinth: cochlea, vestibule, canals) leaves
    slivers along its intersection curves, and the mesher keeps every surface triangle, so
    the seams must be remeshed before the volume mesh. MMG's surface remesher (MMGS 5.8
    through ``mmgpy``) remeshes everything but the *required* triangles: those of
    ``surface`` that are triangles of ``fixed`` too (same three points), at least ``rings``
    rings of triangles away from any other. The cochlea's own triangles, sized for the
    array, stay exactly as they are, so the array still cuts the same round-window cap.

    Ridge detection is off: the seams are creases, and a crease MMG keeps as a ridge keeps
    its sliver edges wherever the crease's angle crosses the detection angle (on 10 shape
    model ears, with ridges detected at 50-80 degrees, 4 reached the cochlea's own smallest
    triangle quality; without ridges and ``hausdorff`` 0.03 mm, 29 of 30 did at once and the
    30th with the retry of :data:`HAUSDORFF_FACTORS`). The creases are rounded within about
    ``hausdorff`` instead; the real labyrinth has no sharp creases.

    Parameters
    ----------
    surface : TriSurface
        Closed, oriented surface.
    fixed : TriSurface
        The surface whose triangles are kept where ``surface`` still has them.
    size, min_size : float, mm
        Largest and smallest edge length of the remeshed part (defaults 0.25 and 0.06 mm:
        the lumen's own edges are 0.06–0.2 mm).
    hausdorff : float, mm
        Largest distance of the new surface from the old (MMG's ``hausd``; default 0.03).
    rings : int
        Rings of triangles next to a changed one that are remeshed too (default 2).
    min_quality : float
        The smallest mean ratio accepted at once (or the kept triangles' own smallest, if
        lower); below it the next of :data:`HAUSDORFF_FACTORS` is tried, and the best
        result is returned.
    regions : sequence of str, optional
        The regions of ``surface`` to carry over (default all). MMG keeps the border of a
        region as a feature line it cannot simplify; the borders between the parts of a
        union are its seams, so name only the regions that are needed (on the mean
        labyrinth, carrying the part names left a minimum mean ratio of 0.01, carrying
        the basal cap alone 0.27, with ridge detection on).
    keep : sequence of str
        Regions (among those carried over) whose triangles shared with ``fixed`` are kept
        even within ``rings`` of a changed one: the basal cap, which must stay in its plane
        for the round-window cut (without this, its rim moved out of the plane by 0.01 mm).

    Returns
    -------
    TriSurface
        Closed surface with the regions carried over (as MMG's triangle references).

    Raises
    ------
    ConfigError
        On bad parameters.
    MeshingError
        If MMG fails, or its output is not closed.
    """
    for name, value in (("surface", surface), ("fixed", fixed)):
        if not isinstance(value, TriSurface):
            raise ConfigError(f"{name}: expected a TriSurface, got {type(value).__name__}")
    h = check_positive(size, "size", unit="mm")
    h_min = check_positive(min_size, "min_size", unit="mm")
    if h_min > h:
        raise ConfigError(f"min_size: expected at most size ({h} mm), got {h_min} mm")
    hausd = check_positive(hausdorff, "hausdorff", unit="mm")
    if isinstance(rings, bool) or not isinstance(rings, (int, np.integer)) or rings < 0:
        raise ConfigError(f"rings: expected a non-negative integer, got {rings!r}")
    q_ok = check_range(min_quality, "min_quality", 0.0, 1.0)
    if regions is None:
        names = sorted(surface.regions)
    else:
        if isinstance(regions, str) or not all(isinstance(r, str) for r in regions):
            raise ConfigError(f"regions: expected a sequence of region names, got {regions!r}")
        missing = sorted(set(regions) - set(surface.regions))
        if missing:
            raise ConfigError(f"regions: expected names of the surface's regions "
                              f"{sorted(surface.regions)}, got unknown {missing}")
        names = sorted(set(regions))
    if isinstance(keep, str) or not set(keep) <= set(names):
        raise ConfigError(f"keep: expected names among the regions carried over {names}, got {keep!r}")
    t0 = time.perf_counter()
    pts, fcs = surface.points, surface.faces
    # a triangle is fixed if its three points are those of a triangle of `fixed`
    key = np.round(np.concatenate([pts, fixed.points]), 9)
    _, point_id = np.unique(key, axis=0, return_inverse=True)
    point_id = point_id.ravel()
    own, other = np.sort(point_id[:len(pts)][fcs], axis=1), np.sort(point_id[len(pts):][fixed.faces], axis=1)
    dtype = np.dtype([("a", np.int64), ("b", np.int64), ("c", np.int64)])
    same = np.isin(own.view(dtype).ravel(), other.view(dtype).ravel())
    free = np.zeros(len(pts), dtype=bool)
    free[fcs[~same].ravel()] = True
    for _ in range(int(rings)):
        free[fcs[free[fcs].any(axis=1)].ravel()] = True
    pinned = np.zeros(len(fcs), dtype=bool)
    for name in keep:
        pinned[surface.regions[name]] = True
    required = np.flatnonzero(~free[fcs].any(axis=1) | (pinned & same)).astype(np.int32)
    # MMG references: one per combination of regions (0 is "none")
    code = np.zeros(len(fcs), dtype=np.int64)
    for i, name in enumerate(names):
        code[surface.regions[name]] |= 1 << i
    combos, ref = np.unique(code, return_inverse=True)
    # the kept triangles are not remeshed: a target above their own worst could never be met
    q_in = triangle_mean_ratio(pts, fcs)
    target = min(q_ok, float(q_in[required].min())) if len(required) else q_ok
    best = None
    for factor in HAUSDORFF_FACTORS:
        mesh = mmgpy.MmgMeshS(pts.astype(np.float64), fcs.astype(np.int32))
        mesh.set_triangles(fcs.astype(np.int32), (ref.ravel() + 1).astype(np.int64))
        if len(required):
            mesh.set_required_triangles(required)
        try:
            stats = mesh.remesh(hmin=h_min, hmax=h, hausd=hausd * factor, hgrad=1.3, angle=0, verbose=-1)
        except Exception as exc:  # mmgpy raises RuntimeError on a failed remesh
            raise MeshingError(f"remesh_seams: MMG failed: {exc}") from exc
        if stats.get("return_code", 0) != 0:
            raise MeshingError(f"remesh_seams: MMG returned {stats.get('return_code')}")
        new_pts = np.asarray(mesh.get_vertices(), dtype=np.float64)
        new_fcs, new_ref = mesh.get_triangles_with_refs()
        new_fcs = np.asarray(new_fcs, dtype=np.int64)
        q = triangle_mean_ratio(new_pts, new_fcs)
        worst = float(q.min()) if len(q) else 0.0
        logger.debug("remesh_seams: hausd %g mm: %d triangles, quality min %.3f", hausd * factor,
                     len(new_fcs), worst)
        if best is None or worst > best[0]:
            best = (worst, hausd * factor, new_pts, new_fcs, np.asarray(new_ref, dtype=np.int64) - 1)
        if worst >= target:
            break
    worst, used_hausd, new_pts, new_fcs, new_ref = best
    _, counts, _ = unique_edges(new_fcs)
    if not np.all(counts == 2):
        raise MeshingError(f"remesh_seams: the remeshed surface is not closed "
                           f"({int(np.count_nonzero(counts != 2))} edges not used twice)")
    new_code = combos[new_ref]
    regions = {name: np.flatnonzero(new_code & (1 << i)) for i, name in enumerate(names)}
    logger.info("remeshed seams: %d -> %d triangles (%d kept), quality min %.3f (was %.3f), "
                "hausd %g mm, %.2f s", len(fcs), len(new_fcs), len(required), worst,
                q_in.min(), used_hausd, time.perf_counter() - t0)
    return TriSurface(new_pts, new_fcs, regions)


# --------------------------------------------------------------------------------------
# surface remeshing (gmsh)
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
