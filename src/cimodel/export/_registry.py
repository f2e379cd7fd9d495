"""The format registry: each format module registers a writer and a reader on import.

Modelled on meshio's registry (``register_format("abaqus", [".inp"], read, {...})``):
:func:`write` and :func:`read` dispatch on an explicit format name or on the file
extension, and an unknown name raises :class:`ExportError` listing the valid ones.

Also holds the helpers every writer shares: :func:`staging_dir` (a temporary folder in the
target directory for formats of several files; single files go through
:func:`cimodel._files.atomic_file`, so that a failed write leaves no half-written file), and :func:`file_metadata` (the provenance record each file
carries: cimodel version, label names, materials and stimulation).
"""

from __future__ import annotations

import inspect
import json
import logging
import shutil
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from types import MappingProxyType
from typing import Any, Callable, Iterator, Mapping

from .._version import __version__
from ..errors import CimodelError, ExportError
from ..materials.tables import MaterialTable, Stimulation
from ..volume.mesh import TetMesh

__all__ = [
    "Format",
    "register_format",
    "deregister_format",
    "formats",
    "format_for_path",
    "write",
    "read",
    "staging_dir",
    "file_metadata",
    "metadata_json",
]

logger = logging.getLogger(__name__)

#: ``writer(path, mesh, *, materials, stimulation, **options) -> None``; writes ``path``.
Writer = Callable[..., None]
#: ``reader(path) -> TetMesh``.
Reader = Callable[[Path], TetMesh]

#: Identifies the metadata record in every written file.
METADATA_TAG = "cimodel-metadata"


@dataclass(frozen=True)
class Format:
    """A registered file format.

    Attributes
    ----------
    name : str
        Format name used by ``write(..., format=name)``.
    extensions : tuple of str
        File-name endings that select this format (with the leading dot, lower case).
    writer : callable or None
        ``writer(path, mesh, *, materials, stimulation, **options)``.
    reader : callable or None
        ``reader(path) -> TetMesh``.
    description : str
        One line for help texts.
    """

    name: str
    extensions: tuple[str, ...]
    writer: Writer | None
    reader: Reader | None
    description: str = ""

    @property
    def options(self) -> tuple[str, ...]:
        """Names of the writer's format options (keyword arguments beyond the common ones)."""
        if self.writer is None:
            return ()
        skip = {"path", "mesh", "materials", "stimulation"}
        return tuple(
            p.name
            for p in inspect.signature(self.writer).parameters.values()
            if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name not in skip
        )


_formats: dict[str, Format] = {}


def register_format(
    name: str,
    extensions: list[str] | tuple[str, ...],
    writer: Writer | None,
    reader: Reader | None,
    *,
    description: str = "",
    overwrite: bool = False,
) -> Format:
    """Register a file format.

    Parameters
    ----------
    name : str
        Unique format name (for example ``"vtu"``).
    extensions : sequence of str
        File-name endings, for example ``[".vtu"]``; compared case-insensitively, the
        longest matching ending wins (``".materials.json"`` before ``".json"``).
    writer : callable or None
        ``writer(path, mesh, *, materials, stimulation, **options) -> None``. It must write
        ``path`` completely or not at all (see :func:`~cimodel._files.atomic_file`), and record
        :func:`file_metadata` in the file.
    reader : callable or None
        ``reader(path) -> TetMesh``.
    description : str
        One line for help texts.
    overwrite : bool
        Replace an existing registration of ``name`` instead of raising.

    Returns
    -------
    Format

    Raises
    ------
    ExportError
        If ``name`` is already registered and ``overwrite`` is false, or the arguments are
        malformed.
    """
    if not isinstance(name, str) or not name:
        raise ExportError(f"name: expected a non-empty string, got {name!r}")
    if name in _formats and not overwrite:
        raise ExportError(f"name: format '{name}' is already registered")
    exts = tuple(str(e).lower() for e in extensions)
    bad = [e for e in exts if not e.startswith(".") or len(e) < 2]
    if bad:
        raise ExportError(f"extensions: expected endings like '.vtu', got {bad}")
    if writer is None and reader is None:
        raise ExportError(f"format '{name}': expected a writer, a reader or both, got neither")
    for role, fn in (("writer", writer), ("reader", reader)):
        if fn is not None and not callable(fn):
            raise ExportError(f"{role}: expected a callable, got {fn!r}")
    fmt = Format(name, exts, writer, reader, description)
    _formats[name] = fmt
    logger.debug("registered format %s %s", name, exts)
    return fmt


def deregister_format(name: str) -> None:
    """Remove a registered format (raises :class:`ExportError` if it is unknown)."""
    _lookup(name)
    del _formats[name]


def formats() -> Mapping[str, Format]:
    """Read-only view of the registered formats, by name (for CLI ``choices=``)."""
    return MappingProxyType(dict(sorted(_formats.items())))


def _lookup(name: str) -> Format:
    try:
        return _formats[name]
    except (KeyError, TypeError):
        raise ExportError(f"Unknown format {name!r}. Pick one of {sorted(_formats)}") from None


def format_for_path(path: str | PathLike[str]) -> str:
    """Name of the format whose extension matches ``path`` (longest ending wins).

    Raises
    ------
    ExportError
        If no registered extension matches; the message lists the known ones.
    """
    fname = Path(path).name.lower()
    best: tuple[int, str] | None = None
    for fmt in _formats.values():
        for ext in fmt.extensions:
            if (
                fname.endswith(ext)
                and len(fname) > len(ext)
                and (best is None or len(ext) > best[0])
            ):
                best = (len(ext), fmt.name)
    if best is None:
        known = sorted({e for f in _formats.values() for e in f.extensions})
        raise ExportError(
            f"path: cannot infer the format of {str(path)!r} from its extension; "
            f"known extensions are {known} (or pass format= one of {sorted(_formats)})"
        )
    return best[1]


def _resolve(path: Any, format: str | None) -> tuple[Path, Format]:
    if not isinstance(path, (str, PathLike)):
        raise TypeError(f"path: expected a str or path-like, got {type(path).__name__}")
    p = Path(path)
    name = format_for_path(p) if format is None else format
    if isinstance(name, str):
        name = name.lower().lstrip(".")
    return p, _lookup(name)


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
        The labelled tetrahedral mesh.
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
        The written file.

    Raises
    ------
    ExportError
        Unknown format (the message lists the valid ones), unknown option, missing output
        directory, or a failure of the underlying library.
    ConfigError
        If ``materials`` does not cover the labels of the mesh.
    """
    p, fmt = _resolve(path, format)
    if not isinstance(mesh, TetMesh):
        raise TypeError(f"mesh: expected a TetMesh, got {type(mesh).__name__}")
    if materials is not None and not isinstance(materials, MaterialTable):
        raise TypeError(f"materials: expected a MaterialTable, got {type(materials).__name__}")
    if stimulation is not None and not isinstance(stimulation, Stimulation):
        raise TypeError(f"stimulation: expected a Stimulation, got {type(stimulation).__name__}")
    if fmt.writer is None:
        raise ExportError(f"format '{fmt.name}' cannot be written; it is read-only")
    unknown = sorted(set(opts) - set(fmt.options))
    if unknown:
        raise ExportError(
            f"format '{fmt.name}' has no option(s) {unknown}; valid options are {list(fmt.options)}"
        )
    if p.is_dir():
        raise ExportError(f"path: {str(p)!r} is a directory, expected a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ExportError(f"path: the directory {str(parent)!r} does not exist")
    if materials is not None:
        used = sorted(set(mesh.labels.tolist()))
        materials.check_covers((mesh.label_names[i] for i in used), name="materials")
    t0 = time.perf_counter()
    try:
        fmt.writer(p, mesh, materials=materials, stimulation=stimulation, **opts)
    except CimodelError:
        raise
    except Exception as exc:  # library failures (gmsh, meshio, h5py, OS errors)
        raise ExportError(f"writing {str(p)!r} as '{fmt.name}' failed: {exc}") from exc
    logger.info(
        "wrote %s (%s, %d points, %d tets) in %.2f s",
        p,
        fmt.name,
        len(mesh.points),
        len(mesh.tets),
        time.perf_counter() - t0,
    )
    return p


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
        Unknown or write-only format, missing file, or a file that holds no labelled
        tetrahedra.
    """
    p, fmt = _resolve(path, format)
    if fmt.reader is None:
        readable = sorted(n for n, f in _formats.items() if f.reader is not None)
        raise ExportError(
            f"format '{fmt.name}' cannot be read as a mesh; readable formats are {readable}"
        )
    if not p.is_file():
        raise ExportError(f"path: no such file {str(p)!r}")
    t0 = time.perf_counter()
    try:
        mesh = fmt.reader(p)
    except ExportError:
        raise
    except Exception as exc:  # includes a ConfigError from an inconsistent file
        raise ExportError(f"reading {str(p)!r} as '{fmt.name}' failed: {exc}") from exc
    logger.info("read %s (%s, %r) in %.2f s", p, fmt.name, mesh, time.perf_counter() - t0)
    return mesh


# ---------------------------------------------------------------------------------------
# Helpers shared by the writers


def _temp_name(path: Path, kind: str, suffix: str | None = None) -> Path:
    # Hidden, unique, in the target directory (same file system, so rename is atomic), and
    # ending like the target so that libraries that pick the format by extension still work.
    end = path.suffix if suffix is None else suffix
    return path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.{kind}{end}")


@contextmanager
def staging_dir(path: Path) -> Iterator[Path]:
    """Yield a temporary directory next to ``path``, removed afterwards in any case.

    For formats made of several files (XDMF + HDF5): write them into the directory under
    their final names, then move them out with :func:`os.replace`, the main file last.
    """
    tmp = _temp_name(Path(path), "dir").with_suffix("")
    tmp.mkdir()
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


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
