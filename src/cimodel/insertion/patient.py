"""The scala tympani of a cochlea as a swept lumen, and trajectories carried between cochleae.

The insertion simulation runs once on the reference cochlea (the mean of the shape model)
and its trajectory is carried to every patient through the shape model's correspondence,
as in section 2.2 of Mangado et al.: each trajectory point is written in *section
coordinates* of the reference scala tympani (the position between two corresponded section
rings, and the offset from the nearest wall point in units of the local section), then
rebuilt from the patient's rings. Because patients' sections differ in size, the rebuilt
trajectory is then pushed clear of the patient's wall by the array's radius where needed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .._validation import as_points
from ..anatomy.generator import Cochlea
from ..errors import ConfigError, DuctTooNarrowError, InsertionError
from .lumen import SweptLumen

__all__ = ["scala_tympani_lumen", "SectionCoordinates", "to_section_coordinates",
           "from_section_coordinates", "clear_of_wall"]

logger = logging.getLogger(__name__)


#: A section whose plane holds less than this share of the radial direction (its normal
#: within 30° of the radius: rings tilted towards the modiolus near the helicotrema, in
#: about 1 patient in 100) takes its e1 from the previous section instead.
_MIN_RADIAL_SHARE = 0.5


def _transported_where_oblique(e1: np.ndarray, radial_norm: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Unit e1 ``(n, 3)``: the radial direction in each section plane, where it is well
    defined; elsewhere the neighbouring section's e1 projected into this plane.

    ``e1`` is the radial direction projected into the planes of normals ``t`` ``(n, 3)``,
    ``radial_norm`` ``(n,)`` the length before projection. Where the plane is nearly
    normal to the radius the projection is short and swings from one section to the next
    (a 170° turn in one step was seen), which the swept lumen rightly refuses.
    """
    share = np.linalg.norm(e1, axis=1) / np.maximum(radial_norm, 1e-12)
    good = share >= _MIN_RADIAL_SHARE
    if not good.any():
        raise InsertionError("the scala tympani rings are nowhere normal to the cochlea's spiral")
    out = e1 / np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-300)
    first = int(np.argmax(good))
    order = list(range(first + 1, len(out))) + list(range(first - 1, -1, -1))
    for i in order:
        if good[i]:
            continue
        prev = out[i - 1] if i > first else out[i + 1]
        v = prev - (prev @ t[i]) * t[i]
        out[i] = v / np.linalg.norm(v)
    return out


def _section_frames(rings: np.ndarray, axis_point: np.ndarray, axis_dir: np.ndarray):
    """Origins ``(n, 3)``, frames ``(n, 3, 3)`` (rows t, e1, e2) and CCW profiles ``(n, m, 2)``."""
    centres = rings.mean(axis=1)
    x = rings - centres[:, None, :]
    # plane normal of each ring: the direction of least spread
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    t = vt[:, 2, :]
    along = np.gradient(centres, axis=0)
    t *= np.sign(np.einsum("ij,ij->i", t, along))[:, None]
    # e1: away from the modiolar axis, in the section plane
    radial = centres - axis_point - np.outer((centres - axis_point) @ axis_dir, axis_dir)
    e1 = radial - np.einsum("ij,ij->i", radial, t)[:, None] * t
    e1 = _transported_where_oblique(e1, np.linalg.norm(radial, axis=1), t)
    e2 = np.cross(t, e1)
    frames = np.stack([t, e1, e2], axis=1)
    prof = np.stack([np.einsum("nmk,nk->nm", x, e1), np.einsum("nmk,nk->nm", x, e2)], axis=-1)
    p0, p1 = prof, np.roll(prof, -1, axis=1)
    area = 0.5 * (p0[..., 0] * p1[..., 1] - p1[..., 0] * p0[..., 1]).sum(axis=1)
    if np.all(area < 0):
        prof = prof[:, ::-1]
    elif not np.all(area > 0):
        raise InsertionError("the scala tympani rings do not have a consistent orientation")
    return centres, frames, prof


def scala_tympani_lumen(cochlea: Cochlea, *, guide_radius_mm: float | None = None) -> SweptLumen:
    """The scala tympani of ``cochlea`` as a :class:`SweptLumen` (its section rings)."""
    if not isinstance(cochlea, Cochlea):
        raise ConfigError(f"cochlea: expected a Cochlea, got {type(cochlea).__name__}")
    point, axis = cochlea.modiolar_axis
    origins, frames, profiles = _section_frames(cochlea.st_rings(), point, axis)
    lumen = SweptLumen(origins=origins, frames=frames, profiles=profiles)
    return lumen.with_guide(guide_radius_mm) if guide_radius_mm is not None else lumen


@dataclass(frozen=True)
class SectionCoordinates:
    """Trajectory points in the section coordinates of a scala tympani.

    Attributes
    ----------
    u : (k,) float
        Position along the rings (ring index plus fraction); < 0 before the round window
        (then the point lies on the straight extension of the entrance).
    local : (k, 2) float
        Offset from the section centroid along (e1, e2), in units of the section's
        half-extent along e1 and e2.
    axial_mm : (k,) float
        For points before the first or beyond the last ring: distance along the section
        normal from that ring's plane (mm); 0 in between.
    """

    u: np.ndarray
    local: np.ndarray
    axial_mm: np.ndarray


def _interp_sections(lumen: SweptLumen, u: np.ndarray):
    n = lumen.n_sections
    uc = np.clip(u, 0.0, n - 1.0)
    i = np.minimum(np.floor(uc).astype(int), n - 2)
    f = (uc - i)[:, None]
    o = (1 - f) * lumen.origins[i] + f * lumen.origins[i + 1]
    fr = (1 - f)[:, :, None] * lumen.frames[i] + f[:, :, None] * lumen.frames[i + 1]
    # re-orthonormalise the interpolated frames
    t = fr[:, 0] / np.linalg.norm(fr[:, 0], axis=1, keepdims=True)
    e1 = fr[:, 1] - np.einsum("ij,ij->i", fr[:, 1], t)[:, None] * t
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(t, e1)
    prof = (1 - f)[:, :, None] * lumen.profiles[i] + f[:, :, None] * lumen.profiles[i + 1]
    centre2d = prof.mean(axis=1)
    half = 0.5 * (prof.max(axis=1) - prof.min(axis=1))
    return o, t, e1, e2, centre2d, half


def to_section_coordinates(lumen: SweptLumen, points: np.ndarray) -> SectionCoordinates:
    """Write ``points`` ``(k, 3)`` in the section coordinates of ``lumen``."""
    pts = as_points(points, "points")
    base = lumen.without_guide() if lumen.guide_radius_mm is not None else lumen
    u = np.asarray(base.locate(pts), dtype=np.float64)
    o, t, e1, e2, c2, half = _interp_sections(base, u)
    d = pts - o
    outside = (u <= 0.0) | (u >= base.n_sections - 1.0)
    axial = np.where(outside, np.einsum("ij,ij->i", d, t), 0.0)
    q = np.stack([np.einsum("ij,ij->i", d, e1), np.einsum("ij,ij->i", d, e2)], axis=1)
    local = (q - c2) / half
    return SectionCoordinates(u=u, local=local, axial_mm=axial)


def from_section_coordinates(lumen: SweptLumen, coords: SectionCoordinates) -> np.ndarray:
    """Rebuild points ``(k, 3)`` from section coordinates in another (corresponded) lumen."""
    base = lumen.without_guide() if lumen.guide_radius_mm is not None else lumen
    o, t, e1, e2, c2, half = _interp_sections(base, coords.u)
    q = c2 + coords.local * half
    return o + q[:, :1] * e1 + q[:, 1:] * e2 + coords.axial_mm[:, None] * t


#: clear_of_wall's relaxation: every this many passes, a node still too close to the wall
#: is asked this much less clearance (mm), down to its ``min_margin_mm``.
_RELAX_EVERY = 50
_RELAX_STEP_MM = 0.01


def _per_node(value: float | np.ndarray, n: int, name: str) -> np.ndarray:
    """``value`` (mm) as a fresh ``(n,)`` array of finite values >= 0, or a ConfigError."""
    v = np.array(value, dtype=np.float64)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,):
        raise ConfigError(f"{name}: expected a float or shape ({n},), got shape {v.shape}")
    if not np.all(np.isfinite(v) & (v >= 0)):
        raise ConfigError(f"{name}: expected finite values >= 0 mm, got a minimum of {np.nanmin(v)}")
    return v


def clear_of_wall(
    lumen: SweptLumen,
    points: np.ndarray,
    radius_mm: np.ndarray,
    *,
    margin_mm: float | np.ndarray = 0.01,
    min_margin_mm: float | np.ndarray | None = None,
    iterations: int = 300,
    tolerance_mm: float = 0.005,
    smooth: float = 0.05,
) -> np.ndarray:
    """Move rod nodes so that each stands at least its radius plus ``margin_mm`` from the wall.

    Nodes too close to the wall are moved along the gradient of the gap; a light Laplacian
    smoothing of the displacement between passes keeps the curve fair without shortening it. If the margin cannot be reached
    everywhere, an overlap of the rod with the wall up to ``tolerance_mm`` is accepted;
    beyond that :class:`~cimodel.errors.DuctTooNarrowError` says the lumen is too narrow
    for the rod.

    Parameters
    ----------
    lumen : SweptLumen
    points : (n, 3) float, mm
        Rod nodes.
    radius_mm : (n,) float, mm
        Rod radius at each node.
    margin_mm : float or (n,) float, mm
        Clearance beyond the radius, one for all nodes or one each.
    min_margin_mm : float or (n,) float, mm, optional
        If given, a node still too close to the wall after each 50 passes is asked
        0.01 mm less clearance, down to this (a section too small for its clearance
        otherwise pushes the node from wall to wall until the passes run out), and a node
        left nearer the wall than its radius plus this is an error. Without it, a node
        short of its margin is accepted if it does not overlap the wall.

    Returns
    -------
    (n, 3) float, mm
        The moved nodes.
    """
    x = as_points(points, "points").copy()
    x0 = x.copy()
    r = np.asarray(radius_mm, dtype=np.float64)
    if r.shape != (len(x),):
        raise ConfigError(f"radius_mm: expected shape ({len(x)},), got {r.shape}")
    m = _per_node(margin_mm, len(x), "margin_mm")
    if min_margin_mm is not None:
        floor = np.minimum(m, _per_node(min_margin_mm, len(x), "min_margin_mm"))
    stuck = None
    for it in range(iterations):
        gap, grad = lumen.gap_and_gradient(x)
        excess = gap + r + m  # > 0: closer to the wall than radius + margin
        bad = excess > 0
        if not bad.any():
            return x
        if min_margin_mm is not None and it % _RELAX_EVERY == _RELAX_EVERY - 1:
            if np.all(m[bad] <= floor[bad]):
                # every node still too close asks no more than its floor already: if 50
                # passes more did not bring the worst overlap down, more passes will not
                worst = float((gap + r)[bad].max())
                if stuck is not None and worst > stuck - 1e-4:
                    break
                stuck = worst
            m[bad] = np.maximum(m[bad] - _RELAX_STEP_MM, floor[bad])
        gn = grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-12)
        # over-relaxed (1.5 ×): a node pressed into a corner of the section (the lateral wall
        # and the partition) otherwise oscillates between the two walls for hundreds of passes
        x[bad] -= (1.5 * excess[bad] + 0.2 * m[bad])[:, None] * gn[bad]
        if smooth > 0 and len(x) > 2:
            # smooth the displacement, not the curve: a Laplacian of the positions pulls a
            # spiral inwards pass after pass (300 passes shortened a 28 mm trajectory by 13 %)
            disp = x - x0
            lap = np.zeros_like(x)
            lap[1:-1] = 0.5 * (disp[:-2] + disp[2:]) - disp[1:-1]
            x += smooth * lap
    gap = lumen.gap(x)
    # without a floor: clear of the wall, if not by the full margin; with one: by the floor
    excess = gap + r + (floor if min_margin_mm is not None else 0.0)
    if np.all(excess <= tolerance_mm):
        logger.info("clear_of_wall: margin %.3f mm not reached everywhere (worst overlap %.4f mm)",
                    float(m.max()), float((gap + r).max()))
        return x
    what = "its radius plus the smallest clearance asked" if min_margin_mm is not None else "its radius"
    raise DuctTooNarrowError(
        f"the scala tympani is too narrow for the array: a node stays {float(excess.max()):.4f} mm "
        f"closer to the wall than {what} after repositioning",
        nodes=tuple(np.flatnonzero(excess > tolerance_mm)),
    )
