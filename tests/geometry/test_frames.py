"""Parallel-transport frames against invariants and closed forms.

* orthonormal, right-handed and tangent-following on random smooth curves (property test);
* no twist on a straight line;
* the Bishop frame of a helix, ``E1(s) = cos(τ s) N(s) - sin(τ s) B(s)`` with torsion
  ``τ = b / (a² + b²)``, with errors shrinking at the rate of the method;
* zero holonomy around planar loops and, around a trefoil knot, the area enclosed by the
  tangent indicatrix (Gauss-Bonnet).
"""

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cimodel.errors import ConfigError, GeometryError
from cimodel.geometry.curves import arc_length, tangents
from cimodel.geometry.frames import (
    frame_twist,
    holonomy,
    interpolate_frames,
    orthonormality_error,
    parallel_transport_frames,
    roll_frames,
    validate_frames,
)

METHODS = ["double_reflection", "rotation"]
A, B = 2.0, 0.5  # helix radius and pitch / 2π (mm)
C = np.hypot(A, B)
TAU = B / C**2  # torsion of the helix


def helix(n, turns=2.0):
    """Samples, exact tangents and the Frenet normal and binormal of the helix."""
    t = np.linspace(0.0, 2 * np.pi * turns, n)
    x = np.c_[A * np.cos(t), A * np.sin(t), B * t]
    tan = np.c_[-A * np.sin(t), A * np.cos(t), np.full_like(t, B)] / C
    normal = np.c_[-np.cos(t), -np.sin(t), np.zeros_like(t)]
    return t, x, tan, normal, np.cross(tan, normal)


def random_smooth_curve(seed, n=120):
    """A random Fourier curve with a drift, so that it never stops or turns back."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    drift = rng.normal(size=3)
    drift *= 4.0 / np.linalg.norm(drift)
    x = np.outer(t, drift)
    for k in range(1, 4):
        amp = rng.normal(scale=0.6 / k, size=(2, 3))
        x += np.outer(np.sin(2 * np.pi * k * t), amp[0]) + np.outer(
            np.cos(2 * np.pi * k * t), amp[1]
        )
    return x


# --- invariants -----------------------------------------------------------------------


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), method=st.sampled_from(METHODS), with_normal=st.booleans())
def test_frames_on_random_smooth_curves_are_orthonormal_and_right_handed(seed, method, with_normal):
    x = random_smooth_curve(seed)
    normal = np.random.default_rng(seed + 1).normal(size=3) if with_normal else None
    f = parallel_transport_frames(x, normal, method=method)
    assert f.shape == (len(x), 3, 3)
    assert orthonormality_error(f).max() < 1e-12
    assert np.allclose(np.linalg.det(f), 1.0, atol=1e-12)
    assert np.allclose(np.cross(f[:, 0], f[:, 1]), f[:, 2], atol=1e-12)
    validate_frames(f, tangents=tangents(x), atol=1e-12)
    if normal is not None:  # E1(0) is the projected initial normal (eq. 3)
        t0 = f[0, 0]
        r = normal - np.dot(normal, t0) * t0
        assert np.allclose(f[0, 1], r / np.linalg.norm(r), atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_no_twist_on_a_straight_line(method):
    rng = np.random.default_rng(5)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    s = np.concatenate([[0.0], np.cumsum(rng.uniform(0.01, 2.0, 60))])  # uneven spacing
    line = np.array([1.0, 2.0, 3.0]) + s[:, None] * u
    # Rounding only: the coordinates reach ~60 mm and some steps are 0.01 mm.
    for tan in (None, np.tile(u, (len(line), 1))):
        f = parallel_transport_frames(line, [0.0, 0.0, 1.0], tangents=tan, method=method)
        assert np.allclose(f[:, 0], u, rtol=0, atol=1e-12)
        assert np.allclose(f[:, 1], f[0, 1], rtol=0, atol=1e-12)  # E1 constant
        assert np.allclose(f[:, 2], f[0, 2], rtol=0, atol=1e-12)
        assert np.allclose(frame_twist(f), 0.0, rtol=0, atol=1e-12)


# --- helix: the closed form -----------------------------------------------------------


def helix_error(n, method, exact_tangents):
    t, x, tan, normal, binormal = helix(n)
    f = parallel_transport_frames(
        x, normal[0], tangents=tan if exact_tangents else None, method=method
    )
    theta = TAU * C * t  # τ s, with s the arc length of the smooth helix
    e1 = np.cos(theta)[:, None] * normal - np.sin(theta)[:, None] * binormal
    e2 = np.sin(theta)[:, None] * normal + np.cos(theta)[:, None] * binormal
    return max(np.abs(f[:, 1] - e1).max(), np.abs(f[:, 2] - e2).max())


@pytest.mark.parametrize(
    "method, exact_tangents, order, bound_at_400",
    [
        # With the exact tangents the double reflection method is fourth order.
        ("double_reflection", True, 4, 1e-9),
        ("rotation", True, 2, 1e-3),
        # Estimated tangents (second order) limit both to second order.
        ("double_reflection", False, 2, 1e-4),
        ("rotation", False, 2, 2e-3),
    ],
)
def test_bishop_frame_of_a_helix_matches_the_closed_form(
    method, exact_tangents, order, bound_at_400
):
    errors = np.array([helix_error(n, method, exact_tangents) for n in (100, 200, 400)])
    rates = np.log2(errors[:-1] / errors[1:])
    assert np.all(np.abs(rates - order) < 0.25), rates
    assert errors[-1] < bound_at_400


def test_frenet_frame_of_a_helix_twists_at_the_torsion():
    t, x, tan, normal, binormal = helix(400)
    frenet = np.stack([tan, normal, binormal], axis=1)
    ds = C * np.diff(t)
    # The discrete twist is τ Δs up to O(Δs²) (here 8e-5 relative).
    assert np.allclose(frame_twist(frenet), TAU * ds, rtol=2e-4)
    assert np.isclose(frame_twist(frenet).sum(), TAU * C * t[-1], rtol=2e-4)
    # Against the minimal rotation of the tangents the exact Bishop frame twists by
    # O(Δs³) per step (the local error of the rotation method); the double reflection
    # frame follows it: 8-fold less per halving of the step.
    twists = []
    for n in (200, 400):
        _, x, tan, normal, _ = helix(n)
        twists.append(
            np.abs(frame_twist(parallel_transport_frames(x, normal[0], tangents=tan))).max()
        )
    assert twists[1] < 1e-6 and 7.5 < twists[0] / twists[1] < 8.5
    rotation = parallel_transport_frames(x, normal[0], tangents=tan, method="rotation")
    assert np.abs(frame_twist(rotation)).max() < 1e-13  # zero twist by construction


def test_normal_derivative_has_no_component_along_the_other_normal():
    # Eq. 2: E1' = -k1 T, so <E1', E2> = 0 (zero twist rate). The centred difference
    # used to check it is itself second order, so the residual must fall 16-fold when
    # the spacing falls 4-fold, while the curvature term <E1', T> stays put.
    rates = []
    for n in (200, 800):
        _, x, tan, normal, _ = helix(n)
        f = parallel_transport_frames(x, normal[0], tangents=tan)
        de1 = np.diff(f[:, 1], axis=0) / np.diff(arc_length(x))[:, None]
        rates.append(np.abs(np.einsum("ij,ij->i", de1, 0.5 * (f[1:, 2] + f[:-1, 2]))).max())
        curvature = np.abs(np.einsum("ij,ij->i", de1, 0.5 * (f[1:, 0] + f[:-1, 0])))
        assert np.allclose(curvature.max(), A / C**2, rtol=1e-3)  # |k1| <= κ = a / (a² + b²)
    assert rates[0] < 1e-4 and rates[0] / rates[1] > 14


# --- closed loops ---------------------------------------------------------------------


def ellipse(n, a=3.0, b=1.2):
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[a * np.cos(phi), b * np.sin(phi), np.zeros(n)]


def random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("shape", ["circle", "ellipse"])
def test_frame_around_a_planar_loop_comes_back_to_itself(method, shape):
    loop = ellipse(150, 2.0, 2.0) if shape == "circle" else ellipse(150)
    loop = loop @ random_rotation(3).T + [1.0, -2.0, 0.5]  # any plane
    for normal in (None, [0.3, -0.4, 0.8], [1.0, 0.2, 0.0]):
        assert abs(holonomy(loop, normal, method=method)) < 1e-12
    # The same, with frames carried along the loop with its first point repeated.
    closed = np.vstack([loop, loop[:1]])
    tan = tangents(loop, closed=True)
    f = parallel_transport_frames(
        closed, [0.3, -0.4, 0.8], tangents=np.vstack([tan, tan[:1]]), method=method
    )
    assert np.allclose(f[-1], f[0], atol=1e-12)


def trefoil(t):
    x = np.c_[np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t), -np.sin(3 * t)]
    d = np.c_[np.cos(t) + 4 * np.cos(2 * t), -np.sin(t) + 4 * np.sin(2 * t), -3 * np.cos(3 * t)]
    return x, d / np.linalg.norm(d, axis=1)[:, None]


def enclosed_area(tantrix):
    """Signed area enclosed by a closed spherical polygon (triangles from the pole)."""
    a, b, pole = tantrix, np.roll(tantrix, -1, axis=0), np.array([0.0, 0.0, 1.0])
    num = np.einsum("ij,j->i", np.cross(a, b), pole)
    den = 1.0 + a @ pole + b @ pole + np.einsum("ij,ij->i", a, b)
    return float(np.sum(2.0 * np.arctan2(num, den)))


def test_holonomy_of_a_trefoil_is_the_area_enclosed_by_its_tangent_indicatrix():
    _, dense = trefoil(np.linspace(0, 2 * np.pi, 200_000, endpoint=False))
    expected = np.angle(np.exp(1j * enclosed_area(dense)))  # modulo 2π, in (-π, π]
    assert abs(expected) > 1.0  # far from the planar case
    errors = []
    for n in (100, 200, 400):
        x, tan = trefoil(np.linspace(0, 2 * np.pi, n, endpoint=False))
        errors.append(abs(holonomy(x, tangents=tan) - expected))
        assert abs(holonomy(x, [0.2, 1.0, 0.3], tangents=tan) - holonomy(x, tangents=tan)) < 1e-12
    assert errors[-1] < 1e-8
    assert errors[0] / errors[1] > 10 and errors[1] / errors[2] > 10


# --- rolling and interpolation --------------------------------------------------------


def test_rolling_the_initial_normal_rolls_every_frame():
    x = random_smooth_curve(42)
    f = parallel_transport_frames(x, [0.0, 0.0, 1.0])
    phi = 0.7
    t0 = f[0, 0]
    rolled_normal = np.cos(phi) * f[0, 1] + np.sin(phi) * np.cross(t0, f[0, 1])
    assert np.allclose(parallel_transport_frames(x, rolled_normal), roll_frames(f, phi), atol=1e-12)


def test_interpolated_frames_on_a_circle_match_the_closed_form():
    n = 40
    phi = np.linspace(0, 1.5 * np.pi, n)
    circle = np.c_[np.cos(phi), np.sin(phi), np.zeros(n)]
    tan = np.c_[-np.sin(phi), np.cos(phi), np.zeros(n)]
    # E1 tilted out of the plane: a constant rotation of (inward normal, +z).
    f = roll_frames(parallel_transport_frames(circle, -circle[0], tangents=tan), 0.4)
    s = phi.copy()  # parametrise by the angle: the interpolation only needs monotone s
    q = np.linspace(0, phi[-1], 333)
    g = interpolate_frames(f, s, q)
    inward = -np.c_[np.cos(q), np.sin(q), np.zeros_like(q)]
    up = np.array([0.0, 0.0, 1.0])
    assert np.allclose(g[:, 0], np.c_[-np.sin(q), np.cos(q), np.zeros_like(q)], atol=1e-12)
    e1 = np.cos(0.4) * inward + np.sin(0.4) * np.cross(g[:, 0], inward)
    assert np.allclose(g[:, 1], e1, atol=1e-12)
    assert np.allclose(g[:, 1] @ up, np.sin(0.4) * np.cross(g[:, 0], inward) @ up, atol=1e-12)
    assert np.allclose(interpolate_frames(f, s, s), f, atol=1e-13)
    assert orthonormality_error(g).max() < 1e-13


def test_interpolation_reproduces_twisted_frames_at_the_vertices():
    _, x, tan, normal, binormal = helix(60)
    frenet = np.stack([tan, normal, binormal], axis=1)  # twisting frames
    s = arc_length(x)
    assert np.allclose(interpolate_frames(frenet, s, s), frenet, atol=1e-12)
    mid = interpolate_frames(frenet, s, 0.5 * (s[:-1] + s[1:]))
    assert orthonormality_error(mid).max() < 1e-13
    assert np.allclose(np.linalg.det(mid), 1.0)


# --- errors ---------------------------------------------------------------------------


def test_initial_normal_parallel_to_the_tangent_is_rejected():
    line = np.array([[0.0, 0, 0], [0, 0, 1], [0, 0, 2]])
    msg = (
        "initial_normal: expected a non-zero vector not parallel to the initial tangent "
        "T(0) = [0.0, 0.0, 1.0], got [0.0, 0.0, -2.0]"
    )
    with pytest.raises(ConfigError, match=re.escape(msg)):
        parallel_transport_frames(line, [0.0, 0.0, -2.0])
    with pytest.raises(ConfigError, match="non-zero vector"):
        parallel_transport_frames(line, [0.0, 0.0, 0.0])
    with pytest.raises(
        ConfigError,
        match=re.escape("initial_normal: expected a vector of shape (3,), got shape (2,)"),
    ):
        parallel_transport_frames(line, [1.0, 0.0])
    with pytest.raises(ConfigError, match="expected finite values"):
        parallel_transport_frames(line, [np.nan, 1.0, 0.0])


def test_cusps_and_bad_methods_are_rejected():
    x = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    tan = np.array([[1.0, 0, 0], [1, 0, 0], [-1, 0, 0]])
    with pytest.raises(
        GeometryError, match=re.escape("the tangent reverses between vertices 1 and 2 (a cusp)")
    ):
        parallel_transport_frames(x, tangents=tan)
    with pytest.raises(
        ConfigError,
        match=re.escape("method: expected one of ['double_reflection', 'rotation'], got 'frenet'"),
    ):
        parallel_transport_frames(x, method="frenet")


def test_validate_frames_names_the_failing_frame():
    f = np.tile(np.eye(3), (4, 1, 1))
    f[2, 2] *= -1.0  # a reflection
    with pytest.raises(
        ConfigError,
        match=re.escape("frames: expected right-handed frames (det = +1), frame 2 has det -1"),
    ):
        validate_frames(f)
    f[2, 2] *= -1.0
    f[1, 1] = [0.0, 1.0, 0.1]
    with pytest.raises(ConfigError, match=re.escape("frames: expected orthonormal rows")):
        validate_frames(f)
