"""Pure geometry: surfaces, tetrahedral meshes, curves, frames, quality. No pipeline knowledge.

The one home of the mesh and curve primitives every stage uses: :class:`TriSurface` and
:class:`TetMesh` carry lazily cached topology and measures; :mod:`.quality` holds every
element quality measure; :mod:`.curves` and :mod:`.frames` arc length, resampling and
parallel-transport frames; :mod:`.gmsh_session` the one gmsh session.
"""

from .quality import QualityStats, QualityThresholds, tetrahedron_quality
from .surface import TriSurface
from .tetmesh import TetMesh

__all__ = ["TriSurface", "TetMesh", "QualityStats", "QualityThresholds", "tetrahedron_quality"]
