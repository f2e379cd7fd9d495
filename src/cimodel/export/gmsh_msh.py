"""Gmsh ``.msh`` (4.1 or 2.2), written and read through the gmsh API.

meshio is not used here: its ``.msh`` writer loses physical tags (4.1) and writes cell data
that NumPy 2 cannot read back. The file holds

* one discrete volume entity per label, tag = label id, in a physical group of dimension 3
  with the same tag, named by the label name (``"bone"``, ``"contact_3"``);
* optionally the boundary triangles: one discrete surface per pair of adjacent labels and
  per label on the outside, grouped into physical surfaces ``"<label>_boundary"`` (tag =
  label id) and ``"outer_boundary"`` (tag :data:`OUTER_BOUNDARY_TAG`, the ground of a
  monopolar stimulation); triangles are oriented outwards from the lower label id;
* node tags ``1 … n`` and tetrahedron tags ``1 … m`` in the order of the :class:`TetMesh`.
  Reading a 4.1 file restores both orders exactly. The 2.2 writer of gmsh renumbers the
  elements entity by entity, so from a 2.2 file the tetrahedra come back grouped by label
  (in their original order within a label), nodes used by no tetrahedron are dropped, and
  a triangle is repeated once per physical group it belongs to (MSH 2 has one physical tag
  per element line);
* a ``$cimodel`` section (a gmsh model attribute, skipped by other readers) with the JSON
  metadata of :func:`~cimodel.export._registry.file_metadata`.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .._files import atomic_file
from ..errors import ExportError
from ..geometry.gmsh_session import gmsh_session
from ..io.registry import ReadError
from ..materials.tables import MaterialTable, Stimulation
from ..volume.mesh import LABEL_NAMES, TetMesh
from ._registry import (
    check_flag,
    file_metadata,
    label_names_from_metadata,
    metadata_json,
    register_format,
)

__all__ = ["write_msh", "read_msh", "label_boundaries", "OUTER_BOUNDARY_TAG", "MSH_VERSIONS"]

logger = logging.getLogger(__name__)

#: Physical tag of the ``"outer_boundary"`` surface group (raised above the largest label
#: id if a label uses it).
OUTER_BOUNDARY_TAG = 1000

#: Supported ``msh_version`` values.
MSH_VERSIONS = (4.1, 2.2)

#: Name of the gmsh model attribute (file section ``$cimodel``) holding the metadata.
_ATTRIBUTE = "cimodel"
_CHUNK = 200  # characters per attribute line; gmsh splits read lines at 1023

#: gmsh element types: 4-node tetrahedron, 3-node triangle; higher-order tetrahedra.
_TET, _TRI = 4, 2
_HIGH_ORDER_TETS = {11, 29, 30, 31}

#: Outward faces of a positively oriented tetrahedron (a, b, c, d).
_TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def label_boundaries(mesh: TetMesh) -> list[tuple[int, int, np.ndarray]]:
    """Triangles between labels and on the outside of ``mesh``.

    Parameters
    ----------
    mesh : TetMesh

    Returns
    -------
    list of (a, b, faces)
        For every pair of labels ``a < b`` that touch, and for every label ``a`` on the
        outside (``b = 0``): ``faces (k, 3) int64`` (0-based nodes), oriented outwards from
        label ``a``. Sorted by ``(a, b)`` with the outside pairs ``(a, 0)`` first per ``a``.
        Faces shared by more than two tetrahedra (non-manifold input) are skipped with a
        warning.
    """
    tets, labels = mesh.tets, mesh.labels
    m = len(tets)
    if m == 0:
        return []
    faces = tets[:, _TET_FACES].reshape(-1, 3)  # (4m, 3), outward from its tetrahedron
    owner = np.repeat(labels, 4)
    key_nodes = np.sort(faces, axis=1)
    n = int(tets.max()) + 1
    if n < 2**21:  # pack three node indices into one int64 key
        key = (key_nodes[:, 0] << 42) | (key_nodes[:, 1] << 21) | key_nodes[:, 2]
        _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(key_nodes, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    count = counts[inverse]
    if np.any(count > 2):
        logger.warning(
            "%d faces are shared by more than two tetrahedra (non-manifold); skipped",
            int(np.count_nonzero(counts > 2)),
        )
    outer = np.nonzero(count == 1)[0]
    inner = np.nonzero(count == 2)[0]
    # Pair up the two sides of every interior face.
    order = inner[np.argsort(inverse[inner], kind="stable")]
    first, second = order[0::2], order[1::2]
    la, lb = owner[first], owner[second]
    differ = la != lb
    first, second, la, lb = first[differ], second[differ], la[differ], lb[differ]
    swap = la > lb
    side = np.where(swap, second, first)  # the face as seen from the lower label
    lo, hi = np.minimum(la, lb), np.maximum(la, lb)

    out: list[tuple[int, int, np.ndarray]] = []
    for a in np.unique(labels).tolist():
        sel = outer[owner[outer] == a]
        if sel.size:
            out.append((int(a), 0, faces[sel]))
        for b in np.unique(hi[lo == a]).tolist():
            out.append((int(a), int(b), faces[side[(lo == a) & (hi == b)]]))
    return out


def _check_version(msh_version: Any) -> float:
    try:
        v = float(msh_version)
    except (TypeError, ValueError):
        v = float("nan")
    if v not in MSH_VERSIONS or isinstance(msh_version, bool):
        raise ExportError(f"msh_version: expected one of {list(MSH_VERSIONS)}, got {msh_version!r}")
    return v


def write_msh(
    path: Path,
    mesh: TetMesh,
    *,
    materials: MaterialTable | None = None,
    stimulation: Stimulation | None = None,
    msh_version: float = 4.1,
    binary: bool = False,
    boundaries: bool = True,
) -> None:
    """Write ``mesh`` as a Gmsh ``.msh`` file through the gmsh API.

    Takes the arguments of :func:`cimodel.export.write`. The file is written to a temporary
    name, then renamed; ``materials`` and ``stimulation`` are recorded in the ``$cimodel``
    metadata section.

    Parameters
    ----------
    msh_version : {4.1, 2.2}
        File format version; 4.1 by default, 2.2 for older solvers (tetrahedra grouped by
        label, unused nodes dropped, see the module notes).
    binary : bool
        Binary instead of ASCII sections (smaller, faster, bit-exact coordinates).
        ASCII coordinates have 16 significant digits (relative error < 1e-15).
    boundaries : bool
        Also write the boundary triangles of every label (see :func:`label_boundaries`) as
        physical surfaces ``"<label>_boundary"`` and ``"outer_boundary"``.

    Raises
    ------
    ExportError
        On a bad option or a gmsh failure.
    """
    version = _check_version(msh_version)
    check_flag("binary", binary)
    check_flag("boundaries", boundaries)
    pts, tets, labels = mesh.points, mesh.tets, mesh.labels
    ids = np.unique(labels).tolist()
    meta = file_metadata(mesh, f"msh{version}", materials, stimulation)
    text = metadata_json(meta)

    # All nodes are stored, in order, on the first volume entity: the MSH 2 writer numbers
    # nodes entity by entity, so this keeps tag k + 1 for node k in both versions.
    node_entity = int(ids[0]) if ids else 1
    if version == 2.2:
        n_unused = len(pts) - len(np.unique(tets))
        if n_unused:
            logger.warning("msh 2.2: %d nodes used by no tetrahedron are not written", n_unused)
        if np.any(np.diff(labels) < 0):
            logger.info("msh 2.2: tetrahedra are stored grouped by label")
    pieces = label_boundaries(mesh) if boundaries else []
    outer_tag = max(OUTER_BOUNDARY_TAG, max(ids, default=0) + 1)

    with atomic_file(path, suffix=".msh") as tmp, gmsh_session("cimodel-msh-writer") as (gmsh, set_option):
        model = gmsh.model
        for s, (_a, _b, _faces) in enumerate(pieces, start=1):
            model.addDiscreteEntity(2, s)
        for lab in ids:
            bnd = [s for s, (a, b, _) in enumerate(pieces, start=1) if lab in (a, b)]
            model.addDiscreteEntity(3, int(lab), bnd)
        if not ids:
            model.addDiscreteEntity(3, node_entity)
        model.mesh.addNodes(3, node_entity, np.arange(1, len(pts) + 1), pts.ravel())
        for lab in ids:
            sel = np.nonzero(labels == lab)[0]
            model.mesh.addElementsByType(int(lab), _TET, sel + 1, (tets[sel] + 1).ravel())
        next_tag = len(tets) + 1
        for s, (_a, _b, faces) in enumerate(pieces, start=1):
            etags = np.arange(next_tag, next_tag + len(faces))
            model.mesh.addElementsByType(s, _TRI, etags, (faces + 1).ravel())
            next_tag += len(faces)
        for lab in ids:
            model.addPhysicalGroup(3, [int(lab)], int(lab), name=mesh.label_names[lab])
        if pieces:
            for lab in ids:
                surfs = [s for s, (a, b, _) in enumerate(pieces, start=1) if lab in (a, b)]
                if surfs:
                    name = f"{mesh.label_names[lab]}_boundary"
                    model.addPhysicalGroup(2, surfs, int(lab), name=name)
            outer = [s for s, (_a, b, _) in enumerate(pieces, start=1) if b == 0]
            if outer:
                model.addPhysicalGroup(2, outer, outer_tag, name="outer_boundary")
        model.setAttribute(_ATTRIBUTE, [text[i : i + _CHUNK] for i in range(0, len(text), _CHUNK)])
        set_option("Mesh.MshFileVersion", version)
        set_option("Mesh.Binary", int(binary))
        set_option("Mesh.SaveAll", 0)
        gmsh.write(str(tmp))
    logger.debug("msh %s: %d volumes, %d boundary surfaces", version, len(ids), len(pieces))


@contextmanager
def _msh_named(path: Path) -> Iterator[Path]:
    """``path``, or a link to it ending in ``.msh`` (gmsh picks its reader by extension)."""
    if path.suffix.lower() == ".msh":
        yield path
        return
    with tempfile.TemporaryDirectory() as tmp:
        link = Path(tmp) / "mesh.msh"
        try:
            os.symlink(path.resolve(), link)
        except OSError:
            shutil.copyfile(path, link)
        yield link


def read_msh(path: Path) -> TetMesh:
    """Read a ``.msh`` file (any version gmsh reads) into a :class:`TetMesh`.

    Labels are the tags of the 3-D physical groups and their names the physical names
    (for files without physical groups: the volume entity tags). Nodes and tetrahedra are
    sorted by their tags, which restores the order of a file written by :func:`write_msh`.

    Parameters
    ----------
    path : Path

    Returns
    -------
    TetMesh

    Raises
    ------
    ReadError
        If the file holds no tetrahedra, or higher-order tetrahedra.
    """
    with _msh_named(Path(path)) as src, gmsh_session("cimodel-msh-reader") as (gmsh, _):
        model = gmsh.model
        gmsh.merge(str(src))
        meta = None
        if _ATTRIBUTE in model.getAttributeNames():
            try:
                meta = json.loads("".join(model.getAttribute(_ATTRIBUTE)))
            except json.JSONDecodeError:
                logger.warning("%s: unreadable $%s section ignored", path, _ATTRIBUTE)
        node_tags, coords, _ = model.mesh.getNodes(returnParametricCoord=False)
        node_tags = np.asarray(node_tags, dtype=np.int64)
        coords = np.asarray(coords, dtype=np.float64).reshape(-1, 3)

        groups = model.getPhysicalGroups(3)
        names: dict[int, str] = {}
        entity_label: dict[int, int] = {}
        for _dim, ptag in groups:
            names[int(ptag)] = model.getPhysicalName(3, ptag)
            for ent in model.getEntitiesForPhysicalGroup(3, ptag):
                if int(ent) in entity_label:
                    logger.warning(
                        "%s: volume %d is in several physical groups; keeping label %d",
                        path,
                        ent,
                        entity_label[int(ent)],
                    )
                    continue
                entity_label[int(ent)] = int(ptag)
        etags_all, enodes_all, labels_all = [], [], []
        for _dim, ent in model.getEntities(3):
            types, etags, enodes = model.mesh.getElements(3, ent)
            for typ, et, en in zip(types, etags, enodes, strict=True):
                if typ in _HIGH_ORDER_TETS:
                    raise ReadError(
                        f"{path}: higher-order tetrahedra (gmsh type {typ}) are not supported; "
                        "expected linear 4-node tetrahedra"
                    )
                if typ != _TET:
                    logger.warning(
                        "%s: %d volume elements of gmsh type %d ignored", path, len(et), typ
                    )
                    continue
                if groups and int(ent) not in entity_label:
                    logger.warning(
                        "%s: %d tetrahedra of volume %d are in no physical group; dropped",
                        path,
                        len(et),
                        ent,
                    )
                    continue
                lab = entity_label.get(int(ent), int(ent))
                etags_all.append(np.asarray(et, dtype=np.int64))
                enodes_all.append(np.asarray(en, dtype=np.int64).reshape(-1, 4))
                labels_all.append(np.full(len(et), lab, dtype=np.int32))
    if not etags_all:
        raise ReadError(f"{path}: no tetrahedra found, expected a volume mesh")
    etags = np.concatenate(etags_all)
    order = np.argsort(etags, kind="stable")
    enodes = np.concatenate(enodes_all)[order]
    labels = np.concatenate(labels_all)[order]

    node_order = np.argsort(node_tags, kind="stable")
    sorted_tags = node_tags[node_order]
    points = coords[node_order]
    idx = np.searchsorted(sorted_tags, enodes)
    if np.any(idx >= len(sorted_tags)) or np.any(
        sorted_tags[np.minimum(idx, len(sorted_tags) - 1)] != enodes
    ):
        raise ReadError(f"{path}: tetrahedra reference undefined nodes")

    meta_names = label_names_from_metadata(meta)
    label_names = {}
    for lab in np.unique(labels).tolist():
        label_names[lab] = (
            names.get(lab) or meta_names.get(lab) or LABEL_NAMES.get(lab) or f"volume_{lab}"
        )
    if meta:
        logger.debug("%s written by cimodel %s", path, meta.get("cimodel_version"))
    return TetMesh(points=points, tets=idx, labels=labels, label_names=label_names)


register_format(
    "msh",
    [".msh"],
    write_msh,
    read_msh,
    description="Gmsh MSH 4.1 (or 2.2 with msh_version=2.2), physical groups named by label",
)
