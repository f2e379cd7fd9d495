"""The rigid lumen an electrode array is pushed into: a swept-section tube.

A :class:`SweptLumen` is the scala tympani as the cochlea generator represents it: a
sequence of section planes, each with an origin, an orthonormal frame and a boundary polygon.
Between the planes the tube is interpolated smoothly, and :meth:`SweptLumen.gap` gives a
signed distance to its wall (positive outside) with an exact gradient of that approximation.

A straight insertion guide (the sheath that leads the array to the round window) can be
prepended before the entrance with :meth:`SweptLumen.with_guide`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import Callable, Literal, Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from .._validation import as_frames, as_points, check_positive
from ..errors import ConfigError
from ..geometry.curves import arc_length

__all__ = ["SweptLumen"]

logger = logging.getLogger(__name__)

#: Tolerance on the orthonormality of the section frames.
_FRAME_TOL = 1e-6
#: Convergence of the section coordinate (in section-index units).
_U_TOL = 1e-12

ProfileShape = Literal["ellipse", "half_ellipse"]


def _polygon_area_centroid(profiles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed areas ``(n,)`` (mm², > 0 counter-clockwise) and centroids ``(n, 2)`` (mm)."""
    x, y = profiles[..., 0], profiles[..., 1]
    xn, yn = np.roll(x, -1, axis=-1), np.roll(y, -1, axis=-1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum(axis=-1)
    safe = np.where(np.abs(area) > 0, area, 1.0)
    cx = ((x + xn) * cross).sum(axis=-1) / (6.0 * safe)
    cy = ((y + yn) * cross).sum(axis=-1) / (6.0 * safe)
    return area, np.stack([cx, cy], axis=-1)


def _smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``3x² − 2x³`` on [0, 1] (clamped outside) and its derivative."""
    xc = np.clip(x, 0.0, 1.0)
    return xc * xc * (3.0 - 2.0 * xc), 6.0 * xc * (1.0 - xc)


def _polygon_sdf(
    q: np.ndarray, poly: np.ndarray, poly_u: np.ndarray | None, q_u: np.ndarray | None,
    smoothing: float,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Signed distance of 2D points to their own polygons, with derivatives.

    Parameters
    ----------
    q : (k, 2) float
        Query points in section coordinates (mm).
    poly : (k, m + 1, 2) float
        One counter-clockwise polygon per query point (mm), first vertex repeated at the end.
    poly_u : (k, m + 1, 2) float or None
        Derivative of the polygon vertices with respect to the section coordinate.
    q_u : (k, 2) float or None
        Derivative of ``q`` with respect to the section coordinate at fixed 3D position.
    smoothing : float
        Width (mm) of the log-sum-exp smooth minimum over the edges used for inside points;
        0 gives the exact distance.

    Returns
    -------
    sdf : (k,) float
        Negative inside, positive outside (mm).
    grad_q : (k, 2) float or None
        Gradient with respect to ``q`` (only when ``poly_u`` is given).
    dsdf_du : (k,) float or None
        Total derivative with respect to the section coordinate at fixed 3D position.
    """
    ax, ay = poly[:, :-1, 0], poly[:, :-1, 1]
    bx, by = poly[:, 1:, 0], poly[:, 1:, 1]
    abx, aby = bx - ax, by - ay
    qx, qy = q[:, :1], q[:, 1:]
    aqx, aqy = qx - ax, qy - ay
    len2 = np.maximum(abx * abx + aby * aby, 1e-300)
    tau = np.clip((aqx * abx + aqy * aby) / len2, 0.0, 1.0)
    dx, dy = aqx - tau * abx, aqy - tau * aby  # from the closest point on each edge to q
    dist = np.sqrt(dx * dx + dy * dy)
    kk = np.arange(len(q))
    imin = np.argmin(dist, axis=1)
    dmin = dist[kk, imin]

    # Crossing-number inside test (even-odd rule; exact for simple polygons).
    straddle = (ay > qy) != (by > qy)
    den = np.where(straddle, by - ay, 1.0)
    x_cross = ax + (qy - ay) * abx / den
    inside = (np.count_nonzero(straddle & (qx < x_cross), axis=1) % 2) == 1

    use_smooth = inside & (smoothing > 0.0)
    weights = None
    if smoothing > 0.0 and np.any(use_smooth):
        expo = np.exp(-(dist - dmin[:, None]) / smoothing)
        z = expo.sum(axis=1)
        weights = expo / z[:, None]
        unsigned = np.where(use_smooth, dmin - smoothing * np.log(z), dmin)
    else:
        unsigned = dmin
    sdf = np.where(inside, -unsigned, unsigned)
    if poly_u is None:
        return sdf, None, None

    # Unit vectors from the wall to q; on the wall fall back to the edge normal.
    safe = dist > 1e-12
    inv = np.where(safe, 1.0 / np.where(safe, dist, 1.0), 0.0)
    side = np.where(inside, 1.0, -1.0)[:, None] / np.sqrt(len2)
    nx = np.where(safe, dx * inv, -aby * side)
    ny = np.where(safe, dy * inv, abx * side)
    # d(dist_e)/du at fixed 3D point: n_e . (q_u - (1 - tau) a_u - tau b_u)
    aux, auy = poly_u[:, :-1, 0], poly_u[:, :-1, 1]
    bux, buy = poly_u[:, 1:, 0], poly_u[:, 1:, 1]
    wux = aux + tau * (bux - aux)
    wuy = auy + tau * (buy - auy)
    ddist_du = nx * (q_u[:, :1] - wux) + ny * (q_u[:, 1:] - wuy)

    sign = np.where(inside, -1.0, 1.0)
    g_unsigned = np.stack([nx[kk, imin], ny[kk, imin]], axis=1)
    du_unsigned = ddist_du[kk, imin]
    if weights is not None:
        g_smooth = np.stack([(weights * nx).sum(axis=1), (weights * ny).sum(axis=1)], axis=1)
        du_smooth = (weights * ddist_du).sum(axis=1)
        g_unsigned = np.where(use_smooth[:, None], g_smooth, g_unsigned)
        du_unsigned = np.where(use_smooth, du_smooth, du_unsigned)
    return sdf, sign[:, None] * g_unsigned, sign * du_unsigned


def _checked_frames(frames: np.ndarray, origins: np.ndarray) -> np.ndarray:
    """The section frames ``(n, 3, 3)``, checked against the origins ``(n, 3)`` (mm).

    Raises :class:`ConfigError` unless the frames are finite, orthonormal and right-handed,
    turn by less than 90 degrees between neighbouring sections, and every origin lies ahead
    of the previous section plane.
    """
    n = len(origins)
    frm = as_frames(frames, "frames", n=n)
    if not np.all(np.isfinite(frm)):
        raise ConfigError("frames: expected finite values, got NaN or infinity")
    gram = np.einsum("nij,nkj->nik", frm, frm)
    err = np.abs(gram - np.eye(3)).max(axis=(1, 2))
    if err.max() > _FRAME_TOL:
        i = int(np.argmax(err))
        raise ConfigError(
            f"frames: expected orthonormal rows (t, e1, e2), section {i} deviates by "
            f"{err[i]:.3g}"
        )
    det = np.linalg.det(frm)
    if np.any(det < 0):
        i = int(np.argmax(det < 0))
        raise ConfigError(
            f"frames: expected right-handed frames (e1 x e2 = t), section {i} has "
            f"determinant {det[i]:.3g}"
        )
    t = frm[:, 0]
    for name, row in (("t", 0), ("e1", 1), ("e2", 2)):
        dots = np.einsum("ij,ij->i", frm[:-1, row], frm[1:, row])
        if np.any(dots <= 0):
            i = int(np.argmax(dots <= 0))
            raise ConfigError(
                f"frames: expected {name} to turn by less than 90 degrees between "
                f"neighbouring sections, sections {i} and {i + 1} have {name}.{name} = "
                f"{dots[i]:.3g}"
            )
    adv = np.einsum("ij,ij->i", t[:-1], origins[1:] - origins[:-1])
    if np.any(adv <= 0):
        i = int(np.argmax(adv <= 0))
        raise ConfigError(
            f"origins: expected each origin ahead of the previous section plane, origin "
            f"{i + 1} lies {adv[i]:.3g} mm along t of section {i}"
        )
    return frm


def _checked_profiles(profiles: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The profiles ``(n, m, 2)`` (mm), checked, and their centroids ``(n, 2)`` (mm).

    Raises :class:`ConfigError` unless there are ``n`` finite counter-clockwise polygons of
    at least 3 vertices each.
    """
    prof = np.asarray(profiles, dtype=np.float64)
    if prof.ndim != 3 or prof.shape[0] != n or prof.shape[2] != 2 or prof.shape[1] < 3:
        raise ConfigError(
            f"profiles: expected an array of shape ({n}, m, 2) with m >= 3, got shape "
            f"{prof.shape}"
        )
    if not np.all(np.isfinite(prof)):
        raise ConfigError("profiles: expected finite values, got NaN or infinity")
    area, cen = _polygon_area_centroid(prof)
    if np.any(area <= 0):
        i = int(np.argmax(area <= 0))
        raise ConfigError(
            f"profiles: expected counter-clockwise polygons (area > 0), section {i} has "
            f"signed area {area[i]:.3g} mm²"
        )
    return prof, cen


@dataclass(frozen=True, repr=False, eq=False)
class SweptLumen:
    """A tube swept by a sequence of planar sections, optionally led in by a straight guide.

    Attributes
    ----------
    origins : (n, 3) float64, mm
        A point in each section plane, ordered from the entrance (round window) to the far
        end (apex).
    frames : (n, 3, 3) float64
        Rows ``(t, e1, e2)`` of each section, orthonormal and right-handed
        (``e1 × e2 = t``). ``t`` is the plane normal, pointing roughly along the duct
        towards the apex (it need not be the exact centreline tangent); ``e1, e2`` span the
        section plane.
    profiles : (n, m, 2) float64, mm
        Boundary of each section: a closed simple polygon, counter-clockwise in ``(e1, e2)``
        coordinates about the origin (last vertex not repeated). Vertex ``j`` of one section
        corresponds to vertex ``j`` of the next; the same ``m`` for every section.
    guide_radius_mm : float or None
        Inner radius of the straight insertion guide before the entrance; ``None`` for no
        guide (the first section is then extruded backwards).
    guide_blend_mm : float
        Length (mm of centreline) over which the guide blends into the lumen.

    Notes
    -----
    **Interpolation.** The section data (origins, frames, vertices and centreline arc
    length) are interpolated by cubic splines in the section index ``u ∈ [0, n − 1]``.
    A point ``x`` belongs to the interpolated plane through it, ``t(u)·(x − o(u)) = 0``;
    ``u(x)`` is found by a discrete walk between consecutive section planes from a
    warm-start index and a safeguarded Newton iteration inside the bracketing pair.

    **Gap.** The gap is the 2D signed distance, in that plane, from
    ``q = (e1(u)·(x − o(u)), e2(u)·(x − o(u)))`` to the interpolated polygon. This is the
    3D distance to the wall when the wall is parallel to ``t`` where it is closest (a
    straight tube, a torus with its planes through the axis, any tube whose sections are
    normal to the duct); where the wall is inclined by an angle ``α`` to ``t`` (taper,
    tilted planes) it over-estimates the distance by a factor ``1/cos α``. The polygon
    itself differs from a smooth wall by its chord error (``r(1 − cos(π/m))`` for a circle
    of radius ``r``).

    Beyond the last section the last profile is extruded along ``t``; before the first it
    is extruded backwards unless a guide is attached. The guide is a straight circular tube
    on the axis through the first section's centroid along ``t_0``; over the first
    ``guide_blend_mm`` of centreline the signed distances of guide and lumen are blended
    with a smoothstep, so the wall and the gradient are continuous.

    The swept tube is well defined only while neighbouring section planes do not cross
    inside it, i.e. while the section half-width stays below the bend radius of the duct.

    **Cost.** All queries are vectorised; with a warm-start hint, a gap and gradient for
    150 points against 64-vertex profiles takes about 1–3 ms.
    """

    origins: np.ndarray
    frames: np.ndarray
    profiles: np.ndarray
    guide_radius_mm: float | None = None
    guide_blend_mm: float = 0.5

    _centroids2d: np.ndarray = field(init=False, repr=False)
    _centerline: np.ndarray = field(init=False, repr=False)
    _arc: np.ndarray = field(init=False, repr=False)
    _coef_ot: np.ndarray = field(init=False, repr=False)
    _coef_rest: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        org = as_points(self.origins, "origins")
        n = len(org)
        if n < 2:
            raise ConfigError(f"origins: expected at least 2 sections, got {n}")
        frm = _checked_frames(self.frames, org)
        prof, cen = _checked_profiles(self.profiles, n)
        if self.guide_radius_mm is not None:
            object.__setattr__(
                self, "guide_radius_mm", check_positive(self.guide_radius_mm,
                                                        "guide_radius_mm", unit="mm")
            )
        object.__setattr__(
            self, "guide_blend_mm", check_positive(self.guide_blend_mm, "guide_blend_mm",
                                                   unit="mm")
        )

        t = frm[:, 0]
        centerline = org + cen[:, :1] * frm[:, 1] + cen[:, 1:] * frm[:, 2]
        arc = arc_length(centerline)
        idx = np.arange(n, dtype=np.float64)
        ot = np.concatenate([org, t], axis=1)
        rest = np.concatenate(
            [frm[:, 1], frm[:, 2], arc[:, None],
             np.concatenate([prof, prof[:, :1]], axis=1).reshape(n, -1)], axis=1
        )
        read_only = {"origins": org, "frames": frm, "profiles": prof, "_centroids2d": cen,
                     "_centerline": centerline, "_arc": arc}
        for name, arr in read_only.items():
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "_coef_ot", _spline_coefficients(idx, ot))
        object.__setattr__(self, "_coef_rest", _spline_coefficients(idx, rest))

    def __repr__(self) -> str:
        guide = "none" if self.guide_radius_mm is None else f"{self.guide_radius_mm:g} mm"
        return (
            f"SweptLumen(sections={self.n_sections}, vertices={self.n_vertices}, "
            f"length={self.length_mm:.3f} mm, guide={guide})"
        )

    # ------------------------------------------------------------------ properties
    @property
    def n_sections(self) -> int:
        """Number of sections ``n``."""
        return len(self.origins)

    @property
    def n_vertices(self) -> int:
        """Number of vertices ``m`` of every profile."""
        return self.profiles.shape[1]

    @property
    def centerline(self) -> np.ndarray:
        """Section centroids ``(n, 3)`` float, mm, from the entrance to the far end."""
        return self._centerline

    @property
    def arc_length(self) -> np.ndarray:
        """Cumulative arc length ``(n,)`` float (mm) of the centroid polyline, 0 at the entrance."""
        return self._arc

    @property
    def length_mm(self) -> float:
        """Length of the centreline (mm)."""
        return float(self._arc[-1])

    @property
    def entrance(self) -> np.ndarray:
        """Centroid of the first section ``(3,)`` (mm): the point the guide axis passes through."""
        return self._centerline[0].copy()

    @property
    def entrance_direction(self) -> np.ndarray:
        """Unit insertion direction ``(3,)``: ``t`` of the first section (into the lumen)."""
        return self.frames[0, 0].copy()

    def with_guide(self, radius_mm: float, *, blend_mm: float = 0.5) -> SweptLumen:
        """Return a copy with a straight insertion guide before the entrance.

        Parameters
        ----------
        radius_mm : float
            Inner radius of the guide tube (mm); typically the array's base radius plus a
            clearance of about 0.05 mm.
        blend_mm : float
            Length of centreline (mm) over which the guide blends into the lumen.
        """
        return replace(self, guide_radius_mm=radius_mm, guide_blend_mm=blend_mm)

    def without_guide(self) -> SweptLumen:
        """Return a copy without insertion guide."""
        return replace(self, guide_radius_mm=None)

    def wall_points(self) -> np.ndarray:
        """The profile vertices in 3D, ``(n, m, 3)`` float (mm), for plotting and meshing."""
        p = self.profiles
        return (
            self.origins[:, None, :]
            + p[..., :1] * self.frames[:, None, 1]
            + p[..., 1:] * self.frames[:, None, 2]
        )

    # ------------------------------------------------------------------ queries
    def locate(self, points: np.ndarray, *, hint: np.ndarray | None = None) -> np.ndarray:
        """Section coordinate of each point.

        Parameters
        ----------
        points : (k, 3) float
            Query points (mm).
        hint : (k,) float, optional
            Section coordinates of nearby earlier positions of the same points (a warm start).
            Section planes are infinite, so a point lies between many pairs of planes of a
            spiral; the walk from the hint picks the pair nearest to it in index, and a hint
            far from the point gives a wrong section. Without a hint, the local minima of
            the distance to the section centroids (one per nearby turn) and the entrance
            are tried and the section with the smallest signed distance is kept (the signed
            distance of a union), at about four times the cost.

        Returns
        -------
        (k,) float
            ``u`` in ``[0, n − 1]`` inside the swept part (integer values on the section
            planes); before the entrance / beyond the far end it continues linearly with the
            axial distance from the first / last plane in units of the section spacing.
        """
        pts = as_points(points, "points")
        hint_arr = self._check_hint(hint, len(pts))
        if hint_arr is None:
            hint_arr = self._query(pts, None, 0.0, gradient=False)[2]
        u, before, after, f0, fl = self._solve_u(pts, hint_arr)
        n = self.n_sections
        sp0 = float(self.frames[0, 0] @ (self.origins[1] - self.origins[0]))
        spl = float(self.frames[-1, 0] @ (self.origins[-1] - self.origins[-2]))
        u = np.where(before, f0 / sp0, u)
        return np.where(after, (n - 1) + fl / spl, u)

    def arc_length_at(self, section: np.ndarray) -> np.ndarray:
        """Centreline arc length (mm) at section coordinates ``(k,)`` (see :meth:`locate`).

        Linear beyond the ends, with the end spacing.
        """
        u = np.asarray(section, dtype=np.float64)
        shape = u.shape
        u = u.ravel()
        n = self.n_sections
        s = _spline_eval(self._coef_rest, np.clip(u, 0.0, n - 1.0))[0][:, 6]
        s = np.where(u < 0, u * (self._arc[1] - self._arc[0]), s)
        s = np.where(u > n - 1, self._arc[-1] + (u - (n - 1)) * (self._arc[-1] - self._arc[-2]), s)
        return s.reshape(shape)

    def gap(
        self, points: np.ndarray, *, hint: np.ndarray | None = None, smoothing_mm: float = 0.0
    ) -> np.ndarray:
        """Signed distance ``(k,)`` (mm) from the points to the wall; positive outside.

        Parameters
        ----------
        points : (k, 3) float
            Query points (mm).
        hint : (k,) float, optional
            Warm-start section coordinates (see :meth:`locate`).
        smoothing_mm : float
            If > 0, inside points use a log-sum-exp smooth minimum of width ``smoothing_mm``
            over the polygon edges instead of the exact minimum. This makes the distance
            differentiable where two walls are equally close (corners of the profile), at the
            price of a slight under-estimate (at most ``smoothing_mm · ln m``).

        Returns
        -------
        (k,) float
            The approximate signed distance described in the class notes (mm).
        """
        return self.query(points, hint=hint, smoothing_mm=smoothing_mm, gradient=False)[0]

    def gap_and_gradient(
        self, points: np.ndarray, *, hint: np.ndarray | None = None, smoothing_mm: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance ``(k,)`` (mm) and its exact gradient ``(k, 3)`` (see :meth:`gap`)."""
        g, grad, _ = self.query(points, hint=hint, smoothing_mm=smoothing_mm, gradient=True)
        return g, grad

    def query(
        self,
        points: np.ndarray,
        *,
        hint: np.ndarray | None = None,
        smoothing_mm: float = 0.0,
        gradient: bool = True,
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Signed distance, its gradient and the section coordinates, in one pass.

        What a solver that follows points along the lumen needs at every iteration: the
        gap and its gradient for the energy, and the section coordinates as the warm start
        (``hint``) of the next query of the same points.

        Parameters
        ----------
        points : (k, 3) float
            Query points (mm), finite.
        hint : (k,) float, optional
            Warm-start section coordinates (see :meth:`locate`).
        smoothing_mm : float
            Width (mm) of the smooth minimum over the profile edges (see :meth:`gap`).
        gradient : bool
            Whether to compute the gradient.

        Returns
        -------
        gap : (k,) float
            Signed distance to the wall (mm), positive outside (as :meth:`gap`).
        gradient : (k, 3) float or None
            Its exact gradient (as :meth:`gap_and_gradient`); ``None`` if not asked for.
        section : (k,) float
            Section coordinate of each point, clamped to ``[0, n − 1]`` (unlike
            :meth:`locate`, which continues it beyond the ends).

        Raises
        ------
        ConfigError
            If the points or the hint are malformed or not finite, or ``smoothing_mm < 0``.
        """
        pts = as_points(points, "points")
        return self._query(pts, self._check_hint(hint, len(pts)), float(smoothing_mm),
                           gradient=gradient)

    # ------------------------------------------------------------------ internals
    def _check_hint(self, hint: np.ndarray | None, k: int) -> np.ndarray | None:
        if hint is None:
            return None
        h = np.asarray(hint, dtype=np.float64).ravel()
        if h.shape != (k,) or not np.all(np.isfinite(h)):
            raise ConfigError(f"hint: expected {k} finite section coordinates, got shape "
                              f"{np.shape(hint)}")
        return h

    def _candidate_cells(self, pts: np.ndarray, n_best: int = 3) -> np.ndarray:
        """Starting cells ``(k, n_best + 1)`` for points without a hint.

        The local minima (along the duct) of the distance to the section centroids, one per
        turn the point is near, the ``n_best`` closest, plus the entrance cell 0.
        """
        n = self.n_sections
        c = self._centerline
        c2 = np.einsum("ij,ij->i", c, c)
        out = np.zeros((len(pts), n_best + 1), dtype=np.intp)
        for start in range(0, len(pts), 1024):  # chunks bound the memory
            p = pts[start:start + 1024]
            d2 = c2[None, :] - 2.0 * p @ c.T
            pad = np.pad(d2, ((0, 0), (1, 1)), constant_values=np.inf)
            is_min = (d2 <= pad[:, :-2]) & (d2 <= pad[:, 2:])
            d2 = np.where(is_min, d2, np.inf)
            k_best = min(n_best, n)
            best = np.argpartition(d2, k_best - 1, axis=1)[:, :k_best]
            # Fewer minima than n_best: repeat the nearest one.
            first = best[np.arange(len(p)), np.argmin(np.take_along_axis(d2, best, 1), 1)]
            best = np.where(np.isfinite(np.take_along_axis(d2, best, 1)), best, first[:, None])
            out[start:start + 1024, :k_best] = best
            if k_best < n_best:
                out[start:start + 1024, k_best:n_best] = first[:, None]
        return np.clip(out, 0, n - 2)

    def _plane_value(self, pts: np.ndarray, j: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", self.frames[j, 0], pts - self.origins[j])

    def _solve_u(
        self, pts: np.ndarray, hint: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Section coordinate by a plane walk and a bracketed Newton iteration.

        Returns ``u`` clamped to ``[0, n − 1]``, the masks of points before the first and
        beyond the last plane, and the plane values of the bracketing pair of sections.
        """
        n = self.n_sections
        j = np.clip(np.floor(hint), 0, n - 2).astype(np.intp)
        # Walk: forward while the point is ahead of plane j+1, back while behind plane j.
        fa = self._plane_value(pts, j)
        fb = self._plane_value(pts, j + 1)
        for _ in range(n + 1):
            fwd = (fb >= 0.0) & (j < n - 2)
            bwd = ~fwd & (fa < 0.0) & (j > 0)
            moved = fwd | bwd
            if not np.any(moved):
                break
            j = j + fwd.astype(np.intp) - bwd.astype(np.intp)
            fa = np.where(moved, self._plane_value(pts, j), fa)
            fb = np.where(moved, self._plane_value(pts, j + 1), fb)
        # Planes are infinite: "before the entrance" is decided where the walk stopped.
        before = (j == 0) & (fa < 0.0)
        after = (j == n - 2) & (fb >= 0.0)
        u = np.where(before, 0.0, np.where(after, n - 1.0, 0.0))
        idx = np.nonzero(~(before | after))[0]
        if idx.size:
            u[idx] = self._newton_u(pts[idx], j[idx], fa[idx], fb[idx])
        return u, before, after, fa, fb

    def _newton_u(self, pts: np.ndarray, j: np.ndarray, fa: np.ndarray,
                  fb: np.ndarray) -> np.ndarray:
        """Root of ``t(u)·(x − o(u))`` in ``[j, j + 1]`` (safeguarded Newton)."""
        lo = j.astype(np.float64)
        hi = lo + 1.0
        denom = np.where(fa - fb > 0, fa - fb, 1.0)
        u = lo + np.clip(fa / denom, 0.0, 1.0)
        for _ in range(60):
            val, der = _spline_eval(self._coef_ot, u, derivative=True)
            rel = pts - val[:, :3]
            t = val[:, 3:]
            f = (t * rel).sum(axis=1)
            fu = (der[:, 3:] * rel).sum(axis=1) - (t * der[:, :3]).sum(axis=1)
            lo = np.where(f >= 0.0, u, lo)
            hi = np.where(f < 0.0, u, hi)
            ok = fu < 0.0
            trial = u - f / np.where(ok, fu, -1.0)
            bad = ~ok | (trial < lo) | (trial > hi)
            trial = np.where(bad, 0.5 * (lo + hi), trial)
            done = np.abs(trial - u).max() < _U_TOL
            u = trial
            if done:
                break
        return u

    def _query(
        self, pts: np.ndarray, hint: np.ndarray | None, smoothing: float, gradient: bool
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Signed distance ``(k,)``, its gradient ``(k, 3)`` and section coordinates ``(k,)``."""
        if smoothing < 0 or not np.isfinite(smoothing):
            raise ConfigError(f"smoothing_mm: expected a value >= 0, got {smoothing!r}")
        if hint is None:
            # The lumen is the union of its parts near the point: keep the smallest distance.
            cand = self._candidate_cells(pts)
            best = None
            for c in range(cand.shape[1]):
                res = self._query(pts, cand[:, c].astype(np.float64), smoothing, gradient)
                if best is None:
                    best = res
                    continue
                better = res[0] < best[0]
                best = (
                    np.where(better, res[0], best[0]),
                    None if not gradient else np.where(better[:, None], res[1], best[1]),
                    np.where(better, res[2], best[2]),
                )
            return best
        k = len(pts)
        u, before, after, _, _ = self._solve_u(pts, hint)
        guided = self.guide_radius_mm is not None
        sdf = np.zeros(k)
        grad = np.zeros((k, 3)) if gradient else None
        # Points in the guide never need the lumen.
        lum = np.nonzero(~before)[0] if guided else np.arange(k)
        if lum.size:
            sl, gl, s_arc, s_u, grad_u = self._lumen_sdf(
                pts[lum], u[lum], (before | after)[lum], smoothing, gradient
            )
            sdf[lum] = sl
            if gradient:
                grad[lum] = gl
        if not guided:
            return sdf, grad, u
        blend = self.guide_blend_mm
        near = np.zeros(k, dtype=bool)
        if lum.size:
            near[lum] = s_arc < blend
        use = np.nonzero(before | near)[0]
        if use.size:
            axis = self.frames[0, 0]
            rel0 = pts[use] - self._centerline[0]
            perp = rel0 - (rel0 @ axis)[:, None] * axis
            rho = np.sqrt((perp * perp).sum(axis=1))
            dg = rho - self.guide_radius_mm
            # Position of each used point within the lumen subset (for the blend ones).
            pos = np.full(k, -1)
            pos[lum] = np.arange(lum.size)
            p_use = pos[use]
            inb = p_use >= 0
            beta = np.zeros(use.size)
            dbeta = np.zeros(use.size)
            if np.any(inb):
                beta[inb], dbeta[inb] = _smoothstep(s_arc[p_use[inb]] / blend)
            lum_sdf = sdf[use]
            sdf[use] = (1.0 - beta) * dg + beta * lum_sdf
            if gradient:
                ggrad = perp / np.where(rho > 1e-15, rho, 1.0)[:, None]
                dbdx = np.zeros((use.size, 3))
                if np.any(inb):
                    pu = p_use[inb]
                    dbdx[inb] = (dbeta[inb] * s_u[pu] / blend)[:, None] * grad_u[pu]
                grad[use] = (1.0 - beta)[:, None] * ggrad + beta[:, None] * grad[use] \
                    + (lum_sdf - dg)[:, None] * dbdx
        return sdf, grad, u

    def _lumen_sdf(self, pts: np.ndarray, u: np.ndarray, clamped: np.ndarray,
                   smoothing: float, gradient: bool):
        """Signed distance to the swept part (no guide), gradient, arc length and ∇u."""
        m = self.n_vertices
        val, der = _spline_eval(self._coef_ot, u, derivative=gradient)
        rval, rder = _spline_eval(self._coef_rest, u, derivative=gradient)
        o, t = val[:, :3], val[:, 3:]
        e1, e2, s_arc = rval[:, 0:3], rval[:, 3:6], rval[:, 6]
        poly = rval[:, 7:].reshape(-1, m + 1, 2)
        rel = pts - o
        q = np.stack([(e1 * rel).sum(axis=1), (e2 * rel).sum(axis=1)], axis=1)
        if not gradient:
            sdf, _, _ = _polygon_sdf(q, poly, None, None, smoothing)
            return sdf, None, s_arc, None, None
        o_u, t_u = der[:, :3], der[:, 3:]
        e1_u, e2_u = rder[:, 0:3], rder[:, 3:6]
        poly_u = rder[:, 7:].reshape(-1, m + 1, 2)
        q_u = np.stack([(e1_u * rel).sum(axis=1) - (e1 * o_u).sum(axis=1),
                        (e2_u * rel).sum(axis=1) - (e2 * o_u).sum(axis=1)], axis=1)
        if np.any(clamped):
            # Clamped points see a fixed (extruded) section: no dependence on u.
            q_u[clamped] = 0.0
            poly_u[clamped] = 0.0
        sdf, g_q, g_u = _polygon_sdf(q, poly, poly_u, q_u, smoothing)
        fu = (t_u * rel).sum(axis=1) - (t * o_u).sum(axis=1)
        free = ~clamped & (fu < 0)
        grad_u = np.where(free[:, None], -t / np.where(free, fu, -1.0)[:, None], 0.0)
        grad = g_q[:, :1] * e1 + g_q[:, 1:] * e2 + g_u[:, None] * grad_u
        return sdf, grad, s_arc, rder[:, 6], grad_u

    # ------------------------------------------------------------------ constructors
    @classmethod
    def straight_tube(
        cls,
        length_mm: float,
        radius_mm: float,
        *,
        origin: Sequence[float] = (0.0, 0.0, 0.0),
        direction: Sequence[float] = (0.0, 0.0, 1.0),
        section_spacing_mm: float = 0.5,
        n_vertices: int = 64,
    ) -> SweptLumen:
        """A straight circular tube.

        Parameters
        ----------
        length_mm : float
            Length of the tube (mm), from ``origin`` along ``direction``.
        radius_mm : float
            Inner radius (mm).
        origin : (3,) float
            Centre of the entrance section (mm).
        direction : (3,) float
            Axis direction (normalised here).
        section_spacing_mm : float
            Target distance between sections (mm).
        n_vertices : int
            Vertices per profile polygon.
        """
        length = check_positive(length_mm, "length_mm", unit="mm")
        radius = check_positive(radius_mm, "radius_mm", unit="mm")
        spacing = check_positive(section_spacing_mm, "section_spacing_mm", unit="mm")
        o = as_points(np.reshape(origin, (1, 3)), "origin")[0]
        d = as_points(np.reshape(direction, (1, 3)), "direction")[0]
        if np.linalg.norm(d) == 0:
            raise ConfigError("direction: expected a non-zero vector, got (0, 0, 0)")
        d = d / np.linalg.norm(d)
        n = max(2, int(np.ceil(length / spacing)) + 1)
        s = np.linspace(0.0, length, n)
        helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = helper - (helper @ d) * d
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(d, e1)
        frames = np.broadcast_to(np.stack([d, e1, e2]), (n, 3, 3)).copy()
        profile = _ellipse_profile(2 * radius, 2 * radius, _check_vertices(n_vertices))
        return cls(o + s[:, None] * d, frames, np.broadcast_to(profile, (n,) + profile.shape))

    @classmethod
    def torus_arc(
        cls,
        bend_radius_mm: float,
        tube_radius_mm: float,
        angle_rad: float,
        *,
        section_spacing_mm: float = 0.1,
        n_vertices: int = 64,
    ) -> SweptLumen:
        """A circular-section tube bent along a circular arc (part of a torus).

        The centre circle lies in the xy-plane about the z-axis, starting at
        ``(bend_radius_mm, 0, 0)`` and heading towards +y. ``e1`` is +z and ``e2`` the
        outward radial direction.

        Parameters
        ----------
        bend_radius_mm : float
            Radius of the centre circle (mm).
        tube_radius_mm : float
            Inner radius of the tube (mm); must be smaller than ``bend_radius_mm``.
        angle_rad : float
            Angle swept by the arc (rad), in (0, 2π).
        section_spacing_mm : float
            Target centreline distance between sections (mm).
        n_vertices : int
            Vertices per profile polygon.
        """
        big = check_positive(bend_radius_mm, "bend_radius_mm", unit="mm")
        small = check_positive(tube_radius_mm, "tube_radius_mm", unit="mm")
        if small >= big:
            raise ConfigError(
                f"tube_radius_mm: expected a value < bend_radius_mm = {big}, got {tube_radius_mm!r}"
            )
        ang = check_positive(angle_rad, "angle_rad", unit="rad")
        if ang >= 2 * np.pi:
            raise ConfigError(f"angle_rad: expected a value < 2π, got {angle_rad!r}")
        spacing = check_positive(section_spacing_mm, "section_spacing_mm", unit="mm")
        n = max(3, int(np.ceil(big * ang / spacing)) + 1)
        th = np.linspace(0.0, ang, n)
        c, s = np.cos(th), np.sin(th)
        zero, one = np.zeros(n), np.ones(n)
        origins = np.stack([big * c, big * s, zero], axis=1)
        t = np.stack([-s, c, zero], axis=1)
        e1 = np.stack([zero, zero, one], axis=1)
        e2 = np.stack([c, s, zero], axis=1)
        profile = _ellipse_profile(2 * small, 2 * small, _check_vertices(n_vertices))
        return cls(origins, np.stack([t, e1, e2], axis=1),
                   np.broadcast_to(profile, (n,) + profile.shape))

    @classmethod
    def spiral(
        cls,
        *,
        turns: float = 2.5,
        start_radius_mm: float = 4.0,
        end_radius_mm: float = 1.2,
        rise_mm: float = 3.0,
        width_mm: float | Sequence[float] = 1.2,
        height_mm: float | Sequence[float] = 1.2,
        shape: ProfileShape = "ellipse",
        section_spacing_mm: float = 0.1,
        n_vertices: int = 64,
    ) -> SweptLumen:
        """A logarithmic (planar or helical) spiral tube of cochlear size.

        The centreline is ``c(θ) = (ρ(θ) cos θ, ρ(θ) sin θ, rise · θ/θ_max)`` with
        ``ρ(θ) = ρ0 · e^(−bθ)`` from ``start_radius_mm`` to ``end_radius_mm`` over
        ``θ_max = 2π · turns``; z is the modiolar axis and the entrance lies on the x-axis
        (0°), so angular depth is ``atan2(y, x)`` unwrapped. ``e1`` points along +z (towards
        the apex) and ``e2`` radially outward (towards the lateral wall).

        Parameters
        ----------
        turns : float
            Number of turns.
        start_radius_mm, end_radius_mm : float
            Spiral radius of the centreline at the entrance and at the far end (mm).
        rise_mm : float
            Height gained along z over the whole spiral (mm); 0 gives a planar spiral.
        width_mm, height_mm : float or sequence of float
            Section width (along e2, radial) and height (along e1, axial) in mm. A number
            gives a constant section; a pair ``(base, apex)`` a linear taper in arc length;
            a longer sequence values sampled uniformly in arc length from base to apex.
        shape : {"ellipse", "half_ellipse"}
            ``"ellipse"`` (a circle when width = height) or a half-ellipse with its flat
            roof on the +e1 (apical) side, as the scala tympani under the basilar membrane.
        section_spacing_mm : float
            Centreline distance between sections (mm).
        n_vertices : int
            Vertices per profile polygon.
        """
        n_turns = check_positive(turns, "turns")
        r0 = check_positive(start_radius_mm, "start_radius_mm", unit="mm")
        r1 = check_positive(end_radius_mm, "end_radius_mm", unit="mm")
        if r1 > r0:
            raise ConfigError(
                f"end_radius_mm: expected a value <= start_radius_mm = {r0}, got {end_radius_mm!r}"
            )
        rise = float(rise_mm)
        if not np.isfinite(rise):
            raise ConfigError(f"rise_mm: expected a finite number, got {rise_mm!r}")
        spacing = check_positive(section_spacing_mm, "section_spacing_mm", unit="mm")
        if shape not in ("ellipse", "half_ellipse"):
            raise ConfigError(
                f"shape: expected one of ['ellipse', 'half_ellipse'], got {shape!r}"
            )
        m = _check_vertices(n_vertices)
        width = _taper(width_mm, "width_mm")
        height = _taper(height_mm, "height_mm")
        th_max = 2 * np.pi * n_turns
        b = np.log(r0 / r1) / th_max

        def curve(th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            rho = r0 * np.exp(-b * th)
            c, s = np.cos(th), np.sin(th)
            p = np.stack([rho * c, rho * s, rise * th / th_max], axis=1)
            dp = np.stack([rho * (-b * c - s), rho * (-b * s + c),
                           np.full_like(th, rise / th_max)], axis=1)
            return p, dp

        dense = np.linspace(0.0, th_max, 20001)
        p, dp = curve(dense)
        arc = arc_length(p)
        n = max(3, int(np.ceil(arc[-1] / spacing)) + 1)
        th = np.interp(np.linspace(0.0, arc[-1], n), arc, dense)
        origins_c, dp = curve(th)
        t = dp / np.linalg.norm(dp, axis=1, keepdims=True)
        z = np.array([0.0, 0.0, 1.0])
        e1 = z[None, :] - t[:, 2:3] * t
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(t, e1)
        frac = np.linspace(0.0, 1.0, n)
        w, h = width(frac), height(frac)
        make = _ellipse_profile if shape == "ellipse" else _half_ellipse_profile
        if shape == "half_ellipse":
            n_roof = _roof_vertices(w[0], h[0], m)
            profiles = np.stack([make(wi, hi, m, n_roof) for wi, hi in zip(w, h, strict=True)])
        else:
            profiles = np.stack([make(wi, hi, m) for wi, hi in zip(w, h, strict=True)])
        # Sections are placed so that their centroid lies on the spiral.
        _, cen = _polygon_area_centroid(profiles)
        profiles = profiles - cen[:, None, :]
        return cls(origins_c, np.stack([t, e1, e2], axis=1), profiles)


# ---------------------------------------------------------------------- helpers
def _spline_coefficients(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Cubic-spline coefficients ``(n − 1, 4, d)``, highest power first, per unit interval."""
    if len(x) == 2:
        c = np.zeros((1, 4, y.shape[1]))
        c[0, 2] = y[1] - y[0]
        c[0, 3] = y[0]
        return c
    spl = CubicSpline(x, y, axis=0, bc_type="not-a-knot")
    return np.ascontiguousarray(np.transpose(spl.c, (1, 0, 2)))


def _spline_eval(
    coef: np.ndarray, u: np.ndarray, *, derivative: bool = False
) -> tuple[np.ndarray, np.ndarray | None]:
    """Value ``(k, d)`` and optional derivative of a spline at ``u`` (clamped to the range)."""
    nseg = coef.shape[0]
    seg = np.clip(u.astype(np.intp), 0, nseg - 1)
    tau = (u - seg)[:, None]
    c = coef[seg]
    c0, c1, c2, c3 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
    val = ((c0 * tau + c1) * tau + c2) * tau + c3
    if not derivative:
        return val, None
    der = (3.0 * c0 * tau + 2.0 * c1) * tau + c2
    return val, der


def _check_vertices(n_vertices: int) -> int:
    m = int(n_vertices)
    if m != n_vertices or m < 8:
        raise ConfigError(f"n_vertices: expected an integer >= 8, got {n_vertices!r}")
    return m


def _taper(value: float | Sequence[float], name: str) -> Callable[[np.ndarray], np.ndarray]:
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ConfigError(f"{name}: expected a positive number or a sequence of positive "
                          f"numbers (mm), got {value!r}")
    if arr.size == 1:
        return lambda f: np.full_like(f, arr[0])
    grid = np.linspace(0.0, 1.0, arr.size)
    return lambda f: np.interp(f, grid, arr)


def _ellipse_profile(width: float, height: float, m: int) -> np.ndarray:
    """Ellipse with axes ``height`` along e1 and ``width`` along e2, CCW, ``(m, 2)``."""
    phi = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
    return np.stack([0.5 * height * np.cos(phi), 0.5 * width * np.sin(phi)], axis=1)


def _roof_vertices(width: float, height: float, m: int) -> int:
    a, b = 0.5 * width, height
    # Ramanujan's approximation of the ellipse perimeter, halved.
    half_perimeter = 0.5 * np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b)))
    return int(np.clip(round(m * width / (width + half_perimeter)), 2, m - 4))


def _half_ellipse_profile(width: float, height: float, m: int, n_roof: int) -> np.ndarray:
    """Half-ellipse with a flat roof on the +e1 side, CCW in (e1, e2), ``(m, 2)``.

    The roof is the chord ``e1 = 0`` of width ``width`` (along e2); the floor reaches
    ``e1 = −height``. ``n_roof`` vertices lie on the roof (the two corners included).
    """
    n_floor = m - n_roof + 2
    # In (y, z) = (lateral, axial): the floor from (-a, 0) down to (0, -h) and up to (a, 0),
    # then the roof back. Counter-clockwise in (y, z).
    phi = np.linspace(np.pi, 2 * np.pi, n_floor)
    floor = np.stack([0.5 * width * np.cos(phi), height * np.sin(phi)], axis=1)
    yr = np.linspace(0.5 * width, -0.5 * width, n_roof)[1:-1]
    roof = np.stack([yr, np.zeros_like(yr)], axis=1)
    yz = np.concatenate([floor, roof])
    # (e1, e2) = (z, y) is a reflection of (y, z): reverse to stay counter-clockwise.
    return yz[::-1, ::-1].copy()
