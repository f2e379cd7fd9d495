"""Reading and writing surfaces, and the registry mechanism of every file format."""

from .registry import Format, FormatError, FormatRegistry, ReadError, WriteError
from .surfaces import SURFACE_FORMATS, read_surface, write_surface

__all__ = [
    "Format",
    "FormatError",
    "FormatRegistry",
    "ReadError",
    "WriteError",
    "SURFACE_FORMATS",
    "read_surface",
    "write_surface",
]
