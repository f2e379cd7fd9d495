"""The exception hierarchy of cimodel.

Every error the library raises on bad input is a :class:`CimodelError`, so a caller (the
CLI, a batch runner) can catch one type. Messages name the parameter, what was expected and
what was given. Code that reacts to a failure (the pipeline's retries) catches a subclass,
never a message text: the subclasses below are the failures the pipeline reacts to.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "CimodelError",
    "ConfigError",
    "FolderBusyError",
    "ResourceError",
    "GeometryError",
    "ShapeModelError",
    "InsertionError",
    "MeshingError",
    "DuctTooNarrowError",
    "QualityError",
    "RoundWindowPlaneError",
    "IntersectionError",
    "ExportError",
    "FormatError",
    "ReadError",
    "WriteError",
]


class CimodelError(Exception):
    """Base class of every cimodel error."""


class ConfigError(CimodelError, ValueError):
    """A parameter or configuration value is out of its valid range or of the wrong kind."""


class FolderBusyError(ConfigError):
    """Another cimodel run holds the lock of the output folder (:func:`cimodel._files.folder_lock`)."""


class ResourceError(ConfigError):
    """A valid request that would not fit this machine (memory, disk): refused before it
    starts, with the estimate and the limit (:func:`cimodel._resources.check_fits`)."""


class GeometryError(CimodelError):
    """A geometric construction failed (self-intersection, degenerate input, ...)."""


class ShapeModelError(CimodelError, ValueError):
    """A shape-model operation got incompatible input (weights, shapes, files)."""


class InsertionError(CimodelError):
    """The electrode insertion or placement could not be done as requested."""


class MeshingError(CimodelError):
    """Volume or surface meshing failed or missed its quality thresholds."""


class DuctTooNarrowError(InsertionError):
    """The scala tympani is too narrow for the array: a rod node overlaps the wall after
    repositioning, even with the thinnest fluid film between array and wall.

    Attributes
    ----------
    nodes : tuple of int
        The rod nodes (indices into the trajectory, tip first) left overlapping the wall.
    """

    def __init__(self, message: str, nodes: tuple[int, ...] = ()) -> None:
        super().__init__(message)
        self.nodes = tuple(int(i) for i in nodes)

    def __reduce__(self):
        return type(self), (str(self), self.nodes)


class QualityError(MeshingError):
    """The tetrahedra miss their quality thresholds after every optimiser (the pipeline
    meshes once more with the wall remeshed finer where they failed).

    Attributes
    ----------
    where : (k, 3) float64, mm
        Centroids of the tetrahedra below the minimum threshold (the worst 50 at most), or
        of the worst 50 if only the mean or the 1st percentile is missed; ``(0, 3)`` if
        unknown.
    """

    def __init__(self, message: str, where=None) -> None:
        super().__init__(message)
        self.where = np.zeros((0, 3)) if where is None else np.asarray(where, dtype=np.float64).reshape(-1, 3)

    def __reduce__(self):
        return type(self), (str(self), self.where)


class RoundWindowPlaneError(MeshingError):
    """A carrier triangle lies in the round-window plane after snapping, which would leave a
    ring of the mesh in that plane (the pipeline moves the array and meshes again)."""


class IntersectionError(MeshingError):
    """Surfaces of the model cross each other or themselves (two turns in contact, an array
    folding on itself, an array through the wall).

    Attributes
    ----------
    kinds : dict of str to int
        Pairs of intersecting triangles by the bodies on either side of them, e.g.
        ``{"silicone|cochlea (itself)": 3}``.
    """

    def __init__(self, message: str, kinds: dict[str, int] | None = None) -> None:
        super().__init__(message)
        self.kinds = dict(kinds or {})

    def __reduce__(self):
        return type(self), (str(self), self.kinds)


class ExportError(CimodelError, ValueError):
    """A file could not be written or read in the requested format."""


class FormatError(ExportError):
    """No registered format has the given name or file-name ending, or the format does not
    fit the request (a read-only format to write, an option it does not have)."""


class ReadError(ExportError):
    """A file is missing or cannot be read as its format (not that format, inconsistent)."""


class WriteError(ExportError):
    """A file could not be written (a folder in its place, a failure of the library or the
    operating system)."""
