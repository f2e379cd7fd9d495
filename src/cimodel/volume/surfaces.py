"""The surface soup of the implanted-cochlea model, ready for volume meshing.

The volume mesher needs one closed, conforming, labelled triangle soup: every triangle knows
the two bodies it separates, interfaces are shared (one triangle between two bodies, never
two coincident ones) and no two triangles cross. This module builds that soup from

* the cochlear lumen, a closed :class:`~cimodel.geometry.surface.TriSurface` whose face
  region ``"round_window"`` is the flat basal cap through which the array enters;
* the electrode array, a multi-body conforming surface (:class:`ElectrodeSurface`): carrier
  silicone plus thin contact bodies flush with the carrier surface;
* a bone box around both (Mangado et al. 2018, section 2.4: "an outer box mesh is created,
  representing the surrounding bone").

The extra-cochlear part of the array is cut away at the round-window plane. The paper
intersects the array with a sphere at the base and removes the outer part; here the cut is
a *bounded half-space*: only the connected part of the array that lies outside the plane and
crosses it inside the round window is removed, so parts of a spiral array that lie beyond
the same (infinite) plane deeper in the cochlea are never touched. Triangles that straddle
the plane are clipped exactly, vertices closer to the plane than a fraction of the local
edge length are snapped onto it first (no slivers), and the two planar faces created by the
cut, the cap annulus (cochlea | bone) and the cut disk (silicone | bone), are triangulated
anew with gmsh, boundary nodes fixed. Contacts that lie outside the plane, or closer to it
than a clearance, are merged into the silicone and reported as removed.

Before meshing, the soup is checked: every edge is used by at least two triangles, the
boundary of every body is closed and outward oriented, no two triangles that share no vertex
intersect (a grid broad phase and an exact segment/triangle narrow phase), and the array lies
inside the cochlea.

References
----------
.. [1] L. Mangado et al., "Automatic model generation framework for computational
   simulation of cochlear implantation", Ann. Biomed. Eng. 46 (2018), section 2.4.
.. [2] T. Möller, B. Trumbore, "Fast, minimum storage ray-triangle intersection",
   J. Graphics Tools 2 (1997).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConfigError, IntersectionError, MeshingError
from ..geometry.intersections import IntersectionReport, find_intersections
from ..geometry.surface import TriSurface, unique_edges, winding_numbers
from ..geometry.topology import vertex_components
from .cut import (
    CutElectrode,
    RoundWindow,
    box_surface,
    cut_electrode,
    round_window_plane,
    triangulate_cap,
)
from .soup import (
    BONE,
    COCHLEA,
    CONTACT_BASE,
    OUTSIDE,
    SILICONE,
    ElectrodeSurface,
    ModelSurfaces,
    SoupOptions,
    SurfaceSoup,
    body_name,
    on_grid,
)

__all__ = [
    "ElectrodeSurface",
    "ModelSurfaces",
    "SoupOptions",
    "IntersectionReport",
    "SurfaceSoup",
    "build_surface_soup",
    "find_intersections",
    "BONE",
    "COCHLEA",
    "SILICONE",
]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------
# soup assembly and checks
# --------------------------------------------------------------------------------------
def _oriented_along(points: np.ndarray, faces: np.ndarray, normal: np.ndarray) -> np.ndarray:
    a, b, c = (points[faces[:, i]] for i in range(3))
    flip = np.cross(b - a, c - a) @ normal < 0
    out = faces.copy()
    out[flip] = out[flip][:, ::-1]
    return out


def _check_closed(soup_faces: np.ndarray, sides: np.ndarray, instances: list[int]) -> None:
    """Every body's boundary, oriented outward, must use each directed edge exactly once
    and its reverse exactly once (closed, consistently oriented 2-manifold)."""
    for inst in instances:
        f = np.concatenate(
            [soup_faces[sides[:, 0] == inst], soup_faces[sides[:, 1] == inst][:, ::-1]]
        )
        if len(f) == 0:
            raise MeshingError(f"soup: body '{body_name(inst)}' has no boundary triangles")
        de = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        code = de[:, 0] * (int(de.max()) + 1) + de[:, 1]
        rcode = de[:, 1] * (int(de.max()) + 1) + de[:, 0]
        uniq, counts = np.unique(code, return_counts=True)
        n_dup = int((counts > 1).sum())
        n_open = int((~np.isin(code, rcode)).sum())
        if n_dup or n_open:
            raise MeshingError(
                f"soup: the boundary of body '{body_name(inst)}' is not a closed, "
                f"consistently oriented surface ({n_open} edges without a partner, {n_dup} "
                f"edges used twice in one direction): check face_bodies and the orientation"
            )


@dataclass(frozen=True)
class _CutStage:
    """The inputs on the 2^-30 mm grid and the array cut at the round-window plane.

    Attributes
    ----------
    cochlea : TriSurface
        The cochlear lumen, its points on the grid.
    electrode : ElectrodeSurface
        The array, its points on the grid.
    rw : RoundWindow
        The round-window plane of ``cochlea``.
    ring_xyz : (r, 3) float, mm
        The round-window ring projected onto the plane, on the grid.
    cut : CutElectrode
        The kept array, its points on the grid.
    """

    cochlea: TriSurface
    electrode: ElectrodeSurface
    rw: RoundWindow
    ring_xyz: np.ndarray
    cut: CutElectrode


@dataclass(frozen=True)
class _Cap:
    """The round-window cap: what replaces the round-window region of the cochlea.

    Attributes
    ----------
    cochlea_points : (n_c, 3) float, mm
        The cochlea's points, the ring moved onto the plane if the array was cut.
    wall_mask : (f,) bool
        Cochlea triangles kept (all but the round-window region if the array was cut).
    points : (p, 3) float, mm
        Nodes of the cap triangulation: the ring, every cut loop, then new nodes
        (:func:`~cimodel.volume.cut.triangulate_cap`); empty if there is no cut.
    triangles : list of (t, 3) int
        The annulus, then one disk per cut loop, indices into ``points``.
    n_loop_nodes : int
        Number of nodes of all cut loops.
    """

    cochlea_points: np.ndarray
    wall_mask: np.ndarray
    points: np.ndarray
    triangles: list[np.ndarray]
    n_loop_nodes: int


def _checked_options(model: ModelSurfaces, options: SoupOptions | None) -> SoupOptions:
    """The options to use, after checking the kinds of both arguments.

    Raises
    ------
    ConfigError
        If ``model`` is not a :class:`ModelSurfaces` or ``options`` not a
        :class:`SoupOptions` (or None).
    """
    if not isinstance(model, ModelSurfaces):
        raise ConfigError(f"model: expected ModelSurfaces, got {type(model).__name__}")
    opt = SoupOptions() if options is None else options
    if not isinstance(opt, SoupOptions):
        raise ConfigError(f"options: expected SoupOptions, got {type(opt).__name__}")
    return opt


def _grid_and_cut(model: ModelSurfaces, opt: SoupOptions) -> _CutStage:
    """Round the inputs to the grid, find the round-window plane and cut the array there.

    Parameters
    ----------
    model : ModelSurfaces
    opt : SoupOptions

    Returns
    -------
    _CutStage
    """
    # Inputs, the projected ring and the cut array on the 2^-30 mm grid (see on_grid): the
    # cap triangulation amplifies a last-bit difference of its boundary to about 1e-6 mm.
    cochlea = replace(model.cochlea, points=on_grid(model.cochlea.points))
    el = replace(model.electrode, points=on_grid(model.electrode.points))
    rw = round_window_plane(cochlea)
    c_pts = cochlea.points
    ring = rw.ring
    ring_xyz = on_grid(c_pts[ring] - ((c_pts[ring] - rw.point) @ rw.normal)[:, None] * rw.normal)
    cut = cut_electrode(el, rw, ring_xyz, opt)
    cut = replace(cut, points=on_grid(cut.points))
    return _CutStage(cochlea, el, rw, ring_xyz, cut)


def _round_window_cap(stage: _CutStage) -> _Cap:
    """Replace the round-window region by the cap annulus and the cut disks.

    Parameters
    ----------
    stage : _CutStage

    Returns
    -------
    _Cap
        Without a cut: the cochlea unchanged and no cap triangles.
    """
    c_pts = stage.cochlea.points.copy()
    wall_mask = np.ones(len(stage.cochlea.faces), dtype=bool)
    cap_pts = np.zeros((0, 3))
    cap_tris: list[np.ndarray] = []
    n_loop_nodes = 0
    cut = stage.cut
    if cut.cut:
        c_pts[stage.rw.ring] = stage.ring_xyz
        wall_mask[stage.rw.faces] = False
        cap_pts, cap_tris = triangulate_cap(stage.ring_xyz, [cut.points[lp] for lp in cut.loops])
        n_loop_nodes = sum(len(lp) for lp in cut.loops)
    return _Cap(c_pts, wall_mask, cap_pts, cap_tris, n_loop_nodes)


def _cap_index(stage: _CutStage, cap: _Cap) -> np.ndarray:
    """Soup vertex index of every cap node: ring -> cochlea, loops -> array, new -> appended.

    Returns
    -------
    (p,) int
        Indices into the merged points (cochlea, cut array, new cap nodes, box).
    """
    ring, cut = stage.rw.ring, stage.cut
    n_c, n_e = len(cap.cochlea_points), len(cut.points)
    n_loop_nodes = cap.n_loop_nodes
    cap_index = np.zeros(len(cap.points), dtype=np.int64)
    if cut.cut:
        cap_index[: len(ring)] = ring
        cap_index[len(ring) : len(ring) + n_loop_nodes] = n_c + np.concatenate(cut.loops)
        cap_index[len(ring) + n_loop_nodes :] = (
            n_c + n_e + np.arange(len(cap.points) - len(ring) - n_loop_nodes)
        )
    return cap_index


def _merge_surfaces(
    stage: _CutStage, cap: _Cap, opt: SoupOptions
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge cochlea, cut array, cap and bone box into one soup; drop unused vertices.

    Parameters
    ----------
    stage : _CutStage
    cap : _Cap
    opt : SoupOptions
        ``box_margin`` and ``bone_size`` (mm) of the bone box.

    Returns
    -------
    points : (n, 3) float, mm
        Used vertices: cochlea, array, new cap nodes, box (in that order), not yet on the
        grid.
    faces : (m, 3) int
        Triangles, oriented from ``sides[:, 0]`` to ``sides[:, 1]``.
    sides : (m, 2) int
        Body instances on either side of every triangle (inside, outside).
    """
    cochlea, el, rw, cut = stage.cochlea, stage.electrode, stage.rw, stage.cut
    ring, c_pts, wall_mask = rw.ring, cap.cochlea_points, cap.wall_mask
    n_c = len(c_pts)
    cap_index = _cap_index(stage, cap)
    new_cap = cap.points[len(ring) + cap.n_loop_nodes :] if cut.cut else np.zeros((0, 3))
    inner_pts = np.concatenate([c_pts, cut.points, new_cap])
    used_inner = np.concatenate([cochlea.faces[wall_mask].ravel(), n_c + cut.faces.ravel()])
    lo = inner_pts[np.unique(used_inner)].min(axis=0) - opt.box_margin
    hi = inner_pts[np.unique(used_inner)].max(axis=0) + opt.box_margin
    if opt.box_bounds is not None:
        want_lo, want_hi = (np.asarray(c, dtype=np.float64) for c in opt.box_bounds)
        if np.any(want_lo > lo) or np.any(want_hi < hi):
            raise ConfigError(f"box_bounds: expected a box holding the surfaces with the "
                              f"{opt.box_margin} mm margin, from {np.round(lo, 3).tolist()} to "
                              f"{np.round(hi, 3).tolist()} mm, got {opt.box_bounds}")
        lo, hi = want_lo, want_hi
    box_pts, box_tri = box_surface(lo, hi, opt.bone_size)
    n_inner = len(inner_pts)
    points = np.concatenate([inner_pts, box_pts])

    el_map = np.zeros(2 + el.n_contacts, dtype=np.int64)
    el_map[0], el_map[1] = COCHLEA, SILICONE
    el_map[2:] = CONTACT_BASE + np.arange(1, el.n_contacts + 1)
    faces_list = [cochlea.faces[wall_mask], n_c + cut.faces]
    sides_list = [np.tile([COCHLEA, BONE], (int(wall_mask.sum()), 1)), el_map[cut.bodies]]
    for i, tri in enumerate(cap.triangles):
        f = _oriented_along(points, cap_index[tri], rw.normal)
        faces_list.append(f)
        sides_list.append(np.tile([COCHLEA if i == 0 else SILICONE, BONE], (len(f), 1)))
    faces_list.append(n_inner + box_tri)
    sides_list.append(np.tile([BONE, OUTSIDE], (len(box_tri), 1)))
    faces = np.concatenate(faces_list)
    sides = np.concatenate(sides_list)
    # drop unused vertices (round-window interior, removed array part)
    used = np.zeros(len(points), dtype=bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    return points[used], remap[faces], sides


def _body_labels(
    sides: np.ndarray, el: ElectrodeSurface
) -> tuple[list[int], dict[int, int], tuple[int, ...]]:
    """The bodies of the soup, their labels and the channels left without a contact.

    Parameters
    ----------
    sides : (m, 2) int
        Body instances on either side of every soup triangle.
    el : ElectrodeSurface
        The array before the cut (its ``contact_channel``).

    Returns
    -------
    instances : list of int
        Body instances present, ascending (``OUTSIDE`` excluded).
    body_label : dict of int to int
        Label of every instance: bone, cochlea and silicone keep theirs, a contact gets
        ``3 + channel``.
    removed_channels : tuple of int
        Channels of the array without a contact left, ascending.

    Raises
    ------
    MeshingError
        If no contact is left.
    """
    instances = sorted(set(np.unique(sides).tolist()) - {OUTSIDE})
    body_label = {}
    for inst in instances:
        if inst >= CONTACT_BASE:
            body_label[inst] = 3 + int(el.contact_channel[inst - CONTACT_BASE - 1])
        else:
            body_label[inst] = inst
    kept_channels = {v - 3 for k, v in body_label.items() if k >= CONTACT_BASE}
    all_channels = set(el.contact_channel.tolist())
    removed_channels = tuple(sorted(all_channels - kept_channels))
    if not kept_channels:
        raise MeshingError("electrode: no contact is left inside the cochlea after the cut")
    return instances, body_label, removed_channels


def _check_conforming(faces: np.ndarray) -> None:
    """Every edge of the soup must be used by at least two triangles.

    Parameters
    ----------
    faces : (m, 3) int
        Soup triangles.

    Raises
    ------
    MeshingError
        If an edge is used by one triangle only.
    """
    _, counts, _ = unique_edges(faces)
    if np.any(counts < 2):
        raise MeshingError(
            f"soup: {int((counts < 2).sum())} edges are used by one triangle only: the "
            "surfaces are not conforming (an interface is not shared, or a surface is open)"
        )


def _check_intersections(
    points: np.ndarray, faces: np.ndarray, sides: np.ndarray
) -> IntersectionReport:
    """No two inner triangles of the soup that share no vertex may intersect.

    Parameters
    ----------
    points : (n, 3) float, mm
        Soup vertices.
    faces : (m, 3) int
        Soup triangles.
    sides : (m, 2) int
        Body instances on either side of every triangle; the box (``| outside``) is not
        checked.

    Returns
    -------
    IntersectionReport
        Its ``pairs`` index ``faces``.

    Raises
    ------
    IntersectionError
        If triangles intersect; ``kinds`` counts the pairs per pair of interfaces.
    """
    inner_faces = np.flatnonzero(sides[:, 1] != OUTSIDE)
    report = find_intersections(points, faces[inner_faces])
    report = IntersectionReport(
        report.n_triangles, report.n_candidates, inner_faces[report.pairs], report.seconds
    )
    if not report.ok:
        kinds: dict[str, int] = {}
        for pair in report.pairs.tolist():
            names = sorted("|".join(body_name(b) for b in sides[f]) for f in pair)
            key = " x ".join(names) if names[0] != names[1] else f"{names[0]} (itself)"
            kinds[key] = kinds.get(key, 0) + 1
        ranked = sorted(kinds.items(), key=lambda kv: (-kv[1], kv[0]))
        text = ", ".join(f"{k}: {v}" for k, v in ranked[:6])
        where = points[faces[report.pairs[0, 0]]].mean(axis=0)
        raise IntersectionError(
            f"soup: {len(report.pairs)} pairs of triangles intersect ({text}"
            f"{', ...' if len(ranked) > 6 else ''}), the first near "
            f"({where[0]:.3f}, {where[1]:.3f}, {where[2]:.3f}) mm; the input surfaces must "
            "neither cross each other nor themselves",
            kinds=kinds,
        )
    return report


def _check_containment(stage: _CutStage) -> None:
    """The cut array must lie inside the cochlea: test the deepest vertex of every part.

    Parameters
    ----------
    stage : _CutStage

    Raises
    ------
    MeshingError
        If the winding number of the cochlea at the deepest vertex of a connected part of
        the array is below 0.5.
    """
    cut, rw, cochlea = stage.cut, stage.rw, stage.cochlea
    e_edges, _, _ = unique_edges(cut.faces)
    used = np.zeros(len(cut.points), dtype=bool)
    used[cut.faces.ravel()] = True
    comp = vertex_components(len(cut.points), e_edges, used)
    depth = (cut.points - rw.point) @ rw.normal
    queries = []
    for cid in np.unique(comp[comp >= 0]):
        members = np.flatnonzero(comp == cid)
        queries.append(cut.points[members[np.argmin(depth[members])]])
    wn = winding_numbers(cochlea.points, cochlea.faces, np.asarray(queries))
    if np.any(wn < 0.5):
        raise MeshingError(
            f"electrode: {int((wn < 0.5).sum())} of {len(wn)} connected parts of the array "
            f"lie outside the cochlea (winding numbers {np.round(wn, 3).tolist()})"
        )


def _check_enclosed_volumes(soup: SurfaceSoup) -> None:
    """Every body must enclose a positive volume (its boundary oriented outward).

    Raises
    ------
    MeshingError
        If a body's enclosed volume is zero or negative.
    """
    vols = soup.enclosed_volumes()
    bad = {body_name(k): round(v, 6) for k, v in vols.items() if v <= 0}
    if bad:
        raise MeshingError(f"soup: bodies with non-positive enclosed volume {bad} (inverted?)")


def build_surface_soup(model: ModelSurfaces, options: SoupOptions | None = None) -> SurfaceSoup:
    """Build the closed, conforming, labelled triangle soup of the implanted cochlea.

    Steps: cut the array at the round-window plane (removing contacts that lie outside or
    too close, see :class:`SoupOptions`), triangulate the cap annulus and the cut disk,
    add the bone box, merge everything into one soup and check it.

    Parameters
    ----------
    model : ModelSurfaces
        The cochlea and the placed array.
    options : SoupOptions, optional
        Box, snapping, clearance and checks (defaults: :class:`SoupOptions`).

    Returns
    -------
    SurfaceSoup
        Bodies: bone (label 1), cochlea (2), silicone (3) and every kept contact
        (label ``3 + channel``).

    Raises
    ------
    MeshingError
        If the surfaces intersect, a body is not closed, the array crosses the round-window
        plane outside the round window, the array is not inside the cochlea, or no contact
        is left.
    ConfigError
        If ``model`` or ``options`` are of the wrong kind.

    Notes
    -----
    The paper (Mangado et al. 2018, section 2.4) removes the extra-cochlear array with a
    sphere at the base and remeshes the implant; here a bounded half-space cut at the
    round-window plane does the same with exact, sliver-free planar faces.

    The soup's coordinates are rounded to a binary grid of 2^-30 mm (about 1e-9 mm), so the
    same inputs give the same soup, bit for bit, in any process (see the comment there).
    """
    opt = _checked_options(model, options)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    stage = _grid_and_cut(model, opt)
    cut = stage.cut
    timings["cut"] = time.perf_counter() - t0

    t2 = time.perf_counter()
    cap = _round_window_cap(stage)
    timings["cap"] = time.perf_counter() - t2

    # merge: cochlea | electrode | new cap nodes | box
    t3 = time.perf_counter()
    points, faces, sides = _merge_surfaces(stage, cap, opt)
    instances, body_label, removed_channels = _body_labels(sides, stage.electrode)
    timings["merge"] = time.perf_counter() - t3

    points = on_grid(points)

    # checks: conformity, closed bodies, intersections
    t4 = time.perf_counter()
    _check_conforming(faces)
    _check_closed(faces, sides, instances)
    timings["topology_check"] = time.perf_counter() - t4
    report = None
    if opt.check_intersections:
        report = _check_intersections(points, faces, sides)
        timings["intersection_check"] = report.seconds
    # the array must lie inside the cochlea (checked after the intersections, which give
    # the more specific diagnosis)
    t1 = time.perf_counter()
    _check_containment(stage)
    timings["containment"] = time.perf_counter() - t1

    if cut.removed_contacts:
        logger.warning(
            "round-window cut removed contacts %s (channels without contact: %s)",
            list(cut.removed_contacts),
            list(removed_channels),
        )
    timings["total"] = time.perf_counter() - t0
    soup = SurfaceSoup(
        points=points,
        faces=faces,
        sides=sides,
        body_label=body_label,
        removed_contacts=cut.removed_contacts,
        removed_channels=removed_channels,
        cut=cut.cut,
        intersections=report,
        timings=timings,
    )
    _check_enclosed_volumes(soup)
    logger.info(
        "surface soup: %d points, %d triangles, %d bodies, cut=%s, %.2f s",
        len(points),
        len(faces),
        len(instances),
        cut.cut,
        timings["total"],
    )
    return soup
