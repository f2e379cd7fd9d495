"""Surface files: one registry of formats, chosen by file extension.

STL is read and written here (binary, or ASCII on reading) so that the vertex order is
reproducible: STL stores triangles only, and vertices are numbered in the order they first
occur in the triangles. Two STL files with the same triangles in the same order therefore
give corresponded vertices. PLY, VTK, VTP and OBJ go through meshio, which keeps the order.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Callable

import numpy as np

from .._files import atomic_file
from .._version import __version__
from ..errors import ExportError
from ..geometry.surface import TriSurface

__all__ = ["SURFACE_FORMATS", "read_surface", "write_surface"]


def _write_stl(path: Path, surface: TriSurface) -> None:
    tri = surface.points[surface.faces].astype("<f4")
    a, b, c = (surface.points[surface.faces[:, i]] for i in range(3))
    n = np.cross(b - a, c - a)
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, nn, out=np.zeros_like(n), where=nn > 0).astype("<f4")
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"], rec["v"] = n, tri
    head = f"cimodel {__version__} binary STL".encode().ljust(80, b" ")[:80]
    with open(path, "wb") as f:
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
            rec = np.frombuffer(data[84:], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            return _stable_unique(rec["v"].astype(np.float64))
    text = data.decode("ascii", errors="replace")
    if not text.lstrip().startswith("solid"):
        raise ExportError(f"{path}: not a binary or ASCII STL file")
    verts = [list(map(float, line.split()[1:4])) for line in text.splitlines() if line.strip().startswith("vertex")]
    if not verts or len(verts) % 3:
        raise ExportError(f"{path}: ASCII STL with {len(verts)} vertices, expected a multiple of 3")
    return _stable_unique(np.asarray(verts).reshape(-1, 3, 3))


def _write_meshio(fmt: str) -> Callable[[Path, TriSurface], None]:
    def write(path: Path, surface: TriSurface) -> None:
        import meshio

        mesh = meshio.Mesh(np.asarray(surface.points), [("triangle", np.asarray(surface.faces))])
        kwargs = {"binary": True} if fmt in ("ply", "vtk") else {}
        meshio.write(path, mesh, file_format=fmt, **kwargs)

    return write


def _read_meshio(path: Path) -> TriSurface:
    import meshio

    try:
        mesh = meshio.read(path)
    except Exception as exc:  # meshio raises many kinds
        raise ExportError(f"{path}: could not be read as a surface ({exc})") from exc
    tris = [c.data for c in mesh.cells if c.type == "triangle"]
    if not tris:
        raise ExportError(f"{path}: no triangles found")
    faces = np.concatenate(tris)
    used = np.unique(faces)
    if len(used) != len(mesh.points):  # drop unreferenced points, keeping the order
        remap = -np.ones(len(mesh.points), dtype=np.int64)
        remap[used] = np.arange(len(used))
        return TriSurface(mesh.points[used, :3], remap[faces])
    return TriSurface(mesh.points[:, :3], faces)


#: extension -> (writer or None, reader)
SURFACE_FORMATS: dict[str, tuple[Callable | None, Callable]] = {
    ".stl": (_write_stl, _read_stl),
    ".ply": (_write_meshio("ply"), _read_meshio),
    ".vtk": (_write_meshio("vtk"), _read_meshio),
    ".vtp": (None, _read_meshio),
    ".obj": (_write_meshio("obj"), _read_meshio),
}


def _format_of(path: Path, writing: bool) -> tuple[Callable | None, Callable]:
    ext = path.suffix.lower()
    valid = sorted(e for e, (w, _) in SURFACE_FORMATS.items() if w is not None or not writing)
    if ext not in SURFACE_FORMATS or (writing and SURFACE_FORMATS[ext][0] is None):
        raise ExportError(f"{str(path)!r}: unknown surface format {ext or '(none)'!r}; valid: {valid}")
    return SURFACE_FORMATS[ext]


def write_surface(path: str | os.PathLike, surface: TriSurface) -> Path:
    """Write a surface; the format follows the extension (.stl, .ply, .vtk, .obj).

    The file is written to a temporary name in the same folder, then renamed.
    """
    path = Path(path)
    writer, _ = _format_of(path, writing=True)
    with atomic_file(path) as tmp:
        writer(tmp, surface)
    return path


def read_surface(path: str | os.PathLike) -> TriSurface:
    """Read a triangle surface (.stl, .ply, .vtk, .vtp, .obj)."""
    path = Path(path)
    _, reader = _format_of(path, writing=False)
    if not path.is_file():
        raise ExportError(f"path: no file at {str(path)!r}")
    return reader(path)
