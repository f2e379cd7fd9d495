"""Tests of the electrode surface meshes: closed bodies, analytic volumes and areas, labels,
orientation, quality, the triangle budget and the disk cache."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from cimodel.electrode import (
    OUTSIDE,
    SILICONE,
    ElectrodeMesh,
    electrode_cache_dir,
    load_design,
    mesh_cache_key,
    mesh_electrode,
)
from cimodel.electrode import mesh as mesh_module
from cimodel.errors import ConfigError, MeshingError
from cimodel.geometry.surface import TriSurface

trimesh = pytest.importorskip("trimesh")


@pytest.fixture(scope="session")
def electrode_cache(tmp_path_factory) -> Path:
    """One electrode cache folder for the session (the same path in every test module)."""
    return tmp_path_factory.getbasetemp() / "electrode-cache"


@pytest.fixture(autouse=True)
def _electrode_cache_env(electrode_cache, monkeypatch):
    monkeypatch.setenv("CIMODEL_CACHE_DIR", str(electrode_cache))


def _cached_mesh(cache: Path, *args, **kwargs) -> ElectrodeMesh:
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CIMODEL_CACHE_DIR", str(cache))
        return mesh_electrode(*args, **kwargs)


@pytest.fixture(scope="module")
def flex28(electrode_cache) -> ElectrodeMesh:
    return _cached_mesh(electrode_cache, "FLEX28")


@pytest.fixture(scope="module")
def hifocus(electrode_cache) -> ElectrodeMesh:
    return _cached_mesh(electrode_cache, "HiFocus")


def edge_counts(faces: np.ndarray) -> np.ndarray:
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(e, axis=0, return_counts=True)[1]


# ---------------------------------------------------------------------- bodies
@pytest.mark.parametrize("fixture", ["flex28", "hifocus"])
def test_every_body_is_a_closed_volume_with_the_design_volume(fixture, request):
    m: ElectrodeMesh = request.getfixturevalue(fixture)
    d = m.design
    expected = np.concatenate([[d.silicone_volume_mm3], d.contact_volumes_mm3])
    volumes = []
    for body in range(1, m.n_bodies + 1):
        surf = m.body_surface(body)
        tm = trimesh.Trimesh(surf.points, surf.faces, process=False)
        assert tm.is_watertight and tm.is_winding_consistent and tm.is_volume, body
        assert np.all(edge_counts(surf.faces) == 2)
        volumes.append(surf.volume)
    volumes = np.asarray(volumes)
    assert np.all(volumes > 0)  # normals point out of every body
    # polygonal sections lose about (2π/n)²/6 of the area: a few per cent at 10k triangles
    assert volumes[0] == pytest.approx(expected[0], rel=0.03)
    np.testing.assert_allclose(volumes[1:], expected[1:], rtol=0.05)
    # conforming interfaces: the bodies add up exactly to the volume inside the outer surface
    assert volumes.sum() == pytest.approx(m.outer_surface().volume, rel=1e-12)
    assert m.outer_surface().volume == pytest.approx(d.carrier_volume_mm3, rel=0.03)


def test_outer_surface_is_closed_manifold_genus_zero(flex28):
    outer = flex28.outer_surface()
    assert isinstance(outer, TriSurface)
    assert np.all(edge_counts(outer.faces) == 2)
    tm = trimesh.Trimesh(outer.points, outer.faces, process=False)
    assert tm.is_watertight and tm.is_volume and tm.body_count == 1
    assert tm.euler_number == 2
    # regions partition the outer surface
    sizes = [len(v) for v in outer.regions.values()]
    assert sorted(outer.regions) == sorted(["silicone"] + [f"contact_{k}" for k in range(1, 20)])
    assert sum(sizes) == len(outer.faces)
    assert np.unique(np.concatenate(list(outer.regions.values()))).size == len(outer.faces)


def test_faces_are_unique_and_labels_consistent(flex28):
    m = flex28
    key = np.sort(m.faces, axis=1)
    assert np.unique(key, axis=0).shape[0] == len(m.faces)  # each triangle once
    fb = m.face_bodies
    pairs = {tuple(p) for p in np.unique(fb, axis=0)}
    expected = {(SILICONE, OUTSIDE)} | {(1 + k, OUTSIDE) for k in range(1, 20)} | {
        (1 + k, SILICONE) for k in range(1, 20)}
    assert pairs == expected
    assert np.unique(m.faces).size == len(m.points)  # no unused vertices
    np.testing.assert_array_equal(m.contact_channel, m.design.contact_channel)
    assert m.body_names[:3] == ("outside", "silicone", "contact_1")
    assert m.body_id("contact_19") == 20 and m.body_id(1) == 1
    with pytest.raises(ConfigError, match="body"):
        m.body_id("contact_20")


def test_interfaces_point_from_contact_into_silicone(flex28):
    # the inner face of a contact lies deeper than its outer face: its normal (contact ->
    # silicone) points towards the axis there
    m = flex28
    sel = (m.face_bodies[:, 1] == SILICONE)
    tri = m.points[m.faces[sel]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    c = tri.mean(axis=1)
    radial = np.column_stack([c[:, 0], c[:, 1], np.zeros(len(c))])
    inward = np.einsum("ij,ij->i", n, radial) < 0
    big = np.linalg.norm(n, axis=1) > 0
    # inner faces (normal near radial) all point inward; side walls are perpendicular
    cosang = np.einsum("ij,ij->i", n, radial) / (
        np.linalg.norm(n, axis=1) * np.linalg.norm(radial, axis=1))
    assert np.all(inward[big & (np.abs(cosang) > 0.5)])


# ---------------------------------------------------------------------- geometry
def test_axis_tip_base_and_contact_side(flex28):
    m, d = flex28, flex28.design
    z = m.points[:, 2]
    assert z.min() == pytest.approx(0.0, abs=1e-9) and z.max() == pytest.approx(d.length_mm)
    half = np.radians(d.contact_angle_deg / 2)
    for k in range(1, d.n_contacts + 1):
        sel = (m.face_bodies[:, 0] == 1 + k) & (m.face_bodies[:, 1] == OUTSIDE)
        p = m.points[np.unique(m.faces[sel])]
        assert np.all(p[:, 0] > 0)  # on the +x (contact) side
        phi = np.arctan2(p[:, 1], p[:, 0])
        assert np.abs(phi).max() == pytest.approx(half, abs=1e-6)
        z0, z1 = d.contact_extent[k - 1]
        assert p[:, 2].min() == pytest.approx(z0, abs=1e-7)
        assert p[:, 2].max() == pytest.approx(z1, abs=1e-7)
        # flush: the exposed vertices lie on the carrier surface
        ab = d.semi_axes(p[:, 2])
        np.testing.assert_allclose((p[:, 0] / ab[:, 0]) ** 2 + (p[:, 1] / ab[:, 1]) ** 2, 1.0,
                                   atol=1e-6)


@pytest.mark.parametrize("fixture", ["flex28", "hifocus"])
def test_exposed_contact_areas_match_the_design(fixture, request):
    m: ElectrodeMesh = request.getfixturevalue(fixture)
    np.testing.assert_allclose(m.contact_areas_mm2(), m.design.contact_areas_mm2, rtol=0.02)
    outer = m.outer_surface()
    areas = [TriSurface(outer.points, outer.faces[outer.regions[f"contact_{k}"]]).area
             for k in (1, m.n_contacts)]
    np.testing.assert_allclose(areas, m.contact_areas_mm2()[[0, -1]], rtol=1e-12)


def test_triangle_budget_and_quality(flex28):
    m = flex28
    assert m.n_outer_faces == pytest.approx(10000, rel=0.05)
    assert len(m.faces) < 1.5 * m.n_outer_faces  # interfaces are a small extra
    q = m.triangle_quality()
    assert q.min() > 0.4 and q.mean() > 0.85
    assert m.info["quality_min"] == pytest.approx(q.min())


def test_design_centreline_is_default(flex28):
    m = flex28
    assert m.centreline_method == "design"
    np.testing.assert_array_equal(m.centreline[:, :2], 0.0)
    np.testing.assert_array_equal(m.centreline[:, 2], m.centreline_s)
    assert m.centreline_s[-1] == m.design.length_mm
    np.testing.assert_array_equal(m.contact_s, m.design.contact_s)


def test_arrays_are_read_only(flex28):
    with pytest.raises(ValueError):
        flex28.points[0, 0] = 1.0


# ---------------------------------------------------------------------- validation
def test_mesh_electrode_validates_parameters():
    with pytest.raises(ConfigError, match="target_triangles"):
        mesh_electrode("FLEX28", target_triangles=10)
    with pytest.raises(ConfigError, match="target_triangles"):
        mesh_electrode("FLEX28", target_triangles=10000.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="centreline"):
        mesh_electrode("FLEX28", centreline="spline")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="FLEX99"):
        mesh_electrode("FLEX99")


def test_electrode_mesh_validates_arrays(flex28):
    m = flex28
    common = dict(design=m.design, points=m.points, faces=m.faces, face_bodies=m.face_bodies,
                  contact_channel=m.contact_channel, centreline=m.centreline,
                  centreline_s=m.centreline_s, contact_s=m.contact_s, mesh_size_mm=0.1,
                  target_triangles=10000)
    with pytest.raises(ConfigError, match="face_bodies"):
        ElectrodeMesh(**{**common, "face_bodies": m.face_bodies[:-1]})
    with pytest.raises(ConfigError, match="face_bodies"):
        ElectrodeMesh(**{**common, "face_bodies": m.face_bodies[:, ::-1]})  # outside first
    with pytest.raises(ConfigError, match="faces"):
        ElectrodeMesh(**{**common, "faces": m.faces + len(m.points)})
    with pytest.raises(ConfigError, match=r"contact_s: expected shape \(19,\), got \(3,\)"):
        ElectrodeMesh(**{**common, "contact_s": m.contact_s[:3]})
    with pytest.raises(ConfigError, match=r"contact_channel: expected shape \(19,\), got \(20,\)"):
        ElectrodeMesh(**{**common, "contact_channel": np.arange(20)})
    with pytest.raises(ConfigError, match="centreline_s"):
        ElectrodeMesh(**{**common, "centreline_s": m.centreline_s[::-1]})


def _flaky_extract(monkeypatch, failures: int) -> list[int]:
    """Make the first ``failures`` extractions of a gmsh mesh fail; returns the call log."""
    real = mesh_module._extract
    calls: list[int] = []

    def extract(*args):
        calls.append(len(calls))
        if len(calls) <= failures:
            raise MeshingError("surface not closed (test)")
        return real(*args)

    monkeypatch.setattr(mesh_module, "_extract", extract)
    return calls


def test_a_failed_extraction_is_meshed_again_finer(monkeypatch, caplog):
    plain = mesh_electrode("HiFocus", target_triangles=8000, cache=False)
    calls = _flaky_extract(monkeypatch, failures=2)
    with caplog.at_level(logging.WARNING, logger="cimodel.electrode.mesh"):
        m = mesh_electrode("HiFocus", target_triangles=8000, cache=False)
    assert len(calls) == 3
    assert sum("10 % smaller size" in r.getMessage() for r in caplog.records) == 2
    assert m.info["passes"] == plain.info["passes"] + 2
    assert m.mesh_size_mm == pytest.approx(plain.mesh_size_mm * 0.81, rel=1e-12)
    assert m.n_outer_faces == m.info["n_outer_faces"] > plain.n_outer_faces


def test_three_failed_extractions_raise(monkeypatch):
    calls = _flaky_extract(monkeypatch, failures=3)
    with pytest.raises(MeshingError, match=r"surface not closed \(test\)"):
        mesh_electrode("HiFocus", target_triangles=8000, cache=False)
    assert len(calls) == 3


# ---------------------------------------------------------------------- cache
def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("CIMODEL_CACHE_DIR", str(tmp_path / "c"))
    assert electrode_cache_dir() == tmp_path / "c" / "electrodes"
    monkeypatch.delenv("CIMODEL_CACHE_DIR")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert electrode_cache_dir() == tmp_path / "home" / ".cache" / "cimodel" / "electrodes"


def test_cache_key_depends_on_geometry_and_parameters():
    d = load_design("FLEX28")
    k = mesh_cache_key(d, 10000)
    assert k == mesh_cache_key(load_design("flex28"), 10000)
    assert k == mesh_cache_key(d.replace(name="renamed", description="x"), 10000)
    assert k != mesh_cache_key(d, 12000)
    assert k != mesh_cache_key(d.replace(contact_width_mm=0.35), 10000)


def test_second_call_loads_identical_arrays_and_corrupt_files_are_rebuilt(
        monkeypatch, tmp_path, caplog):
    monkeypatch.setenv("CIMODEL_CACHE_DIR", str(tmp_path))
    d = load_design("FLEX20")
    first = mesh_electrode(d, target_triangles=8000)
    assert first.info["cache"] == "miss"
    files = list(Path(tmp_path, "electrodes").glob("*.npz"))
    assert len(files) == 1 and files[0].name.startswith("FLEX20-")
    assert not list(Path(tmp_path, "electrodes").glob(".*"))  # no temp file left

    second = mesh_electrode(d, target_triangles=8000)
    assert second.info["cache"] == "hit"
    for name in ("points", "faces", "face_bodies", "centreline", "contact_s"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    assert second.mesh_size_mm == first.mesh_size_mm

    files[0].write_bytes(b"this is not an npz file")
    # rebuild while a caller runs gmsh: its state, model and options must survive
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("caller")
        gmsh.option.setNumber("Mesh.MeshSizeMax", 3.25)
        with caplog.at_level(logging.WARNING, logger="cimodel.electrode.mesh"):
            third = mesh_electrode(d, target_triangles=8000)
        assert gmsh.isInitialized() and gmsh.model.getCurrent() == "caller"
        assert gmsh.option.getNumber("Mesh.MeshSizeMax") == 3.25
    finally:
        gmsh.finalize()
    assert third.info["cache"] == "miss"
    assert any("unreadable" in r.getMessage() for r in caplog.records)
    np.testing.assert_array_equal(third.points, first.points)  # single-threaded: reproducible
    np.testing.assert_array_equal(third.faces, first.faces)
    assert mesh_electrode(d, target_triangles=8000).info["cache"] == "hit"  # rewritten

    # cache=False neither reads nor writes (the mesher is replaced by a stub here)
    files[0].write_bytes(b"garbage")
    calls = []

    def fake_build(design, target):
        calls.append(target)
        return {"points": first.points, "faces": first.faces, "face_bodies": first.face_bodies,
                "mesh_size_mm": first.mesh_size_mm, "info": {}}

    monkeypatch.setattr("cimodel.electrode.mesh._mesh_with_gmsh", fake_build)
    caplog.clear()
    off = mesh_electrode(d, target_triangles=8000, cache=False)
    assert off.info["cache"] == "off" and calls == [8000]
    assert files[0].read_bytes() == b"garbage" and not caplog.records

    # a readable file with the right key but inconsistent arrays is rebuilt too
    np.savez(files[0], key=np.array(mesh_cache_key(d, 8000)), points=first.points,
             faces=first.faces, face_bodies=first.face_bodies + 50,
             mesh_size_mm=first.mesh_size_mm, info=np.array("{}"))
    with caplog.at_level(logging.WARNING, logger="cimodel.electrode.mesh"):
        again = mesh_electrode(d, target_triangles=8000)
    assert calls == [8000, 8000] and again.info["cache"] == "miss"
    assert any("inconsistent" in r.getMessage() for r in caplog.records)
    assert mesh_electrode(d, target_triangles=8000).info["cache"] == "hit"
