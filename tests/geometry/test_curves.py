"""Polyline kernels against closed forms: polygons, circles, helices and brute force."""

import re

import numpy as np
import pytest

from cimodel.errors import ConfigError, GeometryError
from cimodel.geometry.curves import (
    arc_length,
    as_curve,
    curve_length,
    nearest_on_polyline,
    point_at,
    resample_at,
    resample_uniform,
    segment_lengths,
    tangents,
)

A, B = 2.0, 0.5  # helix radius and pitch / 2π (mm)
C = np.hypot(A, B)


def helix(n, turns=2.0):
    t = np.linspace(0.0, 2 * np.pi * turns, n)
    return t, np.c_[A * np.cos(t), A * np.sin(t), B * t]


def helix_tangent(t):
    return np.c_[-A * np.sin(t), A * np.cos(t), np.full_like(t, B)] / C


def brute_force_nearest(curve, query):
    a, d = curve[:-1], np.diff(curve, axis=0)
    w = query[:, None, :] - a[None]
    t = np.clip(np.einsum("qsk,sk->qs", w, d) / np.einsum("sk,sk->s", d, d), 0, 1)
    dist = np.linalg.norm(w - t[..., None] * d[None], axis=2)
    return dist.min(axis=1)


# --- arc length -----------------------------------------------------------------------


@pytest.mark.parametrize("n", [3, 7, 64, 1000])
def test_arc_length_of_a_regular_polygon_is_n_chords(n):
    radius = 3.0
    phi = np.linspace(0.0, 2 * np.pi, n + 1)
    poly = np.c_[radius * np.cos(phi), radius * np.sin(phi), np.zeros(n + 1)]
    s = arc_length(poly)
    assert s[0] == 0.0
    assert np.all(np.diff(s) > 0)
    assert np.isclose(s[-1], 2 * n * radius * np.sin(np.pi / n), rtol=1e-13)
    assert np.isclose(curve_length(poly), s[-1], rtol=1e-15)
    assert np.allclose(segment_lengths(poly), 2 * radius * np.sin(np.pi / n), rtol=1e-12)


def test_arc_length_of_a_sampled_helix_converges_at_second_order():
    errors = []
    for n in (50, 100, 200, 400):
        t, x = helix(n)
        errors.append(C * t[-1] - curve_length(x))
    errors = np.array(errors)
    assert np.all(errors > 0)  # chords are shorter than arcs
    assert np.allclose(errors[:-1] / errors[1:], 4.0, rtol=0.05)


# --- resampling -----------------------------------------------------------------------


def test_linear_resampling_at_vertices_and_midpoints_is_exact():
    _, x = helix(40)
    s = arc_length(x)
    assert np.allclose(resample_at(x, s), x, atol=1e-12)
    mid = 0.5 * (s[:-1] + s[1:])
    assert np.allclose(resample_at(x, mid), 0.5 * (x[:-1] + x[1:]), atol=1e-12)


def test_resampling_a_straight_line_moves_by_arc_length():
    rng = np.random.default_rng(7)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    origin = np.array([1.0, -2.0, 0.5])
    line = origin + np.sort(rng.uniform(0, 10, 12))[:, None] * u
    line -= line[0] - origin
    q = rng.uniform(0, curve_length(line), 50)
    for method in ("linear", "cubic"):
        assert np.allclose(resample_at(line, q, method=method), origin + q[:, None] * u, atol=1e-10)


def test_cubic_resampling_stays_closer_to_the_helix_than_linear():
    _, x = helix(60)
    s = arc_length(x)
    mid = 0.5 * (s[:-1] + s[1:])
    lin = resample_at(x, mid, method="linear")
    cub = resample_at(x, mid[2:-2], method="cubic")
    dev_lin = np.abs(np.hypot(lin[:, 0], lin[:, 1]) - A).max()
    dev_cub = np.abs(np.hypot(cub[:, 0], cub[:, 1]) - A).max()
    dphi = 4 * np.pi / 59
    assert np.isclose(dev_lin, A * (1 - np.cos(dphi / 2)), rtol=1e-6)  # chord sagitta
    assert dev_cub < dev_lin / 100


def test_point_at_and_straight_extrapolation():
    x = np.array([[0.0, 0, 0], [1, 0, 0], [1, 2, 0]])
    assert np.allclose(point_at(x, 2.0), [1, 1, 0])
    assert np.allclose(point_at(x, 5.0, extrapolate=True), [1, 4, 0])
    assert np.allclose(point_at(x, -1.5, extrapolate=True), [-1.5, 0, 0])
    msg = "s: expected arc lengths in [0, 3] mm (the curve length), got 5.0 (1 out of range)"
    with pytest.raises(ConfigError, match=re.escape(msg)):
        point_at(x, 5.0)


def test_cubic_extrapolation_follows_the_end_tangent():
    t, x = helix(400)
    total = curve_length(x)
    p = resample_at(x, [total + 1.0], method="cubic", extrapolate=True)[0]
    assert np.allclose(p, x[-1] + helix_tangent(t[-1:])[0], atol=1e-5)


def test_resample_uniform_gives_equal_steps():
    _, x = helix(300)
    total = curve_length(x)
    y = resample_uniform(x, spacing=0.25)
    assert len(y) == int(np.ceil(total / 0.25)) + 1
    assert np.allclose(y[[0, -1]], x[[0, -1]])
    line = np.array([[0.0, 0, 0], [0, 0, 10]])
    assert np.allclose(np.diff(resample_uniform(line, 11), axis=0), [0, 0, 1])
    with pytest.raises(ConfigError, match="exactly one of them"):
        resample_uniform(line)


def test_unknown_method_is_rejected():
    with pytest.raises(
        ConfigError, match=re.escape("method: expected one of ['cubic', 'linear'], got 'quad'")
    ):
        resample_at(np.eye(3), [0.5], method="quad")


# --- tangents -------------------------------------------------------------------------


def test_tangents_of_a_straight_line_are_exact():
    line = np.outer([0.0, 0.3, 1.0, 4.0], [1.0, 2.0, 2.0])
    assert np.allclose(tangents(line), [1 / 3, 2 / 3, 2 / 3], atol=1e-14)


def test_tangents_of_a_nonuniform_helix_converge_at_second_order():
    rng = np.random.default_rng(3)
    errors = []
    for n in (100, 200, 400):
        t = np.linspace(0, 4 * np.pi, n)
        t[1:-1] += rng.uniform(-0.3, 0.3, n - 2) * (t[1] - t[0])
        x = np.c_[A * np.cos(t), A * np.sin(t), B * t]
        errors.append(np.abs(tangents(x) - helix_tangent(t)).max())
    errors = np.array(errors)
    assert np.all(errors[:-1] / errors[1:] > 3.0)
    assert errors[-1] < 1e-3


def test_periodic_tangents_of_a_uniform_circle_are_exact():
    phi = np.linspace(0, 2 * np.pi, 37)[:-1]
    circle = np.c_[np.cos(phi), np.sin(phi), np.zeros_like(phi)]
    assert np.allclose(
        tangents(circle, closed=True), np.c_[-np.sin(phi), np.cos(phi), 0 * phi], atol=1e-13
    )
    with pytest.raises(ConfigError, match="must not repeat its first point"):
        tangents(np.vstack([circle, circle[:1]]), closed=True)


def test_a_curve_that_doubles_back_has_no_tangent():
    with pytest.raises(GeometryError, match="the tangent vanishes at vertex 1"):
        tangents(np.array([[0.0, 0, 0], [1, 0, 0], [0, 0, 0]]))


def test_repeated_points_are_named_in_the_error():
    msg = (
        "trajectory: expected distinct consecutive points, got a zero-length segment "
        "between points 1 and 2 (1 in total)"
    )
    with pytest.raises(ConfigError, match=re.escape(msg)):
        as_curve([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0]], "trajectory")


# --- nearest point --------------------------------------------------------------------


def test_nearest_on_a_straight_segment_is_the_clamped_projection():
    line = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    q = np.array([[3.0, 4.0, 0.0], [-2.0, 0.0, 1.0], [12.0, 3.0, 4.0]])
    nn = nearest_on_polyline(line, q)
    assert np.allclose(nn.points, [[3, 0, 0], [0, 0, 0], [10, 0, 0]])
    assert np.allclose(nn.t, [0.3, 0.0, 1.0])
    assert np.allclose(nn.s, [3.0, 0.0, 10.0])
    assert np.allclose(nn.distance, [4.0, np.sqrt(5.0), np.sqrt(29.0)])
    assert nn.segment.tolist() == [0, 0, 0]


@pytest.mark.parametrize("seed", [0, 1])
def test_nearest_matches_brute_force_on_a_long_helix(seed):
    rng = np.random.default_rng(seed)
    _, x = helix(500, turns=3)
    q = rng.uniform(-4, 4, size=(3000, 3)) + [0, 0, 4]
    nn = nearest_on_polyline(x, q)
    assert np.allclose(nn.distance, brute_force_nearest(x, q), atol=1e-12)
    assert np.allclose(np.linalg.norm(q - nn.points, axis=1), nn.distance, atol=1e-12)
    s = arc_length(x)
    assert np.allclose(nn.s, s[nn.segment] + nn.t * np.diff(s)[nn.segment])


def test_nearest_with_very_uneven_segments_falls_back_exactly():
    # One 100 mm segment and 400 tiny ones: midpoint pruning alone would be wrong.
    rng = np.random.default_rng(11)
    tail = np.c_[np.linspace(0, 2, 401), 0.5 * np.sin(np.linspace(0, 6, 401)), np.zeros(401)]
    x = np.vstack([[[-100.0, 0.0, 0.0]], tail])
    q = rng.uniform([-60, -3, -3], [3, 3, 3], size=(2000, 3))
    nn = nearest_on_polyline(x, q)
    assert np.allclose(nn.distance, brute_force_nearest(x, q), atol=1e-12)


def test_points_on_the_curve_are_their_own_nearest_with_custom_arc_lengths():
    _, x = helix(200)
    labels = 5.0 + 0.1 * np.arange(len(x))  # e.g. stations along an array
    nn = nearest_on_polyline(x, x[10:190:7], s=labels)
    assert np.allclose(nn.distance, 0.0, atol=1e-12)
    assert np.allclose(nn.s, labels[10:190:7], atol=1e-12)
    with pytest.raises(
        ConfigError, match=re.escape("s: expected shape (200,) (one value per vertex), got (3,)")
    ):
        nearest_on_polyline(x, x[:2], s=[0, 1, 2])
