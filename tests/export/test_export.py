"""Export registry and formats: write-read round trips, metadata, atomic writes."""

from __future__ import annotations

import itertools
import json
import re
from pathlib import Path

import numpy as np
import pytest

import cimodel
from cimodel import export
from cimodel.errors import ConfigError, ExportError
from cimodel.export import meshio_formats
from cimodel.io import FormatError, ReadError, WriteError
from cimodel.materials import Stimulation, material_table
from cimodel.volume import LABEL_NAMES, TetMesh
from cimodel.volume.mesh import tet_volumes

gmsh = pytest.importorskip("gmsh")
meshio = pytest.importorskip("meshio")
pytest.importorskip("h5py")

VERSION = cimodel.__version__
ALL_FORMATS = ["inp", "materials.json", "msh", "vtu", "xdmf"]

# (format, options, order kept, coordinate tolerance mm)
ROUND_TRIPS = [
    ("msh", {}, True, 1e-15),
    ("msh", {"binary": True}, True, 0.0),
    ("msh", {"boundaries": False}, True, 1e-15),
    ("msh", {"msh_version": 2.2}, False, 1e-15),
    ("msh", {"msh_version": 2.2, "binary": True}, False, 0.0),
    ("vtu", {}, True, 0.0),
    ("vtu", {"binary": False}, True, 1e-10),
    ("xdmf", {}, True, 0.0),
    ("xdmf", {"compression": None}, True, 0.0),
    ("inp", {}, True, 0.0),
]
EXT = {"msh": "msh", "vtu": "vtu", "xdmf": "xdmf", "inp": "inp", "materials.json": "materials.json"}


def _id(case):
    fmt, opts = case[0], case[1]
    return fmt + "".join(f"-{k}={v}" for k, v in opts.items())


# --- meshes ---------------------------------------------------------------------------


def kuhn_cubes(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` unit cubes in a row, each as 6 Kuhn tetrahedra (a conforming mesh)."""
    grid = {}
    pts = []
    for i, j, k in itertools.product(range(n + 1), range(2), range(2)):
        grid[i, j, k] = len(pts)
        pts.append([i, j, k])
    tets = []
    for c in range(n):
        for perm in itertools.permutations(range(3)):
            corner = [c, 0, 0]
            v = [grid[tuple(corner)]]
            for ax in perm:
                corner[ax] += 1
                v.append(grid[tuple(corner)])
            tets.append(v)
    return np.array(pts, dtype=float), np.array(tets)


def oriented(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    tets = tets.copy()
    neg = tet_volumes(points, tets) < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    return tets


@pytest.fixture(scope="module")
def small_mesh() -> TetMesh:
    """Three cubes of side 1/3 mm (18 tets): bone, cochlea, contact_3.

    Coordinates with an infinite decimal representation test the precision.
    """
    pts, tets = kuhn_cubes(3)
    pts = pts / 3.0 + [0.1, 0.2, 0.7]
    return TetMesh(pts, oriented(pts, tets), np.repeat([1, 2, 6], 6), LABEL_NAMES)


def box_with_sphere(h: float) -> TetMesh:
    """A 4 mm box (bone) holding a 1 mm radius ball (cochlea), meshed by gmsh."""
    gmsh.initialize(argv=[], readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("box-sphere")
        box = gmsh.model.occ.addBox(-2, -2, -2, 4, 4, 4)
        ball = gmsh.model.occ.addSphere(0, 0, 0, 1.0)
        gmsh.model.occ.fragment([(3, box)], [(3, ball)])
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.option.setNumber("Mesh.MeshSizeMin", h)
        gmsh.model.mesh.generate(3)
        tags, xyz, _ = gmsh.model.mesh.getNodes()
        order = np.argsort(tags)
        tags, xyz = tags[order], xyz.reshape(-1, 3)[order]
        tets, labels = [], []
        for _, ent in gmsh.model.getEntities(3):
            _, nodes = gmsh.model.mesh.getElementsByType(4, ent)
            lab = 2 if gmsh.model.occ.getMass(3, ent) < 10 else 1
            tets.append(np.searchsorted(tags, nodes.reshape(-1, 4)))
            labels.append(np.full(len(nodes) // 4, lab))
    finally:
        gmsh.finalize()
    tets, labels = np.vstack(tets), np.concatenate(labels)
    perm = np.random.default_rng(0).permutation(len(tets))  # labels not grouped
    return TetMesh(xyz, oriented(xyz, tets[perm]), labels[perm], LABEL_NAMES)


@pytest.fixture(scope="module")
def gmsh_mesh() -> TetMesh:
    mesh = box_with_sphere(0.4)
    assert len(mesh.tets) > 3000 and set(mesh.labels.tolist()) == {1, 2}
    return mesh


@pytest.fixture(params=["small", "gmsh"])
def mesh(request, small_mesh, gmsh_mesh) -> TetMesh:
    return small_mesh if request.param == "small" else gmsh_mesh


def used_names(m: TetMesh) -> dict[int, str]:
    return {k: m.label_names[k] for k in np.unique(m.labels).tolist()}


def assert_same_mesh(got: TetMesh, want: TetMesh, *, ordered: bool, atol: float) -> None:
    """Same nodes, tetrahedra and labels; by index if ``ordered``, else as sets."""
    assert used_names(got) == used_names(want)
    assert got.points.dtype == np.float64 and got.tets.shape == want.tets.shape
    if ordered:
        np.testing.assert_allclose(got.points, want.points, rtol=0, atol=atol)
        np.testing.assert_array_equal(got.tets, want.tets)
        np.testing.assert_array_equal(got.labels, want.labels)
        return
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(want.points).query(got.points)
    assert dist.max() <= max(atol, 1e-15)
    assert len(np.unique(idx)) == len(idx) == len(want.points)
    mapped = idx[got.tets]

    def as_set(tets, labels):
        rows = np.column_stack([np.sort(tets, axis=1), labels])
        return rows[np.lexsort(rows.T[::-1])]

    np.testing.assert_array_equal(as_set(mapped, got.labels), as_set(want.tets, want.labels))
    assert np.all(tet_volumes(got.points, got.tets) > 0)


def listing(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


# --- round trips ----------------------------------------------------------------------


@pytest.mark.parametrize("case", ROUND_TRIPS, ids=_id)
def test_round_trip(tmp_path, mesh, case):
    fmt, opts, ordered, atol = case
    before = (mesh.points.copy(), mesh.tets.copy(), mesh.labels.copy())
    path = export.write(tmp_path / f"model.{EXT[fmt]}", mesh, **opts)
    assert path == tmp_path / f"model.{EXT[fmt]}"
    got = export.read(path)
    assert_same_mesh(got, mesh, ordered=ordered, atol=atol)
    for a, b in zip(before, (mesh.points, mesh.tets, mesh.labels), strict=True):
        np.testing.assert_array_equal(a, b)  # input not mutated
    expected = ["model.h5", "model.xdmf"] if fmt == "xdmf" else [f"model.{EXT[fmt]}"]
    assert listing(tmp_path) == expected  # no temporary files left


@pytest.mark.parametrize("fmt", ["msh", "vtu", "xdmf", "inp"])
def test_explicit_format_overrides_extension(tmp_path, small_mesh, fmt):
    path = tmp_path / "model.dat"
    export.write(path, small_mesh, format=fmt)
    assert_same_mesh(export.read(path, format=fmt), small_mesh, ordered=True, atol=1e-15)


def test_msh22_groups_tetrahedra_by_label(tmp_path, gmsh_mesh):
    path = export.write(tmp_path / "m.msh", gmsh_mesh, msh_version=2.2)
    got = export.read(path)
    order = np.argsort(gmsh_mesh.labels, kind="stable")
    np.testing.assert_array_equal(got.tets, gmsh_mesh.tets[order])
    np.testing.assert_array_equal(got.labels, gmsh_mesh.labels[order])


@pytest.mark.parametrize("fmt", ["msh", "vtu", "xdmf", "inp"])
def test_custom_label_names_survive(tmp_path, small_mesh, fmt):
    names = {1: "bone", 2: "modiolus", 6: "nerve_7"}
    m = TetMesh(small_mesh.points, small_mesh.tets, small_mesh.labels, label_names=names)
    got = export.read(export.write(tmp_path / f"m.{fmt}", m))
    assert dict(got.label_names) == names
    np.testing.assert_array_equal(got.labels, m.labels)


def test_unused_nodes_survive_msh41_vtu_xdmf(tmp_path, small_mesh):
    pts = np.vstack([small_mesh.points, [[5.0, 5.0, 5.0]]])
    m = TetMesh(pts, small_mesh.tets, small_mesh.labels, LABEL_NAMES)
    for fmt in ("msh", "vtu", "xdmf", "inp"):
        got = export.read(export.write(tmp_path / f"m.{fmt}", m))
        np.testing.assert_allclose(got.points, pts, rtol=0, atol=1e-15)


# --- format specifics -----------------------------------------------------------------


def _gmsh_open(path):
    gmsh.initialize(argv=[], readConfigFiles=False, interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.open(str(path))


@pytest.mark.parametrize("version", [4.1, 2.2])
def test_msh_physical_groups_and_boundaries(tmp_path, small_mesh, version):
    path = export.write(tmp_path / "m.msh", small_mesh, msh_version=version)
    assert path.read_text(encoding="utf-8").splitlines()[1].startswith(f"{version} 0 8")
    _gmsh_open(path)
    try:
        groups = {
            (d, gmsh.model.getPhysicalName(d, t)): t for d, t in gmsh.model.getPhysicalGroups()
        }
        n_tri = {}
        for (d, name), t in groups.items():
            if d == 2:
                ents = gmsh.model.getEntitiesForPhysicalGroup(2, t)
                n_tri[name] = sum(len(gmsh.model.mesh.getElementsByType(2, e)[0]) for e in ents)
        attr = json.loads("".join(gmsh.model.getAttribute("cimodel")))
    finally:
        gmsh.finalize()
    assert {k: v for k, v in groups.items() if k[0] == 3} == {
        (3, "bone"): 1,
        (3, "cochlea"): 2,
        (3, "contact_3"): 6,
    }
    assert groups[(2, "outer_boundary")] == export.OUTER_BOUNDARY_TAG
    # 14 outer unit squares of the 3 x 1 x 1 box, 2 triangles each; 2 per interface.
    # MSH 2 has one physical tag per element line, so each triangle (in two groups) is
    # written, and read back, twice.
    copies = 2 if version == 2.2 else 1
    assert n_tri == {
        "outer_boundary": 28 * copies,
        "bone_boundary": (10 + 2) * copies,
        "cochlea_boundary": (8 + 2 + 2) * copies,
        "contact_3_boundary": (10 + 2) * copies,
    }
    assert attr["cimodel_version"] == VERSION and attr["format"] == f"msh{version}"


def test_msh_without_boundaries_has_only_volumes(tmp_path, small_mesh):
    path = export.write(tmp_path / "m.msh", small_mesh, boundaries=False)
    _gmsh_open(path)
    try:
        assert {d for d, _ in gmsh.model.getPhysicalGroups()} == {3}
    finally:
        gmsh.finalize()


def test_msh_is_readable_by_meshio(tmp_path, gmsh_mesh):
    m = meshio.read(export.write(tmp_path / "m.msh", gmsh_mesh))
    tets = np.concatenate([c.data for c in m.cells if c.type == "tetra"])
    assert len(tets) == len(gmsh_mesh.tets)
    assert {"bone", "cochlea", "outer_boundary"} <= set(m.field_data)


def test_label_boundaries_small_mesh(small_mesh):
    parts = {(a, b): f for a, b, f in export.label_boundaries(small_mesh)}
    assert sorted(parts) == [(1, 0), (1, 2), (2, 0), (2, 6), (6, 0)]
    pts = small_mesh.points
    for (_a, b), faces in parts.items():
        normal = np.cross(pts[faces[:, 1]] - pts[faces[:, 0]], pts[faces[:, 2]] - pts[faces[:, 0]])
        if b:  # interfaces at x = 0.1 + 1/3 and 0.1 + 2/3, outward from the lower label: +x
            assert np.all(normal[:, 0] > 0) and np.allclose(normal[:, 1:], 0)
    outer = np.vstack([f for (a, b), f in parts.items() if b == 0])
    a, b, c = pts[outer[:, 0]], pts[outer[:, 1]], pts[outer[:, 2]]
    enclosed = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    assert enclosed == pytest.approx(3 / 27)  # outward-oriented closed surface


def test_label_boundaries_gmsh_mesh(gmsh_mesh):
    parts = {(a, b): f for a, b, f in export.label_boundaries(gmsh_mesh)}
    assert sorted(parts) == [(1, 0), (1, 2)]
    pts = gmsh_mesh.points
    f = parts[(1, 2)]  # the sphere, seen from the bone: normals point inwards
    centres = pts[f].mean(axis=1)
    normal = np.cross(pts[f[:, 1]] - pts[f[:, 0]], pts[f[:, 2]] - pts[f[:, 0]])
    assert np.all(np.einsum("ij,ij->i", normal, centres) < 0)
    np.testing.assert_allclose(np.linalg.norm(pts[f], axis=2), 1.0, atol=1e-9)


def test_vtu_and_xdmf_cell_data_with_materials(tmp_path, small_mesh):
    mats = material_table()
    for fmt in ("vtu", "xdmf"):
        path = export.write(
            tmp_path / f"m.{fmt}", small_mesh, materials=mats, stimulation=Stimulation.monopolar(3)
        )
        m = meshio.read(path)
        np.testing.assert_array_equal(m.cell_data["label"][0], small_mesh.labels)
        sigma = m.cell_data["conductivity_S_per_m"][0]
        np.testing.assert_allclose(sigma, [1 / 6.41] * 6 + [1 / 0.70] * 6 + [1 / 0.001] * 6)
        np.testing.assert_allclose(m.cell_data["resistivity_ohm_m"][0], 1 / sigma)
        meta = meshio_formats._xml_metadata(path)
        assert meta["cimodel_version"] == VERSION
        assert meta["materials"]["name"] == "mangado2018"
        assert meta["stimulation"]["active"][0]["label"] == "contact_3"
        # the reader ignores the extra arrays
        assert_same_mesh(export.read(path), small_mesh, ordered=True, atol=0.0)


def test_xdmf_hdf5_records_version(tmp_path, small_mesh):
    import h5py

    export.write(tmp_path / "m.xdmf", small_mesh)
    assert "m.h5:/" in (tmp_path / "m.xdmf").read_text(encoding="utf-8")
    with h5py.File(tmp_path / "m.h5", "r") as h5:
        assert h5.attrs["cimodel_version"] == VERSION
        assert json.loads(h5.attrs["cimodel-metadata"])["n_tets"] == 18


def test_inp_cards_are_meshios_byte_for_byte(tmp_path, small_mesh):
    """The Abaqus cards are written a block at a time (meshio's writer formats row by row),
    the same bytes as meshio's but for the heading's writer line; meshio reads them back."""
    import meshio

    path = export.write(tmp_path / "m.inp", small_mesh)
    sets = {small_mesh.label_names[lab]: [np.nonzero(small_mesh.labels == lab)[0]]
            for lab in np.unique(small_mesh.labels).tolist()}
    meshio.abaqus.write(str(tmp_path / "ref.inp"),
                        meshio_formats._fresh_meshio_mesh(small_mesh, cell_sets=sets))
    ours = path.read_text(encoding="ascii").splitlines()
    ref = (tmp_path / "ref.inp").read_text(encoding="ascii").splitlines()
    assert ours[2].startswith("written by cimodel") and ref[2].startswith("written by meshio")
    assert ours[:2] == ref[:2] and ours[3:len(ref)] == ref[3:]
    assert all(line.startswith("**") for line in ours[len(ref):])
    back = meshio.abaqus.read(str(path))
    np.testing.assert_array_equal(back.points, small_mesh.points)
    np.testing.assert_array_equal(back.cells[0].data, small_mesh.tets)


def test_inp_element_sets_and_metadata(tmp_path, small_mesh):
    path = export.write(tmp_path / "m.inp", small_mesh, materials=material_table("literature"))
    text = path.read_text(encoding="utf-8")
    assert "*ELEMENT, TYPE=C3D4" in text
    for name in ("bone", "cochlea", "contact_3"):
        assert f"*ELSET, ELSET={name}\n" in text
    assert f"** written by cimodel v{VERSION}\n" in text
    assert max(len(line) for line in text.splitlines() if line.startswith("**")) <= 80
    m = meshio.read(path)
    assert sorted(m.cell_sets) == ["bone", "cochlea", "contact_3"]
    meta = meshio_formats._inp_metadata(path)
    assert meta["cimodel_version"] == VERSION and meta["materials"]["name"] == "literature"


@pytest.mark.parametrize("fmt", ["msh", "vtu", "xdmf", "inp"])
def test_every_file_records_the_version(tmp_path, small_mesh, fmt):
    path = export.write(tmp_path / f"m.{fmt}", small_mesh)
    raw = path.read_text(encoding="utf-8")
    if fmt == "inp":
        raw = "".join(
            line[len("**cimodel-metadata:") :]
            for line in raw.splitlines()
            if line.startswith("**cimodel-metadata:")
        )
    assert f'"cimodel_version":"{VERSION}"' in raw


def test_write_into_a_running_gmsh_session_keeps_it(tmp_path, small_mesh):
    if gmsh.isInitialized():
        pytest.skip("gmsh was left initialised by another test")
    gmsh.initialize(argv=[], readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
        gmsh.model.add("caller")
        gmsh.model.occ.addBox(0, 0, 0, 1, 1, 1)
        gmsh.model.occ.synchronize()
        models = gmsh.model.list()
        got = export.read(export.write(tmp_path / "m.msh", small_mesh))
        assert gmsh.isInitialized()
        assert gmsh.model.getCurrent() == "caller" and gmsh.model.list() == models
        assert gmsh.model.getEntities(3) == [(3, 1)]
        assert gmsh.option.getNumber("Mesh.MshFileVersion") == 2.2
    finally:
        gmsh.finalize()
    assert_same_mesh(got, small_mesh, ordered=True, atol=1e-15)


# --- materials.json -------------------------------------------------------------------


@pytest.mark.parametrize(
    "stim",
    [None, Stimulation.monopolar(3), Stimulation(active={3: -2e-4})],
    ids=["none", "monopolar", "cathodic"],
)
def test_materials_json_round_trip(tmp_path, small_mesh, stim):
    mats = material_table()
    path = export.write_materials_json(tmp_path / "m.materials.json", small_mesh, mats, stim)
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert doc["cimodel_version"] == VERSION
    assert list(doc["labels"]) == ["bone", "cochlea", "contact_3"]
    assert doc["labels"]["bone"]["id"] == 1 and doc["labels"]["bone"]["resistivity_ohm_m"] == 6.41
    assert doc["labels"]["cochlea"]["n_tets"] == 6
    assert doc["labels"]["cochlea"]["volume_mm3"] == pytest.approx(1 / 27)
    got = export.read_materials_json(path)
    assert dict(got.label_ids) == {"bone": 1, "cochlea": 2, "contact_3": 6}
    assert got.cimodel_version == VERSION
    assert got.stimulation == stim
    for name in got.label_ids:
        assert got.materials[name] == mats[name]
    if stim is not None and stim.is_grounded:
        assert doc["boundary_conditions"]["return"] == {
            "type": "ground",
            "boundary": "outer_boundary",
            "potential_V": 0.0,
        }


def test_materials_json_from_label_ids(tmp_path):
    ids = {name: k for k, name in LABEL_NAMES.items()}
    for labels in (ids, dict(LABEL_NAMES)):
        path = export.write_materials_json(
            tmp_path / "m.json", labels, material_table("literature"), Stimulation.bipolar(5, 6)
        )
        got = export.read_materials_json(path)
        assert dict(got.label_ids) == ids and got.stimulation == Stimulation.bipolar(5, 6)


def test_materials_json_through_the_registry(tmp_path, small_mesh):
    stim = Stimulation.monopolar(3)
    path = export.write(
        tmp_path / "model.materials.json", small_mesh, materials=material_table(), stimulation=stim
    )
    assert export.read_materials_json(path).stimulation == stim
    with pytest.raises(
        ExportError, match=re.escape("format 'materials.json': expected materials=")
    ):
        export.write(tmp_path / "x.materials.json", small_mesh)
    with pytest.raises(
        ExportError,
        match=re.escape(
            "format 'materials.json' cannot be read as a mesh; "
            "readable formats are ['inp', 'msh', 'vtu', 'xdmf']"
        ),
    ):
        export.read(path)


def test_materials_json_validation(tmp_path, small_mesh):
    partial = material_table().with_material("bone", material_table()["bone"])
    small = type(partial)("two", {k: partial[k] for k in ("bone", "cochlea")})
    with pytest.raises(
        ConfigError,
        match=re.escape("materials: table 'two' has no material for label(s) ['contact_3']"),
    ):
        export.write_materials_json(tmp_path / "m.json", small_mesh, small)
    with pytest.raises(
        ConfigError,
        match=re.escape(
            "stimulation: contact label(s) ['contact_1'] are not labels of the mesh "
            "['bone', 'cochlea', 'contact_3']"
        ),
    ):
        export.write_materials_json(
            tmp_path / "m.json", small_mesh, material_table(), Stimulation()
        )
    with pytest.raises(
        ConfigError, match="mesh_or_label_ids: expected a TetMesh or a non-empty one-to-one mapping"
    ):
        export.write_materials_json(
            tmp_path / "m.json", {"bone": 1, "cochlea": 1}, material_table()
        )
    assert listing(tmp_path) == []


def test_read_materials_json_rejects_other_files(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"format": "other"}')
    with pytest.raises(ExportError, match="expected format 'cimodel-materials', got 'other'"):
        export.read_materials_json(p)
    p.write_text("{")
    with pytest.raises(ExportError, match="not valid JSON"):
        export.read_materials_json(p)


# --- registry -------------------------------------------------------------------------


def test_registered_formats():
    assert sorted(export.formats()) == ALL_FORMATS
    assert export.formats()["msh"].options == ("msh_version", "binary", "boundaries")
    assert export.format_for_path("a/b/Model.MSH") == "msh"
    assert export.format_for_path("m.materials.json") == "materials.json"
    assert export.format_for_path("m.xmf") == "xdmf"


def test_unknown_format_lists_the_valid_ones(tmp_path, small_mesh):
    msg = f"Unknown format 'stl'. Pick one of {ALL_FORMATS}"
    with pytest.raises(ExportError, match=re.escape(msg)):
        export.write(tmp_path / "m.stl", small_mesh, format="stl")
    with pytest.raises(ExportError, match=re.escape(msg)):
        export.read(tmp_path / "m.stl", format="stl")


def test_unknown_extension_lists_the_known_ones(tmp_path, small_mesh):
    with pytest.raises(
        ExportError,
        match=re.escape("cannot infer the format of") + ".*known extensions are \\['.inp', '.json'",
    ):
        export.write(tmp_path / "m.stl", small_mesh)


def test_unknown_option_lists_the_valid_ones(tmp_path, small_mesh):
    with pytest.raises(
        ExportError,
        match=re.escape(
            "format 'vtu' has no option(s) ['msh_version']; "
            "valid options are ['binary', 'compression']"
        ),
    ):
        export.write(tmp_path / "m.vtu", small_mesh, msh_version=2.2)


@pytest.mark.parametrize("bad", [3, "4", 4.0, True, None])
def test_bad_msh_version(tmp_path, small_mesh, bad):
    with pytest.raises(
        ExportError, match=re.escape(f"msh_version: expected one of [4.1, 2.2], got {bad!r}")
    ):
        export.write(tmp_path / "m.msh", small_mesh, msh_version=bad)


def test_bad_option_values(tmp_path, small_mesh):
    with pytest.raises(ExportError, match="compression: expected one of"):
        export.write(tmp_path / "m.vtu", small_mesh, compression="lz4")
    with pytest.raises(ExportError, match="binary: expected True or False"):
        export.write(tmp_path / "m.msh", small_mesh, binary="yes")
    with pytest.raises(ExportError, match="float_fmt: expected a float format"):
        export.write(tmp_path / "m.inp", small_mesh, float_fmt="q")
    assert listing(tmp_path) == []


def test_write_argument_checks(tmp_path, small_mesh):
    with pytest.raises(ExportError, match="the directory .* does not exist"):
        export.write(tmp_path / "no" / "m.vtu", small_mesh)
    with pytest.raises(ExportError, match="is a directory"):
        export.write(tmp_path, small_mesh, format="vtu")
    with pytest.raises(TypeError, match="mesh: expected a TetMesh"):
        export.write(tmp_path / "m.vtu", small_mesh.points)
    with pytest.raises(
        ConfigError,
        match=re.escape(
            "materials: table 'two' has no material for label(s) ['cochlea', 'contact_3']"
        ),
    ):
        two = type(material_table())("two", {"bone": material_table()["bone"]})
        export.write(tmp_path / "m.vtu", small_mesh, materials=two)
    with pytest.raises(ExportError, match="no such file"):
        export.read(tmp_path / "missing.vtu")


def test_read_rejects_files_without_tetrahedra(tmp_path):
    path = tmp_path / "tri.vtu"
    meshio.write(path, meshio.Mesh(np.eye(3), [("triangle", np.array([[0, 1, 2]]))]))
    with pytest.raises(ExportError, match="no tetrahedra found"):
        export.read(path)


def test_register_custom_format(tmp_path, small_mesh):
    def writer(path, mesh, *, materials=None, stimulation=None, scale=1.0):
        with export.atomic_file(path) as tmp:
            np.savez(tmp, points=mesh.points * scale, tets=mesh.tets, labels=mesh.labels)

    def reader(path):
        with np.load(path) as d:
            return TetMesh(d["points"], d["tets"], d["labels"], LABEL_NAMES)

    try:
        fmt = export.register_format("npz-test", [".npz"], writer, reader)
        assert fmt.options == ("scale",)
        with pytest.raises(ExportError, match="format 'npz-test' is already registered"):
            export.register_format("npz-test", [".npz"], writer, reader)
        got = export.read(export.write(tmp_path / "m.npz", small_mesh, scale=2.0))
        np.testing.assert_allclose(got.points, 2 * small_mesh.points)
    finally:
        export.deregister_format("npz-test")
    assert "npz-test" not in export.formats()
    with pytest.raises(ExportError, match="expected endings like '.vtu'"):
        export.register_format("bad", ["vtu"], writer, reader)


# --- failed writes leave no partial file ----------------------------------------------


def _failing(original=None, partial=b"partial"):
    def write(filename, *args, **kwargs):
        if original is not None:
            original(filename, *args, **kwargs)
        else:
            Path(filename).write_bytes(partial)
        raise OSError("disk full")

    return write


@pytest.mark.parametrize("fmt", ["msh", "vtu", "xdmf", "inp", "materials.json"])
def test_failed_write_leaves_no_partial_file(tmp_path, monkeypatch, small_mesh, fmt):
    target = tmp_path / f"model.{EXT[fmt]}"
    target.write_text("previous version")
    gmsh_was_running = gmsh.isInitialized()
    if fmt == "msh":
        monkeypatch.setattr(gmsh, "write", _failing())
    elif fmt == "vtu":
        monkeypatch.setattr(meshio.vtu, "write", _failing())
    elif fmt == "xdmf":  # fail after both the .xdmf and the .h5 were written
        monkeypatch.setattr(meshio.xdmf, "write", _failing(meshio.xdmf.write))
    elif fmt == "inp":
        monkeypatch.setattr(meshio_formats, "_write_abaqus", _failing(meshio_formats._write_abaqus))
    else:
        original = Path.write_text

        def write_text(self, data, *args, **kwargs):
            original(self, data[: len(data) // 2], *args, **kwargs)
            raise OSError("disk full")

        monkeypatch.setattr(Path, "write_text", write_text)
    with pytest.raises(ExportError, match="disk full"):
        export.write(target, small_mesh, materials=material_table())
    monkeypatch.undo()
    assert target.read_text(encoding="utf-8") == "previous version"
    assert listing(tmp_path) == [target.name]  # no temporary file, no stray .h5
    assert gmsh.isInitialized() == gmsh_was_running  # the session was closed again


def test_vtu_is_readable_by_vtk(tmp_path, small_mesh):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    path = export.write(tmp_path / "m.vtu", small_mesh, materials=material_table())
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    assert grid.GetNumberOfCells() == 18 and grid.GetNumberOfPoints() == 16
    np.testing.assert_array_equal(
        vtk_to_numpy(grid.GetCellData().GetArray("label")), small_mesh.labels
    )
    np.testing.assert_array_equal(vtk_to_numpy(grid.GetPoints().GetData()), small_mesh.points)


# --- the shared registry mechanism ----------------------------------------------------


def test_every_writer_with_a_reader_has_a_round_trip():
    both = sorted(n for n, f in export.MESH_FORMATS.items() if f.writer and f.reader)
    assert both == sorted({case[0] for case in ROUND_TRIPS})
    assert export.formats()["materials.json"].reader is None  # read_materials_json's test


def test_typed_errors(tmp_path, monkeypatch, small_mesh):
    with pytest.raises(FormatError, match="Unknown format 'stl'"):
        export.write(tmp_path / "m.stl", small_mesh, format="stl")
    with pytest.raises(FormatError, match="cannot infer the format"):
        export.read(tmp_path / "m.stl")
    with pytest.raises(FormatError, match="has no option"):
        export.write(tmp_path / "m.vtu", small_mesh, msh_version=2.2)
    with pytest.raises(FormatError, match="cannot be read as a mesh"):
        export.read(tmp_path / "m.materials.json")
    with pytest.raises(ReadError, match="no such file"):
        export.read(tmp_path / "missing.vtu")
    (tmp_path / "bad.vtu").write_text("<VTKFile>")
    with pytest.raises(ReadError, match=r"reading '.*bad\.vtu' as 'vtu' failed: \w+"):
        export.read(tmp_path / "bad.vtu")
    # a truncated file: the reader's exception has no message; the reason still says what
    export.write(tmp_path / "whole.vtu", small_mesh)
    whole = (tmp_path / "whole.vtu").read_bytes()
    (tmp_path / "bad.vtu").write_bytes(whole[: len(whole) // 2])
    (tmp_path / "whole.vtu").unlink()
    with pytest.raises(ReadError, match=r"failed: \S"):  # a reason, never empty
        export.read(tmp_path / "bad.vtu")

    def silent(*args, **kwargs):
        raise ValueError()  # a library error without a message

    with monkeypatch.context() as mp:
        mp.setattr(meshio.vtu, "read", silent)
        with pytest.raises(ReadError, match=r"failed: ValueError \(the file is truncated or not this format\)"):
            export.read(tmp_path / "bad.vtu")
    with pytest.raises(WriteError, match="the directory .* does not exist"):
        export.write(tmp_path / "no" / "m.vtu", small_mesh)
    monkeypatch.setattr(meshio.vtu, "write", _failing())
    with pytest.raises(WriteError, match="disk full"):
        export.write(tmp_path / "m.vtu", small_mesh)
    assert listing(tmp_path) == ["bad.vtu"]
