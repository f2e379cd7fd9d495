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
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .._validation import as_faces, as_points, check_positive, check_range
from ..errors import ConfigError, IntersectionError, MeshingError, RoundWindowPlaneError
from ..geometry.gmsh_session import gmsh_session
from ..geometry.intersections import IntersectionReport, find_intersections
from ..geometry.surface import TriSurface
from .mesh import LABEL_NAMES

_GRID_INV = 2.0**30  # inverse of the grid the soup's coordinates are rounded to, 1/mm


def _on_grid(points: np.ndarray) -> np.ndarray:
    """Coordinates rounded to a binary grid of 2^-30 mm (about 1e-9 mm), exactly.

    The same patient built in two processes can differ in the last bit of a coordinate
    (numpy's vectorised reductions depend on how an array happens to be aligned in memory),
    and the tetrahedral mesh would differ with it. A one-ulp difference (about 2e-15 mm at
    10 mm) carries a value across a grid boundary with a probability of about 2e-6, so the
    soup, and the mesh built from it in a fresh process, are the same bit for bit.
    """
    return np.round(points * _GRID_INV) / _GRID_INV

__all__ = [
    "ElectrodeSurface",
    "ModelSurfaces",
    "SoupOptions",
    "IntersectionReport",
    "SurfaceSoup",
    "build_surface_soup",
    "find_intersections",
    "remesh_surface",
    "triangle_quality",
    "BONE",
    "COCHLEA",
    "SILICONE",
]

logger = logging.getLogger(__name__)

#: Label ids of the three bulk bodies (see :data:`cimodel.volume.mesh.LABEL_NAMES`).
BONE, COCHLEA, SILICONE = 1, 2, 3
#: Number of stimulation channels; contact bodies get label ``3 + channel``.
N_CHANNELS = 12
#: Body-instance id of contact ``k`` in a :class:`SurfaceSoup` is ``_CONTACT_BASE + k``.
_CONTACT_BASE = 100
#: Body id "outside" in :class:`ElectrodeSurface` and in :class:`SurfaceSoup`.
OUTSIDE = 0
#: Body id of the silicone carrier in :class:`ElectrodeSurface`.
SILICONE_BODY = 1


# --------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, repr=False)
class ElectrodeSurface:
    """The electrode array as one conforming multi-body triangle surface.

    Every triangle separates two bodies. Body ids: ``0`` outside the array, ``1`` silicone
    carrier, ``1 + k`` contact ``k`` (``k = 1 .. n_contacts``, contact 1 most apical).
    Interfaces are shared: the contact/silicone interface is one set of triangles, and the
    outer face of a contact is part of the carrier surface.

    Attributes
    ----------
    points : (n, 3) float64, mm
        Vertex coordinates.
    faces : (m, 3) int64
        0-based vertex indices of each triangle.
    face_bodies : (m, 2) int64
        ``(body behind, body in front)`` of each triangle: the normal (right-hand rule on
        ``faces``) points away from the first body and into the second.
    contact_channel : (n_contacts,) int64
        Stimulation channel (1 .. 12) of each contact; both contacts of a paired channel
        get the label ``contact_<channel>``. Default: contact ``k`` is channel ``k``, which
        needs at most 12 contacts.
    """

    points: np.ndarray
    faces: np.ndarray
    face_bodies: np.ndarray
    contact_channel: np.ndarray | None = None

    def __post_init__(self) -> None:
        pts = as_points(self.points, "points")
        fcs = as_faces(self.faces, "faces", n_points=len(pts))
        fb = np.asarray(self.face_bodies)
        if fb.shape != (len(fcs), 2):
            raise ConfigError(
                f"face_bodies: expected shape ({len(fcs)}, 2) (two bodies per face), got {fb.shape}"
            )
        fb = as_faces(fb, "face_bodies", k=2)
        if np.any(fb[:, 0] == fb[:, 1]):
            i = int(np.flatnonzero(fb[:, 0] == fb[:, 1])[0])
            raise ConfigError(
                f"face_bodies: expected two different bodies per face, got {fb[i].tolist()} "
                f"at face {i}"
            )
        n_contacts = max(int(fb.max()) - 1, 0) if fb.size else 0
        if self.contact_channel is None:
            if n_contacts > N_CHANNELS:
                raise ConfigError(
                    f"contact_channel: needed for more than {N_CHANNELS} contacts, got None "
                    f"with {n_contacts} contacts"
                )
            channel = np.arange(1, n_contacts + 1, dtype=np.int64)
        else:
            channel = np.asarray(self.contact_channel).astype(np.int64).ravel()
            if len(channel) < n_contacts:
                raise ConfigError(
                    f"contact_channel: expected one channel per contact (>= {n_contacts} "
                    f"entries, the largest body id is {n_contacts + 1}), got {len(channel)}"
                )
            if channel.size and (channel.min() < 1 or channel.max() > N_CHANNELS):
                raise ConfigError(
                    f"contact_channel: expected channels in [1, {N_CHANNELS}], got "
                    f"[{channel.min()}, {channel.max()}]"
                )
        for a in (pts, fcs, fb, channel):
            a.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "faces", fcs)
        object.__setattr__(self, "face_bodies", fb)
        object.__setattr__(self, "contact_channel", channel)

    @property
    def n_contacts(self) -> int:
        """Number of contact bodies."""
        return len(self.contact_channel)

    def __repr__(self) -> str:
        return (
            f"ElectrodeSurface(points={len(self.points)}, faces={len(self.faces)}, "
            f"contacts={self.n_contacts})"
        )


@dataclass(frozen=True, repr=False)
class ModelSurfaces:
    """The discrete surfaces of one implanted cochlea, the input of the volume mesher.

    Attributes
    ----------
    cochlea : TriSurface
        Closed cochlear lumen (the fluid), outward normals, with the face region
        ``"round_window"``: the flat basal cap through which the array enters.
    electrode : ElectrodeSurface
        The array, already placed: inside the cochlea, its proximal part possibly leaving
        through the round-window cap.
    """

    cochlea: TriSurface
    electrode: ElectrodeSurface

    def __post_init__(self) -> None:
        if not isinstance(self.cochlea, TriSurface):
            raise ConfigError(f"cochlea: expected a TriSurface, got {type(self.cochlea).__name__}")
        if not isinstance(self.electrode, ElectrodeSurface):
            raise ConfigError(
                f"electrode: expected an ElectrodeSurface, got {type(self.electrode).__name__}"
            )
        rw = self.cochlea.regions.get("round_window")
        if rw is None or len(rw) == 0:
            raise ConfigError(
                "cochlea: expected a non-empty face region 'round_window' (the basal cap), "
                f"got regions {sorted(self.cochlea.regions)}"
            )

    def __repr__(self) -> str:
        return f"ModelSurfaces(cochlea={self.cochlea!r}, electrode={self.electrode!r})"


@dataclass(frozen=True)
class SoupOptions:
    """Options of :func:`build_surface_soup`.

    Parameters
    ----------
    box_margin : float, mm
        Margin of the bone box around the cochlea and the kept array (default 2 mm, which
        keeps the coarse box triangles well away from the fine inner surfaces).
    bone_size : float, mm
        Triangle size on the bone box (default 1 mm, the coarse far-bone element size).
    snap_fraction : float
        Array vertices closer to the round-window plane than ``snap_fraction`` times the
        local edge length are moved onto it before the cut, so that the clipped triangles
        have no slivers (default 0.3).
    contact_clearance : float, mm
        A contact with any vertex outside the round-window plane or closer to it than this
        is merged into the silicone and reported as removed (default 0.05 mm).
    plane_tolerance : float, mm
        The vertices of the round-window region may deviate this much from their
        least-squares plane; they are projected onto it when the array is cut (default 0.02).
    check_intersections : bool
        Run the triangle/triangle intersection check (default True; it takes about a second).
    """

    box_margin: float = 2.0
    bone_size: float = 1.0
    snap_fraction: float = 0.3
    contact_clearance: float = 0.05
    plane_tolerance: float = 0.02
    check_intersections: bool = True

    def __post_init__(self) -> None:
        check_positive(self.box_margin, "box_margin", unit="mm")
        check_positive(self.bone_size, "bone_size", unit="mm")
        check_range(self.snap_fraction, "snap_fraction", 0.0, 0.45)
        check_range(self.contact_clearance, "contact_clearance", 0.0, 10.0, unit="mm")
        check_positive(self.plane_tolerance, "plane_tolerance", unit="mm")


def _body_name(instance: int) -> str:
    if instance == OUTSIDE:
        return "outside"
    if instance >= _CONTACT_BASE:
        return f"contact {instance - _CONTACT_BASE}"
    return LABEL_NAMES[instance]


@dataclass(frozen=True, repr=False)
class SurfaceSoup:
    """A closed, conforming, labelled triangle soup: the input of the volume mesher.

    Attributes
    ----------
    points : (n, 3) float64, mm
    faces : (m, 3) int64
        0-based vertex indices.
    sides : (m, 2) int64
        Body instances ``(behind, in front)`` of every face: the normal points from the
        first into the second. Instances: 0 outside the box, 1 bone, 2 cochlea, 3 silicone,
        ``100 + k`` contact ``k``.
    body_label : Mapping[int, int]
        Label id (:data:`~cimodel.volume.mesh.LABEL_NAMES`) of every body instance.
    removed_contacts : tuple of int
        Contacts (1-based, 1 most apical) removed by the round-window cut.
    removed_channels : tuple of int
        Channels none of whose contacts is left (their label is absent from the model).
    cut : bool
        Whether the array crossed the round-window plane and was cut.
    intersections : IntersectionReport or None
        Result of the intersection check (None if it was switched off).
    timings : Mapping[str, float]
        Wall-clock seconds per stage.
    """

    points: np.ndarray
    faces: np.ndarray
    sides: np.ndarray
    body_label: Mapping[int, int]
    removed_contacts: tuple[int, ...] = ()
    removed_channels: tuple[int, ...] = ()
    cut: bool = False
    intersections: IntersectionReport | None = None
    timings: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        pts = as_points(self.points, "points")
        fcs = as_faces(self.faces, "faces", n_points=len(pts))
        sides = as_faces(self.sides, "sides", k=2)
        if len(sides) != len(fcs):
            raise ConfigError(f"sides: expected {len(fcs)} rows (one per face), got {len(sides)}")
        labels = {int(k): int(v) for k, v in dict(self.body_label).items()}
        missing = sorted(set(np.unique(sides).tolist()) - set(labels) - {OUTSIDE})
        if missing:
            raise ConfigError(f"body_label: no label for body instances {missing}")
        for a in (pts, fcs, sides):
            a.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "faces", fcs)
        object.__setattr__(self, "sides", sides)
        object.__setattr__(self, "body_label", MappingProxyType(labels))
        object.__setattr__(self, "timings", MappingProxyType(dict(self.timings)))

    def __repr__(self) -> str:
        return (
            f"SurfaceSoup(points={len(self.points)}, faces={len(self.faces)}, "
            f"bodies={len(self.body_label)}, removed_contacts={list(self.removed_contacts)})"
        )

    @property
    def instances(self) -> list[int]:
        """Body instances present (outside excluded), sorted."""
        return sorted(self.body_label)

    @property
    def labels(self) -> list[int]:
        """Label ids present, sorted."""
        return sorted(set(self.body_label.values()))

    def face_signed_volumes(self) -> np.ndarray:
        """Signed volume ``(m,)`` mm³ of the tetrahedron (origin, face) of every face."""
        a, b, c = (self.points[self.faces[:, i]] for i in range(3))
        return np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0

    def enclosed_volumes(self) -> dict[int, float]:
        """Volume (mm³) enclosed by the boundary of every body instance.

        Each face adds its signed volume to the body behind it and subtracts it from the
        body in front of it (divergence theorem on the oriented patches).
        """
        v = self.face_signed_volumes()
        out = {}
        for inst in self.instances:
            out[inst] = float(v[self.sides[:, 0] == inst].sum() - v[self.sides[:, 1] == inst].sum())
        return out

    def label_volumes(self) -> dict[int, float]:
        """Volume (mm³) enclosed by the surfaces of every label (instances summed)."""
        out: dict[int, float] = {}
        for inst, vol in self.enclosed_volumes().items():
            lab = self.body_label[inst]
            out[lab] = out.get(lab, 0.0) + vol
        return out

    def patches(self) -> dict[tuple[int, int], np.ndarray]:
        """Face indices of every interface ``(behind, in front)``, orientation normalised.

        Patches are keyed ``(a, b)`` with ``a > b``; faces are listed as they are, use
        :attr:`sides` to see whether one is flipped with respect to its key.
        """
        key = np.sort(self.sides, axis=1)[:, ::-1]
        code = key[:, 0] * 100_000 + key[:, 1]
        uniq, inv = np.unique(code, return_inverse=True)
        return {
            (int(u // 100_000), int(u % 100_000)): np.flatnonzero(inv == i)
            for i, u in enumerate(uniq)
        }


# --------------------------------------------------------------------------------------
# small geometric helpers
# --------------------------------------------------------------------------------------
def triangle_quality(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Shape quality ``4 sqrt(3) A / (l1² + l2² + l3²)`` of every triangle.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int

    Returns
    -------
    (m,) float
        1 for the equilateral triangle, 0 for a degenerate one.
    """
    a, b, c = (points[faces[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    l2 = ((b - a) ** 2).sum(1) + ((c - b) ** 2).sum(1) + ((a - c) ** 2).sum(1)
    return 4.0 * np.sqrt(3.0) * area / np.maximum(l2, 1e-300)


def _unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected edges ``(e, 2)``, use counts ``(e,)`` and the edge of every face corner."""
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    uniq, inv, counts = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    return uniq, counts, inv.reshape(-1, 3)


def _components(n: int, edges: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Connected-component id of every vertex in ``mask`` over ``edges`` (-1 elsewhere)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    keep = mask[edges[:, 0]] & mask[edges[:, 1]]
    e = edges[keep]
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    comp = comp.astype(np.int64)
    comp[~mask] = -1
    return comp


def _ordered_loops(edges: np.ndarray) -> list[np.ndarray]:
    """Split boundary edges ``(e, 2)`` into closed vertex loops; raise if they do not close."""
    nbrs: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        nbrs.setdefault(a, []).append(b)
        nbrs.setdefault(b, []).append(a)
    bad = [v for v, nb in nbrs.items() if len(nb) != 2]
    if bad:
        raise MeshingError(
            f"boundary loop: expected every boundary vertex to have 2 boundary edges, "
            f"{len(bad)} vertices have not (the cut or the round-window region is not a "
            f"simple closed curve)"
        )
    loops = []
    seen: set[int] = set()
    for start in sorted(nbrs):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        prev, cur = start, nbrs[start][0]
        while cur != start:
            loop.append(cur)
            seen.add(cur)
            a, b = nbrs[cur]
            prev, cur = cur, (b if a == prev else a)
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def _plane_basis(normal: np.ndarray) -> np.ndarray:
    """Two unit vectors ``(2, 3)`` spanning the plane orthogonal to ``normal``."""
    ref = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(normal, ref)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(normal, u)])


def _inside_polygon(pts2: np.ndarray, poly2: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test ``(k,) bool`` for 2D points against a closed polygon."""
    x, y = pts2[:, 0:1], pts2[:, 1:2]
    x0, y0 = poly2[:, 0][None, :], poly2[:, 1][None, :]
    x1, y1 = np.roll(poly2[:, 0], -1)[None, :], np.roll(poly2[:, 1], -1)[None, :]
    cond = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (np.count_nonzero(cond & (x < xc), axis=1) % 2) == 1


def _winding_numbers(points: np.ndarray, faces: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Generalised winding number ``(k,)`` of query points w.r.t. a closed oriented surface.

    Sum of the signed solid angles of the triangles (Van Oosterom & Strackee) over 4 pi:
    about 1 inside, 0 outside.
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


# --------------------------------------------------------------------------------------
# round-window plane and cut
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _RoundWindow:
    point: np.ndarray  # (3,) centroid of the region
    normal: np.ndarray  # (3,) outward unit normal
    faces: np.ndarray  # (k,) face indices of the region
    ring: np.ndarray  # (r,) ordered vertex indices of its boundary
    deviation: float  # max distance of the region's vertices from the plane


def _round_window(cochlea: TriSurface) -> _RoundWindow:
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
    edges, counts, _ = _unique_edges(fcs)
    loops = _ordered_loops(edges[counts == 1])
    if len(loops) != 1:
        raise MeshingError(
            f"cochlea: expected the 'round_window' region to be one disk with one boundary "
            f"loop, got {len(loops)} boundary loops"
        )
    return _RoundWindow(centroid, normal, rw, loops[0], deviation)


@dataclass(frozen=True)
class _CutElectrode:
    points: np.ndarray  # (n, 3) kept + new vertices
    faces: np.ndarray  # (m, 3)
    bodies: np.ndarray  # (m, 2) electrode body ids
    loops: list[np.ndarray]  # cut loops, vertex indices into points (ordered)
    removed_contacts: tuple[int, ...]
    cut: bool
    n_snapped: int


def _cut_electrode(
    el: ElectrodeSurface,
    rw: _RoundWindow,
    ring_xyz: np.ndarray,
    opt: SoupOptions,
) -> _CutElectrode:
    """Remove the extra-cochlear part of the array at the round-window plane.

    Only the part connected to a crossing of the plane *inside* the round-window ring is
    removed (a bounded half-space cut).
    """
    pts = el.points.copy()
    faces, bodies = el.faces, el.face_bodies.copy()
    n = len(pts)
    d = (pts - rw.point) @ rw.normal
    edges, _, _ = _unique_edges(faces)
    basis = _plane_basis(rw.normal)
    ring2 = (ring_xyz - rw.point) @ basis.T

    def crossings(dd: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Edges from a vertex in ``pos`` to a vertex with d <= 0, and where they cross."""
        u, v = edges[:, 0], edges[:, 1]
        sel = (pos[u] & (dd[v] <= 0)) | (pos[v] & (dd[u] <= 0))
        e = edges[sel]
        du, dv = dd[e[:, 0]], dd[e[:, 1]]
        t = du / np.where(du - dv == 0, 1.0, du - dv)
        x = pts[e[:, 0]] + t[:, None] * (pts[e[:, 1]] - pts[e[:, 0]])
        inside = _inside_polygon((x - rw.point) @ basis.T, ring2)
        return e, inside

    e_cross, in_ring = crossings(d, d > 0)
    if not np.any(in_ring):
        return _CutElectrode(pts, faces, bodies, [], (), False, 0)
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
    comp = _components(n, edges, d > -reach)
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
            q1 = triangle_quality(all_pts, np.asarray(opt1)).min()
            q2 = triangle_quality(all_pts, np.asarray(opt2)).min()
            tris.extend(opt1 if q1 >= q2 else opt2)
        else:  # pragma: no cover - a clipped triangle has 3 or 4 corners
            raise MeshingError(f"electrode: clipping produced a {len(poly)}-gon")
    if tris:
        keep_faces.append(np.asarray(tris, dtype=np.int64))
        keep_bodies.append(np.tile([SILICONE_BODY, OUTSIDE], (len(tris), 1)))
    faces = np.concatenate(keep_faces)
    bodies = np.concatenate(keep_bodies)
    e2, c2, _ = _unique_edges(faces)
    loops = _ordered_loops(e2[c2 == 1])
    for loop in loops:
        dev = np.abs((all_pts[loop] - rw.point) @ rw.normal).max()
        if dev > 1e-9 * max(1.0, float(np.abs(all_pts).max())):
            raise MeshingError(
                "electrode: the array surface is open away from the round-window cut "
                f"(a boundary loop lies {dev:.3g} mm off the plane)"
            )
        if not np.all(_inside_polygon((all_pts[loop] - rw.point) @ basis.T, ring2)):
            raise MeshingError("electrode: the round-window cut of the array leaves the ring")
    logger.debug(
        "round-window cut: %d vertices snapped, %d triangles clipped, %d loops, removed "
        "contacts %s",
        int(to_snap.sum()),
        int(clip.sum()),
        len(loops),
        removed,
    )
    return _CutElectrode(all_pts, faces, bodies, loops, tuple(removed), True, int(to_snap.sum()))


def _triangulate_cap(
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


def _box_surface(lo: np.ndarray, hi: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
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
            raise MeshingError(f"soup: body '{_body_name(inst)}' has no boundary triangles")
        de = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        code = de[:, 0] * (int(de.max()) + 1) + de[:, 1]
        rcode = de[:, 1] * (int(de.max()) + 1) + de[:, 0]
        uniq, counts = np.unique(code, return_counts=True)
        n_dup = int((counts > 1).sum())
        n_open = int((~np.isin(code, rcode)).sum())
        if n_dup or n_open:
            raise MeshingError(
                f"soup: the boundary of body '{_body_name(inst)}' is not a closed, "
                f"consistently oriented surface ({n_open} edges without a partner, {n_dup} "
                f"edges used twice in one direction): check face_bodies and the orientation"
            )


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
    if not isinstance(model, ModelSurfaces):
        raise ConfigError(f"model: expected ModelSurfaces, got {type(model).__name__}")
    opt = SoupOptions() if options is None else options
    if not isinstance(opt, SoupOptions):
        raise ConfigError(f"options: expected SoupOptions, got {type(opt).__name__}")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    # Inputs, the projected ring and the cut array on the 2^-30 mm grid (see _on_grid): the
    # cap triangulation amplifies a last-bit difference of its boundary to about 1e-6 mm.
    cochlea = replace(model.cochlea, points=_on_grid(model.cochlea.points))
    el = replace(model.electrode, points=_on_grid(model.electrode.points))
    rw = _round_window(cochlea)
    c_pts = cochlea.points.copy()
    ring = rw.ring
    ring_xyz = _on_grid(c_pts[ring] - ((c_pts[ring] - rw.point) @ rw.normal)[:, None] * rw.normal)
    cut = _cut_electrode(el, rw, ring_xyz, opt)
    cut = replace(cut, points=_on_grid(cut.points))
    timings["cut"] = time.perf_counter() - t0

    # cap: replace the round-window region by the annulus and the cut disks
    t2 = time.perf_counter()
    wall_mask = np.ones(len(cochlea.faces), dtype=bool)
    cap_pts = np.zeros((0, 3))
    cap_tris: list[np.ndarray] = []
    n_loop_nodes = 0
    if cut.cut:
        c_pts[ring] = ring_xyz
        wall_mask[rw.faces] = False
        cap_pts, cap_tris = _triangulate_cap(ring_xyz, [cut.points[lp] for lp in cut.loops])
        n_loop_nodes = sum(len(lp) for lp in cut.loops)
    timings["cap"] = time.perf_counter() - t2

    # merge: cochlea | electrode | new cap nodes | box
    t3 = time.perf_counter()
    n_c, n_e = len(c_pts), len(cut.points)
    cap_index = np.zeros(len(cap_pts), dtype=np.int64)
    if cut.cut:
        cap_index[: len(ring)] = ring
        cap_index[len(ring) : len(ring) + n_loop_nodes] = n_c + np.concatenate(cut.loops)
        cap_index[len(ring) + n_loop_nodes :] = (
            n_c + n_e + np.arange(len(cap_pts) - len(ring) - n_loop_nodes)
        )
    new_cap = cap_pts[len(ring) + n_loop_nodes :] if cut.cut else np.zeros((0, 3))
    inner_pts = np.concatenate([c_pts, cut.points, new_cap])
    used_inner = np.concatenate([cochlea.faces[wall_mask].ravel(), n_c + cut.faces.ravel()])
    lo = inner_pts[np.unique(used_inner)].min(axis=0) - opt.box_margin
    hi = inner_pts[np.unique(used_inner)].max(axis=0) + opt.box_margin
    box_pts, box_tri = _box_surface(lo, hi, opt.bone_size)
    n_inner = len(inner_pts)
    points = np.concatenate([inner_pts, box_pts])

    el_map = np.zeros(2 + el.n_contacts, dtype=np.int64)
    el_map[0], el_map[1] = COCHLEA, SILICONE
    el_map[2:] = _CONTACT_BASE + np.arange(1, el.n_contacts + 1)
    faces_list = [cochlea.faces[wall_mask], n_c + cut.faces]
    sides_list = [np.tile([COCHLEA, BONE], (int(wall_mask.sum()), 1)), el_map[cut.bodies]]
    for i, tri in enumerate(cap_tris):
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
    points, faces = points[used], remap[faces]

    instances = sorted(set(np.unique(sides).tolist()) - {OUTSIDE})
    body_label = {}
    for inst in instances:
        if inst >= _CONTACT_BASE:
            body_label[inst] = 3 + int(el.contact_channel[inst - _CONTACT_BASE - 1])
        else:
            body_label[inst] = inst
    kept_channels = {v - 3 for k, v in body_label.items() if k >= _CONTACT_BASE}
    all_channels = set(el.contact_channel.tolist())
    removed_channels = tuple(sorted(all_channels - kept_channels))
    if not kept_channels:
        raise MeshingError("electrode: no contact is left inside the cochlea after the cut")
    timings["merge"] = time.perf_counter() - t3

    points = _on_grid(points)

    # checks: conformity, closed bodies, intersections
    t4 = time.perf_counter()
    _, counts, _ = _unique_edges(faces)
    if np.any(counts < 2):
        raise MeshingError(
            f"soup: {int((counts < 2).sum())} edges are used by one triangle only: the "
            "surfaces are not conforming (an interface is not shared, or a surface is open)"
        )
    _check_closed(faces, sides, instances)
    timings["topology_check"] = time.perf_counter() - t4
    report = None
    if opt.check_intersections:
        inner_faces = np.flatnonzero(sides[:, 1] != OUTSIDE)
        report = find_intersections(points, faces[inner_faces])
        report = IntersectionReport(
            report.n_triangles, report.n_candidates, inner_faces[report.pairs], report.seconds
        )
        timings["intersection_check"] = report.seconds
        if not report.ok:
            kinds: dict[str, int] = {}
            for pair in report.pairs.tolist():
                names = sorted("|".join(_body_name(b) for b in sides[f]) for f in pair)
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
    # the array must lie inside the cochlea (checked after the intersections, which give
    # the more specific diagnosis): test the deepest vertex of every component
    t1 = time.perf_counter()
    e_edges, _, _ = _unique_edges(cut.faces)
    used = np.zeros(len(cut.points), dtype=bool)
    used[cut.faces.ravel()] = True
    comp = _components(len(cut.points), e_edges, used)
    depth = (cut.points - rw.point) @ rw.normal
    queries = []
    for cid in np.unique(comp[comp >= 0]):
        members = np.flatnonzero(comp == cid)
        queries.append(cut.points[members[np.argmin(depth[members])]])
    wn = _winding_numbers(cochlea.points, cochlea.faces, np.asarray(queries))
    if np.any(wn < 0.5):
        raise MeshingError(
            f"electrode: {int((wn < 0.5).sum())} of {len(wn)} connected parts of the array "
            f"lie outside the cochlea (winding numbers {np.round(wn, 3).tolist()})"
        )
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
    vols = soup.enclosed_volumes()
    bad = {_body_name(k): round(v, 6) for k, v in vols.items() if v <= 0}
    if bad:
        raise MeshingError(f"soup: bodies with non-positive enclosed volume {bad} (inverted?)")
    logger.info(
        "surface soup: %d points, %d triangles, %d bodies, cut=%s, %.2f s",
        len(points),
        len(faces),
        len(instances),
        cut.cut,
        timings["total"],
    )
    return soup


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
        If given and every triangle already has a quality (:func:`triangle_quality`) of at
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
    """
    if not isinstance(surface, TriSurface):
        raise ConfigError(f"surface: expected a TriSurface, got {type(surface).__name__}")
    h = check_positive(size, "size", unit="mm")
    angle = check_range(feature_angle, "feature_angle", 0.0, 180.0, unit="degrees")
    if keep_if_quality is not None:
        check_range(keep_if_quality, "keep_if_quality", 0.0, 1.0)
        if triangle_quality(surface.points, surface.faces).min() >= keep_if_quality:
            return surface
    t0 = time.perf_counter()
    pts, fcs = surface.points, surface.faces
    names = sorted(surface.regions)
    code = np.zeros(len(fcs), dtype=np.int64)
    for i, name in enumerate(names):
        code[surface.regions[name]] |= 1 << i
    edges, counts, corner_edge = _unique_edges(fcs)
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
    from scipy.spatial import cKDTree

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
        _, c2, _ = _unique_edges(faces)
        if not np.all(c2 == 2):
            raise MeshingError(
                f"remesh_surface: the remeshed surface of a closed input is not closed "
                f"({int((c2 != 2).sum())} edges not used twice)"
            )
    regions = {name: np.flatnonzero(fcode & (1 << i)) for i, name in enumerate(names)}
    out = TriSurface(points, faces, regions)
    q = triangle_quality(points, faces)
    logger.info(
        "remeshed surface: %d -> %d triangles at %.3g mm, quality min %.3f (was %.3f), %.2f s",
        len(fcs),
        len(faces),
        h,
        q.min(),
        triangle_quality(pts, fcs).min(),
        time.perf_counter() - t0,
    )
    return out
