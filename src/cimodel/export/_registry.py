"""The registry of volume-mesh formats: each format module registers a writer and a reader
on import.

:data:`MESH_FORMATS` is a :class:`~cimodel.io.registry.FormatRegistry`, the mechanism every
kind of file of the project shares (meshio's ``register_format("abaqus", [".inp"], read,
{...})``): :func:`write` and :func:`read` dispatch on an explicit format name or on the file
extension, and an unknown name raises :class:`~cimodel.io.FormatError` (an
:class:`~cimodel.errors.ExportError`) listing the valid ones.

A mesh writer is ``writer(path, mesh, *, materials, stimulation, **options) -> None``: it
writes ``path`` completely or not at all (:func:`cimodel._files.atomic_file`, or
:func:`cimodel._files.staged_files` for formats of several files) and records
:func:`file_metadata` in the file. A reader is ``reader(path) -> TetMesh``.

Also holds the helpers the writers share: :func:`file_metadata` (the provenance record each
file carries: cimodel version, label names, materials and stimulation), :func:`metadata_json`,
:func:`label_names_from_metadata`, and :func:`check_choice` and :func:`check_flag` for the
values of format options.
"""

from __future__ import annotations

import json
import logging
from os import PathLike
from pathlib import Path
from typing import Any, Mapping, Sequence

from .._version import __version__
from ..errors import ExportError
from ..io.registry import FormatRegistry, WriteError
from ..materials.tables import MaterialTable, Stimulation
from ..volume.mesh import TetMesh

logger = logging.getLogger(__name__)

#: Identifies the metadata record in every written file.
METADATA_TAG = "cimodel-metadata"


def _check_request(path: Path, mesh: Any, options: Mapping[str, Any]) -> None:
    """The door of :func:`write`: the mesh, the shared options and the target folder."""
    materials, stimulation = options.get("materials"), options.get("stimulation")
    if not isinstance(mesh, TetMesh):
        raise TypeError(f"mesh: expected a TetMesh, got {type(mesh).__name__}")
    if materials is not None and not isinstance(materials, MaterialTable):
        raise TypeError(f"materials: expected a MaterialTable, got {type(materials).__name__}")
    if stimulation is not None and not isinstance(stimulation, Stimulation):
        raise TypeError(f"stimulation: expected a Stimulation, got {type(stimulation).__name__}")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise WriteError(f"path: the directory {str(parent)!r} does not exist")
    if materials is not None:
        used = sorted(set(mesh.labels.tolist()))
        materials.check_covers((mesh.label_names[i] for i in used), name="materials")


#: The volume-mesh formats, by name.
MESH_FORMATS = FormatRegistry(
    "mesh", shared_options=("materials", "stimulation"), check=_check_request
)

register_format = MESH_FORMATS.register
deregister_format = MESH_FORMATS.deregister
formats = MESH_FORMATS.formats
format_for_path = MESH_FORMATS.format_for_path


def write(
    path: str | PathLike[str],
    mesh: TetMesh,
    *,
    format: str | None = None,
    materials: MaterialTable | None = None,
    stimulation: Stimulation | None = None,
    **opts: Any,
) -> Path:
    """Write ``mesh`` to ``path``.

    Parameters
    ----------
    path : path-like
        Output file; its directory must exist. An existing file is replaced only once the
        new one is complete.
    mesh : TetMesh
        The labelled tetrahedral mesh: ``points`` (n, 3) float, mm; ``tets`` (m, 4) int,
        0-based; ``labels`` (m,) int.
    format : str, optional
        A name from :func:`formats` (``"msh"``, ``"vtu"``, ``"xdmf"``, ``"inp"``,
        ``"materials.json"``); inferred from the extension of ``path`` if omitted.
    materials : MaterialTable, optional
        Recorded in the file's metadata; formats with cell data also get per-cell
        ``conductivity_S_per_m`` and ``resistivity_ohm_m``. Must cover every label of the mesh.
    stimulation : Stimulation, optional
        Recorded in the file's metadata.
    **opts
        Format options (for example ``msh_version=2.2``); see ``formats()[name].options``.

    Returns
    -------
    Path
        The written file, the ``path`` given.

    Raises
    ------
    ExportError
        Unknown format (:class:`~cimodel.io.FormatError`, the message lists the valid
        ones), unknown option, missing output directory, or a failure of the underlying
        library (:class:`~cimodel.io.WriteError`).
    ConfigError
        If ``materials`` does not cover the labels of the mesh.
    TypeError
        If ``mesh``, ``materials`` or ``stimulation`` is of the wrong type.
    """
    return MESH_FORMATS.write(
        path, mesh, format, materials=materials, stimulation=stimulation, **opts
    )


def read(path: str | PathLike[str], format: str | None = None) -> TetMesh:
    """Read a labelled tetrahedral mesh.

    Parameters
    ----------
    path : path-like
        Input file.
    format : str, optional
        A readable format name; inferred from the extension of ``path`` if omitted.

    Returns
    -------
    TetMesh
        Points (mm), tetrahedra (0-based) and labels with their names.

    Raises
    ------
    ExportError
        Unknown or write-only format (:class:`~cimodel.io.FormatError`), missing file, or a
        file that holds no labelled tetrahedra (:class:`~cimodel.io.ReadError`).
    """
    return MESH_FORMATS.read(path, format)


# ---------------------------------------------------------------------------------------
# Helpers shared by the writers


def check_choice(name: str, value: Any, choices: Sequence[Any]) -> None:
    """Raise :class:`ExportError` naming option ``name`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ExportError(f"{name}: expected one of {list(choices)}, got {value!r}")


def check_flag(name: str, value: Any) -> None:
    """Raise :class:`ExportError` naming option ``name`` unless ``value`` is a bool."""
    if not isinstance(value, bool):
        raise ExportError(f"{name}: expected True or False, got {value!r}")


def file_metadata(
    mesh: TetMesh,
    fmt: str,
    materials: MaterialTable | None = None,
    stimulation: Stimulation | None = None,
) -> dict[str, Any]:
    """The provenance record a writer stores in its file.

    Returns
    -------
    dict
        ``{"writer": "cimodel", "cimodel_version", "format", "n_points", "n_tets",
        "label_names": {id: name}, "materials": {...} | None, "stimulation": {...} | None}``
    """
    return {
        "writer": "cimodel",
        "cimodel_version": __version__,
        "format": fmt,
        "n_points": int(len(mesh.points)),
        "n_tets": int(len(mesh.tets)),
        "label_names": {str(k): v for k, v in sorted(mesh.label_names.items())},
        "materials": None if materials is None else materials.to_dict(),
        "stimulation": None if stimulation is None else stimulation.to_dict(),
    }


def metadata_json(meta: Mapping[str, Any]) -> str:
    """``meta`` as one line of JSON without ``--`` (so that it fits in an XML comment)."""
    text = json.dumps(meta, separators=(",", ":"), ensure_ascii=True)
    # "--" can only occur inside JSON strings, where "\u002d" is an equivalent escape.
    return text.replace("--", "-\\u002d")


def label_names_from_metadata(meta: Mapping[str, Any] | None) -> dict[int, str]:
    """The ``label_names`` of a metadata record as ``{id: name}`` (empty if absent)."""
    if not meta or not isinstance(meta.get("label_names"), Mapping):
        return {}
    try:
        return {int(k): str(v) for k, v in meta["label_names"].items()}
    except (TypeError, ValueError):
        logger.warning("ignoring malformed label_names in the file metadata")
        return {}
