"""Tetrahedron quality Q_tet (eq. 6 of Mangado et al.) and its report and thresholds."""

from __future__ import annotations

import itertools
import json
import re
import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cimodel.errors import ConfigError, MeshingError, QualityError
from cimodel.volume import TetMesh
from cimodel.volume.mesh import LABEL_NAMES, tet_volumes
from cimodel.volume.quality import (
    QualityReport,
    QualityThresholds,
    check_quality,
    quality_report,
    tet_quality,
    tetrahedron_quality,
)

HYPOTHESIS_MAX_EXAMPLES = 50
ONE_TET = np.array([[0, 1, 2, 3]])

# Regular tetrahedron (edge 2√2), positively oriented.
REGULAR = np.array([[1, 1, 1], [-1, 1, -1], [1, -1, -1], [-1, -1, 1]], dtype=float)
# Right-corner tetrahedron: V = 1/6, faces 1/2, 1/2, 1/2 and √3/2, so sum A² = 3/2 and
# Q = 3^(7/4) (1/6) / (3/2)^(3/4) = 2^(-1/4).
CORNER = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)


def q1(points: np.ndarray) -> float:
    return float(tetrahedron_quality(points, ONE_TET)[0])


def kuhn_cube() -> TetMesh:
    """The unit cube as 6 congruent Kuhn tetrahedra, 3 labelled bone and 3 cochlea."""
    pts = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], float)
    tets = []
    for perm in itertools.permutations(range(3)):
        v, cur = [0], 0
        for ax in perm:
            cur |= 1 << ax
            v.append(cur)
        tets.append(v)
    tets = np.array(tets)
    neg = tet_volumes(pts, tets) < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    return TetMesh(pts, tets, [1, 1, 1, 2, 2, 2], LABEL_NAMES)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


# --- known values ---------------------------------------------------------------------


def test_regular_tetrahedron_is_one():
    assert q1(REGULAR) == pytest.approx(1.0, abs=1e-14)


def test_inverted_regular_tetrahedron_is_minus_one():
    assert q1(REGULAR[[0, 2, 1, 3]]) == pytest.approx(-1.0, abs=1e-14)


def test_right_corner_tetrahedron_by_hand():
    assert q1(CORNER) == pytest.approx(2.0**-0.25, rel=1e-14)


def test_stretched_corner_tetrahedron_by_hand():
    # (0,0,0), (1,0,0), (0,1,0), (0,0,2): V = 1/3; A² = 1/4, 1, 1, 9/4 (the slanted face
    # has normal (2, 2, 1)/2); Q = 3^(7/4) (1/3) / 4.5^(3/4) = (2/3)^(3/4).
    pts = CORNER * [1, 1, 2]
    assert q1(pts) == pytest.approx((2.0 / 3.0) ** 0.75, rel=1e-14)


@pytest.mark.parametrize("eps", [1e-1, 1e-3, 1e-6])
def test_sliver_tends_to_zero(eps):
    # Four nearly coplanar points on a square: every face has sum A² = (1 + 2ε²)/4 and
    # V = ε/3, so Q = 3^(3/4) ε / (1 + 2ε²)^(3/4) -> 0.
    pts = np.array([[0, 0, 0], [1, 1, 0], [0, 1, eps], [1, 0, eps]], dtype=float)
    expected = 3.0**0.75 * eps / (1 + 2 * eps**2) ** 0.75
    assert q1(pts) == pytest.approx(expected, rel=1e-9)
    assert 0 < q1(pts) < 3 * eps


@pytest.mark.parametrize(
    "pts",
    [
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],  # coplanar
        [[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]],  # collinear
        [[0.5, 0.5, 0.5]] * 4,  # one point
    ],
    ids=["flat", "collinear", "collapsed"],
)
def test_degenerate_tetrahedra_are_zero_without_warnings(pts):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert q1(np.array(pts, dtype=float)) == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rounding_noise_on_collinear_nodes_gives_zero(seed):
    # Collinear nodes, rotated and moved far away: the face areas are pure rounding noise,
    # which must not turn into a large |Q|.
    rng = np.random.default_rng(seed)
    line = np.outer([0.0, 0.3, 0.7, 1.0], [1.0, 1.0, 2.0])
    moved = line @ random_rotation(rng).T + rng.uniform(-100, 100, size=3)
    assert q1(moved) == 0.0


def test_tet_quality_of_a_mesh_matches_the_array_function():
    mesh = kuhn_cube()
    np.testing.assert_allclose(tet_quality(mesh), 2.0**-0.25, rtol=1e-14)
    np.testing.assert_array_equal(tet_quality(mesh), tetrahedron_quality(mesh.points, mesh.tets))


def test_empty_tets_give_empty_array():
    assert tetrahedron_quality(CORNER, np.zeros((0, 4), dtype=int)).shape == (0,)


# --- invariants -----------------------------------------------------------------------

coords = arrays(np.float64, (4, 3), elements=st.floats(-10, 10, allow_nan=False, width=64))


@settings(max_examples=HYPOTHESIS_MAX_EXAMPLES, deadline=None)
@given(pts=coords, seed=st.integers(0, 2**32 - 1), scale=st.floats(1e-3, 1e3))
def test_invariant_to_scale_rotation_translation(pts, seed, scale):
    edges = [np.linalg.norm(pts[i] - pts[j]) for i, j in itertools.combinations(range(4), 2)]
    assume(min(edges) > 1e-2)  # a translation of 100 mm would swamp a smaller tetrahedron
    rng = np.random.default_rng(seed)
    q = q1(pts)
    moved = scale * pts @ random_rotation(rng).T + scale * rng.uniform(-100, 100, size=3)
    assert q1(moved) == pytest.approx(q, abs=1e-7)


@settings(max_examples=HYPOTHESIS_MAX_EXAMPLES, deadline=None)
@given(pts=coords)
def test_bounded_by_one_and_odd_under_reflection(pts):
    q = q1(pts)
    assert -1.0 - 1e-12 <= q <= 1.0 + 1e-12
    assert q1(pts * [-1, 1, 1]) == pytest.approx(-q, abs=1e-12)


@pytest.mark.parametrize("perm", list(itertools.permutations(range(4))))
def test_vertex_order_changes_only_the_sign(perm):
    pts = np.array([[0.1, 0.2, 0.3], [1.3, 0.1, 0.2], [0.4, 1.7, 0.1], [0.2, 0.5, 1.1]])
    q = q1(pts)
    parity = np.linalg.det(np.eye(4)[list(perm)])
    assert float(tetrahedron_quality(pts, [list(perm)])[0]) == pytest.approx(parity * q, rel=1e-12)


# --- validation -----------------------------------------------------------------------


def test_rejects_bad_points_shape():
    with pytest.raises(
        ConfigError, match=re.escape("points: expected an array of shape (n, 3), got shape (4, 2)")
    ):
        tetrahedron_quality(np.zeros((4, 2)), ONE_TET)


def test_rejects_out_of_range_index():
    with pytest.raises(ConfigError, match=re.escape("tets: expected indices < 4")):
        tetrahedron_quality(CORNER, [[0, 1, 2, 4]])


def test_tet_quality_rejects_non_mesh():
    with pytest.raises(TypeError, match="mesh: expected a TetMesh"):
        tet_quality(CORNER)


# --- report ---------------------------------------------------------------------------


def test_report_of_kuhn_cube():
    rep = quality_report(kuhn_cube())
    q = 2.0**-0.25
    assert isinstance(rep, QualityReport)
    assert rep.n_tets == 6 and rep.n_inverted == 0
    assert rep.mean == pytest.approx(q) and rep.min == pytest.approx(q)
    assert rep.p01 == pytest.approx(q) and rep.std == pytest.approx(0.0, abs=1e-15)
    assert rep.histogram.shape == (20,) and rep.bin_edges.shape == (21,)
    assert rep.histogram.sum() == 6 and rep.histogram[16] == 6  # bin [0.80, 0.85)
    assert sorted(rep.per_label) == [1, 2]
    assert rep.per_label[1].name == "bone" and rep.per_label[1].n_tets == 3
    assert rep.per_label[2].name == "cochlea" and rep.per_label[2].mean == pytest.approx(q)
    json.dumps(rep.to_dict())
    assert "mean 0.841" in rep.summary()


def test_report_counts_inverted_in_first_bin():
    mesh = kuhn_cube()
    tets = mesh.tets.copy()
    tets[0] = tets[0][[0, 2, 1, 3]]
    rep = quality_report(TetMesh(mesh.points, tets, mesh.labels, LABEL_NAMES), bins=10)
    assert rep.n_inverted == 1 and rep.histogram[0] == 1
    assert rep.min == pytest.approx(-(2.0**-0.25))


def test_report_percentile_and_std_on_mixed_mesh():
    mesh = kuhn_cube()
    q = tet_quality(mesh)
    rep = quality_report(mesh)
    assert rep.p01 == pytest.approx(np.percentile(q, 1))
    assert rep.std == pytest.approx(q.std())


@pytest.mark.parametrize("bins", [0, -3, 2.5, True])
def test_report_rejects_bad_bins(bins):
    with pytest.raises(ConfigError, match="bins: expected a positive integer"):
        quality_report(kuhn_cube(), bins=bins)


def test_report_rejects_empty_mesh():
    empty = TetMesh(CORNER, np.zeros((0, 4), dtype=int), np.zeros(0, dtype=int), {})
    with pytest.raises(ConfigError, match="expected at least one tetrahedron"):
        quality_report(empty)


# --- thresholds -----------------------------------------------------------------------


def test_default_thresholds():
    th = QualityThresholds()
    assert (th.mean, th.min, th.p01) == (0.8, 0.1, 0.4)


@pytest.mark.parametrize("field", ["mean", "min", "p01"])
def test_thresholds_validated(field):
    with pytest.raises(
        ConfigError, match=re.escape(f"{field}: expected a value in [0.0, 1.0], got 1.5")
    ):
        QualityThresholds(**{field: 1.5})


def test_check_quality_passes_good_mesh():
    check_quality(quality_report(kuhn_cube()))


def test_check_quality_names_every_missed_criterion():
    mesh = kuhn_cube()
    eps = 1e-3
    sliver = np.array([[0, 0, 0], [1, 1, 0], [0, 1, eps], [1, 0, eps]], dtype=float) + [2, 0, 0]
    pts = np.vstack([mesh.points, sliver])
    tets = np.vstack([mesh.tets, [[8, 9, 10, 11]]])
    bad = TetMesh(pts, tets, [*mesh.labels, 6], LABEL_NAMES)
    rep = quality_report(bad)
    with pytest.raises(MeshingError) as info:
        check_quality(rep)
    assert isinstance(info.value, QualityError)
    assert str(info.value) == (
        "mesh quality Q_tet (eq. 6) over 7 tetrahedra misses its thresholds: "
        "mean 0.7211 < 0.8; min 0.00228 < 0.1; p01 0.0526 < 0.4 "
        "(worst label 'contact_3': min 0.00228)"
    )
    with pytest.raises(MeshingError, match=re.escape("min 0.00228 < 0.1 (worst")):
        check_quality(rep, QualityThresholds(mean=0.5, p01=0.0))
    check_quality(rep, QualityThresholds(mean=0.5, min=0.0, p01=0.0))


def test_check_quality_rejects_wrong_types():
    with pytest.raises(TypeError, match="report: expected a QualityReport"):
        check_quality({"mean": 1.0})
    with pytest.raises(TypeError, match="thresholds: expected QualityThresholds"):
        check_quality(quality_report(kuhn_cube()), {"mean": 0.5})
