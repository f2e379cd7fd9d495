"""``materials.json``: label ids, electrical properties and boundary conditions for a solver.

The mesh file carries the geometry and the label of every tetrahedron; this file says what
each label is made of and how the model is stimulated::

    {
      "format": "cimodel-materials", "format_version": 1, "cimodel_version": "0.1.0",
      "units": {"resistivity": "ohm*m", "conductivity": "S/m", "current": "A", ...},
      "material_table": {"name": "mangado2018", "description": "..."},
      "labels": {
        "bone": {"id": 1, "resistivity_ohm_m": 6.41, "conductivity_S_per_m": 0.156,
                 "source": "...", "contents": "...", "n_tets": 1234, "volume_mm3": 56.7},
        ...
      },
      "boundary_conditions": {
        "active": [{"channel": 1, "label": "contact_1", "current_A": 0.0001}],
        "return": {"type": "ground", "boundary": "outer_boundary", "potential_V": 0.0}
      }
    }

``contents`` (what the label holds, in words: ``cochlea`` says whether the vestibule's fluid
is in it) is present when given; ``n_tets`` and ``volume_mm3`` when written from a mesh; ``boundary_conditions``
is ``null`` without a stimulation. ``"outer_boundary"`` is the physical surface of that name
in the ``.msh`` export.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from .._files import atomic_file
from .._version import __version__
from ..errors import ConfigError, ExportError
from ..io.registry import ReadError, WriteError
from ..materials.tables import Material, MaterialTable, Stimulation
from ..volume.mesh import TetMesh
from ._registry import register_format

__all__ = ["MaterialsFile", "write_materials_json", "read_materials_json"]

logger = logging.getLogger(__name__)

FORMAT_NAME = "cimodel-materials"
FORMAT_VERSION = 1
_UNITS = {
    "resistivity": "ohm*m",
    "conductivity": "S/m",
    "current": "A",
    "potential": "V",
    "length": "mm",
    "volume": "mm^3",
}


@dataclass(frozen=True)
class MaterialsFile:
    """The content of a ``materials.json`` file.

    Attributes
    ----------
    label_ids : Mapping[str, int]
        Label name → label id (the ids of the mesh file).
    materials : MaterialTable
        Material of every label of ``label_ids``.
    stimulation : Stimulation or None
        Boundary conditions, if any.
    cimodel_version : str
        Version of cimodel that wrote the file.
    """

    label_ids: Mapping[str, int]
    materials: MaterialTable
    stimulation: Stimulation | None
    cimodel_version: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "label_ids", MappingProxyType(dict(self.label_ids)))


def _label_ids(mesh_or_label_ids: Any) -> tuple[dict[str, int], dict[str, dict[str, Any]]]:
    """Name → id, and per-label mesh statistics (empty without a mesh)."""
    if isinstance(mesh_or_label_ids, TetMesh):
        mesh = mesh_or_label_ids
        vols = mesh.volumes
        ids: dict[str, int] = {}
        stats: dict[str, dict[str, Any]] = {}
        for lab in np.unique(mesh.labels).tolist():
            name = mesh.label_names[lab]
            sel = mesh.labels == lab
            ids[name] = int(lab)
            stats[name] = {
                "n_tets": int(np.count_nonzero(sel)),
                "volume_mm3": float(vols[sel].sum()),
            }
        return ids, stats
    if isinstance(mesh_or_label_ids, Mapping) and mesh_or_label_ids:
        items = list(mesh_or_label_ids.items())
        try:
            if all(isinstance(k, str) for k, _ in items):
                ids = {k: int(v) for k, v in items}
            elif all(
                isinstance(k, (int, np.integer)) and not isinstance(k, bool) for k, _ in items
            ):
                ids = {str(v): int(k) for k, v in items}
            else:
                raise TypeError
        except (TypeError, ValueError):
            ids = {}
        if ids and len(set(ids.values())) == len(ids) == len(items):
            return ids, {}
    raise ConfigError(
        "mesh_or_label_ids: expected a TetMesh or a non-empty one-to-one mapping of label "
        f"names to ids (or ids to names), got {mesh_or_label_ids!r}"
    )


def write_materials_json(
    path: str | PathLike[str],
    mesh_or_label_ids: TetMesh | Mapping[str, int] | Mapping[int, str],
    materials: MaterialTable,
    stimulation: Stimulation | None = None,
    *,
    contents: Mapping[str, str] | None = None,
) -> Path:
    """Write label ids, materials and boundary conditions as JSON.

    Parameters
    ----------
    path : path-like
        Output file (written to a temporary name, then renamed).
    mesh_or_label_ids : TetMesh or Mapping
        A mesh (its labels that occur, with tetrahedron counts and volumes) or a mapping
        label name → id (or id → name).
    materials : MaterialTable
        Must cover every label.
    stimulation : Stimulation, optional
        Its contacts must be labels of the mesh.
    contents : Mapping[str, str], optional
        What a label holds, in words (``labels[name]["contents"]``), e.g. that ``cochlea``
        holds the fluid of the vestibule too.

    Returns
    -------
    Path

    Raises
    ------
    ConfigError
        If a label has no material, a stimulated contact is not a label, the label
        mapping is malformed, or ``contents`` names a label the mesh does not have.
    WriteError
        If the file cannot be written (an :class:`~cimodel.errors.ExportError`).
    """
    ids, stats = _label_ids(mesh_or_label_ids)
    if not isinstance(materials, MaterialTable):
        raise TypeError(f"materials: expected a MaterialTable, got {type(materials).__name__}")
    if stimulation is not None and not isinstance(stimulation, Stimulation):
        raise TypeError(f"stimulation: expected a Stimulation, got {type(stimulation).__name__}")
    materials.check_covers(ids, name="materials")
    unknown = sorted(set(contents or {}) - set(ids))
    if unknown:
        raise ConfigError(f"contents: expected label names of the mesh {sorted(ids)}, got {unknown}")
    if stimulation is not None:
        missing = [lab for lab in stimulation.labels if lab not in ids]
        if missing:
            raise ConfigError(
                f"stimulation: contact label(s) {missing} are not labels of the mesh "
                f"{sorted(ids, key=ids.__getitem__)}"
            )
    labels: dict[str, dict[str, Any]] = {}
    for name, lab in sorted(ids.items(), key=lambda kv: kv[1]):
        mat = materials[name]
        labels[name] = {
            "id": lab,
            "resistivity_ohm_m": mat.resistivity,
            "conductivity_S_per_m": mat.conductivity,
            "source": mat.source,
            **({"contents": str(contents[name])} if contents and name in contents else {}),
            **stats.get(name, {}),
        }
    doc = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "cimodel_version": __version__,
        "units": _UNITS,
        "material_table": {"name": materials.name, "description": materials.description},
        "labels": labels,
        "boundary_conditions": None if stimulation is None else stimulation.to_dict(),
    }
    p = Path(path)
    if not (p.parent if str(p.parent) else Path(".")).is_dir():
        raise WriteError(f"path: the directory {str(p.parent)!r} does not exist")
    try:
        with atomic_file(p) as tmp:
            tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise WriteError(f"writing {str(p)!r} failed: {exc}") from exc
    logger.info("wrote %s (%d labels, table '%s')", p, len(labels), materials.name)
    return p


def read_materials_json(path: str | PathLike[str]) -> MaterialsFile:
    """Read a file written by :func:`write_materials_json`.

    Raises
    ------
    ReadError
        If the file is missing, not JSON, or not a ``cimodel-materials`` file (an
        :class:`~cimodel.errors.ExportError`).
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReadError(f"path: no such file {str(p)!r}") from None
    except json.JSONDecodeError as exc:
        raise ReadError(f"{p}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        got = doc.get("format") if isinstance(doc, dict) else doc
        raise ReadError(f"{p}: expected format '{FORMAT_NAME}', got {got!r}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise ReadError(
            f"{p}: expected format_version {FORMAT_VERSION}, got {doc.get('format_version')!r}"
        )
    try:
        table = doc["material_table"]
        mats = {
            name: Material(
                resistivity=e["resistivity_ohm_m"],
                conductivity=e["conductivity_S_per_m"],
                source=e.get("source", ""),
            )
            for name, e in doc["labels"].items()
        }
        ids = {name: int(e["id"]) for name, e in doc["labels"].items()}
        bc = doc.get("boundary_conditions")
        return MaterialsFile(
            label_ids=ids,
            materials=MaterialTable(
                name=table["name"], materials=mats, description=table.get("description", "")
            ),
            stimulation=None if bc is None else Stimulation.from_dict(bc),
            cimodel_version=str(doc["cimodel_version"]),
        )
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ReadError(f"{p}: malformed {FORMAT_NAME} file ({exc})") from None


def _write_via_registry(
    path: Path,
    mesh: TetMesh,
    *,
    materials: MaterialTable | None = None,
    stimulation: Stimulation | None = None,
) -> None:
    if materials is None:
        raise ExportError("format 'materials.json': expected materials=, a MaterialTable, got None")
    write_materials_json(path, mesh, materials, stimulation)


register_format(
    "materials.json",
    [".materials.json", ".json"],
    _write_via_registry,
    None,
    description="label ids, resistivity/conductivity and boundary conditions (JSON)",
)
