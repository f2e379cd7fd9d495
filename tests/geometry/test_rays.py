"""Ray casting against closed surfaces: analytic oracles on a box and a sphere."""

import numpy as np
import pytest

from cimodel.errors import ConfigError
from cimodel.geometry.rays import cast_ray, cast_rays, wall_thickness


def _box(half: float = 1.0):
    """An axis-aligned cube of half-width ``half`` centred at the origin, outward normals."""
    v = np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = []
    for a, b, c, d in quads:
        faces += [(a, b, c), (a, c, d)]
    f = np.array(faces)
    # orient outwards: each face normal must point away from the centre
    p = v[f]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flip = np.einsum("ij,ij->i", n, p.mean(axis=1)) < 0
    f[flip] = f[flip][:, ::-1]
    return v.astype(float), f


def _sphere(n: int = 40):
    """A UV sphere of radius 1, outward normals."""
    th = np.linspace(0, np.pi, n + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
    pts = [[0, 0, 1.0]] + [[np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)]
                           for t in th for p in ph] + [[0, 0, -1.0]]
    m = len(ph)
    faces = [(0, 1 + j, 1 + (j + 1) % m) for j in range(m)]
    for i in range(len(th) - 1):
        for j in range(m):
            a, b = 1 + i * m + j, 1 + i * m + (j + 1) % m
            c, d = a + m, b + m
            faces += [(a, c, d), (a, d, b)]
    last = len(pts) - 1
    base = 1 + (len(th) - 1) * m
    faces += [(base + j, last, base + (j + 1) % m) for j in range(m)]
    return np.array(pts), np.array(faces)


def test_ray_from_inside_a_box_leaves_once_at_the_wall():
    v, f = _box(1.0)
    hits = cast_ray(v, f, [0.2, -0.3, 0.1], [1.0, 0.0, 0.0])
    assert len(hits.t) == 1 and hits.t[0] == pytest.approx(0.8)
    assert bool(hits.leaving[0])


def test_ray_from_outside_enters_then_leaves_nearest_first():
    v, f = _box(1.0)
    hits = cast_ray(v, f, [-3.0, 0.1, 0.2], [2.0, 0.0, 0.0])  # direction normalised
    np.testing.assert_allclose(hits.t, [2.0, 4.0])
    assert not hits.leaving[0] and hits.leaving[1]
    # t_max cuts the far crossing off; a ray pointing away misses
    assert len(cast_ray(v, f, [-3.0, 0.1, 0.2], [1.0, 0, 0], t_max=3.0).t) == 1
    assert len(cast_ray(v, f, [-3.0, 0.1, 0.2], [-1.0, 0, 0]).t) == 0


def test_rays_from_the_centre_of_a_sphere_meet_it_at_its_radius():
    v, f = _sphere()
    rng = np.random.default_rng(0)
    d = rng.normal(size=(50, 3))
    hits = cast_rays(v, f, np.zeros((50, 3)), d)
    t = np.array([h.t[0] for h in hits])
    # the polyhedron lies inside the unit sphere, within its chord sagitta
    assert np.all(t <= 1.0 + 1e-12) and np.all(t > 0.99)
    assert all(h.leaving[0] for h in hits)


def test_bad_input_is_refused():
    v, f = _box()
    with pytest.raises(ConfigError, match="direction"):
        cast_ray(v, f, [0, 0, 0], [0, 0, 0])
    with pytest.raises(ConfigError, match="t_max"):
        cast_ray(v, f, [0, 0, 0], [1, 0, 0], t_max=-1.0)


def test_wall_thickness_of_a_spherical_shell_is_its_gap():
    """Analytic oracle: two concentric spheres (R = 1 and 0.95 mm, the inner one turned
    inwards, as the two walls of a shell of bone) are 0.05 mm apart at every vertex, less
    the polygons' sag; a single sphere of radius 1 mm has no body thinner than 0.2 mm."""
    from scipy.spatial.transform import Rotation

    from cimodel.geometry.surface import TriSurface

    pts, faces = _sphere(40)
    # the inner sphere turned a little, so that no ray runs exactly through its vertices
    inner = Rotation.from_rotvec([0.011, 0.007, 0.013]).apply(0.95 * pts)
    shell_pts = np.vstack([pts, inner])
    shell_faces = np.vstack([faces, faces[:, ::-1] + len(pts)])
    shell = TriSurface(shell_pts, shell_faces)
    t = wall_thickness(shell.points, shell.faces, shell.vertex_normals, max_mm=0.2)
    assert np.all(np.isfinite(t))
    sag = 1.0 - np.cos(np.pi / 40)  # the outer sphere's chords reach in by at most this
    np.testing.assert_allclose(t, 0.05, atol=sag)
    assert np.median(np.abs(t - 0.05)) < 1e-3
    one = TriSurface(pts, faces)
    assert np.all(np.isinf(wall_thickness(one.points, one.faces, one.vertex_normals, max_mm=0.2)))
    with pytest.raises(ConfigError, match="max_mm: expected a positive number"):
        wall_thickness(one.points, one.faces, one.vertex_normals, max_mm=0.0)


def test_wall_thickness_sides_and_a_coarse_wall_facing_a_fine_one():
    """The shell of bone between a fine sphere (R = 1 mm, 80 x 39 quads) and a coarse one
    turned inwards (R = 0.96 mm, 24 x 11): the body is on the surface's inside at every
    vertex and nothing is near outside. The coarse wall's vertices are up to 0.13 mm from
    the nearest fine vertex, more than ``max_mm`` (0.09) itself: every fine vertex still
    finds the coarse wall, 0.04 mm plus at most its polygons' sag away."""
    from scipy.spatial.transform import Rotation

    from cimodel.geometry.surface import TriSurface

    fine, ff = _sphere(40)
    coarse, cf = _sphere(12)
    coarse = Rotation.from_rotvec([0.011, 0.007, 0.013]).apply(0.96 * coarse)
    shell = TriSurface(np.vstack([fine, coarse]), np.vstack([ff, cf[:, ::-1] + len(fine)]))
    args = (shell.points, shell.faces, shell.vertex_normals)
    inside = wall_thickness(*args, max_mm=0.09, side="inside")
    assert np.all(np.isinf(wall_thickness(*args, max_mm=0.09, side="outside")))
    np.testing.assert_array_equal(wall_thickness(*args, max_mm=0.09), inside)
    t = inside[: len(fine)]
    assert np.all(np.isfinite(t))
    sag_fine, sag_coarse = 1.0 - np.cos(np.pi / 40), 0.96 * (1.0 - np.cos(np.pi / 12))
    assert t.min() >= 0.04 - sag_fine and t.max() <= 0.04 + sag_coarse + 1e-9
    with pytest.raises(ConfigError, match="side: expected one of"):
        wall_thickness(*args, side="left")


def test_wall_thickness_sides_is_both_sides_at_once():
    """``wall_thickness_sides`` gives, bit for bit, ``wall_thickness`` outside and inside (a
    shell of bone inside, two spheres 0.004 mm apart outside)."""
    from scipy.spatial.transform import Rotation

    from cimodel.geometry.rays import wall_thickness_sides
    from cimodel.geometry.surface import TriSurface

    pts, faces = _sphere(30)
    inner = Rotation.from_rotvec([0.011, 0.007, 0.013]).apply(0.97 * pts)
    other = pts + [2.004, 0.0, 0.0]
    surf = TriSurface(np.vstack([pts, inner, other]),
                      np.vstack([faces, faces[:, ::-1] + len(pts), faces + 2 * len(pts)]))
    args = (surf.points, surf.faces, surf.vertex_normals)
    outside, inside = wall_thickness_sides(*args, max_mm=0.05)
    np.testing.assert_array_equal(outside, wall_thickness(*args, max_mm=0.05, side="outside"))
    np.testing.assert_array_equal(inside, wall_thickness(*args, max_mm=0.05, side="inside"))
    np.testing.assert_array_equal(np.minimum(outside, inside), wall_thickness(*args, max_mm=0.05))
    assert np.isfinite(outside).any() and np.isfinite(inside).any()
