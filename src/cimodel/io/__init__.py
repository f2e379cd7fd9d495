"""Reading and writing surfaces."""

from .surfaces import SURFACE_FORMATS, read_surface, write_surface

__all__ = ["SURFACE_FORMATS", "read_surface", "write_surface"]
