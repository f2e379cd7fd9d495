"""Tests of the centrelines: cotangent Laplacian, harmonic coordinate, heat centreline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import Delaunay
from scipy.spatial.transform import Rotation

from cimodel.electrode import (
    cotangent_laplacian,
    design_centreline,
    harmonic_coordinate,
    heat_centreline,
    mesh_electrode,
    project_onto_centreline,
)
from cimodel.errors import ConfigError
from cimodel.geometry.surface import TriSurface


@pytest.fixture(scope="session")
def electrode_cache(tmp_path_factory) -> Path:
    """One electrode cache folder for the session (the same path in every test module)."""
    return tmp_path_factory.getbasetemp() / "electrode-cache"


@pytest.fixture(autouse=True)
def _electrode_cache_env(electrode_cache, monkeypatch):
    monkeypatch.setenv("CIMODEL_CACHE_DIR", str(electrode_cache))


def tube(radius: float, n_around: int, n_along: int, centre, *, caps: bool = True):
    """A structured tube around a curve ``centre(t) -> (points (k,3), frame normals (k,3,2))``.

    Returns the surface, the tip vertex indices and the base vertex indices (the cap disks
    with ``caps``, else the end rings).
    """
    t = np.linspace(0.0, 1.0, n_along)
    c, n1, n2 = centre(t)
    th = 2 * np.pi * np.arange(n_around) / n_around
    pts = (c[:, None, :] + radius * (np.cos(th)[None, :, None] * n1[:, None, :]
                                     + np.sin(th)[None, :, None] * n2[:, None, :])).reshape(-1, 3)
    idx = np.arange(n_along * n_around).reshape(n_along, n_around)
    a, b = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    cq, d = np.roll(idx[1:], -1, axis=1), idx[1:]
    faces = np.concatenate([np.stack([a, b, cq], -1).reshape(-1, 3),
                            np.stack([a, cq, d], -1).reshape(-1, 3)])
    tip, base = idx[0], idx[-1]
    if caps:
        p0, p1 = len(pts), len(pts) + 1
        pts = np.vstack([pts, c[0], c[-1]])
        ring0, ring1 = idx[0], idx[-1]
        fan0 = np.stack([np.full(n_around, p0), np.roll(ring0, -1), ring0], -1)
        fan1 = np.stack([np.full(n_around, p1), ring1, np.roll(ring1, -1)], -1)
        faces = np.concatenate([faces, fan0, fan1])
        tip, base = np.append(ring0, p0), np.append(ring1, p1)
    return TriSurface(pts, faces), tip, base


def straight(length):
    def centre(t):
        k = len(t)
        c = np.zeros((k, 3))
        c[:, 2] = length * t
        return c, np.tile([1.0, 0, 0], (k, 1)), np.tile([0, 1.0, 0], (k, 1))
    return centre


def arc(radius, angle):
    def centre(t):
        phi = angle * t
        c = np.stack([radius * np.cos(phi), radius * np.sin(phi), np.zeros_like(phi)], -1)
        radial = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], -1)
        up = np.tile([0, 0, 1.0], (len(t), 1))
        return c, radial, up
    return centre


# ---------------------------------------------------------------------- Laplacian
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cotangent_laplacian_is_exact_for_linear_functions_on_a_flat_mesh(seed):
    rng = np.random.default_rng(seed)
    xy = np.vstack([rng.uniform(0, 1, (120, 2)), [[0, 0], [1, 0], [1, 1], [0, 1]]])
    tri = Delaunay(xy).simplices
    pts = np.column_stack([xy, np.zeros(len(xy))])
    L = cotangent_laplacian(pts, tri)
    assert abs(L - L.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0, atol=1e-10)
    assert np.linalg.eigvalsh(L.toarray()).min() > -1e-10  # positive semi-definite
    boundary = np.unique(Delaunay(xy).convex_hull)
    interior = np.setdiff1d(np.arange(len(xy)), boundary)
    f = 0.3 * xy[:, 0] - 1.7 * xy[:, 1] + 0.2  # linear: discrete harmonic inside
    np.testing.assert_allclose((L @ f)[interior], 0.0, atol=1e-9)
    # Dirichlet energy of x on the unit square = its area
    assert xy[:, 0] @ (L @ xy[:, 0]) == pytest.approx(1.0, rel=1e-12)


def test_harmonic_coordinate_is_linear_along_an_open_cylinder():
    surf, tip, base = tube(0.4, 32, 41, straight(6.0), caps=False)
    u = harmonic_coordinate(surf, tip, base)
    np.testing.assert_allclose(u, surf.points[:, 2] / 6.0, atol=1e-10)


def test_harmonic_coordinate_obeys_the_maximum_principle():
    surf, tip, base = tube(0.3, 24, 50, straight(5.0))
    u = harmonic_coordinate(surf, tip, base)
    assert np.all(u >= -1e-12) and np.all(u <= 1 + 1e-12)
    assert np.all(u[tip] == 0.0) and np.all(u[base] == 1.0)


# ---------------------------------------------------------------------- heat centreline
@pytest.mark.parametrize("seed", [3, 4])
def test_heat_centreline_recovers_the_axis_of_a_moved_cylinder(seed):
    length, radius = 10.0, 0.4
    surf, tip, base = tube(radius, 32, 101, straight(length))
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=seed).as_matrix()
    shift = rng.uniform(-5, 5, 3)
    moved = surf.with_points(surf.points @ R.T + shift)
    line, s = heat_centreline(moved, tip, base, n=80)
    axis = R[:, 2]
    rel = line - shift
    along = rel @ axis
    off = np.linalg.norm(rel - along[:, None] * axis, axis=1)
    assert off.max() < 0.02
    np.testing.assert_allclose(line[0], shift, atol=1e-9)  # tip disk centroid
    np.testing.assert_allclose(line[-1], shift + length * axis, atol=1e-9)
    assert np.all(np.diff(along) > 0)  # ordered from the tip
    assert s[0] == 0.0 and s[-1] == pytest.approx(length, abs=0.02)
    np.testing.assert_allclose(s, along, atol=0.02)


def test_heat_centreline_follows_a_bent_tube():
    # a quarter torus: the level sets are the meridian circles, their centres the arc
    R, r = 3.0, 0.4
    surf, tip, base = tube(r, 32, 121, arc(R, np.pi / 2))
    line, s = heat_centreline(surf, tip, base, n=60)
    radial = np.hypot(line[:, 0], line[:, 1])
    assert np.abs(radial - R).max() < 0.02
    assert np.abs(line[:, 2]).max() < 1e-3
    assert s[-1] == pytest.approx(R * np.pi / 2, rel=0.01)
    angles = np.arctan2(line[:, 1], line[:, 0])
    assert np.all(np.diff(angles) > 0)


def test_heat_centreline_validates_its_input():
    surf, tip, base = tube(0.3, 12, 10, straight(2.0))
    with pytest.raises(ConfigError, match="n: expected an integer >= 2"):
        heat_centreline(surf, tip, base, n=1)
    with pytest.raises(ConfigError, match="disjoint"):
        heat_centreline(surf, tip, np.append(base, tip[0]))
    with pytest.raises(ConfigError, match="tip_vertices: expected at least one"):
        heat_centreline(surf, [], base)
    with pytest.raises(ConfigError, match="base_vertices: expected vertex indices"):
        heat_centreline(surf, tip, [10**6])


def test_heat_centreline_of_the_flex28_mesh_is_its_axis():
    m = mesh_electrode("FLEX28", centreline="heat")
    d = m.design
    off = np.hypot(m.centreline[:, 0], m.centreline[:, 1])
    assert off.max() < 0.02
    np.testing.assert_allclose(m.centreline[[0, -1], 2], [0.0, d.length_mm], atol=1e-9)
    np.testing.assert_allclose(m.centreline_s, m.centreline[:, 2], atol=0.02)
    np.testing.assert_allclose(m.contact_s, d.contact_s, atol=0.02)
    assert m.centreline_method == "heat"


# ---------------------------------------------------------------------- helpers
def test_design_centreline_is_the_z_axis():
    pts, s = design_centreline(28.0, spacing_mm=0.1)
    assert len(s) == 281 and s[0] == 0.0 and s[-1] == 28.0
    np.testing.assert_allclose(np.diff(s), 0.1)
    np.testing.assert_array_equal(pts[:, :2], 0.0)
    np.testing.assert_array_equal(pts[:, 2], s)
    with pytest.raises(ConfigError, match="spacing_mm"):
        design_centreline(28.0, spacing_mm=0.0)


def test_project_onto_centreline_known_answers():
    line = np.array([[0.0, 0, 0], [2, 0, 0], [2, 3, 0]])
    s = np.array([0.0, 2.0, 5.0])
    q = np.array([[1.0, 0.5, 0], [2.5, 1.0, 0], [-1.0, 0, 0], [2.0, 9.0, 1.0], [0.5, 0, 0]])
    np.testing.assert_allclose(project_onto_centreline(q, line, s), [1.0, 3.0, 0.0, 5.0, 0.5])
    with pytest.raises(ConfigError, match="query"):
        project_onto_centreline(np.zeros((2, 2)), line, s)
