"""The exception hierarchy of cimodel.

Every error the library raises on bad input is a :class:`CimodelError`, so a caller (the
CLI, a batch runner) can catch one type. Messages name the parameter, what was expected and
what was given.
"""

from __future__ import annotations

__all__ = [
    "CimodelError",
    "ConfigError",
    "GeometryError",
    "ShapeModelError",
    "InsertionError",
    "MeshingError",
    "ExportError",
]


class CimodelError(Exception):
    """Base class of every cimodel error."""


class ConfigError(CimodelError, ValueError):
    """A parameter or configuration value is out of its valid range or of the wrong kind."""


class GeometryError(CimodelError):
    """A geometric construction failed (self-intersection, degenerate input, ...)."""


class ShapeModelError(CimodelError, ValueError):
    """A shape-model operation got incompatible input (weights, shapes, files)."""


class InsertionError(CimodelError):
    """The electrode insertion or placement could not be done as requested."""


class MeshingError(CimodelError):
    """Volume or surface meshing failed or missed its quality thresholds."""


class ExportError(CimodelError, ValueError):
    """A file could not be written or read in the requested format."""
