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


@dataclass(frozen=True)
class _PlaneFrame:
    """The round-window plane with its ring in in-plane coordinates.

    Attributes
    ----------
    point : (3,) float, mm
        A point of the plane (the centroid of the round-window region).
    normal : (3,) float
        Outward unit normal of the plane.
    basis : (2, 3) float
        Orthonormal in-plane axes (:func:`~cimodel.geometry.planar.plane_basis`).
    ring2 : (r, 2) float, mm
        The round-window ring, projected onto the plane, in ``basis`` coordinates.
    """

    point: np.ndarray
    normal: np.ndarray
    basis: np.ndarray
    ring2: np.ndarray

    def in_ring(self, x: np.ndarray) -> np.ndarray:
        """Whether points of the plane lie inside the ring.

        Parameters
        ----------
        x : (k, 3) float, mm
            Points on (or near) the plane.

        Returns
        -------
        (k,) bool
        """
        return points_in_polygon((x - self.point) @ self.basis.T, self.ring2)


def _plane_crossings(
    pts: np.ndarray, edges: np.ndarray, d: np.ndarray, frame: _PlaneFrame
) -> tuple[np.ndarray, np.ndarray]:
    """Edges from a vertex in front of the plane to one on or behind it, and where they cross.

    Parameters
    ----------
    pts : (n, 3) float, mm
        Array vertices.
    edges : (e, 2) int
        Unique edges of the array surface.
    d : (n,) float, mm
        Signed distance of every vertex from the plane (> 0: outside the cochlea).
    frame : _PlaneFrame

    Returns
    -------
    crossing : (c, 2) int
        The edges with one vertex at ``d > 0`` and the other at ``d <= 0``.
    in_ring : (c,) bool
        Whether the edge crosses the plane inside the round-window ring.
    """
    pos = d > 0
    u, v = edges[:, 0], edges[:, 1]
    sel = (pos[u] & (d[v] <= 0)) | (pos[v] & (d[u] <= 0))
    e = edges[sel]
    du, dv = d[e[:, 0]], d[e[:, 1]]
    t = du / np.where(du - dv == 0, 1.0, du - dv)
    x = pts[e[:, 0]] + t[:, None] * (pts[e[:, 1]] - pts[e[:, 0]])
    return e, frame.in_ring(x)


def _exit_neighbourhood(
    pts: np.ndarray,
    edges: np.ndarray,
    d: np.ndarray,
    e_cross: np.ndarray,
    in_ring: np.ndarray,
    opt: SoupOptions,
) -> tuple[np.ndarray, float]:
    """The part of the array around its exit through the round window.

    The neighbourhood is every connected component of ``{d > -reach}`` that touches a
    crossing of the plane inside the ring, ``reach`` the larger of the snapping distance
    and the contact clearance.

    Parameters
    ----------
    pts : (n, 3) float, mm
        Array vertices.
    edges : (e, 2) int
        Unique edges of the array surface.
    d : (n,) float, mm
        Signed distance of every vertex from the plane.
    e_cross : (c, 2) int
        Edges crossing the plane (:func:`_plane_crossings`).
    in_ring : (c,) bool
        Whether each crossing lies inside the round-window ring.
    opt : SoupOptions
        ``snap_fraction`` and ``contact_clearance``.

    Returns
    -------
    near : (n,) bool
        Vertices of the neighbourhood.
    snap : float, mm
        Snapping distance: ``snap_fraction`` times the median length of the crossing edges.

    Raises
    ------
    MeshingError
        If the neighbourhood also crosses the plane outside the ring.
    """
    seg = pts[e_cross[in_ring, 0]] - pts[e_cross[in_ring, 1]]
    h = float(np.median(np.linalg.norm(seg, axis=1)))
    snap = opt.snap_fraction * h
    reach = max(snap, opt.contact_clearance)
    comp = vertex_components(len(pts), edges, d > -reach)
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
    return near, snap


def _vertices_to_snap(pts: np.ndarray, faces: np.ndarray, edges: np.ndarray, near: np.ndarray,
                      d: np.ndarray, snap: float, fraction: float) -> np.ndarray:
    """The vertices of the exit neighbourhood moved onto the plane.

    Those nearer to it than ``snap`` and than ``fraction`` times their shortest edge, so
    that no edge shrinks below ``1 - 2 * fraction`` of its length (``snap`` comes from the
    median crossing edge; where the carrier's triangles near the plane are smaller, a
    triangle across the plane had all three corners within it and lay in the plane after
    snapping: 1 patient in 50, and a depth shift of 0.03 mm moved it to the next
    triangle). Of a triangle that would still lie in the plane, the farthest corner stays.

    Parameters
    ----------
    pts : (n, 3) float, mm
    faces : (m, 3) int
    edges : (e, 2) int
        Unique edges of the array surface.
    near : (n,) bool
        Vertices of the exit neighbourhood.
    d : (n,) float, mm
        Signed distance of every vertex from the plane.
    snap : float, mm
    fraction : float
        ``snap_fraction``.

    Returns
    -------
    (n,) bool
    """
    length = np.linalg.norm(pts[edges[:, 0]] - pts[edges[:, 1]], axis=1)
    shortest = np.full(len(pts), np.inf)
    np.minimum.at(shortest, edges[:, 0], length)
    np.minimum.at(shortest, edges[:, 1], length)
    to_snap = near & (np.abs(d) < np.minimum(snap, fraction * shortest))
    for _ in range(len(faces)):
        flat = faces[to_snap[faces].all(axis=1)]
        far = flat[np.arange(len(flat)), np.argmax(np.abs(d[flat]), axis=1)]
        far = far[d[far] != 0]  # a triangle exactly in the plane is refused by _classify_faces
        if not len(far):
            break
        to_snap[far] = False
    return to_snap


def _merge_close_contacts(
    faces: np.ndarray,
    bodies: np.ndarray,
    touch: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Merge the contacts that touch the cut zone into the silicone.

    Parameters
    ----------
    faces : (m, 3) int
        Array triangles.
    bodies : (m, 2) int
        Electrode body ids on either side of every triangle; changed in place.
    touch : (n,) bool
        Vertices of the exit neighbourhood closer to the plane than the contact clearance.

    Returns
    -------
    faces : (m', 3) int
        The triangles, without those that now separate silicone from silicone.
    bodies : (m', 2) int
    removed : list of int
        Zero-based indices of the merged contacts, ascending.
    """
    fb_touch = touch[faces].any(axis=1)
    removed = sorted({int(b) - 1 for b in np.unique(bodies[fb_touch]) if b >= 2})
    if removed:
        for k in removed:
            bodies[bodies == k + 1] = SILICONE_BODY
        internal = bodies[:, 0] == bodies[:, 1]
        faces, bodies = faces[~internal], bodies[~internal]
    return faces, bodies, removed


def _classify_faces(
    faces: np.ndarray, bodies: np.ndarray, near: np.ndarray, d: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Classify the array triangles against the plane, after snapping.

    Parameters
    ----------
    faces : (m, 3) int
        Array triangles.
    bodies : (m, 2) int
        Electrode body ids on either side of every triangle.
    near : (n,) bool
        Vertices of the exit neighbourhood.
    d : (n,) float, mm
        Signed distance from the plane, 0 for the snapped vertices.

    Returns
    -------
    st : (m, 3) int
        State of every corner: +1 outside (to remove), 0 on the plane, -1 kept.
    drop : (m,) bool
        Triangles entirely outside (no kept corner).
    clip : (m,) bool
        Triangles with corners on both sides, to be clipped.

    Raises
    ------
    RoundWindowPlaneError
        If a triangle of the neighbourhood lies in the plane.
    MeshingError
        If a triangle that is removed or clipped is not silicone | outside.
    """
    outside = near & (d > 0)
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
    return st, drop, clip


def _clip_polygons(
    faces: np.ndarray, st: np.ndarray, pts: np.ndarray, d: np.ndarray, frame: _PlaneFrame
) -> tuple[list[list[int]], np.ndarray]:
    """Clip straddling triangles at the plane, keeping their inner part.

    Every crossed edge gets one new vertex, shared by the two triangles beside it, placed
    by linear interpolation of ``d`` and projected onto the plane.

    Parameters
    ----------
    faces : (k, 3) int
        The triangles to clip.
    st : (k, 3) int
        Their corner states (:func:`_classify_faces`).
    pts : (n, 3) float, mm
        Array vertices, after snapping.
    d : (n,) float, mm
        Signed distance from the plane, after snapping.
    frame : _PlaneFrame

    Returns
    -------
    polygons : list of list of int
        The kept part of every triangle (3 or 4 corners, in its order), indices into
        ``points``.
    points : (n + q, 3) float, mm
        ``pts`` followed by the ``q`` new vertices on the plane.
    """
    n = len(pts)
    new_pts: list[np.ndarray] = []
    edge_point: dict[tuple[int, int], int] = {}

    def cut_point(i: int, j: int) -> int:
        key = (i, j) if i < j else (j, i)
        if key not in edge_point:
            di, dj = d[i], d[j]
            x = pts[i] + (di / (di - dj)) * (pts[j] - pts[i])
            x -= ((x - frame.point) @ frame.normal) * frame.normal
            edge_point[key] = n + len(new_pts)
            new_pts.append(x)
        return edge_point[key]

    clipped = []
    for f, s in zip(faces.tolist(), st.tolist(), strict=True):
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
    return clipped, np.concatenate([pts, np.asarray(new_pts).reshape(-1, 3)])


def _triangulate_polygons(polygons: list[list[int]], points: np.ndarray) -> list[list[int]]:
    """Triangles of the clipped polygons; a quadrilateral is split along its better diagonal.

    Parameters
    ----------
    polygons : list of list of int
        Clipped triangles (:func:`_clip_polygons`), 3 or 4 corners each.
    points : (p, 3) float, mm
        Their vertices.

    Returns
    -------
    list of [int, int, int]
        The triangles, in the order of ``polygons``; of the two splits of a quadrilateral,
        the one whose worse triangle has the larger mean ratio.
    """
    tris = []
    for poly in polygons:
        if len(poly) == 3:
            tris.append(poly)
        elif len(poly) == 4:
            a, b, c, e = poly
            opt1 = [[a, b, c], [a, c, e]]
            opt2 = [[a, b, e], [b, c, e]]
            q1 = triangle_mean_ratio(points, np.asarray(opt1)).min()
            q2 = triangle_mean_ratio(points, np.asarray(opt2)).min()
            tris.extend(opt1 if q1 >= q2 else opt2)
        else:  # pragma: no cover - a clipped triangle has 3 or 4 corners
            raise MeshingError(f"electrode: clipping produced a {len(poly)}-gon")
    return tris


def _cut_loops(faces: np.ndarray, points: np.ndarray, frame: _PlaneFrame) -> list[np.ndarray]:
    """The boundary loops of the cut array, checked to lie on the plane inside the ring.

    Parameters
    ----------
    faces : (m, 3) int
        Triangles of the cut array.
    points : (p, 3) float, mm
        Its vertices.
    frame : _PlaneFrame

    Returns
    -------
    list of (l,) int
        Every boundary loop, ordered vertex indices into ``points``.

    Raises
    ------
    MeshingError
        If a loop lies off the plane (the array surface was open) or leaves the ring.
    """
    e2, c2, _ = unique_edges(faces)
    loops = edge_loops(e2[c2 == 1])
    for loop in loops:
        dev = np.abs((points[loop] - frame.point) @ frame.normal).max()
        if dev > 1e-9 * max(1.0, float(np.abs(points).max())):
            raise MeshingError(
                "electrode: the array surface is open away from the round-window cut "
                f"(a boundary loop lies {dev:.3g} mm off the plane)"
            )
        if not np.all(frame.in_ring(points[loop])):
            raise MeshingError("electrode: the round-window cut of the array leaves the ring")
    return loops


def cut_electrode(
    el: ElectrodeSurface,
    rw: RoundWindow,
    ring_xyz: np.ndarray,
    opt: SoupOptions,
) -> CutElectrode:
    """Remove the extra-cochlear part of the array at the round-window plane.

    Only the part connected to a crossing of the plane *inside* the round-window ring is
    removed (a bounded half-space cut). Vertices of that part closer to the plane than
    ``opt.snap_fraction`` times the crossing edge length are snapped onto it, contacts
    closer than ``opt.contact_clearance`` are merged into the silicone, triangles outside
    are dropped and those straddling the plane clipped exactly.

    Parameters
    ----------
    el : ElectrodeSurface
        The placed array.
    rw : RoundWindow
        The round-window plane (:func:`round_window_plane`).
    ring_xyz : (r, 3) float, mm
        The round-window ring, projected onto the plane.
    opt : SoupOptions
        ``plane_tolerance``, ``snap_fraction`` and ``contact_clearance``.

    Returns
    -------
    CutElectrode
        The kept array; ``cut`` is False (and the array unchanged) if it does not cross
        the plane inside the ring.

    Raises
    ------
    MeshingError
        If the round-window region is not flat, the array crosses the plane outside the
        ring, a non-silicone triangle reaches the cut or the cut leaves an open surface.
    RoundWindowPlaneError
        If a carrier triangle lies in the plane after snapping.
    """
    pts = el.points.copy()
    faces, bodies = el.faces, el.face_bodies.copy()
    d = (pts - rw.point) @ rw.normal
    edges, _, _ = unique_edges(faces)
    basis = plane_basis(rw.normal)
    frame = _PlaneFrame(rw.point, rw.normal, basis, (ring_xyz - rw.point) @ basis.T)
    e_cross, in_ring = _plane_crossings(pts, edges, d, frame)
    if not np.any(in_ring):
        return CutElectrode(pts, faces, bodies, [], (), False, 0)
    if rw.deviation > opt.plane_tolerance:
        raise MeshingError(
            f"cochlea: the 'round_window' region must be flat to cut the array there: its "
            f"vertices deviate up to {rw.deviation:.3g} mm from their plane, expected <= "
            f"plane_tolerance = {opt.plane_tolerance} mm"
        )
    near, snap = _exit_neighbourhood(pts, edges, d, e_cross, in_ring, opt)
    # snap near-plane vertices of the neighbourhood onto the plane
    to_snap = _vertices_to_snap(pts, faces, edges, near, d, snap, opt.snap_fraction)
    pts[to_snap] -= d[to_snap, None] * rw.normal
    d[to_snap] = 0.0
    # contacts in the neighbourhood and closer than the clearance are merged into silicone
    touch = near & (d > -opt.contact_clearance)
    faces, bodies, removed = _merge_close_contacts(faces, bodies, touch)
    st, drop, clip = _classify_faces(faces, bodies, near, d)
    keep_faces = [faces[~(drop | clip)]]
    keep_bodies = [bodies[~(drop | clip)]]
    clipped, all_pts = _clip_polygons(faces[clip], st[clip], pts, d, frame)
    tris = _triangulate_polygons(clipped, all_pts)
    if tris:
        keep_faces.append(np.asarray(tris, dtype=np.int64))
        keep_bodies.append(np.tile([SILICONE_BODY, OUTSIDE], (len(tris), 1)))
    faces = np.concatenate(keep_faces)
    bodies = np.concatenate(keep_bodies)
    loops = _cut_loops(faces, all_pts, frame)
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

