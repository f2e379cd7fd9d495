"""Stage 2: the electrode array placed in a patient's scala tympani.

``insert_array(cochlea, design)`` takes the insertion trajectory (carried from the shape
model's reference insertion, or simulated on this cochlea), places the detailed array mesh
along it with parallel-transport frames (eq. 2–5 of Mangado et al.), and measures the result.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal, Mapping

import numpy as np
from scipy.spatial import cKDTree

from .._validation import as_points
from .._version import __version__
from ..anatomy.generator import Cochlea
from ..anatomy.measures import measure_cochlea
from ..electrode import ElectrodeDesign, ElectrodeMesh, load_design, mesh_electrode
from ..errors import ConfigError, DuctTooNarrowError, InsertionError
from ..geometry.curves import arc_length
from ..geometry.surface import TriSurface
from ..limits import RANGES
from .patient import (
    SectionCoordinates,
    clear_of_wall,
    from_section_coordinates,
    scala_tympani_lumen,
)
from .placement import (
    Placement,
    angular_insertion_depth,
    area_change,
    contact_measures,
    length_change_percent,
    place_array,
    signed_distance,
    window_depth,
)
from .reference import ReferenceInsertion, reference_config, reference_insertion
from .rod import InsertionResult, simulate_insertion

__all__ = ["ImplantedArray", "insert_array", "patient_trajectory", "INSERTION_KEYS"]

logger = logging.getLogger(__name__)

InsertionMode = Literal["reference", "simulate"]

#: Length of carrier (mm) left outside the round window by a full insertion: the array's
#: lead continues there, and the volume model needs the array to cross the round window.
LEAD_OUTSIDE_MM = 1.0

#: Keys of ``insertion.json`` (and of ``summary.json["insertion"]``).
INSERTION_KEYS = (
    "depth_mm", "angular_depth_deg", "contacts_inside", "contacts_outside", "length_change_pct",
    "area_change_pct_mean", "area_change_pct_std", "max_penetration_mm",
)


@dataclass(frozen=True, repr=False, eq=False)
class ImplantedArray:
    """An electrode array placed in a cochlea, with its measures.

    Attributes
    ----------
    design : ElectrodeDesign
    mesh : ElectrodeMesh
        The array mesh in its straight reference configuration.
    placement : Placement
        Placed vertices (same order and faces as ``mesh``), centreline and frames.
    trajectory : (j, 3) float, mm
        The insertion trajectory used, tip first.
    trajectory_s : (j,) float, mm
    entry_s : float
        Arc length of the round window along the trajectory (mm).
    insertion : {"reference", "simulate"}
        Where the trajectory came from.
    force_depth_mm, force_N : (k,) float
        Insertion force against depth (from the simulation that made the trajectory).
    measures : Mapping[str, Any]
        ``depth_mm``, ``angular_depth_deg``, ``contacts_inside``, ``contacts_outside``,
        ``length_change_pct``, ``area_change_pct_mean``, ``area_change_pct_std``,
        ``max_penetration_mm``, and per contact ``contact_angle_deg``,
        ``contact_distance_to_axis_mm`` and ``contact_to_modiolus_mm`` (to the scala
        tympani's modiolar wall along the way to the axis, the clinicians' measure; None
        outside the round window), with ``contact_to_modiolus_mm_mean``.
    area_change_pct : (m,) float
        Area change of each triangle of the array mesh (%).
    """

    design: ElectrodeDesign
    mesh: ElectrodeMesh
    placement: Placement
    trajectory: np.ndarray
    trajectory_s: np.ndarray
    entry_s: float
    insertion: str
    force_depth_mm: np.ndarray
    force_N: np.ndarray
    measures: Mapping[str, Any]
    area_change_pct: np.ndarray
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "measures", MappingProxyType(dict(self.measures)))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    def __repr__(self) -> str:
        m = self.measures
        return (f"ImplantedArray({self.design.name}, depth {m['depth_mm']:.1f} mm, "
                f"{m['angular_depth_deg']:.0f}°, contacts {m['contacts_inside']} in / "
                f"{m['contacts_outside']} out)")

    def surface(self) -> TriSurface:
        """The placed array's outer surface (regions ``silicone``, ``contact_k``)."""
        outer = self.mesh.outer_surface()
        idx = self._outer_vertex_map(outer)
        return outer.with_points(self.placement.points[idx])

    def _outer_vertex_map(self, outer: TriSurface) -> np.ndarray:
        # outer_surface() keeps the mesh's vertex numbering when it uses all vertices;
        # otherwise it renumbers: map back by coordinates of the straight mesh.
        if len(outer.points) == len(self.mesh.points):
            return np.arange(len(self.mesh.points))
        d, idx = cKDTree(self.mesh.points).query(outer.points)
        if d.max() > 1e-9:
            raise InsertionError("could not map the outer surface onto the array mesh")
        return idx

    def insertion_record(self) -> dict[str, Any]:
        """The record written to ``insertion.json``."""
        return {k: self.measures[k] for k in INSERTION_KEYS} | {
            k: v for k, v in self.measures.items() if k not in INSERTION_KEYS
        }


def _entry_arc(lumen, traj: np.ndarray, s: np.ndarray) -> float:
    """Arc length from the tip at which the trajectory crosses the round window (section 0)."""
    u = np.asarray(lumen.locate(traj), dtype=np.float64)  # > 0 past the round-window plane
    if u[0] <= 0:
        raise InsertionError("the trajectory's tip is not inside the scala tympani")
    out = np.flatnonzero(u <= 0)
    if len(out) == 0:
        return float(s[-1])
    j = int(out[0])
    f = u[j - 1] / (u[j - 1] - u[j])
    return float(s[j - 1] + f * (s[j] - s[j - 1]))


def patient_trajectory(
    reference: ReferenceInsertion, cochlea: Cochlea, *, inside_mm: float | None = None,
    wall_margin_mm: float = 0.01, min_wall_margin_mm: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The reference trajectory carried into ``cochlea``, kept clear of its wall.

    Parameters
    ----------
    reference : ReferenceInsertion
    cochlea : Cochlea
    inside_mm : float, optional
        If the carried trajectory is shorter than this inside the round window (a patient
        with a shorter duct than the reference), it is continued apically at the same
        position in the section (as a lateral-wall array follows the wall), as far as the
        scala tympani is wide enough for the tip.
    wall_margin_mm : float
        Clearance (mm) kept between the rod's surface and the wall, beyond its radius.
        0.01 mm by default (the rod model itself stands 4–20 µm off the wall). For a volume
        mesh, 0.06 mm leaves a film of fluid that tetrahedra can fill: with 0.01 mm the
        thinnest tetrahedra of the mean patient's 15-body mesh reach Q_tet 0.001, with
        0.06 mm its minimum is 0.106 (but the array then goes less deep). Where a section
        is too small for the rod and this clearance (near the tip, in a narrow apex), the
        clearance asked of the nodes there is what the section leaves (:func:`node_wall_margins`),
        down to ``min(wall_margin_mm, FACETED_WALL_MM)``; elsewhere it is kept. A tip that
        still jams is dropped (:func:`_cleared`).
    min_wall_margin_mm : float, optional
        The least clearance instead of :data:`FACETED_WALL_MM` (at least
        :data:`MIN_WALL_MARGIN_MM`): for a duct that leaves less room than that beside the
        array over most of its length (the pipeline's one retry for a full insertion
        stopped short).

    Returns
    -------
    trajectory : (N, 3) float, mm
        Tip first.
    radius_mm : (N,) float
        The rod radius at each point.
    """
    lumen = scala_tympani_lumen(cochlea)
    coords = reference.coords
    u, local = coords.u, coords.local
    radius = np.asarray(reference.radius_mm, dtype=np.float64)
    pts = from_section_coordinates(lumen, coords)
    keep = _tip_fits(lumen, u, radius)
    if keep < len(pts):  # the patient's duct is narrower than the tip there: a shallower stop
        logger.info("patient_trajectory: the carried tip does not fit; %d of %d nodes dropped",
                    len(pts) - keep, len(pts))
        pts, radius, u, local = pts[-keep:], radius[-keep:], u[-keep:], local[-keep:]
    guided = lumen.with_guide(float(radius.max()) + 0.05)
    least = min(float(wall_margin_mm), FACETED_WALL_MM if min_wall_margin_mm is None else float(min_wall_margin_mm))

    def cleared(p, r):
        return _cleared(lumen, guided, p, r, wall_margin_mm, least)

    if inside_mm is None:
        return cleared(pts, radius)
    # Continued apically if shorter than inside_mm. Keeping clear of the wall moves the
    # trajectory off the lateral wall, which shortens it (by up to 2 mm with a 0.06 mm
    # margin): the extension is then made longer by what the first pass lost, once.
    entry_raw = _entry_arc(lumen, pts, arc_length(pts))
    p_ext, r_ext = _extended(lumen, pts, radius, u[0], local[0], float(inside_mm) - entry_raw)
    first, r_first = cleared(p_ext, r_ext)
    short = float(inside_mm) - _entry_arc(lumen, first, arc_length(first))
    if short > 0.05 and len(first) == len(p_ext):
        longer, r_longer = _extended(lumen, pts, radius, u[0], local[0],
                                     float(inside_mm) - entry_raw + 1.05 * short)
        if len(longer) > len(p_ext):  # the duct has room for more: clear the longer one
            return cleared(longer, r_longer)
    return first, r_first


#: Most times :func:`_cleared` drops a jammed tip and clears the rod again.
_CLEARING_ROUNDS = 4

#: The thinnest fluid film (mm) a node is left with when a larger one is asked: the volume
#: model's wall (the cochlea's triangles) lies up to 0.025 mm inside the swept lumen that
#: the rod is cleared of (measured on patients of the shipped model, worst where the duct
#: turns tightly), so a thinner film lets the array cross the meshed wall.
FACETED_WALL_MM = 0.03


def _cleared(lumen, guided, pts: np.ndarray, radius: np.ndarray,
             wall_margin_mm: float, least: float) -> tuple[np.ndarray, np.ndarray]:
    """The rod ``pts`` (tip first) cleared of the wall, and its radii: ``(k, 3)``, ``(k,)``.

    Each node is asked the clearance its section has room for (:func:`node_wall_margins`),
    which :func:`clear_of_wall` lowers where it must, to ``least`` (``min(wall_margin_mm,
    FACETED_WALL_MM)`` unless asked otherwise). A node that still overlaps the wall is where the array stops: it
    and every node beyond it (nearer the tip) are dropped, a shallower insertion, and the
    rest is cleared again.

    Raises
    ------
    DuctTooNarrowError
        If fewer than two nodes would be left, or the rod still jams after
        :data:`_CLEARING_ROUNDS` rounds.
    """
    margins = node_wall_margins(lumen, pts, radius, wall_margin_mm, least)
    rounds = 1
    while True:
        try:
            return clear_of_wall(guided, pts, radius, margin_mm=margins, min_margin_mm=least), radius
        except DuctTooNarrowError as exc:
            keep = len(pts) - 1 - max(exc.nodes)
            if keep < 2 or rounds == _CLEARING_ROUNDS:
                raise
            rounds += 1
            logger.info("patient_trajectory: the rod jams %d nodes from its tip; the tip's %d nodes dropped",
                        max(exc.nodes), len(pts) - keep)
            pts, radius, margins = pts[-keep:], radius[-keep:], margins[-keep:]


def _extended(lumen, pts: np.ndarray, radius: np.ndarray, u_tip: float, local_tip: np.ndarray,
              missing_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The trajectory ``pts`` (tip first) continued apically by up to ``missing_mm``."""
    if missing_mm <= 0:
        return pts, radius
    ext = _extension(lumen, u_tip, local_tip, radius[0], missing_mm)
    if not len(ext):
        return pts, radius
    k = len(ext)
    ext_coords = SectionCoordinates(u=ext, local=np.repeat(local_tip[None, :], k, axis=0),
                                    axial_mm=np.zeros(k))
    return (np.concatenate([from_section_coordinates(lumen, ext_coords), pts]),
            np.concatenate([np.full(k, radius[0]), radius]))


#: The smallest clearance (mm) asked between the rod and the wall: the rod model's own
#: (it stands 4–20 µm off the wall).
MIN_WALL_MARGIN_MM = 0.01

#: Largest wall margin accepted (mm): a fifth of the basal scala tympani's height (~1 mm);
#: more leaves no room for the array in the upper turns.
MAX_WALL_MARGIN_MM = RANGES["wall_margin_mm"].hi
#: Play (mm) left in a section beyond the rod's radius and its clearance.
_PLAY_MM = 0.01


def node_wall_margins(lumen, points: np.ndarray, radius_mm: np.ndarray, wall_margin_mm: float,
                      min_margin_mm: float = MIN_WALL_MARGIN_MM) -> np.ndarray:
    """The clearance (mm) to ask of each rod node ``(n,)``: ``wall_margin_mm`` where its
    section has room for it, less where the section is smaller.

    A section of smallest half-extent ``h`` holds a rod of radius ``r`` with a clearance of
    ``h - r`` all round at best; a node is asked ``min(wall_margin_mm, h - r - play)``
    (play: 0.01 mm), and never less than ``min_margin_mm``. Asking the full
    clearance of a node whose section cannot give it pushes that node from wall to wall
    until :func:`clear_of_wall` gives up, and lowering it for the whole array (as a single
    margin must) puts the base of the array within 0.01 mm of the wall, where the faceted
    wall and the array's surface cross.

    Parameters
    ----------
    lumen : SweptLumen
    points : (n, 3) float, mm
    radius_mm : (n,) float, mm
    wall_margin_mm : float, mm
    min_margin_mm : float, mm
        The least clearance asked (default :data:`MIN_WALL_MARGIN_MM`); at most
        ``wall_margin_mm``.

    Returns
    -------
    (n,) float, mm
    """
    base = lumen.without_guide() if lumen.guide_radius_mm is not None else lumen
    u = np.asarray(base.locate(as_points(points, "points")), dtype=np.float64)
    left = _room_at(base, u) - np.asarray(radius_mm, dtype=np.float64) - _PLAY_MM
    top = max(float(wall_margin_mm), 0.0)
    return np.clip(left, min(float(min_margin_mm), top), top)


def _smallest_half_extent(lumen) -> np.ndarray:
    """Each section's smallest half-extent ``(n_sections,)`` mm: the largest rod radius it holds."""
    prof = lumen.profiles
    return 0.5 * (prof.max(axis=1) - prof.min(axis=1)).min(axis=1)


def _room_at(lumen, u: np.ndarray) -> np.ndarray:
    """The smallest half-extent (mm) of the section at each section coordinate ``u`` ``(k,)``."""
    n = lumen.n_sections
    return np.interp(np.clip(u, 0.0, n - 1), np.arange(n), _smallest_half_extent(lumen))


def _tip_fits(lumen, u: np.ndarray, radius: np.ndarray) -> int:
    """How many nodes to keep, counted from the base: all but the tip's run of nodes that lie
    in sections too small for the rod.

    A section fits a node when its smallest half-extent exceeds the node's radius by
    0.02 mm (the smallest wall margin, 0.01 mm, and 0.01 mm of play; not the wall margin
    asked for, so that a larger margin makes a tighter fit, not a shallower insertion). At
    least two nodes are kept.
    """
    ok = _room_at(lumen, u) >= radius + MIN_WALL_MARGIN_MM + _PLAY_MM
    # nodes are tip first: drop the tip's run of nodes that do not fit (a node nearer the
    # base that does not fit is clear_of_wall's to move, or to refuse)
    fits = np.flatnonzero(ok)
    first = int(fits[0]) if len(fits) else len(u)
    return max(len(u) - first, 2)


def _extension(lumen, u_tip: float, local_tip: np.ndarray, r_tip: float, missing_mm: float) -> np.ndarray:
    """Section coordinates (deepest first) continuing the trajectory beyond its tip."""
    n = lumen.n_sections
    arc = lumen.arc_length
    u_max = float(n - 1) - 0.5
    half = _smallest_half_extent(lumen)
    s_tip = float(np.interp(u_tip, np.arange(n), arc))
    us = []
    step = 0.2
    s = s_tip
    while s - s_tip < missing_mm:
        s += step
        uu = float(np.interp(s, arc, np.arange(n)))
        if uu >= u_max or np.interp(uu, np.arange(n), half) < r_tip + 0.03:
            break
        us.append(uu)
    return np.array(us[::-1])


def insert_array(
    cochlea: Cochlea,
    design: ElectrodeDesign | str = "FLEX28",
    *,
    depth_mm: float | None = None,
    contacts_out: int | None = None,
    insertion: InsertionMode = "reference",
    model=None,
    model_path=None,
    orientation: float | np.ndarray | None = None,
    config_overrides: Mapping[str, Any] | None = None,
    mesh: ElectrodeMesh | None = None,
    wall_margin_mm: float = 0.01,
    min_wall_margin_mm: float | None = None,
) -> ImplantedArray:
    """Insert an electrode array into a cochlea.

    Parameters
    ----------
    cochlea : Cochlea
        The patient (an instance of ``model`` when ``insertion="reference"``).
    design : ElectrodeDesign or str
        The array (default FLEX28).
    depth_mm : float, optional
        Insertion depth: array length inside the round window (mm). By default a full
        insertion: the array's length less 1 mm (:data:`LEAD_OUTSIDE_MM`), or as deep as
        the patient's scala tympani allows.
    contacts_out : int, optional
        Instead of a depth: leave this many basal contacts (channels; a FLEX28 pair is one)
        outside, a partial insertion (see :func:`channels_out_depth`).
    insertion : {"reference", "simulate"}
        ``"reference"`` (default): the trajectory simulated once on the shape model's mean,
        carried here through the model's correspondence. ``"simulate"``: run the mechanical
        insertion on this cochlea.
    model : ShapeModel, optional
        The shape model the cochlea comes from (default: the shipped model).
    orientation : float or (3,) float, optional
        Which way the contacts face (default: towards the modiolar axis).
    config_overrides : mapping, optional
        Insertion settings (``youngs_modulus_mpa``, ``friction``, ...) for the simulation.
    wall_margin_mm : float
        Clearance kept between the carried trajectory's rod and the wall
        (see :func:`patient_trajectory`).
    min_wall_margin_mm : float, optional
        The least clearance where a section has no room for ``wall_margin_mm`` (default
        :data:`FACETED_WALL_MM`; see :func:`patient_trajectory`).
    """
    t0 = time.perf_counter()
    if not isinstance(cochlea, Cochlea):
        raise ConfigError(f"cochlea: expected a Cochlea, got {type(cochlea).__name__}")
    if insertion not in ("reference", "simulate"):
        raise ConfigError(f"insertion: expected 'reference' or 'simulate', got {insertion!r}")
    if depth_mm is not None and contacts_out is not None:
        raise ConfigError("depth_mm / contacts_out: expected at most one of them, got both")
    RANGES["wall_margin_mm"].check(wall_margin_mm, "wall_margin_mm")
    if min_wall_margin_mm is not None:
        RANGES["wall_margin_mm"].check(min_wall_margin_mm, "min_wall_margin_mm")
    if contacts_out is not None and (int(contacts_out) != contacts_out or not 0 <= contacts_out <= 3):
        raise ConfigError(f"contacts_out: expected 0, 1, 2 or 3, got {contacts_out!r}")
    design = load_design(design) if not isinstance(design, ElectrodeDesign) else design
    if depth_mm is not None and not 0.0 < float(depth_mm) <= design.length_mm:
        raise ConfigError(
            f"depth_mm: expected a depth in (0, {design.length_mm:g}] mm (the array length), got {depth_mm!r}"
        )
    mesh = mesh if mesh is not None else mesh_electrode(design)
    cfg_over = dict(config_overrides or {})
    timings: dict[str, float] = {}

    if insertion == "reference":
        ref = reference_insertion(model, design, model_path=model_path,
                                  config=reference_config(design, **cfg_over) if cfg_over else None)
        t1 = time.perf_counter()
        traj, _ = patient_trajectory(ref, cochlea, inside_mm=design.length_mm,
                                     wall_margin_mm=wall_margin_mm, min_wall_margin_mm=min_wall_margin_mm)
        force_d, force = np.asarray(ref.depth_mm), np.asarray(ref.force_N)
        timings["trajectory_s"] = time.perf_counter() - t1
    else:
        t1 = time.perf_counter()
        lumen = scala_tympani_lumen(cochlea)
        res: InsertionResult = simulate_insertion(lumen, reference_config(design, **cfg_over),
                                                  depth_mm=depth_mm)
        traj, traj_s = np.asarray(res.trajectory), np.asarray(res.trajectory_s)
        force_d, force = np.asarray(res.depth_mm), np.asarray(res.force_N)
        timings["simulation_s"] = time.perf_counter() - t1

    lumen = scala_tympani_lumen(cochlea)
    # recompute arc length along the (possibly repositioned) trajectory
    traj_s = arc_length(traj)
    entry_s = _entry_arc(lumen, traj, traj_s)
    if entry_s < float(np.min(mesh.contact_s)):
        _refuse_too_wide(cochlea, design, traj_s, entry_s, wall_margin_mm)
    depth = depth_mm
    if insertion == "simulate" and depth is not None:
        depth = min(depth, entry_s)  # the pushed length, as far as it lies inside
    if depth is None and contacts_out is None:
        # Full insertion: all but the last LEAD_OUTSIDE_MM of the carrier, which stands for
        # the lead leaving through the round window (the volume model cuts it there).
        depth = min(entry_s, design.length_mm - LEAD_OUTSIDE_MM)
    axis = cochlea.modiolar_axis
    t2 = time.perf_counter()
    if contacts_out:
        depth = channels_out_depth(mesh.contact_s, mesh.contact_channel, int(contacts_out), entry_s)
    placement = place_array(
        mesh.points, mesh.centreline, mesh.centreline_s, traj, entry_s=entry_s,
        depth_mm=depth, contact_s=mesh.contact_s, orientation=orientation, modiolar_axis=axis,
    )
    timings["placement_s"] = time.perf_counter() - t2
    measures = _measures(cochlea, mesh, placement)
    timings["total_s"] = time.perf_counter() - t0
    return ImplantedArray(
        design=design, mesh=mesh, placement=placement, trajectory=traj, trajectory_s=traj_s,
        entry_s=entry_s, insertion=insertion, force_depth_mm=force_d, force_N=force,
        measures=measures["scalars"], area_change_pct=measures["area"],
        metadata={"cimodel_version": __version__, "timings": timings, "wall_margin_mm": wall_margin_mm,
                  "min_wall_margin_mm": min_wall_margin_mm,
                  "synthetic": bool(cochlea.metadata.get("synthetic", False))},
    )


def _refuse_too_wide(cochlea: Cochlea, design: ElectrodeDesign, traj_s: np.ndarray, entry_s: float,
                     film_mm: float) -> None:
    """Raise :class:`DuctTooNarrowError`: the carried trajectory, its jammed tip dropped,
    reaches no contact's depth inside the round window."""
    # the trajectory's tip was dropped where the rod jams: the array's own arc length there
    jam_s = max(0.0, design.length_mm - float(traj_s[-1]))
    width = 2.0 * float(design.semi_axes(np.array([min(jam_s, design.length_mm)])).max())
    raise DuctTooNarrowError(
        f"electrode: {design.name} does not fit this scala tympani: it jams {jam_s:.1f} mm from its tip, where "
        f"the carrier is {width:.2f} mm wide ({width + 2 * film_mm:.2f} mm with the {film_mm:g} mm fluid film "
        f"kept on each side), and only {max(entry_s, 0.0):.2f} mm of it would be inside the round window, no "
        f"contact (the scala tympani's section at the round window is "
        f"{measure_cochlea(cochlea).st_height_base_mm:.2f} mm high); a thinner film (wall_margin_mm) or a "
        "slimmer array may fit")


def channels_out_depth(contact_s: np.ndarray, contact_channel: np.ndarray, k: int, entry_s: float) -> float:
    """Depth (mm) that leaves the ``k`` most basal electrode contacts outside.

    A contact here is an electrical contact, a channel, as the volume model labels them
    (``contact_1`` … ``contact_12``): the two surfaces of a FLEX28 pair count as one. This
    matches the paper's figures (FLEX28, full insertion to 3 contacts out: "23 and 18 mm";
    3 channels out is 18.75 mm, 3 single surfaces out would be 21.9 mm). The round window
    lies half-way between the last channel inside and the first outside; where the duct is
    shorter, at the duct's end, if the last channel inside still clears the window
    (:func:`~cimodel.insertion.placement.window_depth`).

    Parameters
    ----------
    contact_s : (c,) float, mm
        Arc length of every contact surface from the tip.
    contact_channel : (c,) int
        Its channel (1 = most apical).
    k : int
        Channels to leave outside, 1 ≤ k < the number of channels.
    entry_s : float, mm
        Depth available along the trajectory.
    """
    s = np.asarray(contact_s, dtype=float)
    ch = np.asarray(contact_channel, dtype=int)
    n = int(ch.max())
    if not 1 <= k < n:
        raise ConfigError(f"contacts_out: expected 1 … {n - 1} (the array has {n} channels), got {k}")
    inner = float(s[ch <= n - k].max())  # most basal surface of the last channel inside
    outer = float(s[ch > n - k].min())   # most apical surface of the first channel outside
    depth = window_depth(inner, outer, entry_s, what=f"contacts_out={k}")
    if depth > entry_s:
        raise InsertionError(
            f"contacts_out={k} (depth {depth:.4g} mm) exceeds the insertion depth available along "
            f"the trajectory: {entry_s:.4g} mm from the round window (entry_s); this cochlea is too "
            f"short to keep channel {n - k} inside"
        )
    return depth


def _measures(cochlea: Cochlea, mesh: ElectrodeMesh, placement: Placement) -> dict[str, Any]:
    axis = cochlea.modiolar_axis
    rw = cochlea.round_window_centre
    ac = area_change(mesh.points, placement.points, mesh.faces)
    cm = contact_measures(placement, modiolar_axis=axis, round_window=rw, lumen=cochlea.scala_tympani)
    # Penetration into the scala tympani wall, over the part of the array inside the round
    # window (the part outside passes through the round-window opening by design).
    s_vertex = np.clip(mesh.points[:, 2], 0.0, None)
    inner = s_vertex < placement.depth_mm - 0.1
    pen = 0.0
    if inner.any():
        d = signed_distance(placement.points[inner], cochlea.scala_tympani)
        pen = float(max(0.0, d.max()))
    inside = placement.contacts_inside
    channels = mesh.contact_channel
    ch_inside = sorted({int(c) for c, i in zip(channels, inside) if i})
    scalars = {
        "depth_mm": float(placement.depth_mm),
        "angular_depth_deg": angular_insertion_depth(placement, modiolar_axis=axis, round_window=rw),
        "contacts_inside": int(inside.sum()),
        "contacts_outside": int((~inside).sum()),
        "length_change_pct": length_change_percent(mesh.centreline, placement.centreline),
        "area_change_pct_mean": float(ac.mean_percent),
        "area_change_pct_std": float(ac.std_percent),
        "max_penetration_mm": pen,
        "channels_inside": ch_inside,
        "channels_outside": sorted(set(int(c) for c in channels) - set(ch_inside)),
        "contact_angle_deg": [float(a) for a in cm.angle_deg],
        "contact_distance_to_axis_mm": [float(x) for x in cm.distance_to_axis_mm],
        "contact_to_modiolus_mm": [None if not np.isfinite(x) else float(x) for x in cm.distance_to_modiolus_mm],
        "contact_to_modiolus_mm_mean": (float(np.nanmean(cm.distance_to_modiolus_mm))
                                        if np.isfinite(cm.distance_to_modiolus_mm).any() else None),
    }
    return {"scalars": scalars, "area": np.asarray(ac.per_triangle_percent)}
