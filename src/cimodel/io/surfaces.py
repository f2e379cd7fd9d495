"""Surface files: the registry :data:`SURFACE_FORMATS`, chosen by name or file extension.

STL is read and written here (binary, or ASCII on reading) so that the vertex order is
reproducible: STL stores triangles only, and vertices are numbered in the order they first
occur in the triangles. Two STL files with the same triangles in the same order therefore
give corresponded vertices. PLY, VTK and OBJ go through meshio, which keeps the order; VTP
(read only) through VTK.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Any, Callable, Mapping

import meshio
import numpy as np

from .._files import atomic_file
from .._version import __version__
from ..errors import ExportError
from ..geometry.surface import TriSurface
from ..geometry.vtk_objects import pyvista
from .registry import FormatRegistry, ReadError

__all__ = ["SURFACE_FORMATS", "read_surface", "write_surface"]

#: One binary STL record: normal, three vertices (float32) and the attribute count.
_STL_RECORD = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def _check_surface(path: Path, surface: Any, options: Mapping[str, Any]) -> None:
    if not isinstance(surface, TriSurface):
        raise ExportError(f"surface: expected a TriSurface, got {type(surface).__name__}")


#: The surface formats, by name: ``write_surface`` and ``read_surface`` dispatch here.
SURFACE_FORMATS = FormatRegistry("surface", check=_check_surface)


def _write_stl(path: Path, surface: TriSurface) -> None:
    tri = surface.points[surface.faces].astype("<f4")
    a, b, c = (surface.points[surface.faces[:, i]] for i in range(3))
    n = np.cross(b - a, c - a)
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, nn, out=np.zeros_like(n), where=nn > 0).astype("<f4")
    rec = np.zeros(len(tri), dtype=_STL_RECORD)
    rec["n"], rec["v"] = n, tri
    head = f"cimodel {__version__} binary STL".encode().ljust(80, b" ")[:80]
    with atomic_file(path) as tmp, open(tmp, "wb") as f:
        f.write(head)
        f.write(struct.pack("<I", len(tri)))
        f.write(rec.tobytes())


def _stable_unique(tri: np.ndarray) -> TriSurface:
    flat = tri.reshape(-1, 3)
    _, first, inverse = np.unique(flat, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # unique vertices in order of first occurrence
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    points = flat[first[order]]
    faces = rank[inverse.ravel()].reshape(-1, 3)
    return TriSurface(points, faces)


def _read_stl(path: Path) -> TriSurface:
    data = path.read_bytes()
    if len(data) >= 84:
        (count,) = struct.unpack("<I", data[80:84])
        if 84 + 50 * count == len(data):
            rec = np.frombuffer(data[84:], dtype=_STL_RECORD)
            return _stable_unique(rec["v"].astype(np.float64))
    text = data.decode("ascii", errors="replace")
    if not text.lstrip().startswith("solid"):
        raise ReadError(f"{path}: not a binary or ASCII STL file")
    verts = [list(map(float, line.split()[1:4])) for line in text.splitlines() if line.strip().startswith("vertex")]
    if not verts or len(verts) % 3:
        raise ReadError(f"{path}: ASCII STL with {len(verts)} vertices, expected a multiple of 3")
    return _stable_unique(np.asarray(verts).reshape(-1, 3, 3))


def _meshio_writer(fmt: str) -> Callable[[Path, TriSurface], None]:
    kwargs = {"binary": True} if fmt in ("ply", "vtk") else {}
    # PLY stores 32-bit indices; given them, meshio does not warn on stderr that it casts.
    index = np.int32 if fmt == "ply" else None

    def write(path: Path, surface: TriSurface) -> None:
        faces = np.asarray(surface.faces, dtype=index)
        mesh = meshio.Mesh(np.asarray(surface.points), [("triangle", faces)])
        with atomic_file(path) as tmp:
            meshio.write(tmp, mesh, file_format=fmt, **kwargs)

    return write


def _triangles(path: Path, points: np.ndarray, tris: list[np.ndarray]) -> TriSurface:
    """The surface of the triangles ``tris`` (blocks of (k, 3) indices into ``points``);
    points used by no triangle are dropped, the order of the others kept."""
    if not tris:
        raise ReadError(f"{path}: no triangles found")
    faces = np.concatenate(tris)
    used = np.unique(faces)
    if len(used) != len(points):
        remap = -np.ones(len(points), dtype=np.int64)
        remap[used] = np.arange(len(used))
        return TriSurface(points[used, :3], remap[faces])
    return TriSurface(points[:, :3], faces)


def _meshio_reader(fmt: str) -> Callable[[Path], TriSurface]:
    # The format's own reader: meshio.read would guess by the extension, and on a file it
    # cannot read it prints and exits the interpreter.
    module = getattr(meshio, fmt)

    def read(path: Path) -> TriSurface:
        mesh = module.read(str(path))
        return _triangles(path, mesh.points, [c.data for c in mesh.cells if c.type == "triangle"])

    return read


def _read_vtp(path: Path) -> TriSurface:
    # meshio has no reader of XML PolyData; VTK's (through pyvista, imported on first use).
    poly = pyvista().XMLPolyDataReader(str(path)).read()
    tris = [f for f in poly.irregular_faces if len(f) == 3]
    blocks = [np.array(tris, dtype=np.int64)] if tris else []
    return _triangles(path, np.asarray(poly.points, dtype=np.float64), blocks)


SURFACE_FORMATS.register("stl", [".stl"], _write_stl, _read_stl,
                         description="binary STL (ASCII also read); vertices in order of first use")
SURFACE_FORMATS.register("ply", [".ply"], _meshio_writer("ply"), _meshio_reader("ply"),
                         description="binary PLY (meshio)")
SURFACE_FORMATS.register("vtk", [".vtk"], _meshio_writer("vtk"), _meshio_reader("vtk"),
                         description="legacy VTK, binary (meshio)")
SURFACE_FORMATS.register("vtp", [".vtp"], None, _read_vtp,
                         description="VTK XML PolyData, read only (VTK)")
SURFACE_FORMATS.register("obj", [".obj"], _meshio_writer("obj"), _meshio_reader("obj"),
                         description="Wavefront OBJ (meshio)")


def write_surface(path: str | os.PathLike, surface: TriSurface, *, format: str | None = None) -> Path:
    """Write a triangle surface; the format follows ``format`` or the extension.

    Parameters
    ----------
    path : str or os.PathLike
        The file (``.stl``, ``.ply``, ``.vtk``, ``.obj``); missing folders are created. It
        is written to a temporary name in the same folder, then renamed.
    surface : TriSurface
        ``points`` (n, 3) float, mm; ``faces`` (m, 3) int, 0-based.
    format : str, optional
        A writable name of :data:`SURFACE_FORMATS`; inferred from the extension if omitted.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    FormatError
        Unknown or read-only format (the message lists the valid ones).
    WriteError
        If the file cannot be written.
    ExportError
        If ``surface`` is not a TriSurface.
    """
    return SURFACE_FORMATS.write(path, surface, format)


def read_surface(path: str | os.PathLike, *, format: str | None = None) -> TriSurface:
    """Read a triangle surface (``.stl``, ``.ply``, ``.vtk``, ``.vtp``, ``.obj``).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    format : str, optional
        A name of :data:`SURFACE_FORMATS`; inferred from the extension if omitted.

    Returns
    -------
    TriSurface
        ``points`` (n, 3) float64, mm; ``faces`` (m, 3) int64, 0-based. Points used by no
        triangle are dropped, the order of the others kept.

    Raises
    ------
    FormatError
        Unknown format (the message lists the valid ones).
    ReadError
        If the file is missing, not of its format or holds no triangles.
    """
    return SURFACE_FORMATS.read(path, format)
