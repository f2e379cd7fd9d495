"""The volume model: labelled tetrahedral mesh, quality, materials."""

from .mesh import LABEL_NAMES, TetMesh

__all__ = ["TetMesh", "LABEL_NAMES"]
