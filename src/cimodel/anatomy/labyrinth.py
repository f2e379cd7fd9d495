"""The synthetic bony labyrinth: cochlea, vestibule, three semicircular canals, one surface.

The cochlea comes from :func:`cimodel.anatomy.build_cochlea`; this module adds the vestibule
(an ellipsoid), the superior, posterior and lateral canals (tubes swept along circular arcs,
each with an ampulla at one end) and the common crus of the superior and posterior canals
(a capsule), and joins everything into one closed surface with a boolean union
(``manifold3d``, which guarantees an oriented 2-manifold without self-intersections). The
geometry is SYNTHETIC: sizes and angles are calibrated to published anatomy
(:mod:`cimodel.anatomy.labyrinth_priors`), the shape is not segmented from scans.

Two steps: :func:`labyrinth_parts` makes the part meshes (vestibule, crus, one tube per
canal with its ampulla) with a fixed vertex count and connectivity (:class:`LabyrinthResolution`)
and fixed landmark vertices, so a statistical shape model can be trained on them;
:func:`assemble_inner_ear` joins any such parts (the generator's or a shape model's) with the
cochlear lumen, computes the landmarks from the parts and checks the result.
:func:`build_inner_ear` does both.

Frame: the cochlea's consensus cochlear coordinate system (Verbist et al. 2010), a right ear:
z the modiolar axis to the apex, x through the round window, the round window facing -y.
The head is placed in it by one rotation, :func:`head_to_cochlear` (every number and its
source there): Deshpande et al. 2018 for the modiolar axis (6° below the horizontal, 52° from
the left-right axis, apex forward and lateral), an assumed roll (the round window faces as
laterally as the axis allows); the canal planes then follow Della Santina et al. 2005's mean
right-ear normals in Reid's frame. With these, the round window lies on the lower side of the
basal turn and faces backward and laterally, and the duct runs forward from it, as in life.

Placement rules (head directions, through :func:`head_to_cochlear` and
:func:`head_direction`; every constant named here is assumed and documented where defined):

* Vestibule: an ellipsoid with its long axis in the head's horizontal plane,
  :data:`VESTIBULE_YAW_DEG` from the anterior direction towards lateral, its width across it
  and its height superior-inferior (Gray 1918: ovoid, flattened transversely; Hou & Wang
  2013's axial length and width, coronal length). Its centre lies ``vestibule_offset_sup_mm``
  above, ``vestibule_offset_post_mm`` behind and ``vestibule_offset_med_mm`` medial of the
  round-window centre (assumed, see the priors). The generator's basal turn stands almost
  upright in front of it (the modiolar axis is nearly horizontal), so the vestibule sits
  well behind the round window, clear of the lumen.
* Hook (part ``hook``): the generator's duct ends in a flat cap without a hook, the scala
  vestibuli above the partition, the round window below it, and the vestibule beyond the
  round window. A tube of radius :data:`_HOOK_RADIUS_MM` joins them: it starts in the scala
  vestibuli just past the cap, rises out of the turn's inner wall (away from the round
  window) and bends into the vestibule's front, lower part (:func:`_hook`). It is the only
  contact with the lumen (checked: within ``_CONTACT_MM`` of the basal cap); it keeps
  ``_HOOK_RADIUS_MM + 0.05`` mm from every vertex of the basal cap, so the cap (and the round
  window in it) stays untouched, exposed and facing the middle ear (checked): the volume
  model's array enters through that cap, which must stay one plane.
* Oval window: on the vestibule's lateral wall at fractions :data:`_OVAL_WINDOW_AT` of its
  anterior and superior semi-axes, about 2 mm above and 2-3 mm behind the round window
  (the reference table has the round window below the footplate's midpoint: the model's
  window lies further back, the price of keeping the canals clear of the cochlea). Its
  landmark vertices are a fixed patch of the vestibule mesh, the footplate ellipse of the
  prior-mean length and width (Gong 2024) on the mean vestibule.
* Canal planes: unit normals with the parameters' mutual angles, rotated as near as possible
  (Kabsch) onto Della Santina 2005's mean right-ear normals (Table 1A) carried into the
  cochlear frame. At the prior means they are those normals to within a fraction of a
  degree: lateral canal 19.3° from the head's vertical, superior canal vertical and across
  the petrous ridge, posterior canal vertical and along it.
* Common crus: rises from the upper, back part of the vestibule (anchor ``crus_base``,
  moved towards the centre until its rounded end is buried) along the line where the
  superior and posterior planes meet, ``crus_length_mm`` beyond the wall.
* Superior and posterior canals: the major arc of the circle of their radius through the
  crus top and their ampulla anchor (moved into the plane, and towards the centre until
  buried), bulging up (superior) or back (posterior); ampulla at the vestibule end (Gray).
  Where the superior arc would come within :data:`_COCHLEA_CLEARANCE_MM` of the cochlea, its
  circle is moved back (:func:`_behind_cochlea`): it rises from the crus, arches over the
  vestibule and enters its roof.
* Lateral canal: the circle of its radius in its plane through the vestibule (near
  :data:`_LATERAL_AT`), bulging laterally, cut where it leaves the vestibule and extended
  inward until both ends are buried; the ampulla at the front end. Height and fore-aft
  position adapt to the draw (:data:`_LATERAL_HEIGHTS`, :data:`_LATERAL_SHIFTS_MM`): the
  first that clears the cochlea, the vertical canals and the posterior canal's loop (not
  linked with it) is taken.

A left ear is the mirror image in y of the right ear of the same seed (:func:`mirror_inner_ear`).

Placeable share: with the canals in their anatomical orientation and the adaptive placement
above, about 85-90 % of prior draws can be placed (measured over 200 draws for each of four
cochleae, see :func:`sample_inner_ear`); the rest are drawn again by :func:`sample_inner_ear`,
which records the count. The accepted parameters therefore follow the priors truncated to
placeable labyrinths.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, Mapping

import manifold3d
import numpy as np
from scipy.spatial import cKDTree

from .._validation import check_seed
from .._version import __version__
from ..errors import ConfigError, GeometryError
from ..geometry.curves import arc_length
from ..geometry.intersections import find_intersections
from ..geometry.surface import TriSurface
from ..geometry.topology import vertex_components
from .generator import Cochlea, build_cochlea, sample_cochlea
from .labyrinth_priors import LabyrinthParameters, sample_labyrinth_parameters

__all__ = [
    "ANCHORS",
    "CANALS",
    "DELLA_SANTINA_RIGHT_NORMALS",
    "INNER_EAR_LANDMARKS",
    "LABYRINTH_VOLUME_RANGE_MM3",
    "PART_NAMES",
    "InnerEar",
    "LabyrinthParts",
    "LabyrinthResolution",
    "assemble_inner_ear",
    "SHAPE_PARTS",
    "build_inner_ear",
    "check_labyrinth",
    "clip_labyrinth",
    "draw_generator_labyrinth",
    "draw_labyrinth",
    "head_direction",
    "head_to_cochlear",
    "labyrinth_parts",
    "labyrinth_rng",
    "measure_inner_ear",
    "mirror_inner_ear",
    "parts_from_points",
    "sample_inner_ear",
]

log = logging.getLogger(__name__)

CANALS = ("superior", "posterior", "lateral")

#: Landmarks every :class:`InnerEar` carries (name -> (k, 3) float, mm).
INNER_EAR_LANDMARKS = (
    "oval_window", "round_window", "vestibule_centre", "apex", "helicotrema", "modiolar_axis",
    "canal_superior", "canal_posterior", "canal_lateral",
)

#: Anchor points inside the vestibule, as fractions of its semi-axes (lateral, anterior,
#: superior in the head) from its centre. Assumed, after Gray 1918's description of where
#: each canal opens into the vestibule.
ANCHORS: Mapping[str, tuple[float, float, float]] = MappingProxyType({
    "crus_base": (0.0, -0.65, 0.2),           # upper, back part
    "superior_ampulla": (0.0, 0.1, 0.65),     # upper, front part (its lateral end, Gray)
    "posterior_ampulla": (0.0, -0.3, -0.5),   # lower, back part
})

#: Head direction (anterior, left, superior) to which each vertical canal's arch bulges from
#: the chord between its ends (assumed, after Gray 1918): the superior canal upward, the
#: posterior canal backward (right ear).
_BULGE = {"superior": (0.0, 0.0, 1.0), "posterior": (-1.0, -0.6, 0.3)}

#: Where the lateral canal's plane meets the vestibule: fractions (lateral, anterior,
#: superior) of its semi-axes (assumed: the upper part, Gray 1918), and how far (mm) the
#: circle's centre lies lateral of that point beyond its radius, tried in turn (negative: it
#: reaches medially past the point, so it opens twice into the vestibule; assumed).
_LATERAL_AT = (0.0, 0.1, -0.1)
_LATERAL_GAP_MM = (-0.9, -0.5, -1.3)

#: Heights (fractions of the vestibule's superior semi-axis) tried in turn for the lateral
#: canal's plane, from :data:`_LATERAL_AT` down and up, until its tube clears the vertical
#: canals (the placement adapts to the draw; assumed range).
_LATERAL_HEIGHTS = (0.0, -0.1, 0.1, -0.2, 0.2, -0.3, 0.3, -0.4)

#: Shifts (mm) along the lateral canal's forward direction tried in turn, nearest first.
_LATERAL_SHIFTS_MM = tuple(np.round(np.arange(-2.0, 3.01, 0.25), 2))

#: The duct from the scala vestibuli to the vestibule (:func:`_hook`; all assumed): its
#: radius (mm; the scala vestibuli is about 0.8-0.9 mm high at the cap), how far inside the
#: round window's plane it starts (mm, the first depth at which some rise clears the basal
#: cap: 0.5 mm serves most cochleae; shape-model instances with a lower scala vestibuli at
#: the cap need more), how far its control point lies above the start (mm, the first that
#: clears the basal cap), and its end in the vestibule (fractions lateral, anterior,
#: superior).
_HOOK_RADIUS_MM = 0.35

#: Least gap (mm) between a canal's tube and the front of the cochlea (assumed: bone).
_COCHLEA_CLEARANCE_MM = 0.05
_HOOK_DEPTH_MM = (0.5, 0.7, 0.9, 1.1)
_HOOK_RISE_MM = (2.5, 3.0, 3.5, 4.0, 4.5, 5.0)
_HOOK_END = (0.0, 0.6, -0.3)

#: The oval-window centre on the vestibule wall: fractions of the anterior and superior
#: semi-axes (assumed).
_OVAL_WINDOW_AT = (0.6, -0.45)

#: Angle (degrees) of the vestibule's long axis from the anterior direction, towards lateral,
#: in the head's horizontal plane (assumed: near the superior canal's plane, which runs
#: 37° from the anterior direction at Della Santina's mean normal, so that the crus at the
#: back and the superior ampulla at the front both fit in the thin vestibule).
VESTIBULE_YAW_DEG = 38.0

#: Largest distance (mm) from the basal cap's centre at which a part may touch the cochlear
#: lumen (the vestibule's opening into the basal turn; assumed).
_CONTACT_MM = 4.5

#: Documented range of the labyrinth volume (mm^3) the generator is held to. Naguib (RSNA
#: 2014, MRI, 50 ears) gives 500 ± 70 mm^3 for the whole inner ear including the fluid
#: signal, probably an overestimate; the parametric cochlea's lumen (40-70 mm^3) is smaller
#: than that study's 170 mm^3. Target: more than the cochlear lumen plus a vestibule of the
#: smallest prior size, less than the MRI mean plus 3 SD.
LABYRINTH_VOLUME_RANGE_MM3 = (60.0, 710.0)


# --------------------------------------------------------------------------- the object
@dataclass(frozen=True, repr=False)
class InnerEar:
    """One synthetic inner ear: the bony labyrinth as one closed surface, and its cochlea.

    Attributes
    ----------
    labyrinth : TriSurface
        Closed, 2-manifold, non-self-intersecting surface of the bony labyrinth (cochlear
        lumen, vestibule, three canals with ampullae, common crus), outward normals. Face
        regions: ``round_window`` (from the cochlea, unchanged), ``oval_window``, and the
        parts the faces come from: ``cochlea``, ``vestibule``, ``hook``, ``crus``,
        ``canal_superior``, ``canal_posterior``, ``canal_lateral``.
    cochlea : Cochlea
        The cochlea part, unchanged, in the same frame (mirrored for a left ear).
    landmarks : Mapping[str, (k, 3) float, mm]
        ``oval_window`` and ``round_window`` (centre, centre + outward unit normal),
        ``vestibule_centre`` (1, 3), ``apex`` (1, 3: the lumen point farthest along the
        modiolar axis), ``helicotrema`` (1, 3: end of the scala tympani centreline),
        ``modiolar_axis`` (k, 3), ``canal_superior`` / ``canal_posterior`` /
        ``canal_lateral`` (centre, centre + unit normal of the canal plane); also
        ``vestibule_axes`` (3, 3: unit long, width and height axes) and
        ``centreline_<canal>`` (k, 3: the canal's arc outside the vestibule).
    side : str
        ``"right"`` or ``"left"``.
    metadata : Mapping[str, Any]
        ``source`` (``"generator"``), ``synthetic`` (True), ``side``, ``parameters``
        (labyrinth), ``cochlea_parameters``, ``cimodel_version``.
    """

    labyrinth: TriSurface
    cochlea: Cochlea
    landmarks: Mapping[str, np.ndarray]
    side: str = "right"
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.side not in ("right", "left"):
            raise ConfigError(f"side: expected 'right' or 'left', got {self.side!r}")
        if not isinstance(self.labyrinth, TriSurface):
            raise ConfigError(f"labyrinth: expected a TriSurface, got {type(self.labyrinth).__name__}")
        if not isinstance(self.cochlea, Cochlea):
            raise ConfigError(f"cochlea: expected a Cochlea, got {type(self.cochlea).__name__}")
        lms = {}
        for name in INNER_EAR_LANDMARKS:
            if name not in self.landmarks:
                raise ConfigError(f"landmarks: missing {name!r}; expected all of {INNER_EAR_LANDMARKS}")
        for name, value in self.landmarks.items():
            arr = np.array(value, dtype=np.float64)
            if arr.ndim != 2 or arr.shape[1] != 3 or not np.isfinite(arr).all():
                raise ConfigError(f"landmarks[{name!r}]: expected finite (k, 3) floats, got shape {arr.shape}")
            arr.setflags(write=False)
            lms[name] = arr
        object.__setattr__(self, "landmarks", MappingProxyType(lms))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    def __repr__(self) -> str:
        return f"InnerEar(side={self.side!r}, labyrinth={self.labyrinth!r})"

    def plane(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Centre ``(3,)`` and unit normal ``(3,)`` of a two-point landmark (a window or a canal plane)."""
        pts = self.landmarks[name]
        n = pts[1] - pts[0]
        return pts[0].copy(), n / np.linalg.norm(n)


# --------------------------------------------------------------------------- orientation
#: Right-ear unit normals of the canal planes in Reid's stereotaxic frame (+X anterior,
#: +Y left, +Z superior): Della Santina et al. 2005, JARO 6:191, Table 1A (columns RA, RP,
#: RH; means over 22 subjects, renormalised). Rows: superior (anterior), posterior, lateral
#: (horizontal) canal.
DELLA_SANTINA_RIGHT_NORMALS = np.array([
    [-0.58905, -0.78928, -0.17334],
    [-0.69248, 0.66561, -0.27826],
    [-0.32891, 0.03566, 0.94369],
])

#: Orientation of the modiolar axis in the head (degrees): the basal-turn plane is tilted
#: 84° (79-89) to the Frankfort plane and rotated 52° to the midsagittal plane (Deshpande
#: et al. 2018, Surg Radiol Anat 40:697, abstract). Read as: the axis (the plane's normal)
#: makes 90 - 84 = 6° with the horizontal plane and 52° with the left-right axis.
COCHLEA_TILT_TO_FRANKFORT_DEG = 84.0
COCHLEA_ROTATION_TO_SAGITTAL_DEG = 52.0

#: Roll of the cochlea about its axis (degrees, assumed): 0 puts the round window at the
#: lowest point of the basal turn, facing as laterally as the axis allows; positive values
#: move it backward and laterally round the turn.
ROUND_WINDOW_ROLL_DEG = 0.0


def head_to_cochlear() -> np.ndarray:
    """Rotation from the head (Reid's frame) to the cochlear frame of a right ear.

    Head frame: Reid's stereotaxic frame of Della Santina et al. 2005 (+X anterior, +Y
    left = medial for a right ear, +Z superior). Numbers and their sources:

    * the modiolar axis (cochlear +z, base to apex) makes 90 - 84 = 6° with the horizontal
      plane: Deshpande et al. 2018 (Surg Radiol Anat 40:697, abstract: basal turn 84°
      (79-89) to the Frankfort plane); the Frankfort plane is taken as Reid's horizontal
      plane (they differ by a few degrees: assumed);
    * it makes 52° with the left-right axis: Deshpande 2018 (basal turn rotated 52° to the
      sagittal plane; the angle between the planes is taken as the angle between the axis
      and the sagittal plane's normal: our reading of the abstract);
    * the apex is the forward, lateral and lower end of the axis: assumed, after the
      textbook "apex directed forward, laterally and a little downward" (Gray 1918);
    * the roll about the axis: assumed (:data:`ROUND_WINDOW_ROLL_DEG` = 0): the round window
      (facing cochlear -y) faces as laterally as the axis allows, its outward normal being
      the lateral direction projected perpendicular to the axis; the round window (cochlear
      +x from the axis) then lies on the lower side of the basal turn and faces backward and
      laterally, and the duct runs forward from it.

    Returns
    -------
    (3, 3) float
        ``R`` with rows the cochlear x, y, z axes in head coordinates: a head vector ``v``
        is ``R @ v`` in the cochlear frame, a cochlear vector ``w`` is ``R.T @ w`` in the head.
    """
    el = math.radians(90.0 - COCHLEA_TILT_TO_FRANKFORT_DEG)
    az = math.radians(COCHLEA_ROTATION_TO_SAGITTAL_DEG)
    lat_c, down = math.cos(az), math.sin(el)
    z = np.array([math.sqrt(1.0 - lat_c ** 2 - down ** 2), -lat_c, -down])
    lateral = np.array([0.0, -1.0, 0.0])
    rw = lateral - (lateral @ z) * z
    y0 = -rw / np.linalg.norm(rw)
    x0 = np.cross(y0, z)
    b = math.radians(ROUND_WINDOW_ROLL_DEG)
    x = math.cos(b) * x0 - math.sin(b) * y0
    y = math.sin(b) * x0 + math.cos(b) * y0
    return np.array([x, y, z])


def _head(v) -> np.ndarray:
    """Head vector(s) ``(..., 3)`` in the cochlear frame (right ear)."""
    return np.asarray(v, dtype=np.float64) @ head_to_cochlear().T


_HEAD_DIRECTIONS = {"anterior": (1.0, 0.0, 0.0), "posterior": (-1.0, 0.0, 0.0),
                    "medial": (0.0, 1.0, 0.0), "lateral": (0.0, -1.0, 0.0),
                    "superior": (0.0, 0.0, 1.0), "inferior": (0.0, 0.0, -1.0)}


def head_direction(name: str, side: str = "right") -> np.ndarray:
    """Unit head direction ``(3,)`` in the cochlear frame of an ear.

    Parameters
    ----------
    name : {"anterior", "posterior", "medial", "lateral", "superior", "inferior"}
    side : {"right", "left"}
        A left ear's frame is the mirror image in y of the right ear's.
    """
    if name not in _HEAD_DIRECTIONS:
        raise ConfigError(f"name: expected one of {sorted(_HEAD_DIRECTIONS)}, got {name!r}")
    if side not in ("right", "left"):
        raise ConfigError(f"side: expected 'right' or 'left', got {side!r}")
    d = _head(_HEAD_DIRECTIONS[name])
    return d * np.array([1.0, -1.0, 1.0]) if side == "left" else d


# --------------------------------------------------------------------------- resolution
@dataclass(frozen=True)
class LabyrinthResolution:
    """Vertex counts of the labyrinth parts, the same for every parameter set.

    The defaults give edges of about 0.1-0.2 mm at the prior means (vestibule 0.19-0.2 mm,
    canal tubes 0.1-0.12 mm around and 0.12-0.17 mm along, ampullae 0.21-0.25 mm around).

    Attributes
    ----------
    vestibule_sections : int
        Sections along the vestibule's long axis, poles excluded (odd, so one section is its
        equator).
    vestibule_profile : int
        Points around each vestibule section (a multiple of 4).
    canal_sections : Mapping-like tuple of int
        Sections along the superior, posterior and lateral canal arcs.
    canal_profile : int
        Points around each canal or crus section.
    end_rings : int
        Rings of each hemispherical tube end (pole excluded).
    crus_sections : int
        Sections along the common crus.
    hook_sections : int
        Sections along the duct joining the scala vestibuli to the vestibule.
    """

    vestibule_sections: int = 45
    vestibule_profile: int = 64
    canal_sections: tuple[int, int, int] = (110, 110, 90)
    canal_profile: int = 28
    end_rings: int = 5
    crus_sections: int = 16
    hook_sections: int = 28

    def __post_init__(self) -> None:
        checks = {"vestibule_sections": (self.vestibule_sections, 9),
                  "vestibule_profile": (self.vestibule_profile, 8),
                  "canal_profile": (self.canal_profile, 8), "end_rings": (self.end_rings, 1),
                  "crus_sections": (self.crus_sections, 2),
                  "hook_sections": (self.hook_sections, 4)}
        for name, (v, lo) in checks.items():
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ConfigError(f"LabyrinthResolution.{name}: expected an integer >= {lo}, got {v!r}")
        if self.vestibule_sections % 2 != 1 or self.vestibule_profile % 4 != 0:
            raise ConfigError("LabyrinthResolution.vestibule_sections / vestibule_profile: expected "
                              f"an odd count and a multiple of 4, got {self.vestibule_sections!r}, "
                              f"{self.vestibule_profile!r}")
        if len(self.canal_sections) != 3 or any(
                isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 8
                for v in self.canal_sections):
            raise ConfigError(f"LabyrinthResolution.canal_sections: expected three integers >= 8, "
                              f"got {self.canal_sections!r}")


# --------------------------------------------------------------------------- meshing parts
def _sweep(centre: np.ndarray, u: np.ndarray, v: np.ndarray, su: np.ndarray, sv: np.ndarray,
           m: int, pole_start: np.ndarray, pole_end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed surface of elliptic sections swept along a path, with a pole vertex at each end.

    Parameters
    ----------
    centre, u, v : (n, 3) float
        Section centres and the unit axes of each section.
    su, sv : (n,) float, mm
        Semi-axes of each section along ``u`` and ``v``.
    m : int
        Points per section.
    pole_start, pole_end : (3,) float
        The two end vertices.

    Returns
    -------
    points : (n*m + 2, 3) float, faces : (2*n*m, 3) int, outward (positive volume). Vertex
    ``i*m + j`` is point ``j`` of section ``i``; the poles are the last two vertices. The
    face order depends only on ``n`` and ``m`` up to one global flip, which is fixed for a
    given sweep direction (the handedness of ``u``, ``v`` and the path).
    """
    n = len(centre)
    phi = 2.0 * np.pi * np.arange(m) / m
    rings = (centre[:, None, :] + (su[:, None] * np.cos(phi))[:, :, None] * u[:, None, :]
             + (sv[:, None] * np.sin(phi))[:, :, None] * v[:, None, :])
    pts = np.concatenate([rings.reshape(-1, 3), pole_start[None], pole_end[None]])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(m), indexing="ij")
    a = (i * m + j).ravel()
    b = (i * m + (j + 1) % m).ravel()
    c = ((i + 1) * m + (j + 1) % m).ravel()
    d = ((i + 1) * m + j).ravel()
    jj = np.arange(m)
    ps, pe = n * m, n * m + 1
    faces = np.concatenate([
        np.stack([a, d, c], 1), np.stack([a, c, b], 1),
        np.stack([np.full(m, ps), jj, (jj + 1) % m], 1),
        np.stack([np.full(m, pe), (n - 1) * m + (jj + 1) % m, (n - 1) * m + jj], 1),
    ]).astype(np.int64)
    tri = pts[faces]
    if np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() < 0:
        faces = faces[:, ::-1]
    return pts, np.ascontiguousarray(faces)


def _ellipsoid(centre: np.ndarray, axes: np.ndarray, semi: np.ndarray, res: LabyrinthResolution
               ) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoid ``centre (3,)``, unit axes rows ``axes (3, 3)``, semi-axes ``semi (3,)``; the
    sweep runs along the first axis with ``res.vestibule_sections`` sections."""
    a1, a2, a3 = semi
    n = res.vestibule_sections
    psi = np.linspace(0.0, np.pi, n + 2)[1:-1]
    c = centre - np.cos(psi)[:, None] * a1 * axes[0]
    s = np.sin(psi)
    ones = np.ones((n, 1))
    return _sweep(c, ones * axes[1], ones * axes[2], a2 * s, a3 * s, res.vestibule_profile,
                  centre - a1 * axes[0], centre + a1 * axes[0])


def _tube(path: np.ndarray, normal: np.ndarray, radius: np.ndarray, res: LabyrinthResolution
          ) -> tuple[np.ndarray, np.ndarray]:
    """A tube of circular sections along a planar path ``(n, 3)`` in the plane of unit
    ``normal (3,)``, radius ``(n,)`` mm, with hemispherical ends of ``res.end_rings`` rings.
    Section ``k + i`` (``k = res.end_rings``) is centred on ``path[i]``."""
    tang = np.gradient(path, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    side = np.cross(tang, normal)
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    k = res.end_rings + 1
    psi = np.pi / 2 * (1.0 - np.arange(1, k) / k)  # hemisphere rings, outer to inner
    r0, r1 = radius[0], radius[-1]
    start = path[0] - (r0 * np.cos(psi))[::-1, None] * tang[0]
    end = path[-1] + (r1 * np.cos(psi))[:, None] * tang[-1]
    centre = np.concatenate([start, path, end])
    rad = np.concatenate([(r0 * np.sin(psi))[::-1], radius, r1 * np.sin(psi)])
    u = np.concatenate([np.repeat(side[:1], k - 1, 0), side, np.repeat(side[-1:], k - 1, 0)])
    nn = np.repeat(normal[None], len(centre), 0)
    return _sweep(centre, u, nn, rad, rad, res.canal_profile,
                  path[0] - r0 * tang[0], path[-1] + r1 * tang[-1])


# --------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class _Vestibule:
    centre: np.ndarray  # (3,)
    axes: np.ndarray    # (3, 3) rows: long (anterior), width (lateral), height (superior), cochlear frame
    semi: np.ndarray    # (3,)

    def local(self, frac: tuple[float, float, float]) -> np.ndarray:
        """A point from fractions (lateral, anterior, superior) of the semi-axes."""
        lat, ant, sup = frac
        return (self.centre + ant * self.semi[0] * self.axes[0] + lat * self.semi[1] * self.axes[1]
                + sup * self.semi[2] * self.axes[2])

    def level(self, pts: np.ndarray) -> np.ndarray:
        """Implicit function (< 1 inside) of points ``(n, 3)``."""
        q = (np.asarray(pts) - self.centre) @ self.axes.T / self.semi
        return np.sqrt((q ** 2).sum(axis=-1))


def _place_vestibule(cochlea: Cochlea, p: LabyrinthParameters) -> _Vestibule:
    """The vestibule above, behind and medial of the round window, axes along the head's."""
    yaw = math.radians(VESTIBULE_YAW_DEG)
    axes = _head([[math.cos(yaw), -math.sin(yaw), 0.0], [-math.sin(yaw), -math.cos(yaw), 0.0],
                  [0.0, 0.0, 1.0]])  # long (forward, lateral), width (lateral, back), superior
    semi = np.array([p.vestibule_length_mm, p.vestibule_width_mm, p.vestibule_height_mm]) / 2
    offset = _head([-p.vestibule_offset_post_mm, p.vestibule_offset_med_mm, p.vestibule_offset_sup_mm])
    return _Vestibule(cochlea.round_window_centre + offset, axes, semi)


def _canal_normals(p: LabyrinthParameters) -> np.ndarray:
    """Unit normals ``(3, 3)`` (superior, posterior, lateral; cochlear frame) with the
    parameters' mutual angles, rotated as near as possible (Kabsch) onto Della Santina's mean
    right-ear normals (:data:`DELLA_SANTINA_RIGHT_NORMALS`) carried into the cochlear frame."""
    nominal = _head(DELLA_SANTINA_RIGHT_NORMALS)
    c12, c13, c23 = (math.cos(math.radians(a)) for a in (
        p.angle_superior_posterior_deg, p.angle_superior_lateral_deg, p.angle_lateral_posterior_deg))
    s12 = math.sqrt(1.0 - c12 ** 2)
    y3 = (c23 - c13 * c12) / s12
    hand = float(np.sign(np.linalg.det(nominal)))
    n = np.array([[1.0, 0.0, 0.0], [c12, s12, 0.0],
                  [c13, y3, hand * math.sqrt(1.0 - c13 ** 2 - y3 ** 2)]])
    h = n.T @ nominal
    uu, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ uu.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ uu.T
    return n @ rot.T


def _canal_profile(path: np.ndarray, lumen: float, ampulla: float, ves: _Vestibule,
                   name: str) -> np.ndarray:
    """Radius ``(n,)`` along a canal ``path (n, 3)`` whose last point is in the vestibule: the
    lumen radius with a smooth ampulla bulge just outside the vestibule wall."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    outside = np.flatnonzero(ves.level(path) >= 1.0)
    if len(outside) == 0 or ves.level(path[-1]) >= 1.0:
        raise GeometryError(f"canal_{name}: its ampullated end does not lie in the vestibule")
    s_c = s[outside[-1]] - 0.5 * ampulla
    t = np.clip((s - s_c) / (1.6 * ampulla), -1.0, 1.0)
    return lumen + (ampulla - lumen) * np.cos(0.5 * np.pi * t) ** 2


def _check_buried(centre: np.ndarray, radius: float, ves: _Vestibule, what: str) -> None:
    """Raise unless a ball of ``radius`` about ``centre (3,)`` is inside the vestibule."""
    dirs = np.concatenate([np.eye(3), -np.eye(3), np.array([[1, 1, 1], [-1, -1, 1], [1, -1, -1],
                                                            [-1, 1, -1]]) / math.sqrt(3)])
    lvl = float(ves.level(centre + 1.05 * radius * dirs).max())
    if lvl >= 0.99:
        raise GeometryError(f"{what}: its end is not buried in the vestibule (level {lvl:.3f} "
                            "at the end ball, expected < 0.99); the vestibule is too thin for it")


@dataclass(frozen=True)
class _Layout:
    vestibule: _Vestibule
    normals: np.ndarray                  # (3, 3) superior, posterior, lateral
    crus: tuple[np.ndarray, np.ndarray]  # base, top
    crus_radius: float
    paths: Mapping[str, np.ndarray]      # canal -> (n, 3), ampullated end last
    centres: Mapping[str, np.ndarray]    # canal -> circle centre (3,)
    radii: Mapping[str, np.ndarray]      # canal -> (n,)
    hook: np.ndarray                     # (k, 3) the duct from the scala vestibuli to the vestibule


def _crus(ves: _Vestibule, p: LabyrinthParameters, normals: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, float]:
    """Base, top and radius of the common crus: from the crus anchor (the upper, back, medial
    part of the vestibule) up along the line where the superior and posterior planes meet,
    ``crus_length_mm`` beyond the vestibule's wall."""
    d = np.cross(normals[0], normals[1])
    d = d / np.linalg.norm(d) * (1.0 if d @ ves.axes[2] >= 0 else -1.0)
    crus_r = p.crus_radius_ratio * max(p.superior_lumen_radius_mm, p.posterior_lumen_radius_mm)
    for scale in (1.0, 0.9, 0.8, 0.7, 0.6, 0.5):  # towards the centre until its end is buried
        base = ves.local(tuple(scale * f for f in ANCHORS["crus_base"]))
        if _ball_level(ves, base[None], crus_r)[0] < 0.97:
            break
    qb = (base - ves.centre) @ ves.axes.T / ves.semi
    qd = d @ ves.axes.T / ves.semi
    a, bq, c = qd @ qd, 2 * qb @ qd, qb @ qb - 1.0
    t_exit = (-bq + math.sqrt(bq * bq - 4 * a * c)) / (2 * a)
    _check_buried(base, crus_r, ves, "common crus")
    return base, base + (t_exit + p.crus_length_mm) * d, crus_r


def _ball_level(ves: _Vestibule, pts: np.ndarray, radius: float) -> np.ndarray:
    """Largest vestibule level ``(n,)`` on balls of ``radius`` about points ``(n, 3)``
    (tested along the vestibule's six axis directions)."""
    dirs = np.concatenate([ves.axes, -ves.axes])
    return np.max([ves.level(pts + 1.05 * radius * d) for d in dirs], axis=0)


def _circle(centre: np.ndarray, normal: np.ndarray, radius: float, e0: np.ndarray,
            phi: np.ndarray) -> np.ndarray:
    """Points ``(n, 3)`` of a circle at angles ``phi (n,)`` from the in-plane unit ``e0``."""
    eb = np.cross(normal, e0)
    return centre + radius * (np.cos(phi)[:, None] * e0 + np.sin(phi)[:, None] * eb)


def _into_vestibule(ves: _Vestibule, pts: np.ndarray, lumen: float, name: str) -> int:
    """Index along dense arc points ``(n, 3)`` (starting outside the vestibule) where the arc
    has entered the vestibule deep enough to bury its end ball of radius ``lumen``."""
    lvl = ves.level(pts)
    inside = np.flatnonzero(lvl < 1.0)
    if len(inside) == 0:
        raise GeometryError(f"canal_{name}: its circle does not reach the vestibule")
    first = int(inside[0])
    deep = np.flatnonzero(_ball_level(ves, pts[first:], lumen) < 0.97)
    out = np.flatnonzero(lvl[first:] >= 1.0)
    if len(deep) == 0 or (len(out) and out[0] < deep[0]):
        raise GeometryError(f"canal_{name}: its circle only grazes the vestibule (its end "
                            "cannot be buried)")
    return first + int(deep[0])


def _behind_cochlea(ves: _Vestibule, p: LabyrinthParameters, top: np.ndarray, normal: np.ndarray,
                    name: str, tree: cKDTree, k: int) -> tuple[np.ndarray, np.ndarray]:
    """A vertical canal's circle through the crus top moved back until its arc outside the
    vestibule clears the cochlea by :data:`_COCHLEA_CLEARANCE_MM`: its centre lies ``a`` mm
    in front of the top (in the plane, along the head's anterior direction) and below it, the
    arc runs from the top up, over and down into the vestibule; ``a`` is the largest of 3.2,
    2.95, ... mm that fits (the cochlea is in front)."""
    rc, lumen = getattr(p, f"{name}_radius_mm"), getattr(p, f"{name}_lumen_radius_mm")
    ant = _head([1.0, 0.0, 0.0])
    e = ant - (ant @ normal) * normal
    e /= np.linalg.norm(e)
    u = np.cross(normal, e)
    u = u if u @ ves.axes[2] >= 0 else -u
    reason = "no position tried"
    for a in np.arange(min(rc, 3.2), -0.5 * rc, -0.25):
        centre = top + a * e - math.sqrt(max(rc ** 2 - a ** 2, 0.0)) * u
        e0 = (top - centre) / rc
        sign = 1.0 if np.cross(normal, e0) @ u >= 0 else -1.0
        span = sign * np.linspace(0.0, 1.9 * np.pi, 1200)
        dense = _circle(centre, normal, rc, e0, span)
        try:
            j = _into_vestibule(ves, dense[20:], lumen, name) + 20
        except GeometryError as exc:
            reason = str(exc)
            continue
        path = _circle(centre, normal, rc, e0, np.linspace(0.0, span[j], k))
        out = path[ves.level(path) >= 1.0]
        gap = float(tree.query(out)[0].min()) - lumen if len(out) else math.inf
        if gap >= _COCHLEA_CLEARANCE_MM:
            return path, centre
        reason = f"{gap:.2f} mm from the cochlea (expected {_COCHLEA_CLEARANCE_MM})"
    raise GeometryError(f"canal_{name}: no room for its circle between the crus and the cochlea "
                        f"(last try: {reason})")


def _vertical_canal(ves: _Vestibule, p: LabyrinthParameters, top: np.ndarray, normal: np.ndarray,
                    name: str, k: int, tree: cKDTree) -> tuple[np.ndarray, np.ndarray]:
    """Arc ``(k, 3)`` and centre ``(3,)`` of the superior or posterior canal: the major arc of
    the circle of its radius in its plane through the crus top and its ampulla anchor (moved
    along the normal into the plane), on the side :data:`_BULGE` of the chord; if that arc
    comes too near the cochlea, the circle of :func:`_behind_cochlea` instead."""
    lumen = getattr(p, f"{name}_lumen_radius_mm")
    for scale in (1.0, 0.9, 0.8, 0.7, 0.6):  # towards the centre until the end is buried
        q = ves.local(tuple(scale * f for f in ANCHORS[f"{name}_ampulla"]))
        q = q - ((q - top) @ normal) * normal
        if _ball_level(ves, q[None], lumen)[0] < 0.97:
            break
    rc = getattr(p, f"{name}_radius_mm")
    chord = q - top
    c = float(np.linalg.norm(chord))
    if c >= 1.96 * rc:
        raise GeometryError(f"canal_{name}: its ends are {c:.2f} mm apart, too far for a circle "
                            f"of radius {rc:.2f} mm; expected a larger {name}_radius_mm")
    w = np.cross(normal, chord / c)
    w = w if w @ _head(_BULGE[name]) >= 0 else -w
    centre = 0.5 * (top + q) + math.sqrt(rc ** 2 - c ** 2 / 4) * w
    e0 = (top - centre) / rc
    rel = q - centre
    phi_q = math.atan2(float(rel @ np.cross(normal, e0)), float(rel @ e0)) % (2 * np.pi)
    span = phi_q if phi_q > np.pi else phi_q - 2 * np.pi
    path = _circle(centre, normal, rc, e0, np.linspace(0.0, span, k))
    _check_buried(path[-1], lumen, ves, f"canal_{name}")
    out = path[ves.level(path) >= 1.0]
    if len(out) and float(tree.query(out)[0].min()) - lumen < _COCHLEA_CLEARANCE_MM:
        return _behind_cochlea(ves, p, top, normal, name, tree, k)
    return path, centre


def _lateral_arc(ves: _Vestibule, centre: np.ndarray, n: np.ndarray, rc: float, r_l: float,
                 k: int) -> np.ndarray:
    """Arc ``(k, 3)`` of the circle ``centre (3,)``, unit normal ``n (3,)``, radius ``rc``
    outside the vestibule, from its back opening to its front one, both ends extended into the
    vestibule until a ball of ``r_l`` about them is inside."""
    e0 = (ves.centre - centre) - ((ves.centre - centre) @ n) * n
    e0 /= np.linalg.norm(e0)
    dense = _circle(centre, n, rc, e0, np.linspace(0.0, 2 * np.pi, 1441)[:-1])
    lvl = ves.level(dense)
    outside = np.flatnonzero(lvl >= 1.0)
    if lvl[0] >= 1.0 or len(outside) == 0:
        raise GeometryError("canal_lateral: its circle does not cross the vestibule's wall "
                            f"(level {float(lvl[0]):.2f} at its deepest point, expected < 1)")
    ends = []
    for first, step in ((int(outside[0]), -1), (int(outside[-1]), 1)):  # back in from each exit
        idx = np.arange(first, first + step * 720, step) % 1440
        deep = np.flatnonzero(_ball_level(ves, dense[idx], r_l) < 0.97)
        if len(deep) == 0:
            raise GeometryError("canal_lateral: an end is not buried in the vestibule")
        ends.append(int(idx[deep[0]]))
    if ends[0] >= ends[1] - 2:
        raise GeometryError("canal_lateral: its two ends meet inside the vestibule")
    path = _circle(centre, n, rc, e0, np.linspace(2 * np.pi * ends[0] / 1440,
                                                  2 * np.pi * ends[1] / 1440, k))
    return path[::-1] if (path[0] - path[-1]) @ ves.axes[0] > 0 else path  # ampulla (front) last


def _lateral_fits(ves: _Vestibule, p: LabyrinthParameters, path: np.ndarray, post: np.ndarray,
                  post_centre: np.ndarray, n_post: np.ndarray, tree: cKDTree) -> str:
    """Why a lateral-canal arc ``(k, 3)`` does not fit (empty if it fits): its arch outside the
    vestibule must clear the cochlea by :data:`_COCHLEA_CLEARANCE_MM` and the posterior
    canal's tube ``post (m, 3)`` by 0.05 mm, and cross the posterior canal's plane only outside
    its circle (so the two loops are not linked)."""
    r_l = p.lateral_lumen_radius_mm
    out_mask = ves.level(path) >= 1.0
    out = path[out_mask]
    if not len(out):
        return "its arc lies inside the vestibule"
    radius = _canal_profile(path, r_l, p.lateral_ampulla_radius_mm, ves, "lateral")
    towards = ves.centre - path
    towards /= np.linalg.norm(towards, axis=1, keepdims=True)
    dirs = [towards] + [np.broadcast_to(d, path.shape) for d in np.concatenate([ves.axes, -ves.axes])]
    clear = np.min([ves.level(path + 1.05 * radius[:, None] * d) for d in dirs], axis=0) >= 1.0
    if np.count_nonzero(np.diff(clear.astype(int))) != 2:
        return "its arch touches the vestibule between its two openings"
    gap = float(tree.query(out)[0].min()) - r_l
    if gap < _COCHLEA_CLEARANCE_MM:
        return f"{gap:.2f} mm from the cochlea (expected {_COCHLEA_CLEARANCE_MM})"
    far = ves.level(post) >= 1.0
    d = np.linalg.norm(out[:, None, :] - post[far][None, :, :], axis=2).min() if far.any() else 9.0
    if d - r_l - p.posterior_ampulla_radius_mm < 0.05:
        return f"{d - r_l - p.posterior_ampulla_radius_mm:.2f} mm from the posterior canal"
    side = (path - post_centre) @ n_post
    for i in np.flatnonzero(np.sign(side[:-1]) != np.sign(side[1:])):
        q = path[i] + side[i] / (side[i] - side[i + 1]) * (path[i + 1] - path[i])
        inside = np.linalg.norm(q - post_centre) < p.posterior_radius_mm + r_l + p.posterior_lumen_radius_mm
        if inside and ves.level(q[None])[0] >= 1.0:
            return "it passes through the posterior canal's loop"
    return ""


def _lateral_canal(ves: _Vestibule, p: LabyrinthParameters, normals: np.ndarray, k: int,
                   height: float, post: tuple[np.ndarray, np.ndarray], tree: cKDTree
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Arc ``(k, 3)`` and centre ``(3,)`` of the lateral canal: the circle of its radius in its
    plane through the vestibule point :data:`_LATERAL_AT` (raised by ``height`` of the
    superior semi-axis), centred ``lateral_radius_mm`` plus one of :data:`_LATERAL_GAP_MM`
    lateral of it and slid forward or back (:data:`_LATERAL_SHIFTS_MM`, nearest first): the
    first place where it fits (:func:`_lateral_fits`; ``post`` is the posterior canal's arc and centre)."""
    n = normals[2]
    rc, r_l = p.lateral_radius_mm, p.lateral_lumen_radius_mm
    at = ves.local((_LATERAL_AT[0], _LATERAL_AT[1], _LATERAL_AT[2] + height))
    lat = _head([0.0, -1.0, 0.0])
    lat = lat - (lat @ n) * n
    lat /= np.linalg.norm(lat)
    fwd = np.cross(n, lat)
    fwd = fwd if fwd @ ves.axes[0] >= 0 else -fwd
    reason = "no position tried"
    for gap, shift in itertools.product(_LATERAL_GAP_MM, sorted(_LATERAL_SHIFTS_MM, key=abs)):
        centre = at + (rc + gap) * lat + shift * fwd
        try:
            path = _lateral_arc(ves, centre, n, rc, r_l, k)
        except GeometryError as exc:
            reason = str(exc)
            continue
        reason = _lateral_fits(ves, p, path, post[0], post[1], normals[1], tree)
        if not reason:
            return path, centre
    raise GeometryError(f"canal_lateral: no room between the posterior canal and the cochlea "
                        f"(last try: {reason})")


def _hook(cochlea: Cochlea, ves: _Vestibule, k: int) -> np.ndarray:
    """Centreline ``(k, 3)`` of the duct joining the scala vestibuli's basal end to the vestibule.

    The generator's duct ends in a flat cap (no hook), with the scala vestibuli above the
    partition and the round window below it; the vestibule lies beyond the round window.
    The duct starts in the scala vestibuli, :data:`_HOOK_DEPTH_MM` inside the round window's
    plane, leaves it
    upward in the head (through the turn's inner wall, away from the round window) and bends
    down into the vestibule's front, lower part (a quadratic Bezier curve; assumed shape).
    """
    lumen = cochlea.lumen
    cap = lumen.points[np.unique(lumen.faces[lumen.regions["basal_cap"]])]
    rw = lumen.points[np.unique(lumen.faces[lumen.regions["round_window"]])]
    rw_c, rw_n = cochlea.round_window_centre, cochlea.landmarks["round_window"][1] - cochlea.round_window_centre
    rw_n = rw_n / np.linalg.norm(rw_n)
    z_part, z_roof = float(rw[:, 2].max()), float(cap[:, 2].max())
    up = _head([0.0, 0.0, 1.0])
    end = ves.local(_HOOK_END)
    t = np.linspace(0.0, 1.0, k)[:, None]
    best = 0.0
    # the shallowest start, then the lowest arch, that clear the basal cap (the round
    # window and the scala vestibuli's end: the array's way in must stay one plane)
    for depth, rise in itertools.product(_HOOK_DEPTH_MM, _HOOK_RISE_MM):
        start = np.array([rw_c[0], rw_c[1], 0.5 * (z_part + z_roof)]) - depth * rw_n
        ctrl = start + rise * up
        path = (1 - t) ** 2 * start + 2 * t * (1 - t) * ctrl + t ** 2 * end
        d = float(np.linalg.norm(cap[:, None, :] - path[None, :, :], axis=2).min())
        if d >= _HOOK_RADIUS_MM + 0.05:
            return path
        best = max(best, d)
    raise GeometryError(f"hook: the duct from the scala vestibuli to the vestibule passes "
                        f"{best:.2f} mm from the basal cap at best (expected more than "
                        f"{_HOOK_RADIUS_MM + 0.05:.2f} mm)")


def _layout(cochlea: Cochlea, p: LabyrinthParameters, res: LabyrinthResolution) -> _Layout:
    """Positions of the vestibule, crus and canals (module docstring)."""
    ves = _place_vestibule(cochlea, p)
    normals = _canal_normals(p)
    base, top, crus_r = _crus(ves, p, normals)
    paths, centres, radii = {}, {}, {}
    tree = cKDTree(cochlea.lumen.points)
    for i, name in enumerate(CANALS[:2]):
        paths[name], centres[name] = _vertical_canal(ves, p, top, normals[i], name,
                                                     res.canal_sections[i], tree)
        radii[name] = _canal_profile(paths[name], getattr(p, f"{name}_lumen_radius_mm"),
                                     getattr(p, f"{name}_ampulla_radius_mm"), ves, name)
    error: GeometryError | None = None
    for height in _LATERAL_HEIGHTS:  # the first height at which the lateral canal fits
        try:
            path, ctr = _lateral_canal(ves, p, normals, res.canal_sections[2], height,
                                       (paths["posterior"], centres["posterior"]), tree)
            radius = _canal_profile(path, p.lateral_lumen_radius_mm, p.lateral_ampulla_radius_mm,
                                    ves, "lateral")
            _check_clearance(ves, {**paths, "lateral": path}, {**radii, "lateral": radius})
        except GeometryError as exc:
            error = exc
            continue
        paths["lateral"], centres["lateral"], radii["lateral"] = path, ctr, radius
        return _Layout(ves, normals, (base, top), crus_r, paths, centres, radii,
                       _hook(cochlea, ves, res.hook_sections))
    raise GeometryError(f"{error} (at every lateral-canal height tried)")


def _check_clearance(ves: _Vestibule, paths: Mapping[str, np.ndarray],
                     radii: Mapping[str, np.ndarray]) -> None:
    """Raise if the lateral canal's tube comes within 0.05 mm of a vertical canal's tube
    outside the vestibule (a quick test on the centrelines, before any meshing)."""
    lat, r_lat = paths["lateral"], radii["lateral"]
    out = ves.level(lat) >= 0.95
    for name in ("superior", "posterior"):
        other, r_o = paths[name], radii[name]
        keep = ves.level(other) >= 0.95
        d = np.linalg.norm(lat[out][:, None, :] - other[keep][None, :, :], axis=2)
        gap = d - r_lat[out][:, None] - r_o[keep][None, :]
        if gap.size and float(gap.min()) < 0.05:
            raise GeometryError(f"canal_lateral: its tube comes within {float(gap.min()):.2f} mm "
                                f"of the {name} canal's (expected at least 0.05 mm)")


# --------------------------------------------------------------------------- parts
PART_NAMES = ("vestibule", "hook", "crus", "canal_superior", "canal_posterior", "canal_lateral")


@dataclass(frozen=True, repr=False)
class LabyrinthParts:
    """The labyrinth's part meshes (right ear, cochlear frame), with fixed connectivity.

    For a given :class:`LabyrinthResolution`, every part has the same vertex count and the
    same faces for every parameter set, so a statistical shape model can be trained on the
    point arrays and its outputs assembled again (:func:`assemble_inner_ear`).

    Attributes
    ----------
    meshes : Mapping[str, tuple[(n, 3) float64 mm, (m, 3) int64]]
        Closed outward surfaces by part name (:data:`PART_NAMES`).
    landmarks : Mapping[str, tuple[str, (k,) or (k, r) int64]]
        Landmarks as fixed vertex indices of a part: ``oval_window`` (vestibule vertices of
        the footplate patch), ``vestibule_axes`` (6 vestibule vertices: the ends of its
        long, width and height axes, in that order), ``centreline_<canal>`` (``(k, r)``: the
        rings of the canal tube along its arc, ampullated end last; the centreline is the
        mean of each ring), ``crus_axis`` (``(k, r)``: the rings of the crus).
    parameters : LabyrinthParameters or None
        The parameters the parts were built from (None for parts from elsewhere).
    """

    meshes: Mapping[str, tuple[np.ndarray, np.ndarray]]
    landmarks: Mapping[str, tuple[str, np.ndarray]]
    parameters: LabyrinthParameters | None = None

    def __post_init__(self) -> None:
        meshes = {}
        for name in PART_NAMES:
            if name not in self.meshes:
                raise ConfigError(f"meshes: missing part {name!r}; expected all of {PART_NAMES}")
            pts = np.array(self.meshes[name][0], dtype=np.float64)
            fcs = np.array(self.meshes[name][1], dtype=np.int64)
            if pts.ndim != 2 or pts.shape[1] != 3 or not np.isfinite(pts).all() or fcs.ndim != 2 \
                    or fcs.shape[1] != 3 or fcs.min() < 0 or fcs.max() >= len(pts):
                raise ConfigError(f"meshes[{name!r}]: expected finite (n, 3) points and (m, 3) "
                                  f"faces indexing them, got shapes {pts.shape}, {fcs.shape}")
            pts.setflags(write=False)
            fcs.setflags(write=False)
            meshes[name] = (pts, fcs)
        object.__setattr__(self, "meshes", MappingProxyType(meshes))
        object.__setattr__(self, "landmarks", MappingProxyType(dict(self.landmarks)))

    def __repr__(self) -> str:
        counts = ", ".join(f"{k}: {len(v[0])}/{len(v[1])}" for k, v in self.meshes.items())
        return f"LabyrinthParts({counts})"

    def with_points(self, points: Mapping[str, np.ndarray]) -> "LabyrinthParts":
        """A copy with new vertex positions ``(n, 3)`` for some parts (same connectivity)."""
        meshes = dict(self.meshes)
        for name, pts in points.items():
            pts = np.asarray(pts, dtype=np.float64)
            if name not in meshes or pts.shape != meshes[name][0].shape:
                raise ConfigError(f"points[{name!r}]: expected a part name of {PART_NAMES} and "
                                  f"shape {meshes.get(name, (np.zeros((0, 3)),))[0].shape}, got {pts.shape}")
            meshes[name] = (pts, meshes[name][1])
        return LabyrinthParts(meshes, self.landmarks, None)

    def landmark_points(self, name: str) -> np.ndarray:
        """Points of a landmark ``(k, 3)``: vertices, or ring means for ring landmarks."""
        part, idx = self.landmarks[name]
        pts = self.meshes[part][0][idx]
        return pts.mean(axis=1) if idx.ndim == 2 else pts


@functools.lru_cache(maxsize=8)
def _fixed_indices(res: LabyrinthResolution) -> dict[str, tuple[str, np.ndarray]]:
    """Landmark vertex indices of the parts (they depend on the resolution only)."""
    n, m, k = res.vestibule_sections, res.vestibule_profile, res.end_rings
    eq = n // 2  # the equator section
    axes = np.array([n * m, n * m + 1, eq * m + m // 2, eq * m, eq * m + 3 * m // 4, eq * m + m // 4])
    # the footplate patch, chosen once on the mean vestibule (unit semi-axes in fractions)
    p = LabyrinthParameters()
    semi = np.array([p.vestibule_length_mm, p.vestibule_width_mm, p.vestibule_height_mm]) / 2
    pts, _ = _ellipsoid(np.zeros(3), np.eye(3), semi, res)
    ant, sup = _OVAL_WINDOW_AT
    c = np.array([ant, math.sqrt(1.0 - ant ** 2 - sup ** 2), sup]) * semi
    g = c / semi ** 2
    nrm = g / np.linalg.norm(g)
    e1 = np.array([1.0, 0.0, 0.0]) - nrm[0] * nrm
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(nrm, e1)
    rel = pts - c
    q = ((rel @ e1) / (0.5 * p.oval_window_length_mm)) ** 2 + ((rel @ e2) / (0.5 * p.oval_window_width_mm)) ** 2
    ow = np.flatnonzero((q <= 1.0) & (rel @ nrm > -0.5))
    out = {"oval_window": ("vestibule", ow), "vestibule_axes": ("vestibule", axes)}
    r = res.canal_profile
    for name, ns in zip(CANALS, res.canal_sections):
        out[f"centreline_{name}"] = (f"canal_{name}", (k + np.arange(ns))[:, None] * r + np.arange(r))
    out["crus_axis"] = ("crus", (k + np.arange(res.crus_sections))[:, None] * r + np.arange(r))
    for v in out.values():
        v[1].setflags(write=False)
    return out


def labyrinth_parts(cochlea: Cochlea, params: LabyrinthParameters | None = None, *,
                    resolution: LabyrinthResolution | None = None) -> LabyrinthParts:
    """The part meshes of a synthetic labyrinth attached to ``cochlea`` (module rules).

    Parameters
    ----------
    cochlea : Cochlea
        A right-ear generator cochlea (consensus cochlear frame).
    params : LabyrinthParameters, optional
        Default: the prior means.
    resolution : LabyrinthResolution, optional
        Vertex counts (default :class:`LabyrinthResolution`); the same for every ``params``.

    Returns
    -------
    LabyrinthParts

    Raises
    ------
    ConfigError
        On arguments of the wrong kind.
    GeometryError
        If the canals cannot be placed (an end not buried, ends too far apart for the
        radius, the lateral canal too close to a vertical one).
    """
    p = params if params is not None else LabyrinthParameters()
    res = resolution if resolution is not None else LabyrinthResolution()
    if not isinstance(p, LabyrinthParameters):
        raise ConfigError(f"params: expected LabyrinthParameters, got {type(p).__name__}")
    if not isinstance(res, LabyrinthResolution):
        raise ConfigError(f"resolution: expected LabyrinthResolution, got {type(res).__name__}")
    _check_cochlea(cochlea)
    lay = _layout(cochlea, p, res)
    ves = lay.vestibule
    base, top = lay.crus
    crus_path = base + np.linspace(0.0, 1.0, res.crus_sections)[:, None] * (top - base)
    meshes = {
        "vestibule": _ellipsoid(ves.centre, ves.axes, ves.semi, res),
        "crus": _tube(crus_path, lay.normals[0], np.full(res.crus_sections, lay.crus_radius), res),
        "hook": _tube(lay.hook, _plane_normal(lay.hook), np.full(res.hook_sections, _HOOK_RADIUS_MM), res),
    }
    for i, name in enumerate(CANALS):
        meshes[f"canal_{name}"] = _tube(lay.paths[name], lay.normals[i], lay.radii[name], res)
    return LabyrinthParts(meshes, _fixed_indices(res), p)


#: The parts a shape model carries (:mod:`cimodel.ssm`); the hook, which joins the cochlea's
#: scala vestibuli to the vestibule, is made again for each cochlea (:func:`parts_from_points`).
SHAPE_PARTS = ("vestibule", "crus", "canal_superior", "canal_posterior", "canal_lateral")


def _vestibule_from_points(points: np.ndarray, axis_ends: np.ndarray) -> _Vestibule:
    """The ellipsoid (centre, axes, semi-axes) of vestibule vertices ``(n, 3)`` made by
    :func:`_ellipsoid`: from its six axis-end vertices (indices ``axis_ends``, the
    ``vestibule_axes`` landmark)."""
    ax = points[axis_ends]
    d = np.array([ax[1] - ax[0], ax[3] - ax[2], ax[5] - ax[4]])
    length = np.linalg.norm(d, axis=1)
    return _Vestibule(ax.mean(axis=0), d / length[:, None], 0.5 * length)


def parts_from_points(cochlea: Cochlea, meshes: Mapping[str, tuple[np.ndarray, np.ndarray]], *,
                      resolution: LabyrinthResolution | None = None) -> LabyrinthParts:
    """Labyrinth parts from the meshes of :data:`SHAPE_PARTS`, with the hook made for ``cochlea``.

    A shape model's instance carries the vestibule, crus and canals; the duct that joins
    them to the cochlea's scala vestibuli (``hook``) depends on where the instance's basal
    cap and round window lie, so it is made here by the generator's rule
    (:func:`_hook`) from the cochlea and the vestibule the meshes give.

    Parameters
    ----------
    cochlea : Cochlea
        A right-ear generator cochlea in the frame of the meshes.
    meshes : Mapping[str, ((n, 3) float mm, (m, 3) int)]
        Points and faces of every part of :data:`SHAPE_PARTS`, with the vertex counts of
        ``resolution`` (the connectivity of :func:`labyrinth_parts`).
    resolution : LabyrinthResolution, optional
        Default :class:`LabyrinthResolution`.

    Returns
    -------
    LabyrinthParts
        ``parameters`` is None (the parts come from elsewhere than the priors).

    Raises
    ------
    ConfigError
        On a missing part or a vertex count other than the resolution's.
    GeometryError
        If the hook cannot clear the basal cap (see :func:`_hook`).
    """
    res = resolution if resolution is not None else LabyrinthResolution()
    if not isinstance(res, LabyrinthResolution):
        raise ConfigError(f"resolution: expected LabyrinthResolution, got {type(res).__name__}")
    _check_cochlea(cochlea)
    n_vestibule = res.vestibule_sections * res.vestibule_profile + 2
    missing = [k for k in SHAPE_PARTS if k not in meshes]
    if missing:
        raise ConfigError(f"meshes: missing parts {missing}; expected all of {SHAPE_PARTS}")
    pts = np.asarray(meshes["vestibule"][0], dtype=np.float64)
    if pts.shape != (n_vestibule, 3):
        raise ConfigError(f"meshes['vestibule']: expected ({n_vestibule}, 3) points (the "
                          f"resolution's), got shape {pts.shape}")
    ves = _vestibule_from_points(pts, _fixed_indices(res)["vestibule_axes"][1])
    hook = _hook(cochlea, ves, res.hook_sections)
    out = {k: meshes[k] for k in SHAPE_PARTS}
    out["hook"] = _tube(hook, _plane_normal(hook), np.full(res.hook_sections, _HOOK_RADIUS_MM), res)
    return LabyrinthParts(out, _fixed_indices(res), None)


def draw_labyrinth(cochlea: Cochlea, draw, *, max_draws: int = 40, side: str = "right",
                   what: str = "labyrinth", self_intersection: bool = False
                   ) -> tuple[InnerEar, Any, int]:
    """The first draw that gives an inner ear: ``draw()`` until the parts assemble.

    Parameters
    ----------
    cochlea : Cochlea
        Right-ear cochlea the labyrinth is attached to.
    draw : callable
        ``draw() -> (parts, value)``: a new draw (the parts, and what to return with them:
        the parameters, or a shape model's weights). It may raise :class:`GeometryError`.
    max_draws : int
        Give up after this many draws.
    side, what
        The side of the returned ear; what the error message calls the draws.
    self_intersection : bool
        Also reject an ear whose labyrinth surface intersects itself
        (:func:`check_labyrinth`, about 1 s). The union of valid parts is free of
        self-intersections where the parts cross cleanly, but where a shape model's crus or
        canal end meets the vestibule's wall almost tangentially the union has kept a few
        crossing triangles (seen in 4 of the shipped model's first 10 seeds, in none of the
        generator's first 30); the shape model's sampling asks for this check.

    Returns
    -------
    ear : InnerEar
    value
        The accepted draw's value.
    rejected : int
        Draws rejected before it (parts not placeable or not assembled).

    Raises
    ------
    GeometryError
        If no draw of ``max_draws`` gives an inner ear.
    """
    if isinstance(max_draws, bool) or not isinstance(max_draws, (int, np.integer)) or max_draws < 1:
        raise ConfigError(f"max_draws: expected an integer >= 1, got {max_draws!r}")
    last = ""
    for rejected in range(int(max_draws)):
        try:
            parts, value = draw()
            ear = assemble_inner_ear(cochlea, parts, side=side)
            if self_intersection:
                check_labyrinth(ear.labyrinth)
        except GeometryError as exc:
            log.info("%s draw rejected: %s", what, exc)
            last = str(exc)
            continue
        return ear, value, rejected
    raise GeometryError(f"no valid {what} in {max_draws} draws (the last: {last})")


def draw_generator_labyrinth(cochlea: Cochlea, rng: np.random.Generator, *, side: str = "right",
                             resolution: LabyrinthResolution | None = None,
                             what: str = "labyrinth from the priors"
                             ) -> tuple[InnerEar, LabyrinthParts, int]:
    """:func:`draw_labyrinth` with parameters drawn from the priors with ``rng``.

    Returns the ear, its parts (``parts.parameters`` the accepted draw) and the number of
    draws rejected before it.
    """
    def draw():
        parts = labyrinth_parts(cochlea, sample_labyrinth_parameters(rng), resolution=resolution)
        return parts, parts

    return draw_labyrinth(cochlea, draw, side=side, what=what)


def _plane_normal(path: np.ndarray) -> np.ndarray:
    """Unit normal ``(3,)`` of the plane of a planar curve ``(k, 3)``, on the side the curve
    turns to (its sign would otherwise follow rounding noise, and the tube's vertex order
    with it)."""
    n = _fit_plane(path)[1]
    mid = len(path) // 2
    turn = np.cross(path[mid] - path[0], path[-1] - path[mid])
    return -n if float(n @ turn) < 0 else n


def _check_cochlea(cochlea: Cochlea) -> None:
    if not isinstance(cochlea, Cochlea):
        raise ConfigError(f"cochlea: expected a Cochlea, got {type(cochlea).__name__}")
    for region in ("round_window", "basal_cap"):
        if region not in cochlea.lumen.regions:
            raise ConfigError(f"cochlea: expected a lumen with face region {region!r} "
                              f"(a generator cochlea), got regions {sorted(cochlea.lumen.regions)}")
    if cochlea.metadata.get("side", "right") != "right":
        raise ConfigError("cochlea: expected a right-ear cochlea (mirror the inner ear instead)")


# --------------------------------------------------------------------------- union
def _to_manifold(points: np.ndarray, faces: np.ndarray, first_id: int, name: str):
    mesh = manifold3d.Mesh64(np.ascontiguousarray(points, dtype=np.float64),
                             np.ascontiguousarray(faces, dtype=np.uint64),
                             face_id=np.arange(first_id, first_id + len(faces), dtype=np.uint32))
    man = manifold3d.Manifold(mesh)
    if man.status() != manifold3d.Error.NoError:
        raise GeometryError(f"{name}: not a closed oriented 2-manifold ({man.status()})")
    if man.volume() <= 0:
        raise GeometryError(f"{name}: expected a positive volume (outward faces), got {man.volume():.3g}")
    return man


def _check_contacts(mans: Mapping[str, Any], cap_centre: np.ndarray) -> None:
    """Raise if no part opens into the cochlea, a part touches the cochlea away from its basal
    end, or the lateral canal touches the vertical canals or the crus outside the vestibule."""
    add, inter, sub = manifold3d.OpType.Add, manifold3d.OpType.Intersect, manifold3d.OpType.Subtract
    bb = manifold3d.Manifold.batch_boolean
    others = bb([m for k, m in mans.items() if k != "cochlea"], add)
    pts = np.asarray(bb([mans["cochlea"], others], inter).to_mesh64().vert_properties)[:, :3]
    if len(pts) == 0:
        raise GeometryError("vestibule: does not open into the cochlea (no overlap with the "
                            "cochlear lumen)")
    far = float(np.linalg.norm(pts - cap_centre, axis=1).max())
    if far > _CONTACT_MM:
        raise GeometryError(f"vestibule or canals: touch the cochlea {far:.2f} mm from its basal "
                            f"cap (expected within {_CONTACT_MM} mm: only the vestibule's opening)")
    vertical = bb([mans["crus"], mans["canal_superior"], mans["canal_posterior"]], add)
    touch = bb([bb([mans["canal_lateral"], vertical], inter), mans["vestibule"]], sub)
    if touch.volume() > 1e-6:
        raise GeometryError(f"canal_lateral: crosses the vertical canals outside the vestibule "
                            f"({touch.volume():.3g} mm^3 of overlap)")


def _manifolds(meshes: Mapping[str, tuple[np.ndarray, np.ndarray]]
               ) -> tuple[dict[str, Any], dict[str, int]]:
    """One manifold per mesh, its faces numbered on from the previous mesh's: the manifolds
    and the first face id of each (the union's faces keep the ids they came from)."""
    offsets, mans, nxt = {}, {}, 0
    for name, (pts, fcs) in meshes.items():
        offsets[name] = nxt
        mans[name] = _to_manifold(pts, fcs, nxt, name)
        nxt += len(fcs)
    return mans, offsets


def _arrays(man) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points ``(n, 3)``, faces ``(m, 3)`` and the original face id ``(m,)`` of a manifold."""
    mesh = man.to_mesh64()
    return (np.asarray(mesh.vert_properties)[:, :3].copy(),
            np.asarray(mesh.tri_verts).astype(np.int64), np.asarray(mesh.face_id).astype(np.int64))


def _regions_by_id(fid: np.ndarray, offsets: Mapping[str, int], lumen: TriSurface,
                   whole: tuple[str, ...] = ("round_window",)) -> dict[str, np.ndarray]:
    """Face regions of a union by identity: the part each face came from (by its id's
    offset) and the lumen's named regions (a face cut in two keeps its id on both pieces).
    Raises :class:`GeometryError` if a face of a region in ``whole`` was covered or cut."""
    names = list(offsets)
    part_of = np.searchsorted(np.array([offsets[k] for k in names]), fid, side="right") - 1
    regions = {k: np.flatnonzero(part_of == i) for i, k in enumerate(names)}
    for name, ids in lumen.regions.items():
        regions[name] = np.flatnonzero(np.isin(fid, ids))
    for name in whole:
        ids = lumen.regions[name]
        kept, count = np.unique(fid[regions[name]], return_counts=True)
        n_covered = len(ids) - len(kept)
        n_cut = int(np.count_nonzero(count > 1))
        if n_covered or n_cut:
            raise GeometryError(f"{name}: of its {len(ids)} faces, {n_covered} were covered "
                                f"and {n_cut} cut by the labyrinth's other parts (expected none)")
    return regions


def _union(cochlea: Cochlea, parts: LabyrinthParts
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
    """Union of the lumen and the parts: points, faces, original face id of every face, offsets."""
    mans, offsets = _manifolds({"cochlea": (cochlea.lumen.points, cochlea.lumen.faces),
                                **parts.meshes})
    cap = cochlea.lumen.points[np.unique(cochlea.lumen.faces[cochlea.lumen.regions["basal_cap"]])]
    _check_contacts(mans, cap.mean(axis=0))
    out = manifold3d.Manifold.batch_boolean(list(mans.values()), manifold3d.OpType.Add)
    # Each canal closes one loop through the vestibule: genus 3, no more (no stray contact).
    if out.status() != manifold3d.Error.NoError or out.genus() != 3:
        raise GeometryError(f"labyrinth: the union failed or has the wrong topology (status "
                            f"{out.status()}, genus {out.genus()}, expected genus 3: one loop "
                            "per canal)")
    return (*_arrays(out), offsets)


def _part_landmarks(cochlea: Cochlea, parts: LabyrinthParts) -> dict[str, np.ndarray]:
    """Landmarks computed from the parts' fixed vertices (see :class:`InnerEar`)."""
    vpts, vfaces = parts.meshes["vestibule"]
    ow = parts.landmarks["oval_window"][1]
    patch = vfaces[np.isin(vfaces, ow).all(axis=1)]
    tri = vpts[patch]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    ow_c = (tri.mean(axis=1) * area[:, None]).sum(axis=0) / area.sum()
    _, ow_n = _fit_plane(vpts[ow])
    ow_n = ow_n if ow_n @ (ow_c - vpts.mean(axis=0)) >= 0 else -ow_n
    ves = _vestibule_from_points(vpts, parts.landmarks["vestibule_axes"][1])
    lms = {
        "oval_window": np.array([ow_c, ow_c + ow_n]),
        "round_window": cochlea.landmarks["round_window"],
        "vestibule_centre": ves.centre[None],
        "apex": cochlea.apex[None],
        "helicotrema": cochlea.landmarks["st_centreline"][-1:],
        "modiolar_axis": cochlea.landmarks["modiolar_axis"],
        "vestibule_axes": ves.axes,
    }
    nominal = _head(DELLA_SANTINA_RIGHT_NORMALS)
    for i, name in enumerate(CANALS):
        cl = parts.landmark_points(f"centreline_{name}")
        centre, n = _fit_circle(cl)
        n = n if n @ nominal[i] >= 0 else -n
        lms[f"canal_{name}"] = np.array([centre, centre + n])
        lms[f"centreline_{name}"] = cl
    return lms


def assemble_inner_ear(cochlea: Cochlea, parts: LabyrinthParts, *, side: str = "right",
                       metadata: Mapping[str, Any] | None = None) -> InnerEar:
    """Join labyrinth parts and a cochlea's lumen into one inner ear, with its landmarks.

    Parameters
    ----------
    cochlea : Cochlea
        A right-ear generator cochlea (face regions ``round_window``, ``basal_cap``).
    parts : LabyrinthParts
        Right-ear part meshes in the cochlea's frame, from :func:`labyrinth_parts` or with
        the same connectivity (e.g. from a shape model); the landmarks are computed from
        their fixed vertices.
    side : {"right", "left"}
        A left ear is the mirror image in y of the right ear (:func:`mirror_inner_ear`).
    metadata : Mapping, optional
        Merged into the ear's metadata (after ``source``, ``synthetic`` and ``side``).

    Returns
    -------
    InnerEar

    Raises
    ------
    ConfigError
        On arguments of the wrong kind or an unknown side.
    GeometryError
        With the reason: a part not a closed outward manifold, no opening into the cochlea,
        a part touching the cochlea away from its basal end, the lateral canal crossing a
        vertical one, a union that is not one closed genus-3 surface, the round window
        covered or cut, the oval window covered.
    """
    _check_cochlea(cochlea)
    if not isinstance(parts, LabyrinthParts):
        raise ConfigError(f"parts: expected LabyrinthParts, got {type(parts).__name__}")
    if side not in ("right", "left"):
        raise ConfigError(f"side: expected 'right' or 'left', got {side!r}")
    pts, faces, fid, offsets = _union(cochlea, parts)
    # the parts, and the lumen's regions (the basal cap opens to the volume mesher)
    regions = _regions_by_id(fid, offsets, cochlea.lumen)
    vfaces = parts.meshes["vestibule"][1]
    ow_ids = np.flatnonzero(np.isin(vfaces, parts.landmarks["oval_window"][1]).all(axis=1))
    ow_ids = ow_ids + offsets["vestibule"]
    ids, counts = np.unique(fid[np.isin(fid, ow_ids)], return_counts=True)
    ow_faces = np.flatnonzero(np.isin(fid, ids[counts == 1]))  # faces through the union whole
    if len(ow_faces) < 0.7 * len(ow_ids):
        raise GeometryError(f"oval_window: only {len(ow_faces)} of its {len(ow_ids)} faces came "
                            "through the union whole (expected at least 70 %; a part covers it)")
    regions["oval_window"] = ow_faces
    surface = TriSurface(pts, faces, regions)
    check_labyrinth(surface, self_intersection=False)
    meta = {"source": "generator", "synthetic": True,
            "description": "synthetic bony labyrinth: parametric cochlea, ellipsoidal vestibule, "
                           "swept canals (calibrated to published anatomy, not a scan)",
            "parameters": parts.parameters.as_dict() if parts.parameters is not None else {},
            "cochlea_parameters": dict(cochlea.metadata.get("parameters", {})),
            "cimodel_version": __version__, **dict(metadata or {}), "side": "right"}
    ear = InnerEar(labyrinth=surface, cochlea=cochlea, landmarks=_part_landmarks(cochlea, parts),
                   side="right", metadata=meta)
    log.debug("inner ear: %d faces, volume %.1f mm^3", len(faces), surface.volume)
    return mirror_inner_ear(ear) if side == "left" else ear


def clip_labyrinth(cochlea: Cochlea, parts: LabyrinthParts, canal_mm: float | None) -> TriSurface:
    """The cochlea with the vestibule and the first ``canal_mm`` of each canal: one closed surface.

    The volume model keeps the perilymph of the vestibule, and of the canals as far as the
    cut reaches, as a current path. The cochlea, the duct to the vestibule (``hook``), the
    vestibule and the common crus are kept whole; each semicircular canal is cut across its
    centreline where its arc from either end (from where it leaves the vestibule; for the
    superior and posterior canals' other end, from the top of the common crus) reaches
    ``canal_mm``, the middle dropped, and each cut closed by a flat disc
    (``canal_cap``: fluid | bone in the model). A disc may meet another part (a canal that
    runs along the vestibule's wall); the union then has one more seam, which
    :func:`cimodel.volume.remesh.remesh_surface` mends like the others.

    Why this cut and not the paper's sphere (section 2.4, which cuts the array, not the
    labyrinth): a sphere meets a curved canal at a grazing angle wherever it is nearly
    tangent to it, which leaves slivers no surface remesher can repair (measured on the
    shape model's mean at 6 mm: triangle mean ratio 0.003 after remeshing). A cut across
    the centreline meets the canal wall at a right angle.

    Parameters
    ----------
    cochlea : Cochlea
        Right-ear generator cochlea (regions ``round_window``, ``basal_cap``).
    parts : LabyrinthParts
        Its labyrinth's parts (:func:`labyrinth_parts` or a shape model's).
    canal_mm : float or None
        Arc length of each canal kept beyond the vestibule (or the crus) at either end (mm,
        >= 0.5); None keeps the whole labyrinth.

    Returns
    -------
    TriSurface
        Closed, oriented surface. Faces keep the lumen's regions (``round_window``,
        ``basal_cap``, ...) and the part names; ``canal_cap`` names the discs of the cuts.

    Raises
    ------
    ConfigError
        On a bad ``canal_mm``.
    GeometryError
        If the parts cannot be joined, touch the cochlea away from its basal end, or cover
        or cut the round window or the basal cap.
    """
    _check_cochlea(cochlea)
    if not isinstance(parts, LabyrinthParts):
        raise ConfigError(f"parts: expected LabyrinthParts, got {type(parts).__name__}")
    if canal_mm is not None and (isinstance(canal_mm, bool)
                                 or not isinstance(canal_mm, (int, float, np.integer, np.floating))
                                 or not math.isfinite(canal_mm) or canal_mm < 0.5):
        raise ConfigError(f"canal_mm: expected None or a number of mm >= 0.5, got {canal_mm!r}")
    lumen = cochlea.lumen
    # the parts must join the cochlea at its basal end only (as assemble_inner_ear checks):
    # a part fused to the lumen elsewhere would be a current path the ear does not have
    full, _ = _manifolds({"cochlea": (lumen.points, lumen.faces), **parts.meshes})
    cap = lumen.points[np.unique(lumen.faces[lumen.regions["basal_cap"]])]
    _check_contacts(full, cap.mean(axis=0))
    meshes, caps = dict(parts.meshes), {}
    if canal_mm is not None:
        ves = _vestibule_from_points(parts.meshes["vestibule"][0], parts.landmarks["vestibule_axes"][1])
        for name in CANALS:
            part, rings = parts.landmarks[f"centreline_{name}"]
            cut, ends = _cut_canal(*meshes[part], rings, float(canal_mm), ves)
            if ends is not None:  # else the two cuts would meet: the canal whole
                meshes[part], caps[name] = cut, ends
    mans, offsets = _manifolds({"cochlea": (lumen.points, lumen.faces), **meshes})
    out = manifold3d.Manifold.batch_boolean(list(mans.values()), manifold3d.OpType.Add)
    if out.status() != manifold3d.Error.NoError:
        raise GeometryError(f"clip_labyrinth: the union failed ({out.status()})")
    pts, faces, fid = _arrays(out)
    check_labyrinth(TriSurface(pts, faces), self_intersection=False)
    # the array enters through the basal cap, which must stay one plane: whole, as the window
    regions = _regions_by_id(fid, offsets, lumen, whole=("round_window", "basal_cap"))
    cap_ids = [offsets[f"canal_{name}"] + ids for name, ends in caps.items() for ids in ends]
    regions["canal_cap"] = np.flatnonzero(np.isin(fid, np.concatenate(cap_ids or [np.zeros(0, np.int64)])))
    return TriSurface(pts, faces, regions)


def _cut_canal(pts: np.ndarray, faces: np.ndarray, rings: np.ndarray, keep_mm: float,
               ves: _Vestibule) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray] | None]:
    """A canal tube cut across its rings ``keep_mm`` of arc beyond the vestibule ``ves`` at
    either end, the middle dropped and each cut closed by a fan (outward normals).

    ``rings`` is ``(k, r)``: the vertex indices of the tube's rings along its centreline,
    whose ends are buried in the vestibule (or the crus): the arc is counted from the first
    and the last ring outside the vestibule. Returns ``((points, faces), (start_cap,
    end_cap))``: the closed stubs (vertices renumbered) and the indices of each cap's
    faces; ``((pts, faces), None)`` if the two cuts would meet.
    """
    centre = pts[rings].mean(axis=1)
    arc = arc_length(centre)
    inside = ves.level(centre) < 1.0
    start = int(np.argmin(inside)) if inside[0] else 0
    end = len(rings) - 1 - int(np.argmin(inside[::-1])) if inside[-1] else len(rings) - 1
    j1 = int(np.searchsorted(arc, arc[start] + keep_mm))
    j2 = int(np.searchsorted(arc, arc[end] - keep_mm, side="right")) - 1
    if j2 - j1 < 2:
        return (pts, faces), None
    # the tube's vertices are numbered along it (_sweep): those before the first ring (the
    # closing rings inside the vestibule or crus) belong with it, those after the last with
    # that, and of the two poles (the last two vertices) the first with the first
    ring_of = np.where(np.arange(len(pts)) < rings.min(), 0, len(rings) - 1)
    ring_of[len(pts) - 2] = 0
    ring_of[rings] = np.arange(len(rings))[:, None]
    rf = ring_of[faces]
    kept = faces[(rf.max(axis=1) <= j1) | (rf.min(axis=1) >= j2)]
    # each cut leaves the ring's loop open: close it with a fan round the ring's centre,
    # turned against the kept faces' own direction along each edge
    directed = np.concatenate([kept[:, [0, 1]], kept[:, [1, 2]], kept[:, [2, 0]]])
    new_pts, cap = [pts], []
    for j in (j1, j2):
        loop = np.column_stack([rings[j], np.roll(rings[j], -1)])
        forward = (directed[:, None, :] == loop[None]).all(axis=2).any(axis=0)
        a = np.where(forward, loop[:, 1], loop[:, 0])
        b = np.where(forward, loop[:, 0], loop[:, 1])
        cap.append(np.column_stack([a, b, np.full(len(loop), len(pts) + len(new_pts) - 1)]))
        new_pts.append(centre[j][None])
    all_pts = np.concatenate(new_pts)
    all_faces = np.concatenate([kept, *cap])
    used = np.unique(all_faces)
    remap = np.full(len(all_pts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    first = len(kept) + np.arange(len(cap[0]))
    return (all_pts[used], remap[all_faces]), (first, first + len(cap[0]))


def build_inner_ear(cochlea: Cochlea, params: LabyrinthParameters | None = None, *,
                    side: str = "right", resolution: LabyrinthResolution | None = None) -> InnerEar:
    """Attach a synthetic vestibule, common crus and three semicircular canals to a cochlea.

    ``assemble_inner_ear(cochlea, labyrinth_parts(cochlea, params), side=side)``.

    Parameters
    ----------
    cochlea : Cochlea
        A right-ear cochlea in the consensus cochlear frame (as :func:`build_cochlea` makes
        it), with face regions ``round_window`` and ``basal_cap`` on its lumen.
    params : LabyrinthParameters, optional
        The labyrinth (default: the prior means).
    side : {"right", "left"}
        A left ear is the mirror image in y of the right ear (:func:`mirror_inner_ear`).
    resolution : LabyrinthResolution, optional
        Vertex counts of the parts.

    Returns
    -------
    InnerEar

    Raises
    ------
    ConfigError, GeometryError
        As :func:`labyrinth_parts` and :func:`assemble_inner_ear`.
    """
    if side not in ("right", "left"):
        raise ConfigError(f"side: expected 'right' or 'left', got {side!r}")
    return assemble_inner_ear(cochlea, labyrinth_parts(cochlea, params, resolution=resolution),
                              side=side)


def _mirror_surface(s: TriSurface) -> TriSurface:
    return TriSurface(s.points * np.array([1.0, -1.0, 1.0]), s.faces[:, ::-1], dict(s.regions))


def mirror_inner_ear(ear: InnerEar) -> InnerEar:
    """The mirror image of an inner ear in y (right <-> left).

    Points ``y -> -y``, every face's vertex order reversed (normals stay outward), every
    landmark (points, plane centres and the points one normal away) mirrored, the cochlea
    mirrored with it; ``side`` and ``metadata["side"]`` swapped. The only place a left
    ear is made.
    """
    flip = np.array([1.0, -1.0, 1.0])
    new_side = "left" if ear.side == "right" else "right"
    c = ear.cochlea
    cochlea = Cochlea(lumen=_mirror_surface(c.lumen), scala_tympani=_mirror_surface(c.scala_tympani),
                      landmarks={k: v * flip for k, v in c.landmarks.items()}, st_grid=c.st_grid,
                      metadata={**c.metadata, "side": new_side})
    return replace(ear, labyrinth=_mirror_surface(ear.labyrinth), cochlea=cochlea,
                   landmarks={k: v * flip for k, v in ear.landmarks.items()}, side=new_side,
                   metadata={**ear.metadata, "side": new_side})


def check_labyrinth(surface: TriSurface, *, self_intersection: bool = True) -> None:
    """Raise :class:`GeometryError` unless ``surface`` is one closed, outward, intact surface.

    Checks: every edge shared by exactly two faces, one connected component, positive
    volume, and (``self_intersection=True``) no two triangles that share no vertex
    intersecting (:func:`cimodel.geometry.intersections.find_intersections`, about 1 s for
    the labyrinth). The union in :func:`build_inner_ear` comes from ``manifold3d``, whose
    output is guaranteed free of self-intersections, so the build skips that last check.
    """
    counts = surface.edges_unique_counts
    bad = int(np.count_nonzero(counts != 2))
    if bad:
        raise GeometryError(f"labyrinth: {bad} edges are not shared by exactly two faces "
                            f"(expected a closed 2-manifold; counts seen {sorted(set(counts.tolist()))})")
    comp = vertex_components(len(surface.points), surface.edges_unique,
                             np.ones(len(surface.points), dtype=bool))
    n_comp = len(np.unique(comp[np.unique(surface.faces)]))
    if n_comp != 1:
        raise GeometryError(f"labyrinth: expected one connected surface, got {n_comp} components")
    if not surface.volume > 0:
        raise GeometryError(f"labyrinth: expected a positive volume (outward normals), got "
                            f"{surface.volume:.4g} mm^3")
    if self_intersection:
        rep = find_intersections(surface.points, surface.faces)
        if not rep.ok:
            raise GeometryError(f"labyrinth: {len(rep.pairs)} pairs of triangles intersect")


def sample_inner_ear(seed: int | None, *, side: str = "right") -> InnerEar:
    """A synthetic inner ear with cochlea and labyrinth parameters drawn with ``seed``.

    Seeding: the cochlea is ``sample_cochlea(seed)`` (the same cochlea as ``cimodel anatomy
    sample --seed``), or ``build_cochlea()`` (prior means) for ``seed=None``. The labyrinth
    parameters are drawn from an independent stream, the first child of
    ``numpy.random.SeedSequence(seed)`` (prior means for ``seed=None``). A draw whose parts
    cannot be placed (:class:`GeometryError`) is drawn again from the same stream, at most
    40 times (about one draw in eight to ten is rejected with the default priors, see the
    module docstring); the number of rejected draws is in the metadata.
    """
    if seed is not None:
        check_seed(seed)
    if seed is None:
        return build_inner_ear(build_cochlea(), None, side=side)
    if side not in ("right", "left"):
        raise ConfigError(f"side: expected 'right' or 'left', got {side!r}")
    cochlea = sample_cochlea(int(seed))
    ear, _, rejected = draw_generator_labyrinth(cochlea, labyrinth_rng(int(seed)), side=side,
                                                what=f"labyrinth from the priors (seed {seed})")
    return replace(ear, metadata={**ear.metadata, "seed": int(seed), "rejected_draws": rejected})


def labyrinth_rng(seed: int) -> np.random.Generator:
    """The labyrinth's random stream for a seed: the first child of ``SeedSequence(seed)``,
    independent of the cochlea's stream (``default_rng(seed)``), so adding a labyrinth to a
    seed's patient leaves its cochlea as it was."""
    return np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(1)[0])


def _fit_plane(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    return c, vt[2]


def _fit_circle_2d(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane and circle (Kasa) through points ``(n, 3)``: centre ``(3,)``,
    unit normal ``(3,)``, radius (mm)."""
    c, n = _fit_plane(pts)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    u, v = (pts - c) @ e1, (pts - c) @ e2
    a = np.column_stack([u, v, np.ones_like(u)])
    sol, *_ = np.linalg.lstsq(a, u ** 2 + v ** 2, rcond=None)
    r = float(math.sqrt(sol[2] + (sol[0] / 2) ** 2 + (sol[1] / 2) ** 2))
    return c + sol[0] / 2 * e1 + sol[1] / 2 * e2, n, r


def _fit_circle(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre ``(3,)`` and unit normal ``(3,)`` of the least-squares circle through ``pts``."""
    centre, n, _ = _fit_circle_2d(pts)
    return centre, n


def _fit_circle_radius(pts: np.ndarray) -> float:
    """Radius of the least-squares circle (Kasa) through points ``(n, 3)`` near a plane."""
    return _fit_circle_2d(pts)[2]


def measure_inner_ear(ear: InnerEar) -> dict[str, float]:
    """Measures of an inner ear, from its surface and landmarks.

    Returns
    -------
    dict of str to float
        ``vestibule_length_mm``, ``vestibule_width_mm``, ``vestibule_height_mm``: extents of
        the vestibule's faces along its axes (mm); ``canal_<c>_radius_mm``: radius of the
        least-squares circle through the canal's centreline (mm); ``canal_<c>_lumen_radius_mm``:
        median distance from the canal's surface vertices to its centreline, ampulla
        excluded (mm); ``angle_superior_posterior_deg``, ``angle_superior_lateral_deg``,
        ``angle_lateral_posterior_deg``: angles between the canal planes fitted to the
        canals' centrelines (the ring means of each canal tube; normals oriented as the
        landmarks'; degrees);
        ``ow_rw_distance_mm``: oval-window centre to round-window centre (mm);
        ``ow_above_rw_mm``: how far the oval-window centre lies above the round-window
        centre in the head (along :func:`head_direction` ``"superior"``; mm); ``apex_rw_distance_mm``: apex to round-window
        centre (mm); ``labyrinth_volume_mm3``, ``cochlea_volume_mm3``: enclosed volumes of
        the labyrinth and of the cochlear lumen alone (mm^3).
    """
    if not isinstance(ear, InnerEar):
        raise ConfigError(f"ear: expected an InnerEar, got {type(ear).__name__}")
    s, lm = ear.labyrinth, ear.landmarks
    out: dict[str, float] = {}
    vpts = s.points[np.unique(s.faces[s.regions["vestibule"]])] - lm["vestibule_centre"][0]
    for key, axis in zip(("length", "width", "height"), lm["vestibule_axes"]):
        proj = vpts @ axis
        out[f"vestibule_{key}_mm"] = float(proj.max() - proj.min())
    normals = {}
    for name in CANALS:
        cl = lm[f"centreline_{name}"]
        out[f"canal_{name}_radius_mm"] = _fit_circle_radius(cl)
        cpts = s.points[np.unique(s.faces[s.regions[f"canal_{name}"]])]
        d = np.linalg.norm(cpts[:, None, :] - cl[None, :, :], axis=2)
        near = np.argmin(d, axis=1)
        tube = near < int(0.6 * len(cl))  # the ampulla is at the end of the centreline
        out[f"canal_{name}_lumen_radius_mm"] = float(np.median(d[np.arange(len(cpts)), near][tube]))
        _, n = _fit_plane(cl)
        ref = lm[f"canal_{name}"][1] - lm[f"canal_{name}"][0]
        normals[name] = n if n @ ref >= 0 else -n
    for a, b in (("superior", "posterior"), ("superior", "lateral"), ("lateral", "posterior")):
        cosang = float(np.clip(normals[a] @ normals[b], -1.0, 1.0))
        out[f"angle_{a}_{b}_deg"] = math.degrees(math.acos(cosang))
    ow_c, rw_c = lm["oval_window"][0], lm["round_window"][0]
    out["ow_rw_distance_mm"] = float(np.linalg.norm(ow_c - rw_c))
    out["ow_above_rw_mm"] = float((ow_c - rw_c) @ head_direction("superior", ear.side))
    out["apex_rw_distance_mm"] = float(np.linalg.norm(lm["apex"][0] - rw_c))
    out["labyrinth_volume_mm3"] = float(s.volume)
    out["cochlea_volume_mm3"] = float(ear.cochlea.lumen.volume)
    return out
