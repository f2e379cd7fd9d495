"""The inputs and the output of the surface assembly: the implanted cochlea's surfaces.

:class:`ElectrodeSurface` (the array as one conforming multi-body surface) and
:class:`ModelSurfaces` (it, the cochlear lumen and the contact channels) go in;
:class:`SurfaceSoup`, one closed, conforming, labelled triangle soup, comes out of
:func:`~cimodel.volume.surfaces.build_surface_soup` and goes to the volume mesher.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .._validation import as_faces, as_points, check_positive, check_range, set_frozen
from ..errors import ConfigError
from ..geometry.intersections import IntersectionReport
from ..geometry.surface import TriSurface
from .mesh import label_name

_GRID_INV = 2.0**30  # inverse of the grid the soup's coordinates are rounded to, 1/mm


def on_grid(points: np.ndarray) -> np.ndarray:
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
    "SurfaceSoup",
    "BONE",
    "COCHLEA",
    "SILICONE",
    "OUTSIDE",
]

logger = logging.getLogger(__name__)

#: Label ids of the three bulk bodies (see :func:`cimodel.volume.mesh.model_label_names`).
BONE, COCHLEA, SILICONE = 1, 2, 3
#: Body-instance id of contact ``k`` in a :class:`SurfaceSoup` is ``CONTACT_BASE + k``.
CONTACT_BASE = 100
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
        Stimulation channel (>= 1, from the electrode design) of each contact; both
        contacts of a paired channel get the label ``contact_<channel>`` (label id
        ``3 + channel``). Default: contact ``k`` is channel ``k``.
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
            channel = np.arange(1, n_contacts + 1, dtype=np.int64)
        else:
            channel = np.asarray(self.contact_channel).astype(np.int64).ravel()
            if len(channel) < n_contacts:
                raise ConfigError(
                    f"contact_channel: expected one channel per contact (>= {n_contacts} "
                    f"entries, the largest body id is {n_contacts + 1}), got {len(channel)}"
                )
            if channel.size and channel.min() < 1:
                raise ConfigError(
                    f"contact_channel: expected channels >= 1, got [{channel.min()}, "
                    f"{channel.max()}]"
                )
        set_frozen(self, points=pts, faces=fcs, face_bodies=fb, contact_channel=channel)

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
    box_bounds : (2, 3) float, mm, optional
        The bone box's lower and upper corners, instead of the inner surfaces' bounds plus
        ``box_margin`` (which must still fit inside: the surfaces' bounds plus the margin
        within these). For comparisons at one box, as the grounded outer boundary's distance
        changes the monopolar impedances.
    """

    box_margin: float = 2.0
    bone_size: float = 1.0
    snap_fraction: float = 0.3
    contact_clearance: float = 0.05
    plane_tolerance: float = 0.02
    check_intersections: bool = True
    box_bounds: tuple | None = None

    def __post_init__(self) -> None:
        check_positive(self.box_margin, "box_margin", unit="mm")
        if self.box_bounds is not None:
            try:
                b = np.asarray(self.box_bounds, dtype=np.float64)
            except (TypeError, ValueError):  # ragged or not numbers
                b = None
            if b is None or b.shape != (2, 3) or not np.isfinite(b).all() or not np.all(b[1] > b[0]):
                raise ConfigError(f"box_bounds: expected (2, 3) finite mm, lower corner below the "
                                  f"upper, got {self.box_bounds!r}")
            object.__setattr__(self, "box_bounds", tuple(map(tuple, b.tolist())))
        check_positive(self.bone_size, "bone_size", unit="mm")
        check_range(self.snap_fraction, "snap_fraction", 0.0, 0.45)
        check_range(self.contact_clearance, "contact_clearance", 0.0, 10.0, unit="mm")
        check_positive(self.plane_tolerance, "plane_tolerance", unit="mm")


def body_name(instance: int) -> str:
    if instance == OUTSIDE:
        return "outside"
    if instance >= CONTACT_BASE:
        return f"contact {instance - CONTACT_BASE}"
    return label_name(instance)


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
        Label id of every body instance: 1 bone, 2 cochlea, 3 silicone, ``3 + k`` channel
        ``k`` (see :func:`~cimodel.volume.mesh.model_label_names`).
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
        set_frozen(self, points=pts, faces=fcs, sides=sides, body_label=labels,
                   timings=self.timings)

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

    @property
    def label_names(self) -> Mapping[int, str]:
        """Name of every label present: ``bone``, ``cochlea``, ``silicone``, ``contact_k``."""
        return MappingProxyType({lab: label_name(lab) for lab in self.labels})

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

