"""The round-window cut: the extra-cochlear part of the array removed at the round window.

See :mod:`cimodel.volume.surfaces` for where it sits in the assembly: triangles straddling
the plane are clipped exactly, vertices close to it snapped onto it, and the cap annulus
(cochlea | bone) and the cut disk (silicone | bone) triangulated anew with gmsh; also the
bone box's structured surface.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..errors import MeshingError, RoundWindowPlaneError
from ..geometry.gmsh_session import gmsh_session
from ..geometry.planar import plane_basis, points_in_polygon
from ..geometry.quality import triangle_mean_ratio
from ..geometry.surface import TriSurface, unique_edges
from ..geometry.topology import edge_loops, vertex_components
from .soup import (
    OUTSIDE,
    SILICONE_BODY,
    ElectrodeSurface,
    SoupOptions,
)

__all__ = ["RoundWindow", "round_window_plane", "CutElectrode", "cut_electrode", "triangulate_cap", "box_surface"]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------
# round-window plane and cut
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RoundWindow:
    point: np.ndarray  # (3,) centroid of the region
    normal: np.ndarray  # (3,) outward unit normal
    faces: np.ndarray  # (k,) face indices of the region
    ring: np.ndarray  # (r,) ordered vertex indices of its boundary
    deviation: float  # max distance of the region's vertices from the plane


def round_window_plane(cochlea: TriSurface) -> RoundWindow:
    rw = np.asarray(cochlea.regions["round_window"], dtype=np.int64)
    pts, fcs = cochlea.points, cochlea.faces[rw]
    a, b, c = (pts[fcs[:, i]] for i in range(3))
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normal = cross.sum(axis=0)
    if np.linalg.norm(normal) <= 1e-12 * max(area.sum(), 1e-300):
        raise MeshingError("cochlea: the 'round_window' region has no net normal (not a cap)")
    normal /= np.linalg.norm(normal)
    centroid = (area[:, None] * (a + b + c) / 3.0).sum(axis=0) / area.sum()
    verts = np.unique(fcs)
    deviation = float(np.abs((pts[verts] - centroid) @ normal).max())
    edges, counts, _ = unique_edges(fcs)
    loops = edge_loops(edges[counts == 1])
    if len(loops) != 1:
        raise MeshingError(
            f"cochlea: expected the 'round_window' region to be one disk with one boundary "
            f"loop, got {len(loops)} boundary loops"
        )
    return RoundWindow(centroid, normal, rw, loops[0], deviation)


@dataclass(frozen=True)
class CutElectrode:
    points: np.ndarray  # (n, 3) kept + new vertices
    faces: np.ndarray  # (m, 3)
    bodies: np.ndarray  # (m, 2) electrode body ids
    loops: list[np.ndarray]  # cut loops, vertex indices into points (ordered)
    removed_contacts: tuple[int, ...]
    cut: bool
    n_snapped: int


def cut_electrode(
    el: ElectrodeSurface,
    rw: RoundWindow,
    ring_xyz: np.ndarray,
    opt: SoupOptions,
) -> CutElectrode:
    """Remove the extra-cochlear part of the array at the round-window plane.

    Only the part connected to a crossing of the plane *inside* the round-window ring is
    removed (a bounded half-space cut).
    """
    pts = el.points.copy()
    faces, bodies = el.faces, el.face_bodies.copy()
    n = len(pts)
    d = (pts - rw.point) @ rw.normal
    edges, _, _ = unique_edges(faces)
    basis = plane_basis(rw.normal)
    ring2 = (ring_xyz - rw.point) @ basis.T

    def crossings(dd: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Edges from a vertex in ``pos`` to a vertex with d <= 0, and where they cross."""
        u, v = edges[:, 0], edges[:, 1]
        sel = (pos[u] & (dd[v] <= 0)) | (pos[v] & (dd[u] <= 0))
        e = edges[sel]
        du, dv = dd[e[:, 0]], dd[e[:, 1]]
        t = du / np.where(du - dv == 0, 1.0, du - dv)
        x = pts[e[:, 0]] + t[:, None] * (pts[e[:, 1]] - pts[e[:, 0]])
        inside = points_in_polygon((x - rw.point) @ basis.T, ring2)
        return e, inside

    e_cross, in_ring = crossings(d, d > 0)
    if not np.any(in_ring):
        return CutElectrode(pts, faces, bodies, [], (), False, 0)
    if rw.deviation > opt.plane_tolerance:
        raise MeshingError(
            f"cochlea: the 'round_window' region must be flat to cut the array there: its "
            f"vertices deviate up to {rw.deviation:.3g} mm from their plane, expected <= "
            f"plane_tolerance = {opt.plane_tolerance} mm"
        )
    seg = pts[e_cross[in_ring, 0]] - pts[e_cross[in_ring, 1]]
    h = float(np.median(np.linalg.norm(seg, axis=1)))
    snap = opt.snap_fraction * h
    reach = max(snap, opt.contact_clearance)
    # neighbourhood of the exit: components of {d > -reach} touching an in-ring crossing
    comp = vertex_components(n, edges, d > -reach)
    seeds = np.unique(e_cross[in_ring].ravel())
    seeds = seeds[d[seeds] > 0]
    exit_comps = np.unique(comp[seeds])
    near = np.isin(comp, exit_comps) & (comp >= 0)
    # every crossing of the plane by this neighbourhood must lie inside the ring
    bad = ~in_ring & near[e_cross].any(axis=1)
    if np.any(bad):
        raise MeshingError(
            "electrode: the array crosses the round-window plane partly outside the "
            f"round window ({int(bad.sum())} edges): it pierces the cochlear wall at the base"
        )
    # snap near-plane vertices of the neighbourhood onto the plane
    to_snap = near & (np.abs(d) < snap)
    pts[to_snap] -= d[to_snap, None] * rw.normal
    d[to_snap] = 0.0
    outside = near & (d > 0)
    # contacts in the neighbourhood and closer than the clearance are merged into silicone
    touch = near & (d > -opt.contact_clearance)
    fb_touch = touch[faces].any(axis=1)
    removed = sorted({int(b) - 1 for b in np.unique(bodies[fb_touch]) if b >= 2})
    if removed:
        for k in removed:
            bodies[bodies == k + 1] = SILICONE_BODY
        internal = bodies[:, 0] == bodies[:, 1]
        faces, bodies = faces[~internal], bodies[~internal]
    # classify corners: +1 outside (to remove), 0 on the plane, -1 kept
    state = np.where(outside, 1, np.where(near & (d == 0), 0, -1))
    st = state[faces]
    has_out = (st == 1).any(axis=1)
    has_in = (st == -1).any(axis=1)
    on_plane = (st == 0).all(axis=1)
    if np.any(on_plane & near[faces].all(axis=1)):
        raise RoundWindowPlaneError(
            "electrode: a carrier triangle lies in the round-window plane after snapping; "
            "lower snap_fraction"
        )
    drop = has_out & ~has_in
    clip = has_out & has_in
    if np.any(bodies[drop | clip] != [SILICONE_BODY, OUTSIDE]):
        raise MeshingError("electrode: a non-silicone triangle reaches the round-window cut")
    keep_faces = [faces[~(drop | clip)]]
    keep_bodies = [bodies[~(drop | clip)]]
    new_pts: list[np.ndarray] = []
    edge_point: dict[tuple[int, int], int] = {}

    def cut_point(i: int, j: int) -> int:
        key = (i, j) if i < j else (j, i)
        if key not in edge_point:
            di, dj = d[i], d[j]
            x = pts[i] + (di / (di - dj)) * (pts[j] - pts[i])
            x -= ((x - rw.point) @ rw.normal) * rw.normal
            edge_point[key] = n + len(new_pts)
            new_pts.append(x)
        return edge_point[key]

    clipped = []
    for f, s in zip(faces[clip].tolist(), st[clip].tolist(), strict=True):
        # rotate so that the corner list starts at a kept corner followed by the sequence
        r = s.index(-1)
        f = f[r:] + f[:r]
        s = s[r:] + s[:r]
        poly: list[int] = []
        for k in range(3):
            a, b = f[k], f[(k + 1) % 3]
            sa, sb = s[k], s[(k + 1) % 3]
            if sa <= 0:
                poly.append(a)
            if sa * sb < 0:
                poly.append(cut_point(a, b))
        clipped.append(poly)
    all_pts = np.concatenate([pts, np.asarray(new_pts).reshape(-1, 3)])
    tris = []
    for poly in clipped:
        if len(poly) == 3:
            tris.append(poly)
        elif len(poly) == 4:
            a, b, c, e = poly
            opt1 = [[a, b, c], [a, c, e]]
            opt2 = [[a, b, e], [b, c, e]]
            q1 = triangle_mean_ratio(all_pts, np.asarray(opt1)).min()
            q2 = triangle_mean_ratio(all_pts, np.asarray(opt2)).min()
            tris.extend(opt1 if q1 >= q2 else opt2)
        else:  # pragma: no cover - a clipped triangle has 3 or 4 corners
            raise MeshingError(f"electrode: clipping produced a {len(poly)}-gon")
    if tris:
        keep_faces.append(np.asarray(tris, dtype=np.int64))
        keep_bodies.append(np.tile([SILICONE_BODY, OUTSIDE], (len(tris), 1)))
    faces = np.concatenate(keep_faces)
    bodies = np.concatenate(keep_bodies)
    e2, c2, _ = unique_edges(faces)
    loops = edge_loops(e2[c2 == 1])
    for loop in loops:
        dev = np.abs((all_pts[loop] - rw.point) @ rw.normal).max()
        if dev > 1e-9 * max(1.0, float(np.abs(all_pts).max())):
            raise MeshingError(
                "electrode: the array surface is open away from the round-window cut "
                f"(a boundary loop lies {dev:.3g} mm off the plane)"
            )
        if not np.all(points_in_polygon((all_pts[loop] - rw.point) @ basis.T, ring2)):
            raise MeshingError("electrode: the round-window cut of the array leaves the ring")
    logger.debug(
        "round-window cut: %d vertices snapped, %d triangles clipped, %d loops, removed "
        "contacts %s",
        int(to_snap.sum()),
        int(clip.sum()),
        len(loops),
        removed,
    )
    return CutElectrode(all_pts, faces, bodies, loops, tuple(removed), True, int(to_snap.sum()))


def triangulate_cap(
    ring_xyz: np.ndarray, loops_xyz: list[np.ndarray]
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Triangulate the cap annulus (ring minus loops) and one disk per loop with gmsh.

    Boundary nodes are kept exactly (two-node transfinite lines); the local size at every
    loop node is the mean length of its two loop edges.

    Returns
    -------
    points : (p, 3) float
        All nodes: the ring, then every loop, then new interior nodes.
    triangles : list of (t, 3) int
        The annulus first, then one disk per loop, indices into ``points``.
    """
    loops_all = [ring_xyz, *loops_xyz]
    boundary = np.concatenate(loops_all)
    index = {tuple(x): i for i, x in enumerate(boundary.tolist())}
    if len(index) != len(boundary):
        raise MeshingError("cap: the ring and the cut loops share or repeat nodes")
    with gmsh_session("cimodel_cap", foreign=False) as (gmsh, set_option):
        geo = gmsh.model.geo
        curve_loops = []
        for xyz in loops_all:
            seg = np.linalg.norm(xyz - np.roll(xyz, -1, axis=0), axis=1)
            size = 0.5 * (seg + np.roll(seg, 1))
            tags = [
                geo.addPoint(*x, float(hx)) for x, hx in zip(xyz.tolist(), size, strict=True)
            ]
            lines = [geo.addLine(tags[i], tags[(i + 1) % len(tags)]) for i in range(len(tags))]
            for ln in lines:
                geo.mesh.setTransfiniteCurve(ln, 2)
            curve_loops.append(geo.addCurveLoop(lines))
        surfaces = [geo.addPlaneSurface(curve_loops)]
        surfaces += [geo.addPlaneSurface([cl]) for cl in curve_loops[1:]]
        geo.synchronize()
        set_option("Mesh.Algorithm", 6)
        set_option("Mesh.MeshSizeFromCurvature", 0)
        set_option("Mesh.MeshSizeExtendFromBoundary", 1)
        gmsh.model.mesh.generate(2)
        new_pts: list[list[float]] = []
        tri_out = []
        for s in surfaces:
            tags, coord, _ = gmsh.model.mesh.getNodes(2, s, includeBoundary=True)
            coord = np.asarray(coord).reshape(-1, 3)
            local = {}
            for t, x in zip(np.asarray(tags).tolist(), coord.tolist(), strict=True):
                key = tuple(x)
                if key not in index:
                    index[key] = len(boundary) + len(new_pts)
                    new_pts.append(x)
                local[t] = index[key]
            _, node_tags = gmsh.model.mesh.getElementsByType(2, s)
            tri = np.asarray(node_tags, dtype=np.int64).reshape(-1, 3)
            tri_out.append(np.vectorize(local.__getitem__, otypes=[np.int64])(tri))
    pts = np.concatenate([boundary, np.asarray(new_pts).reshape(-1, 3)])
    for tri in tri_out:
        if tri.size == 0:
            raise MeshingError("cap: gmsh produced no triangles for a round-window face")
    return pts, tri_out


def box_surface(lo: np.ndarray, hi: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Structured triangles ``(p, 3), (t, 3)`` on the box ``[lo, hi]``, outward normals."""
    axes = [
        np.linspace(lo[i], hi[i], max(2, int(np.ceil((hi[i] - lo[i]) / h)) + 1)) for i in range(3)
    ]
    pts_list, tri_list, off = [], [], 0
    for ax in range(3):
        u_ax, v_ax = [i for i in range(3) if i != ax]
        u, v = axes[u_ax], axes[v_ax]
        uu, vv = np.meshgrid(u, v, indexing="ij")
        for side, val in ((-1.0, lo[ax]), (1.0, hi[ax])):
            p = np.zeros((uu.size, 3))
            p[:, ax] = val
            p[:, u_ax] = uu.ravel()
            p[:, v_ax] = vv.ravel()
            nu, nv = len(u), len(v)
            ij = np.arange(nu * nv).reshape(nu, nv)
            a, b = ij[:-1, :-1].ravel(), ij[1:, :-1].ravel()
            c, e = ij[1:, 1:].ravel(), ij[:-1, 1:].ravel()
            t = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, e])]) + off
            pts_list.append(p)
            tri_list.append(t)
            off += len(p)
            normal = np.zeros(3)
            normal[ax] = side
            allp = np.concatenate(pts_list)
            tt = tri_list[-1]
            nrm = np.cross(allp[tt[:, 1]] - allp[tt[:, 0]], allp[tt[:, 2]] - allp[tt[:, 0]])
            flip = nrm @ normal < 0
            tt[flip] = tt[flip][:, ::-1]
    pts = np.concatenate(pts_list)
    tri = np.concatenate(tri_list)
    uniq, inv = np.unique(pts, axis=0, return_inverse=True)
    return uniq, inv.ravel()[tri]

