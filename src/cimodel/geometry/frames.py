"""Parallel-transport (Bishop) frames along polylines.

A frame is a ``(3, 3)`` array whose **rows** are ``(T, E1, E2)``: the unit tangent and two
unit normals with ``E2 = T × E1``, so every frame is a proper rotation (det = +1). A stack
of frames along a curve is ``(n, 3, 3)``.

The Bishop frame is the frame that does not spin about the tangent: along the curve
``E1' = -k1 T`` and ``E2' = -k2 T`` (Mangado et al., eq. 2), unlike the Frenet frame, which
turns about the tangent at the rate of the torsion and is undefined where the curvature
vanishes.

Discretisation. Eq. 3 of the paper carries ``E1`` from one point to the next by the
rotation taking ``T_{i-1}`` to ``T_i`` and re-projects it onto the normal plane. That
*rotation method* is available (``method="rotation"``), but the default is the *double
reflection method* of Wang et al. (2008): it reflects the frame in the plane bisecting the
chord ``x_{i+1} - x_i``, then in the plane that maps the reflected tangent onto ``T_{i+1}``.
We prefer it because

* its global error is fourth order in the vertex spacing against the exact rotation
  minimising frame of the sampled curve, where the rotation method is second order (the
  tests check both rates on a helix);
* it uses the chord, so it sees the curve between the samples, not only its tangents;
* it needs no trigonometry, so nothing degrades when consecutive tangents are almost
  parallel (the common case on a densely sampled centreline), and on a straight line it is
  exactly the identity.

References
----------
.. [1] R. L. Bishop, "There is more than one way to frame a curve", The American
   Mathematical Monthly 82(3), 246-251, 1975. :DOI:`10.2307/2319846`
.. [2] W. Wang, B. Jüttler, D. Zheng, Y. Liu, "Computation of rotation minimizing frames",
   ACM Transactions on Graphics 27(1), 2:1-2:18, 2008. :DOI:`10.1145/1330511.1330513`
.. [3] M. Mangado et al., "Automatic model generation framework for computational
   simulation of cochlear implantation", Annals of Biomedical Engineering 44, 2016.
   :DOI:`10.1007/s10439-015-1541-y`
"""

from __future__ import annotations

import logging
from typing import Literal

import numpy as np

from .._validation import as_frames, as_points
from ..errors import ConfigError, GeometryError
from .curves import as_curve
from .curves import tangents as curve_tangents

__all__ = [
    "FrameMethod",
    "parallel_transport_frames",
    "holonomy",
    "frame_twist",
    "roll_frames",
    "interpolate_frames",
    "orthonormality_error",
    "validate_frames",
]

logger = logging.getLogger(__name__)

FrameMethod = Literal["double_reflection", "rotation"]
_METHODS = ("double_reflection", "rotation")

#: Consecutive tangents with ``T_i · T_{i+1}`` below ``-1 + this`` are a cusp: the curve
#: turns back on itself and no rotation of the frame is preferable to another.
_CUSP_TOL = 1e-10
#: A normal whose component orthogonal to the tangent is shorter than this fraction of
#: its length is treated as parallel to the tangent.
_PARALLEL_TOL = 1e-8


def _skew(k: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[k]×`` of ``(..., 3)`` vectors, shape ``(..., 3, 3)``."""
    z = np.zeros(k.shape[:-1])
    x, y, w = k[..., 0], k[..., 1], k[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def _minimal_rotations(t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """Rotations ``(m, 3, 3)`` of least angle taking unit ``t0[i]`` to unit ``t1[i]``.

    Rodrigues' formula about ``k = t0 × t1`` written without the angle:
    ``R = I + [k]× + [k]×² / (1 + t0 · t1)``. It is exact (and the identity for parallel
    tangents) and loses no accuracy for small angles.
    """
    k = np.cross(t0, t1)
    c = np.einsum("ij,ij->i", t0, t1)
    K = _skew(k)
    return np.eye(3) + K + (K @ K) / (1.0 + c)[:, None, None]


def _check_cusps(t0: np.ndarray, t1: np.ndarray, offset: int = 0) -> None:
    c = np.einsum("ij,ij->i", t0, t1)
    bad = np.flatnonzero(c < -1.0 + _CUSP_TOL)
    if bad.size:
        i = int(bad[0]) + offset
        raise GeometryError(
            f"curve: the tangent reverses between vertices {i} and {i + 1} (a cusp); "
            "parallel transport is undefined there"
        )


def _step_matrices(
    x0: np.ndarray, x1: np.ndarray, t0: np.ndarray, t1: np.ndarray, method: str
) -> np.ndarray:
    """The orthogonal maps ``(m, 3, 3)`` carrying the normal from ``x0[i]`` to ``x1[i]``."""
    _check_cusps(t0, t1)
    if method == "rotation":
        # Eq. 3: r = R · E1(s - ds) with R the rotation taking T(s - ds) to T(s).
        return _minimal_rotations(t0, t1)
    # Double reflection (Wang et al. 2008, Algorithm 1), as matrices H2 · H1.
    v1 = x1 - x0
    c1 = np.einsum("ij,ij->i", v1, v1)
    h1 = np.eye(3) - 2.0 * np.einsum("ij,ik->ijk", v1, v1) / c1[:, None, None]
    t_l = np.einsum("ijk,ik->ij", h1, t0)
    v2 = t1 - t_l
    c2 = np.einsum("ij,ij->i", v2, v2)
    # c2 = 0 means the first reflection already maps T_i onto T_{i+1}.
    safe = c2 > 1e-30
    h2 = np.broadcast_to(np.eye(3), h1.shape).copy()
    h2[safe] -= 2.0 * np.einsum("ij,ik->ijk", v2[safe], v2[safe]) / c2[safe, None, None]
    return h2 @ h1


def _transport(r0: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``r[0] = r0`` and ``r[i + 1] = steps[i] @ r[i]``; returns ``(len(steps) + 1, 3)``."""
    out = np.zeros((len(steps) + 1, 3))
    out[0] = r0
    # A sequential recurrence; each step is a 3×3 product, so plain floats are fastest.
    m = steps.tolist()
    x, y, z = (float(v) for v in r0)
    for i, (a, b, c) in enumerate(m, start=1):
        x, y, z = (
            a[0] * x + a[1] * y + a[2] * z,
            b[0] * x + b[1] * y + b[2] * z,
            c[0] * x + c[1] * y + c[2] * z,
        )
        out[i] = (x, y, z)
    return out


def _initial_normal(t0: np.ndarray, initial_normal: object) -> np.ndarray:
    """A unit vector orthogonal to ``t0``: the given one projected (eq. 3), or a default."""
    if initial_normal is None:
        # The coordinate axis least aligned with T(0), projected onto the normal plane.
        n = np.zeros(3)
        n[int(np.argmin(np.abs(t0)))] = 1.0
    else:
        n = np.asarray(initial_normal, dtype=np.float64)
        if n.shape != (3,):
            raise ConfigError(
                f"initial_normal: expected a vector of shape (3,), got shape {n.shape}"
            )
        if not np.all(np.isfinite(n)):
            raise ConfigError(f"initial_normal: expected finite values, got {n.tolist()}")
    length = float(np.linalg.norm(n))
    r = n - np.dot(n, t0) * t0  # eq. 3: E1 = r - <r, T> T
    if length == 0.0 or np.linalg.norm(r) <= _PARALLEL_TOL * length:
        raise ConfigError(
            "initial_normal: expected a non-zero vector not parallel to the initial tangent "
            f"T(0) = {np.round(t0, 6).tolist()}, got {n.tolist()}"
        )
    return r / np.linalg.norm(r)


def _prepare(curve, tangents, closed):
    c = as_curve(curve, "curve", min_points=3 if closed else 2)
    if tangents is None:
        t = curve_tangents(c, closed=closed)
    else:
        t = as_points(tangents, "tangents", n=len(c))
        norm = np.linalg.norm(t, axis=1)
        bad = np.flatnonzero(norm <= 1e-12)
        if bad.size:
            raise ConfigError(
                f"tangents: expected non-zero vectors, got a zero vector at row {bad[0]}"
            )
        t = t / norm[:, None]
    return c, t


def _check_method(method: str) -> None:
    if method not in _METHODS:
        raise ConfigError(f"method: expected one of {list(_METHODS)}, got {method!r}")


def _assemble(t: np.ndarray, r: np.ndarray) -> np.ndarray:
    # Remove the rounding drift of the recurrence, then E2 = T × E1 (eq. 3).
    e1 = r - np.einsum("ij,ij->i", r, t)[:, None] * t
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(t, e1)
    return np.stack([t, e1, e2], axis=1)


def parallel_transport_frames(
    curve: np.ndarray,
    initial_normal: np.ndarray | None = None,
    *,
    tangents: np.ndarray | None = None,
    closed: bool = False,
    method: FrameMethod = "double_reflection",
) -> np.ndarray:
    """Discrete parallel-transport (Bishop) frames at the vertices of a polyline.

    Parameters
    ----------
    curve : (n, 3) float, mm
        The vertices, with distinct consecutive points.
    initial_normal : (3,) float, optional
        The direction of ``E1`` at the first vertex. Its component along ``T(0)`` is
        removed (eq. 3), so it only needs not to be parallel to ``T(0)``. By default the
        coordinate axis least aligned with ``T(0)`` is used.
    tangents : (n, 3) float, optional
        Tangents at the vertices (normalised here). By default they are estimated with
        :func:`cimodel.geometry.curves.tangents`, which is second-order accurate; pass the
        exact ones when known to get the full accuracy of the double reflection method.
    closed : bool
        If True the curve is a loop (the first point is not repeated at the end); the
        tangents are then periodic. The frames are still carried from vertex 0 to
        ``n - 1``; see :func:`holonomy` for the mismatch after a full turn.
    method : {'double_reflection', 'rotation'}
        The discrete transport: the double reflection method of Wang et al. (2008,
        default) or the minimal rotation between consecutive tangents (eq. 3).

    Returns
    -------
    (n, 3, 3) float
        Rows ``(T, E1, E2)`` of each frame; orthonormal with determinant +1.

    Raises
    ------
    ConfigError
        If the curve or the tangents are malformed, or ``initial_normal`` is zero,
        non-finite or parallel to the initial tangent.
    GeometryError
        If the tangent reverses between consecutive vertices (a cusp).
    """
    _check_method(method)
    c, t = _prepare(curve, tangents, closed)
    r0 = _initial_normal(t[0], initial_normal)
    steps = _step_matrices(c[:-1], c[1:], t[:-1], t[1:], method)  # eq. 2 discretised
    r = _transport(r0, steps)
    return _assemble(t, r)


def holonomy(
    curve: np.ndarray,
    initial_normal: np.ndarray | None = None,
    *,
    tangents: np.ndarray | None = None,
    method: FrameMethod = "double_reflection",
) -> float:
    """Angle (rad) by which a normal carried once around a closed curve comes back rotated.

    Parameters
    ----------
    curve : (n, 3) float, mm
        A closed loop, without repeating the first point at the end.
    initial_normal : (3,) float, optional
        See :func:`parallel_transport_frames`; the result does not depend on it.
    tangents : (n, 3) float, optional
        See :func:`parallel_transport_frames`.
    method : {'double_reflection', 'rotation'}
        See :func:`parallel_transport_frames`.

    Returns
    -------
    float, rad
        The signed angle in ``(-π, π]`` from ``E1(0)`` to the transported ``E1``, right-handed
        about ``T(0)``. It is zero for a planar loop; in general it equals, modulo ``2π``,
        the signed area that the tangent indicatrix (the loop traced by ``T`` on the unit
        sphere) encloses, by the Gauss-Bonnet theorem.
    """
    _check_method(method)
    c, t = _prepare(curve, tangents, closed=True)
    r0 = _initial_normal(t[0], initial_normal)
    cc = np.vstack([c, c[:1]])
    tt = np.vstack([t, t[:1]])
    r = _transport(r0, _step_matrices(cc[:-1], cc[1:], tt[:-1], tt[1:], method))
    rn = r[-1] - np.dot(r[-1], t[0]) * t[0]
    return float(np.arctan2(np.dot(np.cross(r0, rn), t[0]), np.dot(r0, rn)))


def frame_twist(frames: np.ndarray) -> np.ndarray:
    """Twist (rad) between consecutive frames, beyond the minimal rotation of their tangents.

    For each pair, ``E1_i`` is carried to ``i + 1`` by the rotation of least angle taking
    ``T_i`` to ``T_{i+1}``; the twist is the signed angle from it to ``E1_{i+1}``,
    right-handed about ``T_{i+1}``. A Bishop frame has (close to) zero twist, a Frenet
    frame twists by ``τ Δs`` per step, where ``τ`` is the torsion.

    Parameters
    ----------
    frames : (n, 3, 3) float
        Rows ``(T, E1, E2)``.

    Returns
    -------
    (n - 1,) float, rad
    """
    f = as_frames(frames, "frames")
    t0, t1 = f[:-1, 0], f[1:, 0]
    _check_cusps(t0, t1)
    moved = np.einsum("ijk,ik->ij", _minimal_rotations(t0, t1), f[:-1, 1])
    e1 = f[1:, 1]
    sin = np.einsum("ij,ij->i", np.cross(moved, e1), t1)
    cos = np.einsum("ij,ij->i", moved, e1)
    return np.arctan2(sin, cos)


def roll_frames(frames: np.ndarray, angle: float | np.ndarray) -> np.ndarray:
    """Rotate every frame about its own tangent.

    Parameters
    ----------
    frames : (n, 3, 3) float
        Rows ``(T, E1, E2)``.
    angle : float or (n,) float, rad
        Right-handed about ``T``: ``E1 → cos(a) E1 + sin(a) E2``.

    Returns
    -------
    (n, 3, 3) float
        Since parallel transport is linear, rolling Bishop frames by a constant angle gives
        the Bishop frames of the rolled initial normal.
    """
    f = as_frames(frames, "frames")
    a = np.broadcast_to(np.asarray(angle, dtype=np.float64), (len(f),))
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"angle: expected finite values, got {angle!r}")
    cos, sin = np.cos(a)[:, None], np.sin(a)[:, None]
    e1 = cos * f[:, 1] + sin * f[:, 2]
    e2 = -sin * f[:, 1] + cos * f[:, 2]
    return np.stack([f[:, 0], e1, e2], axis=1)


def interpolate_frames(frames: np.ndarray, s: np.ndarray, s_query: np.ndarray) -> np.ndarray:
    """Frames between the vertices of a curve, by fractional minimal rotation.

    Between vertices ``i`` and ``i + 1`` the frame is ``F_i`` rotated by the fraction
    ``u = (q - s_i) / (s_{i+1} - s_i)`` of the least-angle rotation taking ``T_i`` to
    ``T_{i+1}``, then rolled about its tangent by ``u`` times the :func:`frame_twist` of the
    pair. It reproduces ``F_i`` and ``F_{i+1}`` exactly at the vertices and its tangent
    moves along the great circle from ``T_i`` to ``T_{i+1}`` at constant speed.

    Parameters
    ----------
    frames : (n, 3, 3) float
        Rows ``(T, E1, E2)`` at the vertices.
    s : (n,) float, mm
        Strictly increasing arc length of the vertices.
    s_query : (m,) float, mm
        Where to evaluate, within ``[s[0], s[-1]]``.

    Returns
    -------
    (m, 3, 3) float
        Orthonormal frames with determinant +1.
    """
    f = as_frames(frames, "frames")
    sv = np.asarray(s, dtype=np.float64)
    if sv.shape != (len(f),) or len(f) < 2:
        raise ConfigError(
            f"s: expected shape ({len(f)},) (one value per frame, at least 2), got {sv.shape}"
        )
    if not np.all(np.isfinite(sv)) or np.any(np.diff(sv) <= 0):
        raise ConfigError("s: expected finite, strictly increasing arc lengths")
    q = np.atleast_1d(np.asarray(s_query, dtype=np.float64))
    if q.ndim != 1 or not np.all(np.isfinite(q)):
        raise ConfigError(f"s_query: expected a finite 1-D array, got shape {q.shape}")
    tol = 1e-9 * max(sv[-1] - sv[0], 1.0)
    if q.size and (q.min() < sv[0] - tol or q.max() > sv[-1] + tol):
        raise ConfigError(
            f"s_query: expected values in [{sv[0]:.6g}, {sv[-1]:.6g}] mm, "
            f"got the range [{q.min():.6g}, {q.max():.6g}]"
        )
    q = np.clip(q, sv[0], sv[-1])
    i = np.clip(np.searchsorted(sv, q, side="right") - 1, 0, len(sv) - 2)
    u = (q - sv[i]) / (sv[i + 1] - sv[i])

    t0, t1 = f[:-1, 0], f[1:, 0]
    _check_cusps(t0, t1)
    k = np.cross(t0, t1)
    sin_full = np.linalg.norm(k, axis=1)
    angle = np.arctan2(sin_full, np.einsum("ij,ij->i", t0, t1))
    # Axis of the rotation; any unit vector works when the tangents are parallel.
    axis = np.where(
        sin_full[:, None] > 1e-300, k / np.maximum(sin_full, 1e-300)[:, None], f[:-1, 1]
    )
    twist = frame_twist(f)

    phi = u * angle[i]
    ax = axis[i]
    cos, sin = np.cos(phi)[:, None, None], np.sin(phi)[:, None, None]
    K = _skew(ax)
    rot = np.eye(3) + sin * K + (1.0 - cos) * (K @ K)
    base = f[i]  # (m, 3, 3), rows T, E1, E2
    moved = np.einsum("mjk,mik->mij", rot, base)
    return roll_frames(_reorthonormalise(moved), u * twist[i])


def _reorthonormalise(f: np.ndarray) -> np.ndarray:
    t = f[:, 0] / np.linalg.norm(f[:, 0], axis=1)[:, None]
    return _assemble(t, f[:, 1])


def orthonormality_error(frames: np.ndarray) -> np.ndarray:
    """Largest entry of ``|F Fᵀ − I|`` for each frame, shape ``(n,)``."""
    f = as_frames(frames, "frames")
    return np.abs(f @ np.swapaxes(f, 1, 2) - np.eye(3)).max(axis=(1, 2))


def validate_frames(
    frames: np.ndarray,
    *,
    tangents: np.ndarray | None = None,
    name: str = "frames",
    atol: float = 1e-8,
) -> np.ndarray:
    """Check that frames are orthonormal, right-handed and (optionally) follow the tangents.

    Parameters
    ----------
    frames : (n, 3, 3) float
        Rows ``(T, E1, E2)``.
    tangents : (n, 3) float, optional
        Unit tangents that the first rows must match.
    name : str
        The parameter name used in error messages.
    atol : float
        Absolute tolerance of every check.

    Returns
    -------
    (n, 3, 3) float64
        The frames as an array.

    Raises
    ------
    ConfigError
        Naming the first failing frame and its error.
    """
    f = as_frames(frames, name)
    if not np.all(np.isfinite(f)):
        raise ConfigError(f"{name}: expected finite values, got NaN or infinity")
    err = orthonormality_error(f)
    if err.size and err.max() > atol:
        i = int(np.argmax(err > atol))
        raise ConfigError(
            f"{name}: expected orthonormal rows (|F F^T - I| <= {atol:g}), "
            f"frame {i} has error {err[i]:.3g}"
        )
    det = np.linalg.det(f) if len(f) else np.ones(0)
    bad = np.flatnonzero(np.abs(det - 1.0) > atol)
    if bad.size:
        i = int(bad[0])
        raise ConfigError(
            f"{name}: expected right-handed frames (det = +1), frame {i} has det {det[i]:.6g}"
        )
    if tangents is not None:
        t = as_points(tangents, "tangents", n=len(f))
        dev = np.linalg.norm(f[:, 0] - t, axis=1)
        bad = np.flatnonzero(dev > atol)
        if bad.size:
            i = int(bad[0])
            raise ConfigError(
                f"{name}: expected the first row of each frame to be the tangent, "
                f"frame {i} is off by {dev[i]:.3g}"
            )
    return f
