"""TriSurface: cached measures and topology against analytic oracles."""

from __future__ import annotations

import numpy as np
import pytest

from cimodel.errors import ConfigError
from cimodel.geometry.surface import TriSurface, sample_surface, unique_edges, winding_numbers


def _octahedron(r: float = 1.0) -> TriSurface:
    p = r * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    return TriSurface(p, np.array(f))


def _subdivide(pts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split every triangle in four, the new vertices pushed onto the unit sphere."""
    cache: dict[tuple[int, int], int] = {}
    plist = list(pts)

    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in cache:
            m = (plist[a] + plist[b]) / 2
            plist.append(m / np.linalg.norm(m))
            cache[key] = len(plist) - 1
        return cache[key]

    new = []
    for a, b, c in faces.tolist():
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        new += [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
    return np.array(plist), np.array(new)


def _sphere(r: float = 2.0, n: int = 3) -> TriSurface:
    """An octahedron subdivided n times and pushed onto the sphere of radius r."""
    s = _octahedron()
    pts, faces = s.points.copy(), s.faces.copy()
    for _ in range(n):
        pts, faces = _subdivide(pts, faces)
    return TriSurface(r * pts, faces)


def test_octahedron_measures_are_exact():
    s = _octahedron(1.0)
    # 8 equilateral faces of side sqrt(2): area 8 * sqrt(3)/4 * 2; volume 4/3
    assert s.area == pytest.approx(4 * np.sqrt(3), rel=1e-14)
    assert s.volume == pytest.approx(4 / 3, rel=1e-14)
    np.testing.assert_allclose(np.linalg.norm(s.face_normals, axis=1), 1.0, rtol=1e-14)
    # outward: each face normal points away from the centre
    centres = s.points[s.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", s.face_normals, centres) > 0)
    # vertex normals of a symmetric solid point along the vertex positions
    np.testing.assert_allclose(s.vertex_normals, s.points, atol=1e-14)


def test_topology_of_a_closed_and_an_open_surface():
    s = _octahedron()
    assert len(s.edges_unique) == 12 and np.all(s.edges_unique_counts == 2)
    assert s.is_closed and len(s.boundary_edges) == 0
    # every face's corner edges really are its edges
    e = s.edges_unique[s.faces_edges]  # (m, 3, 2)
    np.testing.assert_array_equal(e[:, 0], np.sort(s.faces[:, [0, 1]], axis=1))
    open_ = TriSurface(s.points, s.faces[:4])  # the upper half: a square boundary
    assert not open_.is_closed
    assert len(open_.boundary_edges) == 4
    assert sorted(set(open_.boundary_edges.ravel().tolist())) == [0, 1, 2, 3]


def test_cached_arrays_are_computed_once_and_read_only():
    s = _octahedron()
    assert s.face_areas is s.face_areas
    assert s.edges_unique is s.edges_unique
    with pytest.raises(ValueError):
        s.face_areas[0] = 1.0
    with pytest.raises(ValueError):
        s.edges_unique[0, 0] = 5
    # a moved copy recomputes
    t = s.with_points(2 * s.points)
    assert t.area == pytest.approx(4 * s.area)


def test_winding_numbers_and_contains():
    s = _sphere(2.0, 2)
    q = np.array([[0, 0, 0], [1.0, 0.5, 0.2], [3, 0, 0], [0, 0, -5]], float)
    wn = s.winding_numbers(q)
    np.testing.assert_allclose(wn, [1, 1, 0, 0], atol=1e-9)
    np.testing.assert_array_equal(s.contains(q), [True, True, False, False])
    flipped = TriSurface(s.points, s.faces[:, ::-1])
    np.testing.assert_allclose(flipped.winding_numbers(q), [-1, -1, 0, 0], atol=1e-9)
    np.testing.assert_array_equal(winding_numbers(s.points, s.faces, q), wn)


def test_signed_distance_of_a_sphere():
    s = _sphere(2.0, 4)
    rng = np.random.default_rng(3)
    d = rng.standard_normal((50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    radii = rng.uniform(0.3, 4.0, 50)
    q = d * radii[:, None]
    sd = s.signed_distance(q)
    # the polyhedron lies within 2 * (1 - cos(edge angle)) of the sphere: about 0.003 mm
    np.testing.assert_allclose(sd, radii - 2.0, atol=0.01)
    assert np.all(np.sign(sd[np.abs(radii - 2) > 0.05]) == np.sign(radii - 2)[np.abs(radii - 2) > 0.05])
    # orientation does not change the sign convention (negative inside)
    flipped = TriSurface(s.points, s.faces[:, ::-1])
    np.testing.assert_allclose(flipped.signed_distance(q), sd, atol=1e-12)
    assert s.signed_distance(np.zeros((0, 3))).shape == (0,)


def test_sample_is_seeded_on_the_surface_and_dense_enough():
    s = _sphere(2.0, 2)
    pts, nrm = s.sample(0.2)
    again, _ = s.sample(0.2)
    np.testing.assert_array_equal(pts, again)
    other, _ = s.sample(0.2, seed=1)
    assert not np.array_equal(other, pts)
    assert len(pts) >= s.area / 0.2**2 * 0.99
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, rtol=1e-12)
    # every sample lies on a face: its distance to the polyhedron is zero
    assert np.abs(s.signed_distance(pts[::7])).max() < 1e-9
    p2, _ = sample_surface(s.points, s.faces, 0.2)
    np.testing.assert_array_equal(p2, pts)
    with pytest.raises(ConfigError, match="spacing_mm"):
        s.sample(0.0)


def test_unique_edges_of_two_triangles():
    edges, counts, face_edges = unique_edges(np.array([[0, 1, 2], [2, 1, 3]]))
    np.testing.assert_array_equal(edges, [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]])
    np.testing.assert_array_equal(counts, [1, 1, 2, 1, 1])
    np.testing.assert_array_equal(face_edges, [[0, 2, 1], [2, 3, 4]])
