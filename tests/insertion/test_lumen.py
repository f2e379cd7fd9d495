"""Tests of the swept-section lumen: analytic distances, gradients, location and the guide."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cimodel.errors import ConfigError
from cimodel.insertion import SweptLumen


def _chord_error(radius: float, m: int) -> float:
    """Largest distance between a circle and its inscribed regular m-gon."""
    return radius * (1.0 - np.cos(np.pi / m))


def _fd_gradient(lumen, pts, *, hint=None, smoothing_mm=0.0, h=1e-6):
    fd = np.zeros_like(pts)
    for c in range(3):
        d = np.zeros(3)
        d[c] = h
        fd[:, c] = (
            lumen.gap(pts + d, hint=hint, smoothing_mm=smoothing_mm)
            - lumen.gap(pts - d, hint=hint, smoothing_mm=smoothing_mm)
        ) / (2 * h)
    return fd


def _torus_points(rng, bend, angle, n, reach):
    th = rng.uniform(0.05 * angle, 0.95 * angle, n)
    rr = rng.uniform(0.0, reach, n)
    ph = rng.uniform(0.0, 2 * np.pi, n)
    rho = bend + rr * np.cos(ph)
    pts = np.stack([rho * np.cos(th), rho * np.sin(th), rr * np.sin(ph)], axis=1)
    return pts, rr


@pytest.fixture(scope="module")
def cochlear_spiral() -> SweptLumen:
    return SweptLumen.spiral(
        turns=2.5, width_mm=(2.2, 0.7), height_mm=(1.0, 0.4), shape="half_ellipse"
    ).with_guide(0.45)


# ----------------------------------------------------------------------------- distances
@pytest.mark.parametrize("seed", [0, 1])
def test_straight_tube_gap_matches_cylinder_distance(seed):
    rng = np.random.default_rng(seed)
    m, radius = 128, 0.7
    tube = SweptLumen.straight_tube(10.0, radius, n_vertices=m)
    pts = np.column_stack([rng.uniform(-1.2, 1.2, (300, 2)), rng.uniform(0.5, 9.5, 300)])
    exact = np.hypot(pts[:, 0], pts[:, 1]) - radius
    gap = tube.gap(pts)
    assert np.abs(gap - exact).max() <= _chord_error(radius, m) + 1e-12
    assert np.all(np.sign(gap[np.abs(exact) > 0.01]) == np.sign(exact[np.abs(exact) > 0.01]))


@pytest.mark.parametrize("seed", [0, 1])
def test_torus_gap_matches_analytic_distance(seed):
    rng = np.random.default_rng(seed)
    bend, radius, angle, m = 3.0, 0.7, 2.0, 128
    torus = SweptLumen.torus_arc(bend, radius, angle, n_vertices=m)
    pts, rr = _torus_points(rng, bend, angle, 300, 1.3)
    gap = torus.gap(pts)
    # Distance to a torus tube: |distance to the centre circle| - radius, exactly.
    assert np.abs(gap - (rr - radius)).max() <= _chord_error(radius, m) + 1e-9


def test_torus_length_and_centerline():
    torus = SweptLumen.torus_arc(4.0, 0.5, 1.5)
    assert torus.length_mm == pytest.approx(4.0 * 1.5, rel=1e-4)  # polyline of the arc
    assert np.allclose(np.linalg.norm(torus.centerline[:, :2], axis=1), 4.0)
    assert np.allclose(torus.centerline[:, 2], 0.0)
    assert torus.arc_length[0] == 0.0 and np.all(np.diff(torus.arc_length) > 0)


def test_spiral_length_matches_dense_arc_length():
    lumen = SweptLumen.spiral(turns=2.0, start_radius_mm=4.0, end_radius_mm=1.5, rise_mm=2.0)
    th = np.linspace(0.0, 4 * np.pi, 200001)
    rho = 4.0 * np.exp(-np.log(4 / 1.5) / (4 * np.pi) * th)
    p = np.stack([rho * np.cos(th), rho * np.sin(th), 2.0 * th / (4 * np.pi)], axis=1)
    length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    assert lumen.length_mm == pytest.approx(length, rel=1e-4)
    # Circular sections: the centroid is the spiral itself, so the gap there is -radius.
    assert np.allclose(lumen.gap(lumen.centerline), -0.6, atol=_chord_error(0.6, 64) + 1e-9)


def test_profile_vertices_lie_on_the_wall(cochlear_spiral):
    wall = cochlear_spiral.without_guide().wall_points()[5::40]
    pts = wall.reshape(-1, 3)
    assert np.abs(cochlear_spiral.without_guide().gap(pts)).max() < 1e-9


# ----------------------------------------------------------------------------- gradients
def test_gradient_matches_finite_differences_torus():
    rng = np.random.default_rng(3)
    torus = SweptLumen.torus_arc(3.0, 0.7, 2.0)
    pts, _ = _torus_points(rng, 3.0, 2.0, 200, 1.2)
    for smoothing in (0.0, 0.005):
        _, grad = torus.gap_and_gradient(pts, smoothing_mm=smoothing)
        fd = _fd_gradient(torus, pts, smoothing_mm=smoothing)
        assert np.abs(grad - fd).max() < 1e-6


def test_gradient_matches_finite_differences_spiral(cochlear_spiral):
    rng = np.random.default_rng(4)
    cl = cochlear_spiral.centerline
    pts = cl[rng.integers(10, len(cl) - 10, 200)] + rng.normal(0.0, 0.15, (200, 3))
    hint = cochlear_spiral.locate(pts)
    _, grad = cochlear_spiral.gap_and_gradient(pts, hint=hint, smoothing_mm=0.005)
    fd = _fd_gradient(cochlear_spiral, pts, hint=hint, smoothing_mm=0.005)
    assert np.abs(grad - fd).max() < 1e-6
    # The exact signed distance has a unit gradient (away from the medial axis).
    _, g_exact = cochlear_spiral.gap_and_gradient(pts, hint=hint)
    norms = np.linalg.norm(g_exact, axis=1)
    assert np.median(np.abs(norms - 1.0)) < 0.02


def test_gradient_in_guide_and_blend(cochlear_spiral):
    a = cochlear_spiral.entrance_direction
    side = np.cross(a, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    s = np.linspace(-3.0, 1.0, 81)
    pts = cochlear_spiral.entrance + np.outer(s, a) + 0.2 * side
    hint = np.zeros(len(pts))
    _, grad = cochlear_spiral.gap_and_gradient(pts, hint=hint, smoothing_mm=0.005)
    fd = _fd_gradient(cochlear_spiral, pts, hint=hint, smoothing_mm=0.005)
    assert np.abs(grad - fd).max() < 1e-6


# ----------------------------------------------------------------------------- the guide
def test_guide_is_a_cylinder_behind_the_entrance_and_blends_continuously():
    tube = SweptLumen.straight_tube(5.0, 0.7).with_guide(0.45, blend_mm=0.5)
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(-0.6, 0.6, (200, 2)), rng.uniform(-20.0, -0.01, 200)])
    assert np.allclose(tube.gap(pts), np.hypot(pts[:, 0], pts[:, 1]) - 0.45, atol=1e-12)
    # Beyond the blend it is the tube again; in between the wall moves smoothly.
    z = np.linspace(-0.5, 1.0, 3001)
    line = np.column_stack([np.full_like(z, 0.3), np.zeros_like(z), z])
    g = tube.gap(line)
    assert g[z < 0] == pytest.approx(0.3 - 0.45)
    assert np.abs(g[z > 0.51] - (0.3 - tube.profiles[0, :, 0].max())).max() < 1e-3
    assert np.abs(np.diff(g)).max() < 1e-3  # no jump (0.5 µm spacing, slope < 2)
    assert tube.without_guide().gap(line[:1])[0] == pytest.approx(0.3 - 0.7, abs=1e-3)


def test_guide_points_are_located_without_hint(cochlear_spiral):
    # The guide runs far behind the entrance; its points must not be taken for a later turn.
    a = cochlear_spiral.entrance_direction
    pts = cochlear_spiral.entrance - np.outer(np.linspace(0.5, 28.0, 50), a)
    assert np.allclose(cochlear_spiral.gap(pts), -0.45, atol=1e-12)
    assert np.all(cochlear_spiral.locate(pts) < 0)


# ----------------------------------------------------------------------------- location
def test_locate_gives_integer_coordinates_on_section_planes(cochlear_spiral):
    u = cochlear_spiral.locate(cochlear_spiral.centerline)
    assert np.allclose(u, np.arange(cochlear_spiral.n_sections), atol=1e-9)
    s = cochlear_spiral.arc_length_at(u)
    assert np.allclose(s, cochlear_spiral.arc_length, atol=1e-9)


def test_hint_gives_the_same_answer(cochlear_spiral):
    rng = np.random.default_rng(6)
    cl = cochlear_spiral.centerline
    idx = rng.integers(0, len(cl), 100)
    pts = cl[idx] + rng.normal(0.0, 0.1, (100, 3))
    cold = cochlear_spiral.gap(pts)
    warm = cochlear_spiral.gap(pts, hint=idx + rng.uniform(-3, 3, 100))
    assert np.allclose(cold, warm, atol=1e-12)


def test_smoothing_bounds():
    lumen = SweptLumen.spiral(width_mm=1.8, height_mm=0.8, shape="half_ellipse", turns=1.0)
    rng = np.random.default_rng(7)
    pts = lumen.centerline[rng.integers(0, lumen.n_sections, 300)] + rng.normal(0, 0.2, (300, 3))
    exact = lumen.gap(pts)
    smooth = lumen.gap(pts, smoothing_mm=0.005)
    inside = exact < 0
    # The smooth minimum never exceeds the exact one, by at most smoothing * ln(m).
    assert np.all(smooth[inside] >= exact[inside] - 1e-12)
    assert np.all(smooth[inside] - exact[inside] <= 0.005 * np.log(lumen.n_vertices) + 1e-12)
    assert np.array_equal(smooth[~inside], exact[~inside])


def test_speed_of_a_rod_sized_query(cochlear_spiral):
    import time

    rng = np.random.default_rng(8)
    cl = cochlear_spiral.centerline
    pts = cl[rng.integers(0, len(cl), 150)] + rng.normal(0.0, 0.1, (150, 3))
    hint = cochlear_spiral.locate(pts)
    t0 = time.process_time()
    for _ in range(50):
        cochlear_spiral.gap_and_gradient(pts, hint=hint, smoothing_mm=0.005)
    per_call = (time.process_time() - t0) / 50
    assert per_call < 0.02  # about 1-3 ms on a laptop core


# ----------------------------------------------------------------------------- validation
def test_rejects_clockwise_profile():
    tube = SweptLumen.straight_tube(2.0, 0.5)
    with pytest.raises(ConfigError, match=re.escape("profiles: expected counter-clockwise")):
        SweptLumen(tube.origins, tube.frames, tube.profiles[:, ::-1])


def test_rejects_non_orthonormal_and_left_handed_frames():
    tube = SweptLumen.straight_tube(2.0, 0.5)
    bad = tube.frames.copy()
    bad[1, 1] *= 1.1
    with pytest.raises(ConfigError, match=re.escape("frames: expected orthonormal rows")):
        SweptLumen(tube.origins, bad, tube.profiles)
    left = tube.frames.copy()
    left[:, 2] *= -1
    with pytest.raises(ConfigError, match=re.escape("frames: expected right-handed")):
        SweptLumen(tube.origins, left, tube.profiles)


def test_rejects_sections_out_of_order():
    tube = SweptLumen.straight_tube(2.0, 0.5)
    with pytest.raises(ConfigError, match=re.escape("origins: expected each origin ahead")):
        SweptLumen(tube.origins[::-1], tube.frames, tube.profiles)


def test_rejects_bad_guide_and_constructor_arguments():
    tube = SweptLumen.straight_tube(2.0, 0.5)
    with pytest.raises(ConfigError, match=re.escape("guide_radius_mm: expected a positive")):
        tube.with_guide(-0.1)
    with pytest.raises(ConfigError, match=re.escape("tube_radius_mm: expected a value <")):
        SweptLumen.torus_arc(1.0, 1.5, 1.0)
    with pytest.raises(ConfigError, match=re.escape("shape: expected one of")):
        SweptLumen.spiral(shape="square")
    with pytest.raises(ConfigError, match=re.escape("hint: expected 3 finite")):
        tube.gap(np.zeros((3, 3)), hint=np.zeros(2))


@settings(max_examples=20, deadline=None)
@given(rows=st.integers(1, 5), cols=st.integers(1, 5).filter(lambda c: c != 3))
def test_rejects_points_of_wrong_shape(rows, cols):
    tube = SweptLumen.straight_tube(2.0, 0.5)
    with pytest.raises(ConfigError, match=re.escape("points: expected an array of shape (n, 3)")):
        tube.gap(np.zeros((rows, cols)))


@settings(max_examples=10, deadline=None)
@given(
    turns=st.floats(0.5, 3.0),
    r0=st.floats(3.0, 5.0),
    ratio=st.floats(0.25, 0.9),
    rise=st.floats(0.0, 4.0),
    shape=st.sampled_from(["ellipse", "half_ellipse"]),
)
def test_spiral_sections_are_valid(turns, r0, ratio, rise, shape):
    lumen = SweptLumen.spiral(
        turns=turns, start_radius_mm=r0, end_radius_mm=r0 * ratio, rise_mm=rise,
        width_mm=(1.2, 0.6), height_mm=(0.8, 0.4), shape=shape, section_spacing_mm=0.25,
        n_vertices=32,
    )
    frames = lumen.frames
    assert np.allclose(np.einsum("nij,nkj->nik", frames, frames), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(frames), 1.0)
    # Section centroids are inside their own sections, at the wall distance of the profile.
    assert np.all(lumen.gap(lumen.centerline) < -0.15)


# ----------------------------------------------------------------------------- query
@pytest.mark.parametrize("smoothing", [0.0, 0.005])
def test_query_is_gap_gradient_and_section_in_one_pass(cochlear_spiral, smoothing):
    rng = np.random.default_rng(9)
    cl = cochlear_spiral.centerline
    pts = cl[rng.integers(0, len(cl), 120)] + rng.normal(0.0, 0.2, (120, 3))
    pts = np.vstack([pts, cochlear_spiral.entrance - 1.5 * cochlear_spiral.entrance_direction])
    n = cochlear_spiral.n_sections
    for hint in (None, cochlear_spiral.locate(pts)):
        gap, grad, section = cochlear_spiral.query(pts, hint=hint, smoothing_mm=smoothing)
        g2, grad2 = cochlear_spiral.gap_and_gradient(pts, hint=hint, smoothing_mm=smoothing)
        assert np.array_equal(gap, g2) and np.array_equal(grad, grad2)
        assert np.array_equal(gap, cochlear_spiral.gap(pts, hint=hint, smoothing_mm=smoothing))
        # The section coordinate is locate's, clamped to the swept part.
        assert np.allclose(section, np.clip(cochlear_spiral.locate(pts, hint=hint), 0, n - 1),
                           atol=1e-9)
        assert section.min() >= 0.0 and section.max() <= n - 1
        g3, none, s3 = cochlear_spiral.query(pts, hint=hint, smoothing_mm=smoothing,
                                             gradient=False)
        assert none is None
        assert np.array_equal(g3, gap) and np.array_equal(s3, section)


def test_query_warm_started_from_its_own_sections_gives_the_same_answer(cochlear_spiral):
    rng = np.random.default_rng(10)
    cl = cochlear_spiral.centerline
    pts = cl[rng.integers(5, len(cl) - 5, 80)] + rng.normal(0.0, 0.1, (80, 3))
    gap, grad, section = cochlear_spiral.query(pts)
    warm = cochlear_spiral.query(pts + 1e-4, hint=section)
    assert np.allclose(warm[0], gap, atol=2e-4)
    assert np.allclose(warm[2], section, atol=0.05)


def test_query_validates_its_arguments():
    tube = SweptLumen.straight_tube(2.0, 0.5)
    pts = np.zeros((3, 3))
    bad = pts.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ConfigError, match=re.escape("points: expected finite values")):
        tube.query(bad)
    with pytest.raises(ConfigError, match=re.escape("points: expected an array of shape")):
        tube.query(np.zeros((3, 2)))
    with pytest.raises(ConfigError, match=re.escape("hint: expected 3 finite")):
        tube.query(pts, hint=np.zeros(4))
    with pytest.raises(ConfigError, match=re.escape("smoothing_mm: expected a value >= 0")):
        tube.query(pts, smoothing_mm=-0.1)
