"""Auditory nerve fibres from the organ of Corti to the modiolus (Mangado et al., sec. 2.3).

Every fibre is a quadratic B-spline through three construction points:

1. **start**, a point of the organ-of-Corti curve (``landmarks["organ_of_corti"]``, base
   to apex; on an SSM instance it is the deformed reference curve, as in the paper);
2. **middle**, the start projected onto the curve's principal plane and scaled towards
   the centre of mass of the projected curve by ``middle_scale`` (Fig. 4A, blue);
3. **end**, the centre of mass itself: the same target for every fibre.

The paper's steps, as implemented:

(a) *Projection by eigen-analysis.* The curve is treated as a uniform wire (mass spread
    evenly along its length, so the result does not depend on how densely the curve is
    sampled). Its centroid ``o`` and the eigenvectors of its second-moment tensor give
    the principal plane (the two largest eigenvectors ``e1, e2``) and its normal ``n``
    (the smallest, oriented towards the apex). Each point ``X`` gets plane coordinates
    ``((X − o)·e1, (X − o)·e2)`` and an out-of-plane coordinate ``h = (X − o)·n``.
(b) *Centre of mass.* The centroid ``c`` of the projected 2-D curve (again as a uniform
    wire) is the target of every fibre.
(c) *Middle points.* ``m = c + middle_scale · (p − c)`` for the projected start ``p``:
    the projected curve scaled down towards ``c``.
(d) *Third dimension.* It is recovered from the original curve: the start keeps its own
    ``h`` (it is the organ-of-Corti point, exactly), the middle point takes the ``h`` of
    its start point (so the scaled curve is a smaller copy of the original at the same
    levels, Fig. 4A), and the end takes the ``h`` of the curve's centre of mass, which is
    0 by construction. The end is thus the centre of mass of the curve (within 0.05 mm:
    the projected curve is weighted by its projected length), which lies close to the
    modiolar axis (0.66 mm from it for the default cochlea, against an organ-of-Corti
    radius of 1.0–4.8 mm).
(e) *B-spline.* A quadratic interpolating B-spline (``k = 2``) through the three points,
    parametrised by chord length by default (:func:`scipy.interpolate.make_interp_spline`),
    is sampled at the compartment nodes, equally spaced in arc length from the start to
    the end.

Projected onto the principal plane, every fibre runs along the straight ray from its start
to the target (the three points are collinear there), so fibres of the same turn cannot
cross in projection; fibres one turn apart share a ray but lie at different heights.

Compartments are represented by their nodes: a fibre of ``C`` compartments has ``C`` nodes,
the first on the organ of Corti and the last at the target, and its compartment length is
the arc length between consecutive nodes, ``length / (C − 1)``.

Assumptions (the paper gives no numbers for them):

* ``middle_scale = 0.5``. Anatomically the middle point stands for the spiral ganglion in
  Rosenthal's canal, at the modiolar wall of the scala. With one factor for all fibres it
  falls inside the bone of the modiolus in the basal turn and inside the (wider, relative
  to its radius) lumen of the apical turns of the parametric cochlea.
* The middle points span the whole organ of Corti (about 900° for the default cochlea);
  the real spiral ganglion spans only 560–680° (Avci 2014).
* The paper's target is a point, so every fibre converges on it. In the parametric
  cochlea the upper turns reach within 0.25–0.4 mm of the modiolar axis, and the centre of
  mass (at mid-height, about 0.65 mm off the axis) lies just inside the lumen of an
  upper turn; about 70 % of the nodes of the default bundle lie inside the lumen surface.
  Nothing here keeps the fibres in the bone: they are the paper's construction, not a
  segmentation of the nerve.
* The fibres are spaced uniformly in organ-of-Corti arc length (``distribution``), the
  first at the base, the last at the apex (``oc_range`` ends).

The characteristic frequency follows Greenwood (1990), F = 165.4 · (10^(2.1·x) − 0.88) Hz
with ``x`` the fraction of the organ-of-Corti length from the apex.
"""

from __future__ import annotations

import logging
import math
import numbers
from dataclasses import asdict, dataclass, field
from types import MappingProxyType
from typing import Any, Literal, Mapping

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from .._validation import as_point, as_points, read_only
from .._version import __version__
from ..anatomy.generator import Cochlea
from ..anatomy.measures import cochlear_angles
from ..errors import ConfigError, GeometryError
from ..geometry.curves import arc_length, as_curve, resample_at

__all__ = [
    "DEFAULT_COMPARTMENTS",
    "MIN_COMPARTMENTS",
    "GREENWOOD_A_HZ",
    "GREENWOOD_ALPHA",
    "GREENWOOD_K",
    "FiberBundle",
    "FiberConfig",
    "build_fibers",
    "fiber_spline",
    "greenwood_cf_hz",
    "sample_fiber",
]

logger = logging.getLogger(__name__)

#: Greenwood (1990) map for the human cochlea, F = A · (10^(α·x) − k) Hz, x from the apex.
GREENWOOD_A_HZ = 165.4
GREENWOOD_ALPHA = 2.1
GREENWOOD_K = 0.88

#: Compartments (nodes) per fibre when neither a count nor a spacing is given.
DEFAULT_COMPARTMENTS = 50
#: Fewest compartments per fibre: the activating function needs both neighbours of a node.
MIN_COMPARTMENTS = 3

#: Samples of each spline used to measure and invert its arc length. The chord sum then
#: underestimates the arc length by about L·κ²·h²/24 < 1e-6 mm for these fibres.
_ARC_SAMPLES = 4097

Distribution = Literal["arc_length", "angle"]
_DISTRIBUTIONS = ("arc_length", "angle")
Parametrization = Literal["chord_length", "centripetal"]
_PARAMETRIZATIONS = ("chord_length", "centripetal")


def greenwood_cf_hz(x_from_apex: np.ndarray | float) -> np.ndarray:
    """Greenwood characteristic frequency of a place on the organ of Corti.

    Parameters
    ----------
    x_from_apex : (n,) float or float
        Fraction of the organ-of-Corti length measured from the apex, in [0, 1].

    Returns
    -------
    (n,) float64, Hz
        ``165.4 · (10^(2.1·x) − 0.88)``: about 19.8 Hz at the apex (x = 0) and 20.7 kHz at
        the base (x = 1).

    Raises
    ------
    ConfigError
        If a value is not finite or outside [0, 1].
    """
    x = np.asarray(x_from_apex, dtype=np.float64)
    if not np.all(np.isfinite(x)) or np.any((x < 0.0) | (x > 1.0)):
        raise ConfigError(f"x_from_apex: expected fractions in [0, 1], got {x_from_apex!r}")
    return GREENWOOD_A_HZ * (10.0 ** (GREENWOOD_ALPHA * x) - GREENWOOD_K)


@dataclass(frozen=True)
class FiberConfig:
    """How many fibres, where, and how finely they are divided.

    Attributes
    ----------
    count : int
        Number of fibres (the paper uses 100: "an affordable compromise").
    compartments : int, optional
        Compartments (nodes) per fibre, >= 3. Give this or ``compartment_spacing_mm``, not
        both; with neither, every fibre gets ``DEFAULT_COMPARTMENTS`` (50).
    compartment_spacing_mm : float, optional
        Largest compartment length (mm). Each fibre then gets its own node count,
        ``n = ceil(length / spacing) + 1`` (at least 3), and equal compartments of length
        ``length / (n − 1) <= spacing``.
    middle_scale : float
        Factor in (0, 1) by which the projected organ-of-Corti curve is scaled towards its
        centre of mass to give each fibre's middle point. 0.5 is an assumption: the paper
        does not state its value.
    parametrization : {'chord_length', 'centripetal'}
        Parameter values of the three construction points of each spline: proportional to
        the chord lengths (the default), or to their square roots. With chord length the
        apical fibres, whose first chord is much shorter than the second, overshoot the
        target sideways by up to about 0.4 mm before turning back to it; the centripetal
        choice keeps that below about 0.03 mm.
    distribution : {'arc_length', 'angle'}
        Spacing of the fibre starts along the organ of Corti: uniform in arc length (the
        default) or uniform in cochlear angle.
    oc_range : (float, float)
        The part of the organ of Corti covered, as fractions of its length from the base;
        the first fibre starts at ``oc_range[0]`` and the last at ``oc_range[1]``.
    """

    count: int = 100
    compartments: int | None = None
    compartment_spacing_mm: float | None = None
    middle_scale: float = 0.5
    parametrization: Parametrization = "centripetal"
    distribution: Distribution = "arc_length"
    oc_range: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self) -> None:
        if not _is_int(self.count) or self.count < 1:
            raise ConfigError(f"FiberConfig.count: expected an integer >= 1, got {self.count!r}")
        if self.compartments is not None and self.compartment_spacing_mm is not None:
            raise ConfigError(
                "FiberConfig.compartments, FiberConfig.compartment_spacing_mm: expected one of "
                f"them, got both ({self.compartments!r} and {self.compartment_spacing_mm!r})"
            )
        if self.compartments is not None and (
            not _is_int(self.compartments) or self.compartments < MIN_COMPARTMENTS
        ):
            raise ConfigError(
                f"FiberConfig.compartments: expected an integer >= {MIN_COMPARTMENTS}, "
                f"got {self.compartments!r}"
            )
        if self.compartment_spacing_mm is not None:
            v = _as_real(self.compartment_spacing_mm)
            if v is None or not v > 0.0:
                raise ConfigError(
                    "FiberConfig.compartment_spacing_mm: expected a positive number (mm), "
                    f"got {self.compartment_spacing_mm!r}"
                )
        s = _as_real(self.middle_scale)
        if s is None or not 0.0 < s < 1.0:
            raise ConfigError(
                f"FiberConfig.middle_scale: expected a number in (0, 1), got {self.middle_scale!r}"
            )
        if self.parametrization not in _PARAMETRIZATIONS:
            raise ConfigError(
                f"FiberConfig.parametrization: expected one of {list(_PARAMETRIZATIONS)}, "
                f"got {self.parametrization!r}"
            )
        if self.distribution not in _DISTRIBUTIONS:
            raise ConfigError(
                f"FiberConfig.distribution: expected one of {list(_DISTRIBUTIONS)}, "
                f"got {self.distribution!r}"
            )
        try:
            lo, hi = (float(v) for v in self.oc_range)
        except (TypeError, ValueError):
            lo = hi = math.nan
        if not (0.0 <= lo < hi <= 1.0):
            raise ConfigError(
                "FiberConfig.oc_range: expected two fractions 0 <= start < stop <= 1, "
                f"got {self.oc_range!r}"
            )
        object.__setattr__(self, "oc_range", (lo, hi))

    @property
    def fixed_compartments(self) -> int | None:
        """The common node count per fibre, or None when a spacing is given."""
        if self.compartment_spacing_mm is not None:
            return None
        return int(self.compartments) if self.compartments is not None else DEFAULT_COMPARTMENTS


def _is_int(v: object) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _as_real(v: object) -> float | None:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


@dataclass(frozen=True, repr=False)
class FiberBundle:
    """The nerve fibres of one cochlea, sampled at their compartment nodes.

    Attributes
    ----------
    points : (N, C, 3) float64, mm
        Compartment nodes of every fibre, from the organ of Corti (node 0) to the target.
        ``C`` is the largest node count; fibre ``i`` uses ``points[i, :n_nodes[i]]`` and the
        rest of its row is NaN (only when a compartment spacing was asked for).
    n_nodes : (N,) int64
        Nodes (compartments) of each fibre.
    start, middle, end : (N, 3) float64, mm
        The three construction points of each fibre's B-spline.
    oc_fraction : (N,) float64
        Position of the start along the organ of Corti, as a fraction of its length from
        the base (round window).
    angle_deg : (N,) float64, degrees
        Cochlear angle of the start: 0° towards the round window, unwrapped, growing
        towards the apex.
    cf_hz : (N,) float64, Hz
        Greenwood characteristic frequency of the start.
    length_mm : (N,) float64, mm
        Arc length of each fibre.
    compartment_length_mm : (N,) float64, mm
        Arc length between consecutive nodes, ``length_mm / (n_nodes − 1)``.
    metadata : Mapping[str, Any]
        Method, configuration, projection plane, target, cochlea provenance, version.
    """

    points: np.ndarray
    n_nodes: np.ndarray
    start: np.ndarray
    middle: np.ndarray
    end: np.ndarray
    oc_fraction: np.ndarray
    angle_deg: np.ndarray
    cf_hz: np.ndarray
    length_mm: np.ndarray
    compartment_length_mm: np.ndarray
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        pts = np.array(self.points, dtype=np.float64)
        if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[1] < MIN_COMPARTMENTS:
            raise ConfigError(
                f"points: expected an array of shape (N, C, 3) with C >= {MIN_COMPARTMENTS}, "
                f"got shape {pts.shape}"
            )
        n = pts.shape[0]
        nn = np.array(self.n_nodes)
        if nn.shape != (n,) or (nn.size and not np.issubdtype(nn.dtype, np.integer)):
            raise ConfigError(f"n_nodes: expected ({n},) integers, got {nn.dtype} shape {nn.shape}")
        nn = nn.astype(np.int64)
        if nn.size and (nn.min() < MIN_COMPARTMENTS or nn.max() > pts.shape[1]):
            raise ConfigError(
                f"n_nodes: expected values in [{MIN_COMPARTMENTS}, {pts.shape[1]}], "
                f"got [{nn.min()}, {nn.max()}]"
            )
        valid = np.arange(pts.shape[1])[None, :] < nn[:, None]
        if not np.all(np.isfinite(pts[valid])):
            raise ConfigError("points: expected finite values at the first n_nodes nodes of each fibre")
        object.__setattr__(self, "points", read_only(pts))
        object.__setattr__(self, "n_nodes", read_only(nn))
        for name in ("start", "middle", "end"):
            arr = np.array(as_points(getattr(self, name), name, n=n))
            object.__setattr__(self, name, read_only(arr))
        for name in ("oc_fraction", "angle_deg", "cf_hz", "length_mm", "compartment_length_mm"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            if arr.shape != (n,):
                raise ConfigError(f"{name}: expected an array of shape ({n},), got shape {arr.shape}")
            object.__setattr__(self, name, read_only(arr))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    def __repr__(self) -> str:
        if not self.count:
            return "FiberBundle(fibers=0)"
        return (
            f"FiberBundle(fibers={self.count}, nodes={self.n_nodes.min()}-{self.n_nodes.max()}, "
            f"length_mm={self.length_mm.min():.2f}-{self.length_mm.max():.2f})"
        )

    def __len__(self) -> int:
        return self.count

    @property
    def count(self) -> int:
        """Number of fibres N."""
        return int(self.points.shape[0])

    def fiber(self, i: int) -> np.ndarray:
        """The compartment nodes ``(n_nodes[i], 3)`` mm of fibre ``i`` (a copy)."""
        if not _is_int(i) or not -self.count <= i < self.count:
            raise ConfigError(f"i: expected a fibre index in [0, {self.count}), got {i!r}")
        return self.points[i, : self.n_nodes[i]].copy()


# --------------------------------------------------------------------------- the spline
def fiber_spline(
    start: np.ndarray,
    middle: np.ndarray,
    end: np.ndarray,
    *,
    parametrization: Parametrization = "centripetal",
) -> tuple[BSpline, float]:
    """The quadratic B-spline of one fibre through its three construction points (step e).

    Parameters
    ----------
    start, middle, end : (3,) float, mm
        The construction points, distinct.
    parametrization : {'chord_length', 'centripetal'}
        Parameter steps proportional to the chord lengths or to their square roots.

    Returns
    -------
    spline : scipy.interpolate.BSpline
        ``k = 2`` (with three points, the interpolating parabola), parameter in [0, 1];
        ``spline(0) = start``, ``spline(1) = end``.
    t_middle : float
        The parameter at which the spline passes through ``middle``.

    Raises
    ------
    ConfigError
        If a point is not three finite numbers.
    GeometryError
        If two of the points coincide.
    """
    if parametrization not in _PARAMETRIZATIONS:
        raise ConfigError(
            f"parametrization: expected one of {list(_PARAMETRIZATIONS)}, got {parametrization!r}"
        )
    q = np.stack([as_point(start, "start"), as_point(middle, "middle"), as_point(end, "end")])
    chord = np.linalg.norm(np.diff(q, axis=0), axis=1)
    if chord.min() <= 1e-12:
        raise GeometryError(
            f"start, middle, end: expected three distinct points, got {q.tolist()}"
        )
    step = chord if parametrization == "chord_length" else np.sqrt(chord)
    t = np.array([0.0, step[0], step.sum()]) / step.sum()
    return make_interp_spline(t, q, k=2), float(t[1])


def sample_fiber(
    start: np.ndarray,
    middle: np.ndarray,
    end: np.ndarray,
    *,
    n_nodes: int | None = None,
    spacing_mm: float | None = None,
    parametrization: Parametrization = "centripetal",
) -> tuple[np.ndarray, float]:
    """Nodes of one fibre, equally spaced in arc length along its B-spline.

    Parameters
    ----------
    start, middle, end : (3,) float, mm
        The construction points.
    n_nodes : int, optional
        Number of nodes (>= 3).
    spacing_mm : float, optional
        Instead of ``n_nodes``: the largest node spacing (mm); the node count is then
        ``ceil(length / spacing) + 1`` (at least 3).
    parametrization : {'chord_length', 'centripetal'}
        See :func:`fiber_spline`.

    Returns
    -------
    nodes : (n, 3) float64, mm
        The nodes; the first is ``start`` and the last ``end``, exactly.
    length : float, mm
        The arc length of the spline.

    Raises
    ------
    ConfigError
        If neither or both of ``n_nodes`` and ``spacing_mm`` are given, or one is invalid.
    """
    if (n_nodes is None) == (spacing_mm is None):
        raise ConfigError(
            f"n_nodes, spacing_mm: expected exactly one of them, got {n_nodes!r} and {spacing_mm!r}"
        )
    if n_nodes is not None and (not _is_int(n_nodes) or n_nodes < MIN_COMPARTMENTS):
        raise ConfigError(f"n_nodes: expected an integer >= {MIN_COMPARTMENTS}, got {n_nodes!r}")
    if spacing_mm is not None and not (_as_real(spacing_mm) or 0.0) > 0.0:
        raise ConfigError(f"spacing_mm: expected a positive number (mm), got {spacing_mm!r}")
    spline, _ = fiber_spline(start, middle, end, parametrization=parametrization)
    # Arc length by a dense chord sum, inverted by linear interpolation.
    tt = np.linspace(0.0, 1.0, _ARC_SAMPLES)
    dense = spline(tt)
    arc = arc_length(dense)
    length = float(arc[-1])
    if n_nodes is None:
        n = max(MIN_COMPARTMENTS, int(math.ceil(length / float(spacing_mm) - 1e-9)) + 1)
    else:
        n = int(n_nodes)
    nodes = spline(np.interp(np.linspace(0.0, length, n), arc, tt))
    nodes[0], nodes[-1] = as_point(start, "start"), as_point(end, "end")
    return nodes, length


# --------------------------------------------------------------------------- construction
def _wire_moments(curve: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid ``(d,)`` and second-moment tensor ``(d, d)`` of a polyline as a uniform wire.

    Each segment of length ``l``, midpoint ``m`` and direction ``δ`` contributes
    ``l·[(m − o)(m − o)ᵀ + δδᵀ/12]`` (the exact moment of a straight uniform rod).
    """
    d = np.diff(curve, axis=0)
    seg = np.linalg.norm(d, axis=1)
    mid = 0.5 * (curve[1:] + curve[:-1])
    total = seg.sum()
    centroid = (seg[:, None] * mid).sum(axis=0) / total
    x = mid - centroid
    tensor = np.einsum("k,ki,kj->ij", seg, x, x) + np.einsum("k,ki,kj->ij", seg, d, d) / 12.0
    return centroid, tensor / total


def _start_arc_lengths(arc: np.ndarray, angles: np.ndarray, config: FiberConfig) -> np.ndarray:
    """Arc lengths (mm, from the base) of the fibre starts."""
    lo, hi = config.oc_range
    frac = np.linspace(lo, hi, config.count) if config.count > 1 else np.array([lo])
    total = arc[-1]
    if config.distribution == "arc_length":
        return frac * total
    # Uniform in angle between the angles at the range ends; the angle is made
    # non-decreasing along the curve so that it can be inverted.
    mono = np.maximum.accumulate(angles)
    a_lo, a_hi = np.interp([lo * total, hi * total], arc, mono)
    targets = np.linspace(a_lo, a_hi, config.count) if config.count > 1 else np.array([a_lo])
    keep = np.concatenate(([True], np.diff(mono) > 0))
    return np.clip(np.interp(targets, mono[keep], arc[keep]), lo * total, hi * total)


def _fiber_starts(oc: np.ndarray, arc: np.ndarray, axis: tuple[np.ndarray, np.ndarray],
                  round_window: np.ndarray,
                  config: FiberConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the fibres start on the organ of Corti, and their cochlear angles.

    Parameters
    ----------
    oc : (k, 3) float, mm
        The organ-of-Corti curve, base to apex.
    arc : (k,) float, mm
        Arc length along ``oc`` from the base.
    axis : ((3,) float, (3,) float)
        A point of the modiolar axis (mm) and its unit direction towards the apex.
    round_window : (3,) float, mm
        Centre of the round window (angle 0).
    config : FiberConfig
        Count, range and distribution of the fibres.

    Returns
    -------
    s_start : (N,) float, mm
        Arc length of each start from the base.
    start : (N, 3) float, mm
        The start points, on the polyline exactly (linear interpolation).
    angle_deg : (N,) float, degrees
        Cochlear angle of each start from the round window.
    """
    curve_angles = cochlear_angles(oc, modiolar_axis=axis, round_window=round_window)
    s_start = _start_arc_lengths(arc, curve_angles, config)
    start = resample_at(oc, s_start)  # on the polyline, exactly (linear interpolation)
    angle_deg = np.interp(s_start, arc, curve_angles)
    return s_start, start, angle_deg


def _principal_plane(oc: np.ndarray,
                     axis_dir: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step (a): the principal plane of the curve as a uniform wire.

    Parameters
    ----------
    oc : (k, 3) float, mm
        The organ-of-Corti curve.
    axis_dir : (3,) float
        Unit direction of the modiolar axis towards the apex.

    Returns
    -------
    origin : (3,) float, mm
        Centroid of the curve.
    basis : (2, 3) float
        The two largest eigenvectors ``e1, e2`` of its second-moment tensor (rows).
    normal : (3,) float
        The smallest eigenvector, oriented towards the apex (``normal · axis_dir >= 0``).

    Raises
    ------
    GeometryError
        If the curve is (nearly) straight.
    """
    origin, tensor = _wire_moments(oc)
    evals, evecs = np.linalg.eigh(tensor)  # ascending
    if evals[1] <= 1e-9 * max(evals[2], 1e-300):
        raise GeometryError(
            'landmarks["organ_of_corti"]: the curve is (nearly) straight, it has no principal '
            f"plane (eigenvalues {evals.tolist()} mm²)"
        )
    e1, e2, normal = evecs[:, 2], evecs[:, 1], evecs[:, 0]
    if np.dot(normal, axis_dir) < 0:  # the out-of-plane coordinate grows towards the apex
        normal = -normal
    return origin, np.stack([e1, e2]), normal


def _middle_and_end(oc: np.ndarray, start: np.ndarray, plane: tuple[np.ndarray, ...],
                    middle_scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps (b)–(d): the middle points and the common target (end) of the fibres.

    Parameters
    ----------
    oc : (k, 3) float, mm
        The organ-of-Corti curve.
    start : (N, 3) float, mm
        The start points.
    plane : ((3,), (2, 3), (3,)) float
        ``origin`` (mm), ``basis`` and ``normal`` from :func:`_principal_plane`.
    middle_scale : float
        Scale of the projected curve towards its centre of mass.

    Returns
    -------
    middle : (N, 3) float, mm
        The middle points, each at the height of its start above the plane.
    target : (3,) float, mm
        The centre of mass of the projected curve, in the plane.
    end : (N, 3) float, mm
        ``target`` once per fibre.
    """
    origin, basis, normal = plane
    oc2 = (oc - origin) @ basis.T  # (k, 2) the projected curve
    start2 = (start - origin) @ basis.T  # (N, 2)
    h_start = (start - origin) @ normal  # (N,) the third dimension of the starts

    # (b) The centre of mass of the projected curve: the common target.
    centre2, _ = _wire_moments(oc2)

    # (c) Middle points: the projected curve scaled down towards the centre of mass.
    middle2 = centre2 + middle_scale * (start2 - centre2)

    # (d) The third dimension from the original curve: the middle keeps the height of its
    # start point; the end takes that of the curve's centre of mass (0 about ``origin``).
    middle = origin + middle2 @ basis + h_start[:, None] * normal
    target = origin + centre2 @ basis
    end = np.broadcast_to(target, start.shape).copy()
    return middle, target, end


def _sample_bundle(start: np.ndarray, middle: np.ndarray, end: np.ndarray,
                   config: FiberConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step (e): every fibre's B-spline sampled at its compartment nodes.

    Parameters
    ----------
    start, middle, end : (N, 3) float, mm
        The construction points of the fibres.
    config : FiberConfig
        Compartment count or spacing and the spline parametrization.

    Returns
    -------
    points : (N, C, 3) float, mm
        The nodes, NaN-padded after the last node of a fibre (``C`` the largest count).
    n_nodes : (N,) int64
        Number of nodes of each fibre.
    length : (N,) float, mm
        Arc length of each fibre.
    """
    fixed = config.fixed_compartments
    sampled = [
        sample_fiber(start[i], middle[i], end[i], n_nodes=fixed,
                     spacing_mm=config.compartment_spacing_mm,
                     parametrization=config.parametrization)
        for i in range(config.count)
    ]
    n_nodes = np.array([len(f) for f, _ in sampled], dtype=np.int64)
    length = np.array([L for _, L in sampled])
    points = np.full((config.count, int(n_nodes.max()), 3), np.nan)
    for i, (f, _) in enumerate(sampled):
        points[i, : len(f)] = f
    return points, n_nodes, length


def _check_bundle(cochlea: Cochlea, points: np.ndarray, target: np.ndarray,
                  normal: np.ndarray, axis: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    """Measures worth a log line: nodes outside the lumen's box, target and plane vs the axis.

    Parameters
    ----------
    cochlea : Cochlea
        Its lumen's bounding box (mm) is the bounding region.
    points : (N, C, 3) float, mm
        The NaN-padded nodes.
    target : (3,) float, mm
        The common end of the fibres.
    normal : (3,) float
        Normal of the principal plane.
    axis : ((3,) float, (3,) float)
        A point of the modiolar axis (mm) and its unit direction.

    Returns
    -------
    axis_distance : float, mm
        Distance of ``target`` from the modiolar axis.
    tilt : float, degrees
        Angle between ``normal`` and the axis.
    """
    axis_point, axis_dir = axis
    lo, hi = cochlea.lumen.points.min(axis=0), cochlea.lumen.points.max(axis=0)
    nodes = points[np.isfinite(points[..., 0])]
    outside = int(np.count_nonzero(np.any((nodes < lo) | (nodes > hi), axis=1)))
    if outside:
        logger.warning("%d of %d fibre nodes lie outside the bounding box of the lumen",
                       outside, len(nodes))
    rel = target - axis_point
    axis_distance = float(np.linalg.norm(rel - np.dot(rel, axis_dir) * axis_dir))
    tilt = float(np.degrees(np.arccos(np.clip(np.dot(normal, axis_dir), -1.0, 1.0))))
    return axis_distance, tilt


def build_fibers(cochlea: Cochlea, config: FiberConfig | None = None) -> FiberBundle:
    """Build the nerve fibres of a cochlea (Mangado et al., sec. 2.3, Fig. 4).

    Parameters
    ----------
    cochlea : Cochlea
        A generated cochlea or a shape-model instance; its ``organ_of_corti`` landmark
        ``(k, 3)`` (base to apex) is the trajectory curve the fibres start from.
    config : FiberConfig, optional
        Fibre count, compartments, middle-point scale and spacing (defaults: 100 fibres of
        50 nodes, ``middle_scale = 0.5``, uniform in arc length).

    Returns
    -------
    FiberBundle
        ``points (N, C, 3)`` mm and the per-fibre position, angle, characteristic
        frequency and lengths. Every fibre ends at the same target.

    Raises
    ------
    ConfigError
        If ``cochlea`` or ``config`` is of the wrong type or the curve is malformed.
    GeometryError
        If the curve is degenerate (no principal plane).

    Notes
    -----
    The construction is deterministic: the same cochlea and configuration give the same
    bundle, bit for bit. A warning is logged if a node leaves the bounding box of the
    lumen.
    """
    if not isinstance(cochlea, Cochlea):
        raise ConfigError(f"cochlea: expected a Cochlea, got {type(cochlea).__name__}")
    cfg = config if config is not None else FiberConfig()
    if not isinstance(cfg, FiberConfig):
        raise ConfigError(f"config: expected FiberConfig, got {type(cfg).__name__}")
    oc = as_curve(cochlea.landmarks["organ_of_corti"], 'landmarks["organ_of_corti"]', min_points=3)
    axis = cochlea.modiolar_axis
    rw = cochlea.round_window_centre

    # Positions along the organ of Corti (from the base), angles and Greenwood frequency.
    arc = arc_length(oc)
    total = float(arc[-1])
    s_start, start, angle_deg = _fiber_starts(oc, arc, axis, rw, cfg)
    oc_fraction = s_start / total
    cf_hz = greenwood_cf_hz(np.clip(1.0 - oc_fraction, 0.0, 1.0))

    # (a) Projection onto the principal plane by eigen-analysis of the curve; (b)-(d) the
    # target and the middle points; (e) the B-splines sampled at the compartment nodes.
    origin, basis, normal = _principal_plane(oc, axis[1])
    middle, target, end = _middle_and_end(oc, start, (origin, basis, normal), cfg.middle_scale)
    points, n_nodes, length = _sample_bundle(start, middle, end, cfg)

    axis_distance, tilt = _check_bundle(cochlea, points, target, normal, axis)
    logger.debug(
        "%d fibres, %d-%d nodes, %.2f-%.2f mm; target %.3f mm from the modiolar axis; "
        "principal plane tilted %.1f° from it", cfg.count, n_nodes.min(), n_nodes.max(),
        length.min(), length.max(), axis_distance, tilt,
    )

    metadata = {
        "method": "Mangado et al. 2.3: principal-plane projection, centre of mass, scaled "
                  "middle points, quadratic B-spline",
        "config": _config_dict(cfg),
        "plane_origin_mm": origin.tolist(),
        "plane_normal": normal.tolist(),
        "plane_tilt_deg": tilt,
        "target_mm": target.tolist(),
        "target_axis_distance_mm": axis_distance,
        "oc_length_mm": total,
        "cochlea": _cochlea_provenance(cochlea),
        "cimodel_version": __version__,
    }
    return FiberBundle(
        points=points,
        n_nodes=n_nodes,
        start=start,
        middle=middle,
        end=end,
        oc_fraction=oc_fraction,
        angle_deg=angle_deg,
        cf_hz=cf_hz,
        length_mm=length,
        compartment_length_mm=length / (n_nodes - 1),
        metadata=metadata,
    )


def _config_dict(cfg: FiberConfig) -> dict[str, Any]:
    d = asdict(cfg)
    d["oc_range"] = list(d["oc_range"])
    return d


def _cochlea_provenance(cochlea: Cochlea) -> dict[str, Any]:
    """The JSON-friendly part of the cochlea's metadata that says where it came from."""
    keys = ("source", "synthetic", "seed", "ssm", "mode_weights", "parameters")
    out = {}
    for k in keys:
        if k in cochlea.metadata:
            v = cochlea.metadata[k]
            out[k] = dict(v) if isinstance(v, Mapping) else v
    return out
