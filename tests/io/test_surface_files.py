"""Surface files: a write-read round trip for every writer of ``SURFACE_FORMATS``."""

from __future__ import annotations

import re

import numpy as np
import pytest

from cimodel.errors import ExportError
from cimodel.geometry.surface import TriSurface
from cimodel.geometry.vtk_objects import polydata
from cimodel.io import SURFACE_FORMATS, FormatError, ReadError, read_surface, write_surface

#: Coordinate tolerance (mm) of each writable format; a new writer needs an entry here.
TOLERANCE = {"stl": 1e-6, "ply": 0.0, "vtk": 0.0, "obj": 0.0}  # STL stores float32
WRITABLE = sorted(n for n, f in SURFACE_FORMATS.items() if f.writer is not None)


@pytest.fixture(scope="module")
def octahedron() -> TriSurface:
    """A closed octahedron, vertices numbered in the order the triangles first use them
    (the order an STL file gives back), coordinates with no short decimal form."""
    pts = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]], float)
    pts = pts * np.sqrt(2) + [1 / 3, 2 / 7, 5 / 11]
    faces = [(0, 1, 2), (1, 3, 2), (3, 4, 2), (4, 0, 2), (1, 0, 5), (3, 1, 5), (4, 3, 5), (0, 4, 5)]
    return TriSurface(pts, np.array(faces))


def _assert_same(got: TriSurface, want: TriSurface, atol: float) -> None:
    assert got.points.dtype == np.float64 and got.faces.dtype == np.int64
    np.testing.assert_array_equal(got.faces, want.faces)
    np.testing.assert_allclose(got.points, want.points, rtol=0, atol=atol)


def test_every_writer_has_a_reader_and_a_round_trip():
    assert WRITABLE == sorted(TOLERANCE)
    assert all(SURFACE_FORMATS[n].reader is not None for n in WRITABLE)


@pytest.mark.parametrize("name", WRITABLE)
def test_round_trip(tmp_path, octahedron, name):
    path = write_surface(tmp_path / "sub" / f"ear.{name}", octahedron)
    assert path == tmp_path / "sub" / f"ear.{name}"
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary left
    _assert_same(read_surface(path), octahedron, TOLERANCE[name])


@pytest.mark.parametrize("name", WRITABLE)
def test_round_trip_with_an_explicit_format(tmp_path, octahedron, name):
    path = write_surface(tmp_path / "ear.dat", octahedron, format=name)
    _assert_same(read_surface(path, format=name), octahedron, TOLERANCE[name])


def test_ply_is_written_without_a_warning_on_stderr(tmp_path, octahedron, capfd):
    write_surface(tmp_path / "a.ply", octahedron)
    assert capfd.readouterr().err == ""


def test_unused_points_are_dropped_in_order(tmp_path, octahedron):
    pts = np.vstack([octahedron.points[:3], [[9.0, 9.0, 9.0]], octahedron.points[3:]])
    faces = np.where(octahedron.faces >= 3, octahedron.faces + 1, octahedron.faces)
    got = read_surface(write_surface(tmp_path / "a.ply", TriSurface(pts, faces)))
    _assert_same(got, octahedron, 0.0)


def test_the_stl_header_and_record_count(tmp_path, octahedron):
    data = write_surface(tmp_path / "a.stl", octahedron).read_bytes()
    assert data.startswith(b"cimodel ") and b"binary STL" in data[:80]
    assert len(data) == 84 + 50 * len(octahedron.faces)


def test_ascii_stl_is_read(tmp_path, octahedron):
    lines = ["solid t"]
    for tri in octahedron.points[octahedron.faces]:
        lines += ["facet normal 0 0 0", "outer loop"]
        lines += ["vertex " + " ".join(format(v, ".17g") for v in xyz) for xyz in tri]
        lines += ["endloop", "endfacet"]
    (tmp_path / "a.stl").write_text("\n".join(lines + ["endsolid t"]) + "\n")
    _assert_same(read_surface(tmp_path / "a.stl"), octahedron, 0.0)


def test_errors(tmp_path, octahedron):
    with pytest.raises(FormatError, match=re.escape(
            "format 'vtp' cannot be written as a surface; writable formats are "
            "['obj', 'ply', 'stl', 'vtk']")):
        write_surface(tmp_path / "a.vtp", octahedron)
    with pytest.raises(FormatError, match=r"cannot infer the format of .*'\.obj', '\.ply'"):
        write_surface(tmp_path / "a.xyz", octahedron)
    with pytest.raises(ExportError, match="surface: expected a TriSurface, got ndarray"):
        write_surface(tmp_path / "a.stl", octahedron.points)
    with pytest.raises(ReadError, match="no file at"):
        read_surface(tmp_path / "missing.stl")
    (tmp_path / "bad.stl").write_bytes(b"not an stl")
    with pytest.raises(ReadError, match="not a binary or ASCII STL file"):
        read_surface(tmp_path / "bad.stl")
    (tmp_path / "bad.ply").write_bytes(b"garbage")
    with pytest.raises(ReadError, match=r"reading '.*bad\.ply' as 'ply' failed"):
        read_surface(tmp_path / "bad.ply")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.ply", "bad.stl"]


def test_vtp_is_read(tmp_path, octahedron):
    polydata(octahedron).save(str(tmp_path / "a.vtp"))
    _assert_same(read_surface(tmp_path / "a.vtp"), octahedron, 0.0)
    (tmp_path / "b.xml").write_bytes((tmp_path / "a.vtp").read_bytes())
    _assert_same(read_surface(tmp_path / "b.xml", format="vtp"), octahedron, 0.0)
