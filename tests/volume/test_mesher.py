"""Tests of the surface soup (round-window cut, caps, checks) and the gmsh volume mesher.

Geometry: the synthetic implanted cochlea of ``_synthetic.py`` (spiral tube, carrier with 12
ring contacts leaving through the round window, bone box), at realistic sizes.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gmsh")
pytest.importorskip("scipy")

from cimodel.errors import ConfigError, IntersectionError, MeshingError  # noqa: E402
from cimodel.geometry.quality import triangle_mean_ratio  # noqa: E402
from cimodel.geometry.surface import TriSurface  # noqa: E402
from cimodel.volume.mesh import LABEL_NAMES  # noqa: E402
from cimodel.volume.mesher import (  # noqa: E402
    QUALITY_MEASURE,
    MeshingOptions,
    QualityThresholds,
    mesh_model,
    mesh_soup,
)
from cimodel.volume.remesh import remesh_surface  # noqa: E402
from cimodel.volume.surfaces import (  # noqa: E402
    BONE,
    COCHLEA,
    SILICONE,
    ElectrodeSurface,
    ModelSurfaces,
    SoupOptions,
    build_surface_soup,
    find_intersections,
)

try:  # tests/volume may or may not be a package
    from ._synthetic import N_CARRIER, implanted_cochlea
except ImportError:
    from _synthetic import N_CARRIER, implanted_cochlea


def eq6_quality(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Q_tet = 3^(7/4) V / (sum A_i^2)^(3/4), eq. 6 of Mangado et al. (2018).

    The default thresholds (mean 0.8, min 0.1, p01 0.4) are values of this measure; the
    library's stand-in default measure (edge rms) is stricter and is tested separately.
    """
    p = points[tets]
    a, b, c, d = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
    vol = np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0
    a2 = sum(
        0.25 * (np.cross(y - x, z - x) ** 2).sum(axis=1)
        for x, y, z in ((a, b, c), (a, b, d), (a, c, d), (b, c, d))
    )
    return 3.0**1.75 * vol / a2**0.75


FAST = MeshingOptions(thresholds=QualityThresholds(measure="q_tet"))  # eq. 6, as the pipeline


# --------------------------------------------------------------------------------------
# fixtures: one full and one partial insertion, meshed once per module
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def full_case():
    return implanted_cochlea()


@pytest.fixture(scope="module")
def full_result(full_case):
    return mesh_model(full_case.surfaces, FAST)


@pytest.fixture(scope="module")
def partial_case():
    # pulled out 3.8 mm: bands 11 and 12 lie 0.7-2.8 mm outside, band 10 0.8 mm inside
    return implanted_cochlea(retraction=3.8)


@pytest.fixture(scope="module")
def partial_result(partial_case):
    return mesh_model(partial_case.surfaces, FAST)


def _boundary_faces(tets: np.ndarray) -> tuple[np.ndarray, int]:
    """Faces used by one tetrahedron only, and the largest use count of any face."""
    f = np.sort(tets[:, [0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3]].reshape(-1, 3), axis=1)
    uniq, counts = np.unique(f, axis=0, return_counts=True)
    return uniq[counts == 1], int(counts.max())


def _electrode_volume(el: ElectrodeSurface) -> float:
    """Volume enclosed by the outer array surface (all bodies but 'outside')."""
    a, b, c = (el.points[el.faces[:, i]] for i in range(3))
    v = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    return float(v[el.face_bodies[:, 1] == 0].sum() - v[el.face_bodies[:, 0] == 0].sum())


# --------------------------------------------------------------------------------------
# full insertion
# --------------------------------------------------------------------------------------
def test_full_insertion_has_all_15_labels(full_result):
    mesh, report = full_result.mesh, full_result.report
    assert sorted(set(mesh.labels.tolist())) == list(range(1, 16))
    assert dict(mesh.label_names) == dict(LABEL_NAMES)
    assert report.removed_contacts == () and report.removed_channels == ()
    assert all(n > 500 for n in report.label_tets.values())
    assert sum(report.label_tets.values()) == len(mesh.tets)


def test_label_volumes_fill_their_surfaces(full_case, full_result):
    mesh, report, soup = full_result.mesh, full_result.report, full_result.soup
    vols = mesh.volumes
    assert np.all(vols > 0)
    tet_volume = np.bincount(mesh.labels, weights=vols)
    enclosed = soup.label_volumes()
    for lab, name in LABEL_NAMES.items():
        assert tet_volume[lab] == pytest.approx(enclosed[lab], rel=0.01), name
        assert report.volume_error[name] < 0.01
    # box: the tets fill the box exactly
    lo, hi = soup.points.min(axis=0), soup.points.max(axis=0)
    assert vols.sum() == pytest.approx(np.prod(hi - lo), rel=1e-9)
    # the lumen (fluid + array inside it) keeps the volume of the input cochlea
    inside = tet_volume[2:16].sum()
    assert inside == pytest.approx(full_case.surfaces.cochlea.volume, rel=1e-9)


def test_contact_volumes_match_the_ring_bands(full_result):
    # band k: 24-gon ring of radius r (carrier radius at its middle), thickness 0.06, 0.3 long
    factor = N_CARRIER / (2 * np.pi) * np.sin(2 * np.pi / N_CARRIER)
    mesh = full_result.mesh
    tet_volume = np.bincount(mesh.labels, weights=mesh.volumes)
    for k in range(1, 13):
        u = 2.0 + (k - 1) * 1.8 + 0.15  # distance of the band middle from the tip
        r = 0.25 + 0.15 * u / 24.0
        expected = factor * np.pi * (r**2 - (r - 0.06) ** 2) * 0.3
        assert tet_volume[3 + k] == pytest.approx(expected, rel=0.01)


def test_quality_thresholds_met(full_result):
    mesh, report = full_result.mesh, full_result.report
    q = eq6_quality(mesh.points, mesh.tets)
    assert q.mean() >= 0.8 and q.min() >= 0.1 and np.percentile(q, 1) >= 0.4
    assert report.quality.meets(QualityThresholds())
    assert report.quality.mean == pytest.approx(q.mean())
    assert report.quality.min == pytest.approx(q.min())
    for name, stats in report.label_quality.items():
        assert stats.min >= 0.1, name


def test_a_quality_error_says_where_the_tetrahedra_failed(full_result):
    """The QualityError of a mesh that misses the thresholds carries the centroids of the
    tetrahedra below the minimum (at most 50, the worst first), or of the worst 50 when
    only the mean is missed; it survives pickling (a Dask worker's error)."""
    import pickle

    from cimodel.errors import QualityError
    from cimodel.volume.mesher import _check_mesh

    mesh, report = full_result.mesh, full_result.report
    q = eq6_quality(mesh.points, mesh.tets)
    centroid = mesh.points[mesh.tets].mean(axis=1)
    k = int(np.searchsorted(np.sort(q), 0.35))  # how many tetrahedra lie below 0.35
    assert 0 < k < 50
    with pytest.raises(QualityError) as info:
        _check_mesh(report, MeshingOptions(thresholds=QualityThresholds(min=0.35)), mesh, q)
    np.testing.assert_allclose(info.value.where, centroid[np.argsort(q, kind="stable")[:k]])
    with pytest.raises(QualityError) as info:
        _check_mesh(report, MeshingOptions(thresholds=QualityThresholds(mean=0.99, min=0.0)), mesh, q)
    assert info.value.where.shape == (50, 3)
    again = pickle.loads(pickle.dumps(info.value))
    assert str(again) == str(info.value)
    np.testing.assert_array_equal(again.where, info.value.where)
    assert QualityError("no place").where.shape == (0, 3)


def test_interfaces_conform(full_result):
    mesh, soup = full_result.mesh, full_result.soup
    boundary, max_use = _boundary_faces(mesh.tets)
    assert max_use == 2  # no face shared by three tetrahedra
    n_box = int(np.sum(soup.sides[:, 1] == 0))
    assert len(boundary) == n_box  # no crack: only the box is a boundary

    # every soup triangle is a face of the mesh (surfaces are kept exactly)
    def keys(f):
        f = np.sort(f, axis=1).astype(np.int64)
        return (f[:, 0] << 42) | (f[:, 1] << 21) | f[:, 2]

    tet_faces = keys(mesh.tets[:, [0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3]].reshape(-1, 3))
    index = {tuple(p): i for i, p in enumerate(mesh.points.tolist())}
    to_mesh = np.array([index[tuple(p)] for p in soup.points.tolist()])
    assert np.all(np.isin(keys(to_mesh[soup.faces]), tet_faces))


def test_report_is_complete(full_result):
    report = full_result.report
    assert report.quality_measure == "Q_tet (eq. 6)"
    assert report.intersections is not None and report.intersections.ok
    assert report.intersections.n_candidates > 1000
    for key in ("soup_cut", "soup_intersection_check", "generate", "total"):
        assert report.timings[key] >= 0
    assert set(report.label_volume) == set(LABEL_NAMES.values())
    assert "contact_12" in report.summary()


def test_same_input_gives_identical_mesh(full_case, full_result):
    again = mesh_model(full_case.surfaces, FAST)
    np.testing.assert_array_equal(again.mesh.points, full_result.mesh.points)
    np.testing.assert_array_equal(again.mesh.tets, full_result.mesh.tets)
    np.testing.assert_array_equal(again.mesh.labels, full_result.mesh.labels)


@pytest.mark.slow  # 11 s: a meshing child process with the caches read-only (CI's slow tier)
def test_meshing_child_does_not_depend_on_the_bytecode_caches(full_case, tmp_path, monkeypatch):
    """The meshing child (``options.isolate``) run on the installed package and on a copy
    of it that has no bytecode gives the same mesh, and writes no bytecode. (A child that
    compiled a module allocated differently from one that read its cache, and the same
    task gave 48,209 nodes against 48,337.)"""
    import shutil

    import cimodel
    opts = FAST
    first = mesh_model(full_case.surfaces, opts)
    copy = tmp_path / "site"
    shutil.copytree(Path(cimodel.__file__).parent, copy / "cimodel",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    monkeypatch.setenv("PYTHONPATH", str(copy))
    again = mesh_model(full_case.surfaces, opts)
    assert not list(copy.rglob("*.pyc"))
    np.testing.assert_array_equal(again.mesh.points, first.mesh.points)
    np.testing.assert_array_equal(again.mesh.tets, first.mesh.tets)


@pytest.fixture
def unlimited_stack():
    """The calling process's soft stack limit raised to unlimited, as gmsh does to every
    process that initialises it (a batch worker that built an electrode mesh)."""
    resource = pytest.importorskip("resource")
    soft, hard = resource.getrlimit(resource.RLIMIT_STACK)
    if hard != resource.RLIM_INFINITY:
        pytest.skip("the hard stack limit is finite here")
    resource.setrlimit(resource.RLIMIT_STACK, (resource.RLIM_INFINITY, hard))
    yield
    resource.setrlimit(resource.RLIMIT_STACK, (soft, hard))


_LAYOUT_PROBE = (
    "import ctypes, resource\n"
    "libc = ctypes.CDLL(None)\n"
    "libc.mmap.restype = ctypes.c_void_p\n"
    "libc.mmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_int,"
    " ctypes.c_int, ctypes.c_long]\n"
    "print(resource.getrlimit(resource.RLIMIT_STACK)[0], libc.mmap(None, 1 << 20, 3, 0x22, -1, 0))\n"
)


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="Linux memory layout")
def test_meshing_child_has_a_finite_stack_limit_and_top_down_maps(unlimited_stack):
    """With the caller's stack limit unlimited, a plain child lays its maps out bottom-up
    (Linux's legacy layout), the meshing child top-down with a 64 MiB limit. (In the legacy
    layout one task of the batch identity test gave 49,480-49,482 nodes from run to run,
    and 49,558 every time top-down; this small case meshes the same either way, so the
    layout itself is what is checked here.)"""
    import subprocess
    import sys

    from cimodel.volume.mesher import _CHILD_STACK_BYTES, _child_process_state

    def probe(**kw):
        out = subprocess.run([sys.executable, "-c", _LAYOUT_PROBE], capture_output=True,
                             text=True, check=True, **kw).stdout.split()
        return int(out[0]), int(out[1])

    plain_limit, plain_map = probe()
    child_limit, child_map = probe(preexec_fn=_child_process_state)
    assert plain_limit == -1  # the precondition: the legacy layout in a plain child
    assert child_limit == _CHILD_STACK_BYTES
    assert child_map > 0x7F0000000000 > plain_map  # top-down: just below the stack


# --------------------------------------------------------------------------------------
# partial insertion
# --------------------------------------------------------------------------------------
def test_partial_insertion_removes_the_basal_channels(partial_case, partial_result, caplog):
    assert np.all(partial_case.band_depth[10:] < 0)  # the two basal bands are outside
    assert np.all(partial_case.band_depth[:10] > 0.5)
    mesh, report = partial_result.mesh, partial_result.report
    assert report.removed_contacts == (11, 12)
    assert report.removed_channels == (11, 12)
    assert sorted(set(mesh.labels.tolist())) == list(range(1, 14))
    assert "contact_11" not in mesh.label_names.values()
    enclosed = partial_result.soup.label_volumes()
    tet_volume = np.bincount(mesh.labels, weights=mesh.volumes)
    for lab in range(1, 14):
        assert tet_volume[lab] == pytest.approx(enclosed[lab], rel=0.01)
    assert report.quality.meets(QualityThresholds())


def test_removed_contacts_are_logged(partial_case, caplog):
    with caplog.at_level(logging.WARNING, logger="cimodel.volume.surfaces"):
        build_surface_soup(partial_case.surfaces, SoupOptions(check_intersections=False))
    assert any("removed contacts [11, 12]" in r.getMessage() for r in caplog.records)


# --------------------------------------------------------------------------------------
# the soup: cut, caps, conformity
# --------------------------------------------------------------------------------------
def test_cut_removes_only_the_extra_cochlear_part(full_case, full_result):
    soup = full_result.soup
    el = full_case.surfaces.electrode
    kept = sum(v for k, v in soup.label_volumes().items() if k >= SILICONE)
    # removed: the straight 2 mm outside the round window, a 24-gon prism of radius
    # 0.394 -> 0.4 mm (the tilted cut removes exactly the prism volume up to the plane)
    factor = N_CARRIER / (2 * np.pi) * np.sin(2 * np.pi / N_CARRIER)
    r_mid = 0.25 + 0.15 * (23.1 + 0.45) / 24.0  # mean radius over the outer 2 mm (capped)
    removed = factor * np.pi * r_mid**2 * 2.0
    assert kept == pytest.approx(_electrode_volume(el) - removed, rel=0.01)
    # nothing of the array is left beyond the round-window plane near the window, but the
    # apical half-turn beyond the same (infinite) plane is kept: the cut is bounded
    d = (soup.points - full_case.rw_point) @ full_case.rw_normal
    array_nodes = np.unique(soup.faces[np.isin(soup.sides[:, 0], [SILICONE, *range(100, 113)])])
    rel = soup.points[array_nodes] - full_case.rw_point
    lateral = np.linalg.norm(rel - d[array_nodes, None] * full_case.rw_normal, axis=1)
    window = lateral < 1.0  # the cylinder through the round window (ring radius 0.8 mm)
    assert d[array_nodes[window]].max() <= 1e-9
    assert d[array_nodes[~window]].max() > 1.0


def test_soup_is_conforming_without_slivers(full_result):
    soup = full_result.soup
    e = np.sort(soup.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    # 2 everywhere, 3 on junction lines: band edges (12 x 2 rings x 24) and the cut loop
    patches = soup.patches()
    loop = np.intersect1d(
        np.unique(soup.faces[patches[(SILICONE, BONE)]]),
        np.unique(soup.faces[patches[(SILICONE, COCHLEA)]]),
    )
    assert counts.min() == 2 and counts.max() == 3
    assert int((counts == 3).sum()) == 12 * 2 * N_CARRIER + len(loop)
    assert triangle_mean_ratio(soup.points, soup.faces).min() > 0.3


def test_flex_contacts_share_channel_labels():
    channel = np.array([1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 9, 10, 11, 12])
    case = implanted_cochlea(n_contacts=19, pitch=1.1, contact_channel=channel)
    soup = build_surface_soup(case.surfaces, SoupOptions(check_intersections=False))
    assert len([k for k in soup.body_label if k >= 100]) == 19
    assert soup.labels == list(range(1, 16))
    for k, ch in enumerate(channel, start=1):
        assert soup.body_label[100 + k] == 3 + ch


def test_intersecting_input_is_refused():
    case = implanted_cochlea(gap=-0.05)  # the carrier pierces the lateral wall
    with pytest.raises(MeshingError, match="pairs of triangles intersect") as err:
        mesh_model(case.surfaces, FAST)
    assert "cochlea|bone" in str(err.value) and "silicone|cochlea" in str(err.value)
    assert isinstance(err.value, IntersectionError)  # typed: the kinds are data, not text
    assert any("cochlea|bone" in k for k in err.value.kinds)
    assert any("silicone|cochlea" in k for k in err.value.kinds)
    assert sum(err.value.kinds.values()) == int(str(err.value).split("soup: ")[1].split()[0])


def test_round_window_must_be_flat(full_case):
    co = full_case.surfaces.cochlea
    rw = co.regions["round_window"]
    inner = np.setdiff1d(
        np.unique(co.faces[rw]), np.unique(co.faces[np.setdiff1d(np.arange(len(co.faces)), rw)])
    )
    pts = co.points.copy()
    pts[inner] += 0.1 * full_case.rw_normal  # a dome, 0.1 mm high
    bent = ModelSurfaces(TriSurface(pts, co.faces, co.regions), full_case.surfaces.electrode)
    with pytest.raises(MeshingError, match=r"deviate up to 0\.\d+ mm from their plane"):
        build_surface_soup(bent)


def test_array_outside_the_cochlea_is_refused(full_case):
    el = full_case.surfaces.electrode
    moved = ElectrodeSurface(el.points + [0.0, 0.0, 30.0], el.faces, el.face_bodies)
    with pytest.raises(MeshingError, match="lie outside the cochlea"):
        build_surface_soup(ModelSurfaces(full_case.surfaces.cochlea, moved))


def test_find_intersections_synthetic_surfaces_are_clean(full_case):
    co, el = full_case.surfaces.cochlea, full_case.surfaces.electrode
    assert find_intersections(co.points, co.faces).ok
    assert find_intersections(el.points, el.faces).ok


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------
def test_electrode_surface_validation():
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    with pytest.raises(ConfigError, match=re.escape("face_bodies: expected shape (1, 2)")):
        ElectrodeSurface(pts, [[0, 1, 2]], [[1, 0, 0]])
    with pytest.raises(ConfigError, match="two different bodies per face"):
        ElectrodeSurface(pts, [[0, 1, 2]], [[1, 1]])
    with pytest.raises(ConfigError, match=re.escape("expected channels >= 1, got [0, 0]")):
        ElectrodeSurface(pts, [[0, 1, 2]], [[2, 0]], contact_channel=[0])
    # the channels are the design's: 13 contacts get channels 1 ... 13 (labels 4 ... 16)
    many = ElectrodeSurface(pts, [[0, 1, 2]], [[14, 0]])
    np.testing.assert_array_equal(many.contact_channel, np.arange(1, 14))
    from cimodel.volume.mesh import label_name, model_label_names

    assert label_name(16) == "contact_13" == model_label_names(22)[16]


def test_model_needs_a_round_window(full_case):
    co = full_case.surfaces.cochlea
    with pytest.raises(ConfigError, match="'round_window'"):
        ModelSurfaces(TriSurface(co.points, co.faces), full_case.surfaces.electrode)


def test_options_validation():
    with pytest.raises(ConfigError, match="box_margin: expected a positive number"):
        SoupOptions(box_margin=-1.0)
    with pytest.raises(ConfigError, match="optimizers: expected names from"):
        MeshingOptions(optimizers=("Smooth",))
    with pytest.raises(ConfigError, match=re.escape("mean: expected a value in [0.0, 1.0]")):
        QualityThresholds(mean=1.5)
    with pytest.raises(ConfigError, match="soup: expected a SurfaceSoup"):
        mesh_soup("not a soup")


def test_foreign_gmsh_state_is_not_destroyed(full_result):
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        with pytest.raises(MeshingError, match="already initialised"):
            mesh_soup(full_result.soup, MeshingOptions(thresholds=FAST.thresholds, isolate=False))
        assert gmsh.isInitialized()
    finally:
        gmsh.finalize()


# --------------------------------------------------------------------------------------
# slow: the default (stricter) quality measure, which needs the Netgen optimiser
# --------------------------------------------------------------------------------------
@pytest.mark.slow
def test_default_measure_meets_thresholds_after_optimisation(full_case):
    result = mesh_model(full_case.surfaces)
    report = result.report
    assert report.quality_measure == QUALITY_MEASURE
    assert report.quality.meets(QualityThresholds())
    assert "Netgen" in report.optimizers_run
    enclosed = result.soup.label_volumes()
    for lab in range(1, 16):
        assert result.mesh.label_volume(lab) == pytest.approx(enclosed[lab], rel=0.01)


def test_remeshed_cochlea_meets_the_thresholds_in_one_pass(full_case, full_result):
    """The wall remeshed as the pipeline does (MMG, the round window kept): HXT alone
    meets every threshold, with the same labels and volumes within the tolerance."""
    co = remesh_surface(full_case.surfaces.cochlea, regions=("round_window",), keep=("round_window",))
    result = mesh_model(ModelSurfaces(co, full_case.surfaces.electrode), FAST)
    assert sorted(set(result.mesh.labels.tolist())) == list(range(1, 16))
    assert result.report.optimizers_run == ()
    assert result.report.quality.meets(QualityThresholds())
    assert result.report.quality.min > 0.2
    for lab in range(1, 16):
        assert result.mesh.label_volume(lab) == pytest.approx(full_result.mesh.label_volume(lab), rel=0.01)


def test_soup_is_on_a_fine_grid_and_blind_to_last_bit_differences(full_case):
    # The same patient built in two processes can differ in the last bit of a coordinate;
    # the soup (and so the mesh) must not.
    opt = SoupOptions(check_intersections=False)
    a = build_surface_soup(full_case.surfaces, opt)
    scaled = a.points * 2.0**30
    assert np.array_equal(scaled, np.round(scaled))
    co, el = full_case.surfaces.cochlea, full_case.surfaces.electrode
    rng = np.random.default_rng(0)
    co_pts, el_pts = co.points.copy(), el.points.copy()
    for pts in (co_pts, el_pts):  # one ulp up or down on a third of the coordinates
        pick = rng.random(pts.shape) < 1 / 3
        pts[pick] = np.nextafter(pts[pick], np.where(rng.random(int(pick.sum())) < 0.5, -np.inf, np.inf))
    assert not np.array_equal(co_pts, co.points)
    b = build_surface_soup(ModelSurfaces(TriSurface(co_pts, co.faces, co.regions),
                                         ElectrodeSurface(el_pts, el.faces, el.face_bodies)), opt)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.faces, b.faces)


def test_the_meshing_child_imports_no_scipy():
    """The meshing child compiles every module it imports after numpy and gmsh from source
    (see _fill_isolated); importing the mesher must not pull scipy in (it cost 0.9 s a mesh)."""
    import subprocess
    import sys

    code = ("import sys, numpy, gmsh; before = set(sys.modules); import cimodel.volume.mesher; "
            "new = [m for m in sys.modules if m not in before]; "
            "print(len(new), any(m.split('.')[0] == 'scipy' for m in new))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    n_new, scipy_loaded = out.stdout.split()
    assert scipy_loaded == "False", out.stdout
    assert int(n_new) < 60, out.stdout  # cimodel's own modules and a few of the standard library's
