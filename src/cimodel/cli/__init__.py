"""The command line: ``cimodel …`` (a thin layer over the library)."""

from ._main import app, main

__all__ = ["app", "main"]
