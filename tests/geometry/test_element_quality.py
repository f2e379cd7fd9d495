"""Element quality measures against analytic values, and the one thresholds type."""

from __future__ import annotations

import numpy as np
import pytest

from cimodel.errors import ConfigError
from cimodel.geometry.quality import (
    TET_MEASURES,
    QualityStats,
    QualityThresholds,
    tet_volume_length_ratio,
    tet_volumes,
    tetrahedron_quality,
    triangle_mean_ratio,
    triangle_radius_ratio,
)

REGULAR = np.array([[1, 1, 1], [-1, 1, -1], [1, -1, -1], [-1, -1, 1]], float)
CORNER = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
ONE = np.array([[0, 1, 2, 3]])


def test_regular_tetrahedron_scores_one_in_both_measures():
    for f in TET_MEASURES.values():
        assert float(f(REGULAR, ONE)[0]) == pytest.approx(1.0, abs=1e-12)


def test_corner_tetrahedron_analytic_values():
    # V = 1/6; edges: three of 1, three of sqrt 2 -> l_rms^2 = 3/2
    assert float(tet_volumes(CORNER, ONE)[0]) == pytest.approx(1 / 6)
    expected = 6 * np.sqrt(2) * (1 / 6) / 1.5**1.5
    assert float(tet_volume_length_ratio(CORNER, ONE)[0]) == pytest.approx(expected, rel=1e-14)
    assert float(tetrahedron_quality(CORNER, ONE)[0]) == pytest.approx(2**-0.25, rel=1e-14)


def test_inverted_tetrahedra_are_negative_and_scale_does_not_matter():
    inv = ONE[:, [0, 2, 1, 3]]
    for f in TET_MEASURES.values():
        assert f(CORNER, inv)[0] == pytest.approx(-f(CORNER, ONE)[0])
        assert f(7.5 * CORNER + 3, ONE)[0] == pytest.approx(f(CORNER, ONE)[0], rel=1e-12)


def test_triangle_measures():
    eq = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    right = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    tri = np.array([[0, 1, 2]])
    assert triangle_mean_ratio(eq, tri)[0] == pytest.approx(1.0, abs=1e-14)
    assert triangle_radius_ratio(eq, tri)[0] == pytest.approx(1.0, abs=1e-14)
    # right isosceles, legs 1: A = 1/2, sum l^2 = 4; r_in = (2 - sqrt 2)/2, R = sqrt(2)/2
    assert triangle_mean_ratio(right, tri)[0] == pytest.approx(np.sqrt(3) / 2, rel=1e-14)
    r_in, r_c = (2 - np.sqrt(2)) / 2, np.sqrt(2) / 2
    assert triangle_radius_ratio(right, tri)[0] == pytest.approx(2 * r_in / r_c, rel=1e-14)
    flat = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    assert triangle_mean_ratio(flat, tri)[0] == 0.0
    assert triangle_radius_ratio(flat, tri)[0] == 0.0
    assert triangle_radius_ratio(np.zeros((3, 3)), tri)[0] == 0.0  # no NaN


def test_thresholds_name_the_measure_they_bound():
    t = QualityThresholds()
    assert t.measure == "q_tet" and t.function is tetrahedron_quality
    assert QualityThresholds(measure="volume_length").function is tet_volume_length_ratio
    with pytest.raises(ConfigError, match="measure: expected one of"):
        QualityThresholds(measure="aspect")
    with pytest.raises(ConfigError, match="mean"):
        QualityThresholds(mean=1.5)


def test_stats_meet_thresholds():
    q = np.linspace(0.2, 1.0, 101)
    s = QualityStats.of(q)
    assert (s.n, s.min) == (101, pytest.approx(0.2))
    assert s.p01 == pytest.approx(np.percentile(q, 1))
    assert s.meets(QualityThresholds(mean=0.6, min=0.2, p01=0.2))
    assert not s.meets(QualityThresholds(mean=0.6, min=0.25, p01=0.2))
    assert np.isnan(QualityStats.of(np.zeros(0)).mean)


def test_tet_mesh_caches_measures_and_facets():
    from cimodel.geometry.tetmesh import TetMesh

    # two tetrahedra sharing the facet (1, 2, 3)
    pts = np.vstack([CORNER, [[1, 1, 1]]])
    mesh = TetMesh(pts, [[0, 1, 2, 3], [1, 2, 3, 4]], [1, 2], {1: "bone", 2: "cochlea"})
    np.testing.assert_allclose(mesh.volumes, [1 / 6, 1 / 3])
    assert mesh.volumes is mesh.volumes
    np.testing.assert_array_equal(mesh.quality, tetrahedron_quality(mesh.points, mesh.tets))
    assert len(mesh.facets) == 7 and len(mesh.boundary_facets) == 6
    # the facet opposite node 0 of the first tet is the shared one
    shared = mesh.facets[mesh.t2f[0, 0]]
    np.testing.assert_array_equal(shared, [1, 2, 3])
    assert mesh.t2f[0, 0] not in mesh.boundary_facets
    np.testing.assert_array_equal(mesh.labelled(2), [1])
    # every measure computed once and kept
    assert mesh.element_quality("q_tet") is mesh.quality
    edge = mesh.element_quality("volume_length")
    assert edge is mesh.element_quality("volume_length")
    np.testing.assert_array_equal(edge, tet_volume_length_ratio(mesh.points, mesh.tets))
    with pytest.raises(ConfigError, match="measure: expected one of"):
        mesh.element_quality("aspect")
    with pytest.raises(ConfigError, match="label_names: no name given"):
        TetMesh(pts, [[0, 1, 2, 3]], [7], {1: "bone"})
