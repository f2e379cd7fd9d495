"""Fibre files: VTK polylines (.vtp) and a per-fibre table (.csv), with readers.

VTP
    One polyline cell per fibre through its compartment nodes. Point data: ``fiber_id``,
    ``compartment`` (node index along the fibre, 0 on the organ of Corti) and ``cf_hz``.
    Cell data: ``fiber_id``, ``oc_fraction``, ``angle_deg``, ``cf_hz``, ``length_mm``,
    ``compartment_length_mm`` and ``middle`` (the middle construction point). Field data:
    ``cimodel_fibers`` (the format version) and ``metadata`` (JSON). Written by VTK's XML
    writer (through pyvista), binary, so the float64 coordinates survive exactly.
CSV
    One row per fibre: ``fiber_id, oc_fraction, angle_deg, cf_hz, length_mm, compartments,
    compartment_length_mm, start_x … z, middle_x … z, end_x … z`` (mm, degrees, Hz), with
    17 significant digits. Two comment lines come first: the format and version, and the
    metadata as JSON. The nodes are not stored: :func:`read_fibers_csv` samples them again
    from the three construction points and the node count, which gives the same nodes.

Every writer writes to a temporary file in the target folder, then renames it.
"""

from __future__ import annotations

import csv
import io as _io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_file
from .._json import dumps
from .._version import __version__
from ..errors import CimodelError, ExportError
from ..geometry.vtk_objects import pyvista
from .fibers import FiberBundle, sample_fiber

__all__ = ["read_fibers_csv", "read_fibers_vtp", "write_fibers_csv", "write_fibers_vtp"]

#: Version of the layout of both file kinds.
FORMAT_VERSION = 1

_CELL_SCALARS = ("oc_fraction", "angle_deg", "cf_hz", "length_mm", "compartment_length_mm")
_CSV_COLUMNS = (
    ["fiber_id", "oc_fraction", "angle_deg", "cf_hz", "length_mm", "compartments",
     "compartment_length_mm"]
    + [f"{p}_{c}" for p in ("start", "middle", "end") for c in "xyz"]
)


def _check_bundle(bundle: object) -> FiberBundle:
    if not isinstance(bundle, FiberBundle):
        raise ExportError(f"bundle: expected a FiberBundle, got {type(bundle).__name__}")
    return bundle


def _check_suffix(path: str | os.PathLike, suffix: str) -> Path:
    p = Path(path)
    if p.suffix.lower() != suffix:
        raise ExportError(f"path: expected a file name ending in {suffix}, got {str(p)!r}")
    return p


def _metadata_json(bundle: FiberBundle) -> str:
    return dumps(dict(bundle.metadata), default=str, sort_keys=True)


# --------------------------------------------------------------------------- VTP
def write_fibers_vtp(path: str | os.PathLike, bundle: FiberBundle) -> Path:
    """Write the fibres as VTK polylines (XML PolyData, binary).

    Parameters
    ----------
    path : str or os.PathLike
        The file, ending in ``.vtp``; missing folders are created.
    bundle : FiberBundle
        The fibres.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ExportError
        If the extension is not ``.vtp`` or ``bundle`` is not a FiberBundle.
    """
    p = _check_suffix(path, ".vtp")
    b = _check_bundle(bundle)
    pv = pyvista()
    n = b.n_nodes
    pts = np.concatenate([b.points[i, : n[i]] for i in range(b.count)])
    offsets = np.concatenate(([0], np.cumsum(n)))
    lines = np.concatenate(
        [np.concatenate(([n[i]], np.arange(offsets[i], offsets[i + 1]))) for i in range(b.count)]
    ).astype(np.int64)
    mesh = pv.PolyData(pts, lines=lines)
    fid = np.repeat(np.arange(b.count, dtype=np.int64), n)
    mesh.point_data["fiber_id"] = fid
    mesh.point_data["compartment"] = np.concatenate([np.arange(k, dtype=np.int64) for k in n])
    mesh.point_data["cf_hz"] = b.cf_hz[fid]
    mesh.cell_data["fiber_id"] = np.arange(b.count, dtype=np.int64)
    for name in _CELL_SCALARS:
        mesh.cell_data[name] = getattr(b, name)
    mesh.cell_data["middle"] = b.middle
    mesh.field_data["cimodel_fibers"] = np.array([FORMAT_VERSION], dtype=np.int64)
    mesh.field_data["metadata"] = np.array([_metadata_json(b)])
    with atomic_file(p) as tmp:
        mesh.save(str(tmp), binary=True)
    return p


def read_fibers_vtp(path: str | os.PathLike) -> FiberBundle:
    """Read fibres written by :func:`write_fibers_vtp`.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.vtp`` file.

    Returns
    -------
    FiberBundle

    Raises
    ------
    ExportError
        If the file is missing, unreadable or lacks the fibre arrays.
    """
    p = _check_suffix(path, ".vtp")
    if not p.is_file():
        raise ExportError(f"path: no file at {str(p)!r}")
    pv = pyvista()
    try:
        mesh = pv.read(str(p))
    except Exception as exc:  # VTK raises several kinds
        raise ExportError(f"{str(p)!r}: could not be read as VTK PolyData ({exc})") from exc
    missing = [k for k in ("fiber_id", *_CELL_SCALARS, "middle") if k not in mesh.cell_data]
    if "cimodel_fibers" not in mesh.field_data or missing:
        raise ExportError(
            f"{str(p)!r}: not a cimodel fibre file (missing cell arrays {missing} or the "
            "'cimodel_fibers' field)"
        )
    lines = np.asarray(mesh.lines, dtype=np.int64)
    cells, i = [], 0
    while i < len(lines):
        k = int(lines[i])
        cells.append(lines[i + 1 : i + 1 + k])
        i += k + 1
    order = np.argsort(np.asarray(mesh.cell_data["fiber_id"]), kind="stable")
    cells = [cells[j] for j in order]
    pts = np.asarray(mesh.points, dtype=np.float64)
    n_nodes = np.array([len(c) for c in cells], dtype=np.int64)
    points = np.full((len(cells), int(n_nodes.max(initial=0)), 3), np.nan)
    for j, c in enumerate(cells):
        points[j, : len(c)] = pts[c]
    meta: dict[str, Any] = {}
    if "metadata" in mesh.field_data:
        try:
            meta = json.loads(str(np.asarray(mesh.field_data["metadata"]).ravel()[0]))
        except (ValueError, IndexError):
            meta = {}

    def cell(name: str) -> np.ndarray:
        return np.asarray(mesh.cell_data[name], dtype=np.float64)[order]

    return FiberBundle(
        points=points,
        n_nodes=n_nodes,
        start=points[:, 0],
        middle=cell("middle"),
        end=points[np.arange(len(cells)), n_nodes - 1],
        **{name: cell(name) for name in _CELL_SCALARS},
        metadata=meta,
    )


# --------------------------------------------------------------------------- CSV
def write_fibers_csv(path: str | os.PathLike, bundle: FiberBundle) -> Path:
    """Write one row per fibre: position, angle, frequency, lengths and construction points.

    Parameters
    ----------
    path : str or os.PathLike
        The file, ending in ``.csv``; missing folders are created.
    bundle : FiberBundle
        The fibres.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ExportError
        If the extension is not ``.csv`` or ``bundle`` is not a FiberBundle.
    """
    p = _check_suffix(path, ".csv")
    b = _check_bundle(bundle)
    buf = _io.StringIO()
    buf.write(f"# cimodel nerve fibres, format {FORMAT_VERSION}, cimodel {__version__}; "
              "mm, degrees, Hz; one row per fibre\n")
    buf.write(f"# metadata: {_metadata_json(b)}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_CSV_COLUMNS)

    def g(v: float) -> str:
        return format(float(v), ".17g")

    for i in range(b.count):
        row = [str(i), g(b.oc_fraction[i]), g(b.angle_deg[i]), g(b.cf_hz[i]), g(b.length_mm[i]),
               str(int(b.n_nodes[i])), g(b.compartment_length_mm[i])]
        row += [g(v) for pt in (b.start[i], b.middle[i], b.end[i]) for v in pt]
        w.writerow(row)
    with atomic_file(p) as tmp:
        tmp.write_text(buf.getvalue(), encoding="utf-8")
    return p


def read_fibers_csv(path: str | os.PathLike) -> FiberBundle:
    """Read a fibre table written by :func:`write_fibers_csv` and rebuild the nodes.

    The nodes are sampled again along each fibre's B-spline through its start, middle and
    end with the stored node count (:func:`cimodel.fibers.sample_fiber`).

    Parameters
    ----------
    path : str or os.PathLike
        A ``.csv`` file.

    Returns
    -------
    FiberBundle

    Raises
    ------
    ExportError
        If the file is missing, has other columns or holds values that are not numbers.
    """
    p = _check_suffix(path, ".csv")
    if not p.is_file():
        raise ExportError(f"path: no file at {str(p)!r}")
    meta: dict[str, Any] = {}
    data_lines = []
    for line in p.read_text(encoding="utf-8").splitlines():
        if line.startswith("# metadata:"):
            try:
                meta = json.loads(line[len("# metadata:"):])
            except ValueError:
                meta = {}
        elif line.strip() and not line.startswith("#"):
            data_lines.append(line)
    parsed = list(csv.reader(data_lines))
    header, rows = (parsed[0], parsed[1:]) if parsed else (None, [])
    if header != _CSV_COLUMNS:
        raise ExportError(f"{str(p)!r}: expected the columns {_CSV_COLUMNS}, got {header}")
    if not rows:
        raise ExportError(f"{str(p)!r}: no fibre rows")
    try:
        table = np.array([[float(v) for v in r] for r in rows], dtype=np.float64)
    except ValueError as exc:
        raise ExportError(f"{str(p)!r}: a value is not a number ({exc})") from exc
    if table.shape[1] != len(_CSV_COLUMNS):
        raise ExportError(f"{str(p)!r}: expected {len(_CSV_COLUMNS)} values per row")
    table = table[np.argsort(table[:, 0], kind="stable")]
    col = {name: table[:, j] for j, name in enumerate(_CSV_COLUMNS)}
    xyz = {k: table[:, 7 + 3 * j : 10 + 3 * j] for j, k in enumerate(("start", "middle", "end"))}
    n_nodes = col["compartments"].astype(np.int64)
    config = meta.get("config") if isinstance(meta.get("config"), dict) else {}
    param = config.get("parametrization", "chord_length")
    points = np.full((len(table), int(n_nodes.max()), 3), np.nan)
    try:
        for i in range(len(table)):
            nodes, _ = sample_fiber(xyz["start"][i], xyz["middle"][i], xyz["end"][i],
                                    n_nodes=int(n_nodes[i]), parametrization=param)
            points[i, : n_nodes[i]] = nodes
    except CimodelError as exc:
        raise ExportError(f"{str(p)!r}: fibre {i} cannot be rebuilt ({exc})") from exc
    return FiberBundle(
        points=points,
        n_nodes=n_nodes,
        start=xyz["start"],
        middle=xyz["middle"],
        end=xyz["end"],
        **{name: col[name] for name in _CELL_SCALARS},
        metadata=meta,
    )
