"""Surface remeshing before the volume mesh (MMG's surface remesher, ``mmgpy``), keeping
named regions.

The volume mesher keeps every surface triangle (they are faces of the tetrahedra), so the
surfaces it gets decide whether it can fill them well the first time. The shape model's
lumen is a structured grid of rings and sections (triangle mean ratio down to 0.12, mean
0.73; edges 0.01-0.36 mm): where four of its vertices on a curved wall are nearly coplanar,
HXT fills the space between them with a flat tetrahedron that no optimiser can mend (all
four vertices are fixed on the surface), and the tetrahedra next to its poor triangles hold
the mean quality at 0.79-0.80. The pipeline remeshes it with :func:`remesh_surface`: near-
equilateral triangles within 0.005 mm of it, smaller where it is curved (the Hausdorff
bound) and where the bone or fluid beside it is thin (a size field from
:func:`~cimodel.geometry.rays.wall_thickness`), the basal cap kept. With the vestibule, the
labyrinth's parts are joined to that wall and only the boolean seams are remeshed
(``fixed``), at 0.03 mm: at 0.005 mm MMG fills the seams' and the canal cuts' creases with
slivers (mean ratio 0.000-0.07 on 4 ears). Measured in ``BENCHMARKS.md`` ("First-time-right
meshing, second part").

MMG was chosen over gmsh's own remeshing (``classifySurfaces`` + ``createGeometry`` and a
2D mesh of each re-parametrised patch), which left 201 triangles of mean ratio below 0.3
and a minimum of 0.000 at its patch borders on the labyrinth, and a synthetic cochlea's
tetrahedra at Q_tet 0.03; gmsh's remeshing is gone from the package.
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
from ..geometry.quality import triangle_mean_ratio
from ..geometry.rays import wall_thickness, wall_thickness_sides
from ..geometry.surface import TriSurface, unique_edges
from .soup import on_grid

__all__ = ["MIN_GAP_MM", "open_gaps", "refinement_sizes", "remesh_surface"]

logger = logging.getLogger(__name__)


def _check_names(names, surface: TriSurface, what: str) -> list[str]:
    if isinstance(names, str) or not all(isinstance(r, str) for r in names):
        raise ConfigError(f"{what}: expected a sequence of region names, got {names!r}")
    missing = sorted(set(names) - set(surface.regions))
    if missing:
        raise ConfigError(f"{what}: expected names of the surface's regions {sorted(surface.regions)}, "
                          f"got unknown {missing}")
    return sorted(set(names))


#: Smallest edge (mm) the thickness sizing asks for: a septum thinner than a third of it
#: gets triangles of this size still.
_THIN_FLOOR_MM = 0.004

#: Factors on ``hausdorff`` tried in turn while the result stays below ``min_quality`` (the
#: best result is kept).
HAUSDORFF_FACTORS = (1.0, 0.5, 2.0)


#: Thinnest body (mm) :func:`remesh_surface` leaves between two sheets of its surface:
#: twice its default Hausdorff bound, so that two sheets it may each move by that bound do
#: not cross. Of the first 1000 patients of batch seed 2018, 37 have two turns or the two
#: walls of the apical duct closer than this (down to 0.00015 mm; ``BENCHMARKS.md``).
MIN_GAP_MM = 0.01

#: Rounds of :func:`open_gaps` (each moves a sheet by half of what is missing).
_GAP_ROUNDS = 8


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def open_gaps(surface: TriSurface, gap: float = MIN_GAP_MM, *, fixed_vertices: np.ndarray | None = None
              ) -> tuple[TriSurface, dict]:
    """Move apart the sheets of a closed surface that come closer than ``gap``.

    Where the body on either side of a vertex is thinner than ``gap`` (:func:`~cimodel.
    geometry.rays.wall_thickness`: a septum of bone outside the surface, a pinched duct
    inside it), the vertex moves along its normal, away from the other sheet, by half of
    what is missing; the other sheet's vertices do the same, and the rounds repeat (at most
    8) until every body is at least 0.95 ``gap`` thick. Vertices in ``fixed_vertices`` do not
    move. No vertex moves farther than ``gap / 2`` in one round, so a surface whose sheets are
    a few µm apart changes by a few µm (in the 37 of 1000 shape-model draws that need it,
    0.004 mm in the median, 0.011 mm at most, at a knife edge of the apical duct, whose
    sheets are not parallel): anatomically the same, and a remesher allowed to move each
    sheet by up to ``gap / 2`` (its Hausdorff bound) cannot make them cross. A pleat (a
    vertex thin on both sides) cannot be opened this way; the shape model rejects such draws
    (:data:`cimodel.ssm.model.FOLD_MM`).

    Parameters
    ----------
    surface : TriSurface
        Closed surface with outward normals.
    gap : float, mm
        Thinnest body to leave (default :data:`MIN_GAP_MM`).
    fixed_vertices : (n,) bool, optional
        Vertices that must not move.

    Returns
    -------
    (TriSurface, dict)
        The surface (``surface`` itself when nothing was thinner) and what moved:
        ``thinnest_mm`` before and ``thinnest_after_mm`` (None where no body is thinner than
        ``gap``), ``vertices_moved``, ``max_move_mm``, ``rounds``.
    """
    if not isinstance(surface, TriSurface):
        raise ConfigError(f"surface: expected a TriSurface, got {type(surface).__name__}")
    g = check_positive(gap, "gap", unit="mm")
    keep = np.zeros(len(surface.points), dtype=bool)
    if fixed_vertices is not None:
        keep = np.asarray(fixed_vertices)
        if keep.dtype != bool or keep.shape != (len(surface.points),):
            raise ConfigError(f"fixed_vertices: expected a ({len(surface.points)},) bool array, "
                              f"got {keep.dtype} of shape {keep.shape}")
    pts, moved, first, rounds = surface.points, np.zeros(len(surface.points), dtype=bool), None, 0
    current = surface
    for rounds in range(1, _GAP_ROUNDS + 1):
        nrm = current.vertex_normals
        outside, inside = wall_thickness_sides(pts, current.faces, nrm, max_mm=g)
        thinnest = float(min(outside.min(), inside.min()))
        first = thinnest if first is None else first
        if thinnest >= 0.95 * g:
            rounds -= 1
            break
        # a septum outside pushes the vertex in, a pinched duct inside pushes it out
        step = np.where(inside < g, (g - inside) / 2, 0.0) - np.where(outside < g, (g - outside) / 2, 0.0)
        step[keep] = 0.0
        moved |= step != 0
        pts = pts + step[:, None] * nrm
        current = TriSurface(pts, surface.faces, surface.regions)
    else:
        thinnest = float(wall_thickness(pts, current.faces, current.vertex_normals, max_mm=g).min())
    shift = np.linalg.norm(pts - surface.points, axis=1)
    info = {"gap_mm": g, "thinnest_mm": _finite(first), "thinnest_after_mm": _finite(thinnest),
            "vertices_moved": int(moved.sum()), "max_move_mm": float(shift.max()), "rounds": rounds}
    if moved.any():
        logger.info("open_gaps: %d vertices moved by up to %.4f mm in %d rounds; thinnest body %.4f -> %.4f mm",
                    info["vertices_moved"], info["max_move_mm"], rounds, first, thinnest)
    return current, info


def refinement_sizes(surface: TriSurface, previous: TriSurface, where: np.ndarray, *,
                     radius: float = 0.25, factor: float = 0.5) -> np.ndarray:
    """Edge bounds for remeshing ``surface`` again finer where a volume mesh failed.

    Every vertex of ``surface`` within ``radius`` of a point of ``where`` (the centroids of
    the failed tetrahedra, :attr:`~cimodel.errors.QualityError.where`), and the three nearest
    to each point, gets ``factor`` times the mean edge length of ``previous`` (the remeshed
    surface the mesh failed on) at its nearest vertex; the others ``inf``. With :func:`remesh_surface`'s ``max_sizes``, the
    surface is remeshed as before but finer there, its gradation spreading the change.

    Parameters
    ----------
    surface : TriSurface
        The surface to remesh (the one ``previous`` came from).
    previous : TriSurface
        Its remeshed form on which the volume mesh failed.
    where : (k, 3) float, mm
    radius : float, mm
        Reach of the refinement round each point (default 0.25 mm).
    factor : float
        Ratio of the new edges to the old (default 0.5).

    Returns
    -------
    (n,) float64, mm
    """
    where = np.asarray(where, dtype=np.float64).reshape(-1, 3)
    r = check_positive(radius, "radius", unit="mm")
    f = check_range(factor, "factor", 0.05, 1.0)
    out = np.full(len(surface.points), np.inf)
    if not len(where):
        return out
    edges = unique_edges(previous.faces)[0]
    length = np.linalg.norm(previous.points[edges[:, 0]] - previous.points[edges[:, 1]], axis=1)
    total, count = np.zeros(len(previous.points)), np.zeros(len(previous.points))
    np.add.at(total, edges.ravel(), np.repeat(length, 2))
    np.add.at(count, edges.ravel(), 1.0)
    mean_edge = total / np.maximum(count, 1.0)
    d, _ = cKDTree(where).query(surface.points, distance_upper_bound=r)
    # and the few nearest vertices of each point, where the surface's own are sparse
    _, closest = cKDTree(surface.points).query(where, k=min(3, len(surface.points)))
    near = np.union1d(np.flatnonzero(np.isfinite(d)), np.ravel(closest))
    _, nearest = cKDTree(previous.points).query(surface.points[near])
    out[near] = f * mean_edge[nearest]
    return out


def _fixed_triangles(surface: TriSurface, fixed: TriSurface, rings: int) -> np.ndarray:
    """Whether each triangle of ``surface`` is one of ``fixed`` (the same three points, to
    1e-9 mm) at least ``rings`` rings of triangles away from any that is not."""
    pts, fcs = surface.points, surface.faces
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
    return ~free[fcs].any(axis=1)


def _mmg(pts, fcs, ref, required, h_min, h, hausd, grad, sizes):
    mesh = mmgpy.MmgMeshS(pts.astype(np.float64), fcs.astype(np.int32))
    mesh.set_triangles(fcs.astype(np.int32), (ref + 1).astype(np.int64))
    if required.any():
        mesh.set_required_triangles(np.flatnonzero(required).astype(np.int32))
    if sizes is not None:
        mesh.set_field("metric", sizes.reshape(-1, 1))
        h_min = max(_THIN_FLOOR_MM, min(h_min, float(sizes.min())))
    try:
        stats = mesh.remesh(hmin=h_min, hmax=h, hausd=hausd, hgrad=grad, angle=0, verbose=-1)
    except Exception as exc:  # mmgpy raises RuntimeError on a failed remesh
        raise MeshingError(f"remesh_surface: MMG failed: {exc}") from exc
    if stats.get("return_code", 0) != 0:
        raise MeshingError(f"remesh_surface: MMG returned {stats.get('return_code')}")
    new_fcs, new_ref = mesh.get_triangles_with_refs()
    return (np.asarray(mesh.get_vertices(), dtype=np.float64), np.asarray(new_fcs, dtype=np.int64),
            np.asarray(new_ref, dtype=np.int64) - 1)


def remesh_surface(
    surface: TriSurface,
    *,
    size: float = 0.2,
    min_size: float = 0.02,
    hausdorff: float = 0.005,
    gradation: float = 1.3,
    keep: Sequence[str] = (),
    fixed: TriSurface | None = None,
    rings: int = 2,
    regions: Sequence[str] | None = None,
    min_quality: float | None = None,
    per_thickness: float | None = 3.0,
    min_gap: float | None = MIN_GAP_MM,
    max_sizes: np.ndarray | None = None,
) -> TriSurface:
    """Remesh a closed surface isotropically with MMG, but for the triangles it keeps.

    MMG's surface remesher (MMGS 5.8 through ``mmgpy``) splits, collapses, swaps and moves
    edges until every edge is between ``min_size`` and ``size`` long and the surface lies
    within ``hausdorff`` of a smooth surface through the old one, the size changing by at
    most ``gradation`` from one edge to the next. Kept triangles are MMG's *required* ones,
    left exactly as they are with their borders: those of the regions named in ``keep``
    (the basal cap, which must stay in its plane for the round-window cut), and those
    ``surface`` shares with ``fixed`` at least ``rings`` rings away from any other (a
    boolean union's seams are remeshed, the parts' own triangles kept). Ridge detection is
    off: the cochlea and the labyrinth have no sharp creases, and a crease MMG keeps as a
    ridge keeps its sliver edges wherever its angle crosses the detection angle (on 10
    shape-model labyrinths with ridges detected at 50-80 degrees, 4 reached the cochlea's
    own smallest triangle quality; without, 29 of 30 did at once): creases are rounded
    within about ``hausdorff`` instead.

    Where the body on either side is thin (:func:`~cimodel.geometry.rays.wall_thickness`:
    a septum of bone where two turns of a lumen nearly touch, 7 µm in one shape-model
    draw of 50), every edge is at most ``per_thickness`` times the thickness (down to
    4 µm): HXT fills a septum thinner than its triangles with flat tetrahedra whose four
    vertices lie on the two walls, and no optimiser can move those.

    Where two sheets of the surface are closer than ``min_gap``, they are moved apart first
    (:func:`open_gaps`, by at most a few µm), so that the remeshed sheets do not cross.

    The input is rounded to the soup's 2^-30 mm grid first (:func:`~cimodel.volume.soup.on_grid`),
    so the same surface built in two processes gives the same remeshed surface bit for bit.

    Parameters
    ----------
    surface : TriSurface
        Closed, oriented surface.
    size, min_size : float, mm
        Largest and smallest edge length (defaults 0.2 and 0.02 mm).
    hausdorff : float, mm
        Largest distance of the new surface from the old (MMG's ``hausd``; default 0.005 mm,
        a sixth of the thinnest film of fluid the insertion leaves between array and wall,
        so that the array placed against the old wall stays clear of the new one).
    gradation : float
        Largest ratio of the sizes of neighbouring edges (MMG's ``hgrad``, default 1.3).
    keep : sequence of str
        Regions whose triangles are kept as they are.
    fixed : TriSurface, optional
        A surface whose triangles are kept where ``surface`` still has them.
    rings : int
        Rings of triangles next to one not in ``fixed`` that are remeshed too (default 2).
    regions : sequence of str, optional
        The regions to carry over (default all). MMG keeps the border of a region as a
        feature line it cannot simplify, so name only the regions needed downstream.
    min_quality : float, optional
        If set, the smallest triangle mean ratio to reach (or the kept triangles' own
        smallest, if lower): below it the next factor of :data:`HAUSDORFF_FACTORS` on
        ``hausdorff`` is tried, and the best result is returned.
    per_thickness : float, optional
        Largest ratio of an edge to the thickness of the body it borders (default 3: a
        septum of 0.0084 mm, whose tetrahedra had Q_tet 0.084 at the wall's 0.13 mm
        triangles, then gets 0.025 mm triangles and Q_tet 0.33); None switches it off.
    min_gap : float, optional
        Thinnest body left between two sheets (:func:`open_gaps`; default
        :data:`MIN_GAP_MM`, 0.01 mm); None leaves the surface as it is.
    max_sizes : (n,) float, mm, optional
        Largest edge at each vertex of ``surface`` (``inf`` for no bound), on top of the
        others: :func:`refinement_sizes` where a volume mesh failed.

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
    if not isinstance(surface, TriSurface):
        raise ConfigError(f"surface: expected a TriSurface, got {type(surface).__name__}")
    if fixed is not None and not isinstance(fixed, TriSurface):
        raise ConfigError(f"fixed: expected None or a TriSurface, got {type(fixed).__name__}")
    h = check_positive(size, "size", unit="mm")
    h_min = check_positive(min_size, "min_size", unit="mm")
    if h_min > h:
        raise ConfigError(f"min_size: expected at most size ({h} mm), got {h_min} mm")
    hausd = check_positive(hausdorff, "hausdorff", unit="mm")
    grad = check_range(gradation, "gradation", 1.0, 10.0)
    if isinstance(rings, bool) or not isinstance(rings, (int, np.integer)) or rings < 0:
        raise ConfigError(f"rings: expected a non-negative integer, got {rings!r}")
    q_ok = None if min_quality is None else check_range(min_quality, "min_quality", 0.0, 1.0)
    ratio = None if per_thickness is None else check_range(per_thickness, "per_thickness", 0.5, 100.0)
    gap = None if min_gap is None else check_positive(min_gap, "min_gap", unit="mm")
    if max_sizes is not None:
        max_sizes = np.asarray(max_sizes, dtype=np.float64)
        if max_sizes.shape != (len(surface.points),) or not np.all(max_sizes > 0):
            raise ConfigError(f"max_sizes: expected ({len(surface.points)},) positive mm, got shape "
                              f"{max_sizes.shape}, smallest {np.min(max_sizes, initial=np.inf)}")
    names = sorted(surface.regions) if regions is None else _check_names(regions, surface, "regions")
    kept = _check_names(keep, surface, "keep")
    if not set(kept) <= set(names):
        raise ConfigError(f"keep: expected names among the regions carried over {names}, got {list(keep)!r}")
    _, counts, _ = unique_edges(surface.faces)
    if not np.all(counts == 2):
        raise ConfigError(f"surface: expected a closed surface, got {int(np.count_nonzero(counts != 2))} "
                          "edges not shared by exactly two triangles")
    t0 = time.perf_counter()
    pts, fcs = on_grid(surface.points), surface.faces
    required = np.zeros(len(fcs), dtype=bool) if fixed is None else _fixed_triangles(surface, fixed, rings)
    for name in kept:
        required[surface.regions[name]] = True
    if gap is not None:
        still = np.zeros(len(pts), dtype=bool)
        still[fcs[required].ravel()] = True
        opened, _ = open_gaps(TriSurface(pts, fcs, surface.regions), gap, fixed_vertices=still)
        pts = on_grid(opened.points)
        surface = TriSurface(pts, fcs, surface.regions)
    # MMG references: one per combination of regions
    code = np.zeros(len(fcs), dtype=np.int64)
    for i, name in enumerate(names):
        code[surface.regions[name]] |= 1 << i
    combos, ref = np.unique(code, return_inverse=True)
    q_in = triangle_mean_ratio(pts, fcs)
    sizes = None
    if ratio is not None:
        t = wall_thickness(pts, fcs, surface.vertex_normals, max_mm=h / ratio)
        if np.isfinite(t).any():
            sizes = np.clip(ratio * t, _THIN_FLOOR_MM, h)
            logger.info("remesh_surface: %d vertices on bodies thinner than %.3g mm (thinnest %.4f mm)",
                        int(np.isfinite(t).sum()), h / ratio, float(t.min()))
    if max_sizes is not None and np.isfinite(max_sizes).any():
        bound = np.clip(max_sizes, _THIN_FLOOR_MM, h)
        sizes = bound if sizes is None else np.minimum(sizes, bound)
        logger.info("remesh_surface: %d vertices with a size bound (smallest %.4f mm)",
                    int(np.isfinite(max_sizes).sum()), float(bound.min()))
    # kept triangles are not remeshed: a target above their own worst could never be met
    target = None if q_ok is None else (min(q_ok, float(q_in[required].min())) if required.any() else q_ok)
    best = None
    for factor in HAUSDORFF_FACTORS if target is not None else (1.0,):
        new = _mmg(pts, fcs, ref.ravel(), required, h_min, h, hausd * factor, grad, sizes)
        worst = float(triangle_mean_ratio(new[0], new[1]).min()) if len(new[1]) else 0.0
        logger.debug("remesh_surface: hausd %g mm: %d triangles, quality min %.3f", hausd * factor,
                     len(new[1]), worst)
        if best is None or worst > best[0]:
            best = (worst, hausd * factor, *new)
        if target is None or worst >= target:
            break
    worst, used, new_pts, new_fcs, new_ref = best
    _, counts, _ = unique_edges(new_fcs)
    if not np.all(counts == 2):
        raise MeshingError(f"remesh_surface: the remeshed surface is not closed "
                           f"({int(np.count_nonzero(counts != 2))} edges not used twice)")
    new_code = combos[new_ref]
    out = TriSurface(new_pts, new_fcs, {name: np.flatnonzero(new_code & (1 << i)) for i, name in enumerate(names)})
    logger.info("remeshed surface: %d -> %d triangles (%d kept), quality min %.3f (was %.3f), hausd %g mm, %.2f s",
                len(fcs), len(new_fcs), int(required.sum()), worst, q_in.min(), used, time.perf_counter() - t0)
    return out
