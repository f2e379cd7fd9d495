"""VTU, XDMF and Abaqus ``.inp`` through meshio.

* ``vtu`` (ParaView): cell data ``label`` (int32); with materials also
  ``conductivity_S_per_m`` and ``resistivity_ohm_m``.
* ``xdmf`` + ``.h5`` (FEniCS / dolfinx): the same cell data. With dolfinx:
  ``XDMFFile(comm, path, "r").read_mesh(name="Grid")`` and
  ``read_meshtags(mesh, name="Grid", attribute_name="label")``.
* ``inp`` (Abaqus, CalculiX): ``C3D4`` elements and one element set per label, named by
  the label name (``*ELSET, ELSET=bone``).

Every file carries the metadata record of :func:`~cimodel.export._registry.file_metadata`
(cimodel version, label names, materials, stimulation): as an XML comment after the root
element (VTU, XDMF; also as attributes of the HDF5 root), or as ``**`` comment lines at the
end (inp). meshio's VTU writer changes the cell sets of the object it gets, so each write
builds a fresh ``meshio.Mesh``.

The writers take the arguments of :func:`cimodel.export.write` (``path``, ``mesh``,
``materials``, ``stimulation``) and their own format options, documented with each.
"""

from __future__ import annotations

import json
import logging
import os
import re
from pathlib import Path
from typing import Any

import h5py
import meshio
import numpy as np

from .._files import atomic_file, staged_files
from .._version import __version__
from ..errors import ExportError
from ..io.registry import ReadError
from ..materials.tables import MaterialTable, Stimulation
from ..volume.mesh import LABEL_NAMES, TetMesh
from ._registry import (
    METADATA_TAG,
    check_choice,
    check_flag,
    file_metadata,
    label_names_from_metadata,
    metadata_json,
    register_format,
)

__all__ = ["write_vtu", "read_vtu", "write_xdmf", "read_xdmf", "write_inp", "read_inp"]

logger = logging.getLogger(__name__)

#: Name of the label cell-data array (VTU, XDMF).
LABEL_ARRAY = "label"
_XML_META = re.compile(r"<!--\s*" + METADATA_TAG + r" (.*?)\s*-->", re.S)
_INP_PREFIX = f"**{METADATA_TAG}:"
_INP_CHUNK = 80 - len(_INP_PREFIX)  # keep comment lines within the classic 80-column card
_TAIL_BYTES = 1 << 16


def _cell_data(mesh: TetMesh, materials: MaterialTable | None) -> dict[str, list[np.ndarray]]:
    data = {LABEL_ARRAY: [np.asarray(mesh.labels, dtype=np.int32).copy()]}
    if materials is not None:
        sigma = materials.per_cell(mesh.labels, mesh.label_names)
        data["conductivity_S_per_m"] = [sigma]
        data["resistivity_ohm_m"] = [1.0 / sigma]
    return data


def _fresh_meshio_mesh(mesh: TetMesh, **kwargs: Any) -> meshio.Mesh:
    # A new object with copies of the arrays for every writer (meshio may modify them).
    return meshio.Mesh(
        np.array(mesh.points, dtype=np.float64),
        [("tetra", np.array(mesh.tets, dtype=np.int64))],
        **kwargs,
    )


def _labelled_mesh(
    mesh: TetMesh, fmt: str, materials: MaterialTable | None, stimulation: Stimulation | None
) -> tuple[meshio.Mesh, dict[str, Any]]:
    """A fresh meshio mesh with the cell data of :func:`_cell_data`, and the file's metadata."""
    m = _fresh_meshio_mesh(mesh, cell_data=_cell_data(mesh, materials))
    return m, file_metadata(mesh, fmt, materials, stimulation)


def _append_xml_comment(path: Path, meta: dict[str, Any]) -> None:
    # A comment after the root element is well-formed XML (the "Misc" production).
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(f"\n<!-- {METADATA_TAG} {metadata_json(meta)} -->\n")


def _read_tail(path: Path) -> str:
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        fh.seek(max(0, size - _TAIL_BYTES))
        return fh.read().decode("utf-8", errors="replace")


def _xml_metadata(path: Path) -> dict[str, Any] | None:
    found = _XML_META.findall(_read_tail(path))
    if not found:
        return None
    try:
        return json.loads(found[-1])
    except json.JSONDecodeError:
        logger.warning("%s: unreadable %s comment ignored", path, METADATA_TAG)
        return None


def _to_tetmesh(m: Any, path: Path, meta: dict[str, Any] | None) -> TetMesh:
    """TetMesh from a meshio mesh with a ``label`` cell-data array (or a known alias)."""
    blocks = [i for i, c in enumerate(m.cells) if c.type == "tetra"]
    others = sorted({c.type for c in m.cells if c.type != "tetra"})
    if others:
        logger.warning("%s: cells of type %s ignored (only tetra is read)", path, others)
    if not blocks:
        raise ReadError(f"{path}: no tetrahedra found, expected a volume mesh")
    tets = np.concatenate([np.asarray(m.cells[i].data, dtype=np.int64) for i in blocks])
    key = next(
        (k for k in (LABEL_ARRAY, "gmsh:physical", "medit:ref", "cell_tags") if k in m.cell_data),
        None,
    )
    if key is None:
        raise ReadError(
            f"{path}: no cell data '{LABEL_ARRAY}' found; arrays present: {sorted(m.cell_data)}"
        )
    labels = np.concatenate([np.asarray(m.cell_data[key][i]).ravel() for i in blocks])
    names = label_names_from_metadata(meta)
    label_names = {
        lab: names.get(lab) or LABEL_NAMES.get(lab) or f"label_{lab}"
        for lab in np.unique(labels).astype(int).tolist()
    }
    return TetMesh(
        points=np.asarray(m.points, dtype=np.float64)[:, :3],
        tets=tets,
        labels=labels.astype(np.int32),
        label_names=label_names,
    )


# ---------------------------------------------------------------------------------------
# VTU

_VTU_COMPRESSION = ("zlib", "lzma", None)


def write_vtu(
    path: Path,
    mesh: TetMesh,
    *,
    materials: MaterialTable | None = None,
    stimulation: Stimulation | None = None,
    binary: bool = True,
    compression: str | None = "zlib",
) -> None:
    """Write ``mesh`` as VTK XML unstructured grid (``.vtu``) with cell data ``label``.

    The file is written to a temporary name, then renamed. ``materials`` adds cell data
    ``conductivity_S_per_m`` and ``resistivity_ohm_m``; it and ``stimulation`` are recorded
    in the metadata comment.

    Parameters
    ----------
    binary : bool
        Base64-encoded binary arrays (default) instead of ASCII.
    compression : {"zlib", "lzma", None}
        Compression of binary arrays.
    """
    check_flag("binary", binary)
    check_choice("compression", compression, _VTU_COMPRESSION)
    m, meta = _labelled_mesh(mesh, "vtu", materials, stimulation)
    with atomic_file(path) as tmp:
        meshio.vtu.write(str(tmp), m, binary=binary, compression=compression if binary else None)
        _append_xml_comment(tmp, meta)


def read_vtu(path: Path) -> TetMesh:
    """Read a ``.vtu`` file with a ``label`` cell-data array into a :class:`TetMesh`."""
    return _to_tetmesh(meshio.vtu.read(str(path)), path, _xml_metadata(path))


# ---------------------------------------------------------------------------------------
# XDMF + HDF5

_XDMF_COMPRESSION = ("gzip", None)


def write_xdmf(
    path: Path,
    mesh: TetMesh,
    *,
    materials: MaterialTable | None = None,
    stimulation: Stimulation | None = None,
    compression: str | None = "gzip",
) -> None:
    """Write ``mesh`` as XDMF 3 with its arrays in an HDF5 file beside it.

    ``model.xdmf`` gets ``model.h5`` in the same directory (an existing one is replaced).
    The grid is named ``"Grid"``, the cell data ``label`` (int32), plus
    ``conductivity_S_per_m`` and ``resistivity_ohm_m`` with materials.

    Both files are written in a temporary folder beside ``path`` and moved into place, the
    ``.h5`` first. ``materials`` and ``stimulation`` are recorded in the metadata (XML
    comment and HDF5 root attributes).

    Parameters
    ----------
    compression : {"gzip", None}
        HDF5 dataset compression (gzip level 4, as meshio).
    """
    check_choice("compression", compression, _XDMF_COMPRESSION)
    m, meta = _labelled_mesh(mesh, "xdmf", materials, stimulation)
    path = Path(path)
    # meshio writes the HDF5 file beside the XDMF one, under the name staged for it.
    with staged_files(path.with_suffix(".h5"), path) as (h5_tmp, xdmf_tmp):
        meshio.xdmf.write(str(xdmf_tmp), m, data_format="HDF", compression=compression)
        with h5py.File(h5_tmp, "a") as h5:
            h5.attrs["cimodel_version"] = meta["cimodel_version"]
            h5.attrs[METADATA_TAG] = json.dumps(meta)
        _append_xml_comment(xdmf_tmp, meta)


def read_xdmf(path: Path) -> TetMesh:
    """Read an XDMF (+ HDF5) file with a ``label`` cell-data array into a :class:`TetMesh`."""
    return _to_tetmesh(meshio.xdmf.read(str(path)), path, _xml_metadata(path))


# ---------------------------------------------------------------------------------------
# Abaqus / CalculiX .inp


def write_inp(
    path: Path,
    mesh: TetMesh,
    *,
    materials: MaterialTable | None = None,
    stimulation: Stimulation | None = None,
    float_fmt: str = ".16e",
) -> None:
    """Write ``mesh`` as an Abaqus input file: ``C3D4`` elements, one ``*ELSET`` per label.

    Node and element numbers are 1-based (``k + 1``). The metadata is appended as comment
    lines ``**cimodel-metadata:<json chunk>`` (at most 80 characters each).

    The file is written to a temporary name, then renamed. ``materials`` and
    ``stimulation`` are recorded in the metadata comment (no ``*MATERIAL`` cards are written).

    Parameters
    ----------
    float_fmt : str
        Format of coordinates; the default ``".16e"`` (17 significant digits) round-trips
        float64 exactly.
    """
    try:
        format(1.0 / 3.0, float_fmt)
        f"%{float_fmt}" % (1.0 / 3.0)  # the cards are %-formatted
    except (ValueError, TypeError):
        raise ExportError(
            f"float_fmt: expected a float format such as '.16e', got {float_fmt!r}"
        ) from None
    sets = {
        mesh.label_names[lab]: [np.nonzero(mesh.labels == lab)[0]]
        for lab in np.unique(mesh.labels).tolist()
    }
    bad = [n for n in sets if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", n)]
    if bad:
        raise ExportError(f"inp: label names {bad} are not valid Abaqus set names")
    text = metadata_json(file_metadata(mesh, "inp", materials, stimulation))
    with atomic_file(path) as tmp:
        with open(tmp, "w", encoding="ascii") as fh:
            _write_abaqus(fh, mesh.points, mesh.tets, sets, float_fmt)
            fh.write(f"** written by cimodel v{__version__}\n")
            for i in range(0, len(text), _INP_CHUNK):
                fh.write(f"{_INP_PREFIX}{text[i : i + _INP_CHUNK]}\n")


def _write_abaqus(fh, points: np.ndarray, tets: np.ndarray, sets: dict[str, list[np.ndarray]],
                  float_fmt: str) -> None:
    """The cards of meshio's Abaqus writer (``*NODE``, ``*ELEMENT, TYPE=C3D4``, ``*ELSET``
    with 8 numbers a line), byte for byte but for the heading, each block formatted at once:
    meshio formats row by row in Python (1.2 s of the mean patient's 360,000 tetrahedra,
    against 0.3 s)."""
    fh.write(f"*HEADING\nAbaqus DataFile Version 6.14\nwritten by cimodel v{__version__}\n*NODE\n")
    nodes = np.column_stack([np.arange(1, len(points) + 1), points]).ravel().tolist()
    fh.write((f"%d, %{float_fmt}, %{float_fmt}, %{float_fmt}\n" * len(points)) % tuple(nodes))
    fh.write("*ELEMENT, TYPE=C3D4\n")
    cells = np.column_stack([np.arange(1, len(tets) + 1), tets + 1]).ravel().tolist()
    fh.write(("%d,%d,%d,%d,%d\n" * len(tets)) % tuple(cells))
    for name, (ids,) in sets.items():
        if len(ids):
            lines = [",".join(map(str, chunk)) for chunk in np.array_split(ids + 1, range(8, len(ids), 8))]
            fh.write(f"*ELSET, ELSET={name}\n" + ",\n".join(lines) + "\n")


def _inp_metadata(path: Path) -> dict[str, Any] | None:
    lines = [
        ln[len(_INP_PREFIX) :] for ln in _read_tail(path).splitlines() if ln.startswith(_INP_PREFIX)
    ]
    if not lines:
        return None
    try:
        return json.loads("".join(lines))
    except json.JSONDecodeError:
        logger.warning("%s: unreadable %s comment ignored", path, METADATA_TAG)
        return None


def read_inp(path: Path) -> TetMesh:
    """Read an Abaqus ``.inp`` file into a :class:`TetMesh`; labels from the element sets.

    Set names are matched (case-insensitively, as Abaqus does) to the label names recorded
    in the file's metadata, else to :data:`LABEL_NAMES`; unknown names get new ids from 100
    up. Every tetrahedron must be in exactly one set.
    """
    m = meshio.abaqus.read(str(path))
    meta = _inp_metadata(path)
    blocks = [i for i, c in enumerate(m.cells) if c.type == "tetra"]
    if not blocks:
        raise ReadError(f"{path}: no tetrahedra (C3D4) found, expected a volume mesh")
    others = sorted({c.type for c in m.cells if c.type != "tetra"})
    if others:
        logger.warning("%s: cells of type %s ignored (only tetra is read)", path, others)
    offsets = np.cumsum([0] + [len(m.cells[i].data) for i in blocks])
    tets = np.concatenate([np.asarray(m.cells[i].data, dtype=np.int64) for i in blocks])

    known = {v.lower(): k for k, v in LABEL_NAMES.items()}
    known.update({v.lower(): k for k, v in label_names_from_metadata(meta).items()})
    labels = np.zeros(len(tets), dtype=np.int32)
    label_names: dict[int, str] = {}
    next_id = 100
    for name, per_block in m.cell_sets.items():
        idx = [
            np.asarray(per_block[i], dtype=np.int64) + offsets[j]
            for j, i in enumerate(blocks)
            if i < len(per_block) and len(per_block[i])
        ]
        if not idx:
            continue
        if name.lower() in known:
            lab = known[name.lower()]
        else:
            while next_id in label_names or next_id in known.values():
                next_id += 1
            lab = next_id
            logger.warning("%s: element set %r is not a known label; given id %d", path, name, lab)
        sel = np.concatenate(idx)
        if np.any(labels[sel] != 0):
            raise ReadError(f"{path}: element set {name!r} overlaps another set")
        labels[sel] = lab
        label_names[lab] = name
    if np.any(labels == 0):
        raise ReadError(
            f"{path}: {int(np.count_nonzero(labels == 0))} tetrahedra are in no element set; "
            "expected one set per label"
        )
    return TetMesh(
        points=np.asarray(m.points, dtype=np.float64),
        tets=tets,
        labels=labels,
        label_names=label_names,
    )


register_format(
    "vtu",
    [".vtu"],
    write_vtu,
    read_vtu,
    description="VTK XML unstructured grid (ParaView), cell data 'label'",
)
register_format(
    "xdmf",
    [".xdmf", ".xmf"],
    write_xdmf,
    read_xdmf,
    description="XDMF 3 + HDF5 (FEniCS/dolfinx), cell data 'label'",
)
register_format(
    "inp",
    [".inp"],
    write_inp,
    read_inp,
    description="Abaqus/CalculiX input, C3D4 elements, one *ELSET per label",
)
