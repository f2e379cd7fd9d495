"""Nerve fibres (Mangado et al., sec. 2.3): construction, Greenwood map, files, picture."""

from __future__ import annotations

import csv
import logging
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from cimodel.anatomy import build_cochlea
from cimodel.anatomy.measures import cochlear_angles
from cimodel.errors import ConfigError, ExportError, GeometryError
from cimodel.fibers import (
    DEFAULT_COMPARTMENTS,
    FIBER_FORMATS,
    FiberBundle,
    FiberConfig,
    build_fibers,
    fiber_spline,
    greenwood_cf_hz,
    read_fibers,
    read_fibers_csv,
    read_fibers_vtp,
    render_fibers,
    sample_fiber,
    write_fibers,
    write_fibers_csv,
    write_fibers_vtp,
)
from cimodel.geometry.curves import nearest_on_polyline, resample_uniform
from cimodel.geometry.surface import TriSurface
from cimodel.io import FormatError, ReadError
from cimodel.ssm import default_model

GREENWOOD_BASE_HZ = 165.4 * (10**2.1 - 0.88)  # x = 1 (base): about 20.7 kHz
GREENWOOD_APEX_HZ = 165.4 * (1 - 0.88)  # x = 0 (apex): about 19.8 Hz


@pytest.fixture(scope="module")
def cochlea():
    return build_cochlea()


@pytest.fixture(scope="module")
def ssm_cochlea():
    return default_model().instance([1, -1])


@pytest.fixture(scope="module", params=["generator", "ssm"])
def any_cochlea(request, cochlea, ssm_cochlea):
    return cochlea if request.param == "generator" else ssm_cochlea


@pytest.fixture(scope="module")
def bundle(cochlea):
    return build_fibers(cochlea)


@pytest.fixture(scope="module")
def any_bundle(any_cochlea):
    return build_fibers(any_cochlea)


def _axis_distance(cochlea, pts):
    p, d = cochlea.modiolar_axis
    rel = np.atleast_2d(pts) - p
    return np.linalg.norm(rel - (rel @ d)[:, None] * d, axis=1)


def _plane_frame(b: FiberBundle):
    """Target, unit normal, in-plane offsets ``(N, C, 3)`` and heights ``(N, C)`` of the nodes."""
    n = np.asarray(b.metadata["plane_normal"])
    x = b.points - b.end[0]
    h = x @ n
    return b.end[0], n, x - h[..., None] * n, h


# --------------------------------------------------------------------------- defaults
def test_defaults(bundle):
    cfg = FiberConfig()
    assert cfg.count == 100 and cfg.fixed_compartments == DEFAULT_COMPARTMENTS == 50
    assert cfg.middle_scale == 0.5 and cfg.parametrization == "centripetal"  # no overshoot at the apex
    assert bundle.points.shape == (100, 50, 3) and bundle.points.dtype == np.float64
    assert np.all(bundle.n_nodes == 50) and np.all(np.isfinite(bundle.points))
    assert len(bundle) == 100 and bundle.fiber(3).shape == (50, 3)
    assert not bundle.points.flags.writeable
    for name in ("oc_fraction", "angle_deg", "cf_hz", "length_mm", "compartment_length_mm"):
        assert getattr(bundle, name).shape == (100,)


# --------------------------------------------------------------------------- tonotopy
def test_greenwood_map_ends_and_monotonic(any_bundle):
    b = any_bundle
    assert b.oc_fraction[0] == 0.0 and b.oc_fraction[-1] == pytest.approx(1.0, abs=1e-12)
    assert b.cf_hz[0] == pytest.approx(GREENWOOD_BASE_HZ, rel=1e-9)
    assert b.cf_hz[-1] == pytest.approx(GREENWOOD_APEX_HZ, rel=1e-9)
    assert 20_600 < b.cf_hz[0] < 20_750 and 19 < b.cf_hz[-1] < 21
    assert np.all(np.diff(b.cf_hz) < 0)  # base to apex: high to low


def test_greenwood_function():
    np.testing.assert_allclose(greenwood_cf_hz([0.0, 0.5, 1.0]),
                               165.4 * (10 ** (2.1 * np.array([0.0, 0.5, 1.0])) - 0.88))
    with pytest.raises(ConfigError, match="x_from_apex"):
        greenwood_cf_hz(1.5)


def test_angles_grow_from_the_round_window(any_cochlea, any_bundle):
    b = any_bundle
    oc = any_cochlea.landmarks["organ_of_corti"]
    assert abs(b.angle_deg[0]) < 5.0  # the organ of Corti starts at the round window
    assert np.all(np.diff(b.angle_deg) > 0)
    full = cochlear_angles(oc, modiolar_axis=any_cochlea.modiolar_axis,
                           round_window=any_cochlea.round_window_centre)
    assert b.angle_deg[-1] == pytest.approx(full[-1], abs=1e-9)
    assert 800 < b.angle_deg[-1] < 1000  # about 2.5 turns


def test_mirrored_ear_has_positive_angles(cochlea, bundle):
    m = np.array([1.0, -1.0, 1.0])

    def flip(s: TriSurface) -> TriSurface:
        return TriSurface(s.points * m, s.faces[:, ::-1], s.regions)

    left = replace(cochlea, lumen=flip(cochlea.lumen), scala_tympani=flip(cochlea.scala_tympani),
                   landmarks={k: v * m for k, v in cochlea.landmarks.items()})
    bl = build_fibers(left)
    np.testing.assert_allclose(bl.angle_deg, bundle.angle_deg, atol=1e-9)
    np.testing.assert_allclose(bl.points, bundle.points * m, atol=1e-9)


# --------------------------------------------------------------------------- construction
def test_every_fibre_starts_on_the_organ_of_corti(any_cochlea, any_bundle):
    b = any_bundle
    oc = any_cochlea.landmarks["organ_of_corti"]
    near = nearest_on_polyline(oc, b.start)
    assert near.distance.max() < 1e-12
    np.testing.assert_array_equal(b.points[:, 0], b.start)
    np.testing.assert_array_equal(b.start[0], oc[0])
    np.testing.assert_allclose(b.start[-1], oc[-1], atol=1e-12)
    # uniform in arc length along the curve
    seg = np.linalg.norm(np.diff(oc, axis=0), axis=1)
    s = np.concatenate(([0.0], np.cumsum(seg)))[near.segment] + near.t * seg[near.segment]
    np.testing.assert_allclose(np.diff(s), s[-1] / 99, rtol=1e-9)


def test_common_target_is_the_centre_of_mass_near_the_axis(any_cochlea, any_bundle):
    b = any_bundle
    np.testing.assert_array_equal(b.end, np.broadcast_to(b.end[0], b.end.shape))
    np.testing.assert_array_equal(b.points[:, -1], b.end)
    # independent check: a densely resampled curve, its principal plane by SVD and the
    # centre of mass of its projection (weighted by projected length)
    oc = resample_uniform(any_cochlea.landmarks["organ_of_corti"], 20001)
    mu = oc.mean(axis=0)
    normal = np.linalg.svd(oc - mu, full_matrices=False)[2][2]
    flat = (oc - mu) - ((oc - mu) @ normal)[:, None] * normal
    w = np.linalg.norm(np.diff(flat, axis=0), axis=1)
    centre = mu + (w[:, None] * 0.5 * (flat[1:] + flat[:-1])).sum(axis=0) / w.sum()
    np.testing.assert_allclose(b.end[0], centre, atol=1e-3)
    assert abs(abs(normal @ np.asarray(b.metadata["plane_normal"])) - 1) < 1e-6
    # near the modiolar axis compared with the spiral radius
    r_oc = _axis_distance(any_cochlea, any_cochlea.landmarks["organ_of_corti"])
    d = _axis_distance(any_cochlea, b.end[0])[0]
    assert d < 0.2 * r_oc.max()
    assert d == pytest.approx(b.metadata["target_axis_distance_mm"])


def test_middle_points_scale_the_projected_curve(any_bundle):
    b = any_bundle
    target, n, _, _ = _plane_frame(b)
    s = b.metadata["config"]["middle_scale"]
    dm, ds = b.middle - target, b.start - target
    hm, hs = dm @ n, ds @ n
    np.testing.assert_allclose(hm, hs, atol=1e-12)  # third dimension of the start point
    np.testing.assert_allclose(dm - hm[:, None] * n, s * (ds - hs[:, None] * n), atol=1e-12)


def test_bspline_passes_through_the_three_points(any_bundle):
    b = any_bundle
    for i in (0, 37, 99):
        for param in ("chord_length", "centripetal"):
            spline, t_mid = fiber_spline(b.start[i], b.middle[i], b.end[i], parametrization=param)
            assert spline.k == 2 and 0 < t_mid < 1
            np.testing.assert_allclose(spline(0.0), b.start[i], atol=1e-12)
            np.testing.assert_allclose(spline(t_mid), b.middle[i], atol=1e-12)
            np.testing.assert_allclose(spline(1.0), b.end[i], atol=1e-12)
        # the nodes lie on the chord-length spline, and the middle point near the nodes
        spline, _ = fiber_spline(b.start[i], b.middle[i], b.end[i])
        dense = spline(np.linspace(0, 1, 20001))
        assert cKDTree(dense).query(b.fiber(i))[0].max() < 1e-3
        assert nearest_on_polyline(b.fiber(i), b.middle[i][None]).distance[0] < 0.01


def test_fibres_stay_in_the_bounding_region(any_cochlea, any_bundle):
    lo, hi = any_cochlea.lumen.points.min(axis=0), any_cochlea.lumen.points.max(axis=0)
    pts = any_bundle.points.reshape(-1, 3)
    assert np.all((pts >= lo) & (pts <= hi))


def test_fibres_do_not_cross(any_cochlea, any_bundle):
    b = any_bundle
    target, _, flat, _ = _plane_frame(b)
    # 1. Projected onto the principal plane every fibre stays on the ray from its start to
    #    the target, so two fibres of different directions never cross in projection.
    ray = flat[:, 0] / np.linalg.norm(flat[:, 0], axis=1)[:, None]
    along = np.einsum("ijk,ik->ij", flat, ray)
    assert np.linalg.norm(flat - along[..., None] * ray[:, None], axis=2).max() < 1e-9
    # 2. Fibres one turn apart share a direction but stay apart in 3-D, except near the
    #    common target (within 1 mm of it).
    dense = build_fibers(any_cochlea, FiberConfig(compartments=200))
    pairs = 0
    for i in range(b.count):
        j = np.flatnonzero(np.abs(b.angle_deg - b.angle_deg[i] - 360.0) < 45.0)
        fi = dense.points[i][np.linalg.norm(dense.points[i] - target, axis=1) > 1.0]
        if not len(fi) or not j.size:
            continue
        tree = cKDTree(fi)
        for k in j:
            fk = dense.points[k][np.linalg.norm(dense.points[k] - target, axis=1) > 1.0]
            if len(fk):
                pairs += 1
                assert tree.query(fk)[0].min() > 0.2, (i, k)
    assert pairs > 50


def test_centripetal_parametrization_limits_the_overshoot(any_cochlea):
    def overshoot(b):
        _, _, flat, _ = _plane_frame(b)
        ray = flat[:, 0] / np.linalg.norm(flat[:, 0], axis=1)[:, None]
        return -np.einsum("ijk,ik->ij", flat, ray).min()  # how far past the target line

    chord = build_fibers(any_cochlea, FiberConfig(compartments=200, parametrization="chord_length"))
    centri = build_fibers(any_cochlea, FiberConfig(compartments=200, parametrization="centripetal"))
    assert overshoot(centri) < 0.05 < overshoot(chord) < 0.6
    np.testing.assert_array_equal(centri.start, chord.start)
    np.testing.assert_array_equal(centri.middle, chord.middle)


# --------------------------------------------------------------------------- compartments
@pytest.mark.parametrize("count", [3, 17, 200])
def test_compartment_count(cochlea, count):
    b = build_fibers(cochlea, FiberConfig(count=10, compartments=count))
    assert b.points.shape == (10, count, 3) and np.all(b.n_nodes == count)
    chords = np.linalg.norm(np.diff(b.points, axis=1), axis=2)
    np.testing.assert_allclose(b.compartment_length_mm, b.length_mm / (count - 1))
    # equal arc-length steps: chords agree to second order in the step
    assert np.all(chords.sum(axis=1) <= b.length_mm + 1e-9)
    tol = {3: 0.25, 17: 0.01, 200: 1e-4}[count]
    assert np.all((chords.max(axis=1) - chords.min(axis=1)) / chords.mean(axis=1) < tol)


def test_compartment_spacing(cochlea):
    spacing = 0.1
    b = build_fibers(cochlea, FiberConfig(compartment_spacing_mm=spacing))
    np.testing.assert_array_equal(b.n_nodes, np.ceil(b.length_mm / spacing).astype(int) + 1)
    assert np.all(b.compartment_length_mm <= spacing + 1e-12)
    assert np.all(b.compartment_length_mm > spacing * (b.n_nodes - 2) / (b.n_nodes - 1))
    assert b.points.shape[1] == b.n_nodes.max() and b.n_nodes.min() < b.n_nodes.max()
    for i in (0, 99):
        f = b.fiber(i)
        assert f.shape == (b.n_nodes[i], 3) and np.all(np.isfinite(f))
        assert np.all(np.isnan(b.points[i, b.n_nodes[i]:]))
        np.testing.assert_allclose(np.linalg.norm(np.diff(f, axis=0), axis=1),
                                   b.compartment_length_mm[i], rtol=0.01)


def test_distribution_and_range(cochlea):
    b = build_fibers(cochlea, FiberConfig(count=40, distribution="angle"))
    np.testing.assert_allclose(np.diff(b.angle_deg), (b.angle_deg[-1] - b.angle_deg[0]) / 39, rtol=1e-6)
    r = build_fibers(cochlea, FiberConfig(count=7, oc_range=(0.2, 0.8)))
    np.testing.assert_allclose(r.oc_fraction, np.linspace(0.2, 0.8, 7), atol=1e-12)
    np.testing.assert_allclose(r.cf_hz, greenwood_cf_hz(1 - r.oc_fraction))
    one = build_fibers(cochlea, FiberConfig(count=1))
    assert one.count == 1 and one.oc_fraction[0] == 0.0


def test_same_input_same_output(cochlea, bundle, ssm_cochlea):
    again = build_fibers(build_cochlea())
    for name in ("points", "n_nodes", "start", "middle", "end", "oc_fraction", "angle_deg",
                 "cf_hz", "length_mm", "compartment_length_mm"):
        np.testing.assert_array_equal(getattr(again, name), getattr(bundle, name))
    assert dict(again.metadata) == dict(bundle.metadata)
    a = build_fibers(ssm_cochlea)
    b = build_fibers(default_model().instance([1, -1]))
    np.testing.assert_array_equal(a.points, b.points)


@settings(max_examples=20, deadline=None)
@given(
    count=st.integers(2, 40),
    compartments=st.integers(3, 60),
    scale=st.floats(0.1, 0.9),
    param=st.sampled_from(["chord_length", "centripetal"]),
)
def test_invariants_over_configurations(cochlea, count, compartments, scale, param):
    cfg = FiberConfig(count=count, compartments=compartments, middle_scale=scale, parametrization=param)
    b = build_fibers(cochlea, cfg)
    oc = cochlea.landmarks["organ_of_corti"]
    assert b.points.shape == (count, compartments, 3)
    assert nearest_on_polyline(oc, b.start).distance.max() < 1e-12
    np.testing.assert_array_equal(b.points[:, -1], b.end)
    lo, hi = cochlea.lumen.points.min(axis=0), cochlea.lumen.points.max(axis=0)
    assert np.all((b.points >= lo) & (b.points <= hi))
    assert np.all(np.diff(b.cf_hz) < 0) and np.all(np.diff(b.angle_deg) > 0)
    chords = np.linalg.norm(np.diff(b.points, axis=1), axis=2).sum(axis=1)
    assert np.all(chords <= b.length_mm + 1e-9) and np.all(chords > 0.9 * b.length_mm)


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"count": 0}, "count"),
        ({"count": 2.5}, "count"),
        ({"count": True}, "count"),
        ({"compartments": 2}, "compartments"),
        ({"compartments": 10.0}, "compartments"),
        ({"compartments": 20, "compartment_spacing_mm": 0.1}, "compartment_spacing_mm"),
        ({"compartment_spacing_mm": 0.0}, "compartment_spacing_mm"),
        ({"compartment_spacing_mm": -0.1}, "compartment_spacing_mm"),
        ({"compartment_spacing_mm": math.nan}, "compartment_spacing_mm"),
        ({"middle_scale": 0.0}, "middle_scale"),
        ({"middle_scale": 1.0}, "middle_scale"),
        ({"middle_scale": math.inf}, "middle_scale"),
        ({"middle_scale": "half"}, "middle_scale"),
        ({"parametrization": "uniform"}, "parametrization"),
        ({"distribution": "log"}, "distribution"),
        ({"oc_range": (0.5, 0.5)}, "oc_range"),
        ({"oc_range": (-0.1, 1.0)}, "oc_range"),
        ({"oc_range": (0.0, 1.2)}, "oc_range"),
        ({"oc_range": "all"}, "oc_range"),
    ],
)
def test_bad_config_names_the_parameter(kwargs, name):
    with pytest.raises(ConfigError, match=rf"FiberConfig\.{name}") as info:
        FiberConfig(**kwargs)
    assert "expected" in str(info.value) and "got" in str(info.value)


def test_bad_arguments(cochlea):
    with pytest.raises(ConfigError, match="cochlea"):
        build_fibers(cochlea.lumen)
    with pytest.raises(ConfigError, match="config"):
        build_fibers(cochlea, {"count": 3})
    with pytest.raises(GeometryError, match="distinct"):
        fiber_spline([0, 0, 0], [0, 0, 0], [1, 0, 0])
    with pytest.raises(ConfigError, match="middle"):
        fiber_spline([0, 0, 0], [0, 1], [1, 0, 0])
    with pytest.raises(ConfigError, match="n_nodes, spacing_mm"):
        sample_fiber([0, 0, 0], [0, 1, 0], [1, 0, 0])
    with pytest.raises(ConfigError, match="i:"):
        build_fibers(cochlea, FiberConfig(count=2)).fiber(2)


def test_straight_organ_of_corti_has_no_principal_plane(cochlea):
    oc = cochlea.landmarks["organ_of_corti"]
    straight = np.linspace(oc[0], oc[-1], len(oc))
    flat = replace(cochlea, landmarks={**cochlea.landmarks, "organ_of_corti": straight})
    with pytest.raises(GeometryError, match=r"\(nearly\) straight, it has no principal plane"):
        build_fibers(flat, FiberConfig(count=3))


def test_nodes_outside_the_lumen_box_are_logged(cochlea, caplog):
    lumen = cochlea.lumen
    centre = lumen.points.mean(axis=0)
    small = replace(cochlea, lumen=TriSurface(centre + 0.5 * (lumen.points - centre),
                                              lumen.faces, lumen.regions))
    with caplog.at_level(logging.WARNING, logger="cimodel.fibers.fibers"):
        b = build_fibers(small, FiberConfig(count=5))
    assert any("outside the bounding box of the lumen" in r.getMessage() for r in caplog.records)
    np.testing.assert_array_equal(b.points, build_fibers(cochlea, FiberConfig(count=5)).points)


def test_plane_tilt_is_the_angle_of_the_normal_to_the_axis(any_cochlea, any_bundle):
    _, axis_dir = any_cochlea.modiolar_axis
    normal = np.asarray(any_bundle.metadata["plane_normal"])
    assert normal @ axis_dir > 0  # oriented towards the apex
    tilt = math.degrees(math.acos(min(1.0, normal @ axis_dir)))
    assert any_bundle.metadata["plane_tilt_deg"] == pytest.approx(tilt, abs=1e-9)


# --------------------------------------------------------------------------- files
def _assert_same(a: FiberBundle, b: FiberBundle) -> None:
    np.testing.assert_array_equal(a.n_nodes, b.n_nodes)
    np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-12, equal_nan=True)
    for name in ("start", "middle", "end", "oc_fraction", "angle_deg", "cf_hz", "length_mm",
                 "compartment_length_mm"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert dict(a.metadata) == dict(b.metadata)


@pytest.mark.parametrize("spacing", [None, 0.15])
def test_vtp_round_trip(tmp_path, cochlea, bundle, spacing):
    import pyvista as pv

    b = bundle if spacing is None else build_fibers(cochlea, FiberConfig(compartment_spacing_mm=spacing))
    path = write_fibers_vtp(tmp_path / "sub" / "fibres.vtp", b)
    assert [p.name for p in path.parent.iterdir()] == ["fibres.vtp"]  # no temporary left
    _assert_same(read_fibers_vtp(path), b)
    mesh = pv.read(path)
    assert mesh.n_cells == b.count and mesh.n_points == int(b.n_nodes.sum())
    np.testing.assert_array_equal(mesh.point_data["fiber_id"], np.repeat(np.arange(b.count), b.n_nodes))
    np.testing.assert_array_equal(mesh.point_data["compartment"][: b.n_nodes[0]], np.arange(b.n_nodes[0]))
    np.testing.assert_array_equal(mesh.point_data["cf_hz"], np.repeat(b.cf_hz, b.n_nodes))


@pytest.mark.parametrize("param", ["chord_length", "centripetal"])
def test_csv_round_trip(tmp_path, cochlea, param):
    b = build_fibers(cochlea, FiberConfig(count=30, compartment_spacing_mm=0.2, parametrization=param))
    path = write_fibers_csv(tmp_path / "fibres.csv", b)
    _assert_same(read_fibers_csv(path), b)
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    header, body = rows[0], rows[1:]
    assert header[:7] == ["fiber_id", "oc_fraction", "angle_deg", "cf_hz", "length_mm",
                          "compartments", "compartment_length_mm"]
    assert len(body) == 30 and len(header) == 16
    assert [int(r[0]) for r in body] == list(range(30))
    assert [int(r[5]) for r in body] == b.n_nodes.tolist()
    assert float(body[0][3]) == b.cf_hz[0]


def test_file_errors(tmp_path, bundle):
    with pytest.raises(ExportError, match=r"\.vtp"):
        write_fibers_vtp(tmp_path / "f.vtk", bundle)
    with pytest.raises(ExportError, match=r"\.csv"):
        write_fibers_csv(tmp_path / "f.txt", bundle)
    with pytest.raises(ExportError, match="bundle"):
        write_fibers_csv(tmp_path / "f.csv", bundle.points)
    with pytest.raises(ExportError, match="no file"):
        read_fibers_vtp(tmp_path / "missing.vtp")
    bad = tmp_path / "other.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(ExportError, match="columns"):
        read_fibers_csv(bad)
    import pyvista as pv

    pv.PolyData(np.eye(3)).save(tmp_path / "plain.vtp")
    with pytest.raises(ExportError, match="not a cimodel fibre file"):
        read_fibers_vtp(tmp_path / "plain.vtp")


# --------------------------------------------------------------------------- picture
def test_render_fibers(tmp_path, ssm_cochlea):
    import matplotlib.image as mpimg

    b = build_fibers(ssm_cochlea)
    out = render_fibers(ssm_cochlea, b, tmp_path / "fibres.png", window_size=(600, 480))
    img = mpimg.imread(out)[..., :3]
    assert img.shape[:2] == (480, 600)
    red = (img[..., 0] > 0.7) & (img[..., 1] < 0.3) & (img[..., 2] < 0.3)
    blue = (img[..., 2] > 0.6) & (img[..., 0] < 0.4)
    assert red.sum() > 500 and blue.sum() > 2000
    with pytest.raises(ConfigError, match="out_png"):
        render_fibers(ssm_cochlea, b, tmp_path / "fibres.jpg")


# --------------------------------------------------------------------------- the registry
def test_every_fibre_writer_has_a_reader_and_a_round_trip(tmp_path, cochlea):
    b = build_fibers(cochlea, FiberConfig(count=12, compartment_spacing_mm=0.2))
    assert sorted(FIBER_FORMATS) == ["csv", "vtp"]
    for name, fmt in FIBER_FORMATS.items():
        assert fmt.writer is not None and fmt.reader is not None
        path = write_fibers(tmp_path / f"fibres.{name}", b)
        _assert_same(read_fibers(path), b)
        _assert_same(read_fibers(path, format=name), b)


def test_the_registry_writes_the_same_bytes_as_the_named_writers(tmp_path, bundle):
    a = write_fibers_csv(tmp_path / "a" / "fibers.csv", bundle).read_bytes()
    b = write_fibers(tmp_path / "b" / "fibers.csv", bundle, format="csv").read_bytes()
    assert a == b


def test_fibre_file_names_must_fit_their_format(tmp_path, bundle):
    with pytest.raises(FormatError, match=r"expected a file name ending in \.vtp, got"):
        write_fibers(tmp_path / "f.vtk", bundle, format="vtp")
    with pytest.raises(FormatError, match="cannot infer the format"):
        write_fibers(tmp_path / "f.txt", bundle)
    with pytest.raises(FormatError, match="Unknown format 'npz'"):
        read_fibers(tmp_path / "f.csv", format="npz")
    with pytest.raises(ReadError, match="no file at"):
        read_fibers(tmp_path / "missing.csv")
    (tmp_path / "latin1.csv").write_bytes(b"# \xe9\n")
    with pytest.raises(ReadError, match=r"reading '.*latin1\.csv' as 'csv' failed"):
        read_fibers(tmp_path / "latin1.csv")  # the decoding error, wrapped
    assert [p.name for p in tmp_path.iterdir()] == ["latin1.csv"]
