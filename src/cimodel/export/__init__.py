"""Export of the labelled volume model: the registry of mesh formats (meshio's habit).

>>> from cimodel import export
>>> sorted(export.formats())
['inp', 'materials.json', 'msh', 'vtu', 'xdmf']

``export.write(path, mesh, format=None, materials=None, stimulation=None, **opts)`` picks
the format from the name or the extension; ``export.read(path)`` returns a
:class:`~cimodel.volume.TetMesh`. Each format module registers itself in
:data:`MESH_FORMATS` on import (the one registry mechanism of :mod:`cimodel.io.registry`);
gmsh is started only when a ``.msh`` file is written or read. A writer of a new format
writes through :func:`atomic_file` (a temporary file renamed into place), so that a failed
write leaves no half-written file.
"""

from .._files import atomic_file
from ..io.registry import Format
from . import gmsh_msh, materials_json, meshio_formats  # noqa: F401  (register formats)
from ._registry import (
    MESH_FORMATS,
    deregister_format,
    format_for_path,
    formats,
    read,
    register_format,
    write,
)
from .gmsh_msh import OUTER_BOUNDARY_TAG, label_boundaries
from .materials_json import MaterialsFile, read_materials_json, write_materials_json

__all__ = [
    "Format",
    "MESH_FORMATS",
    "atomic_file",
    "register_format",
    "deregister_format",
    "formats",
    "format_for_path",
    "write",
    "read",
    "write_materials_json",
    "read_materials_json",
    "MaterialsFile",
    "label_boundaries",
    "OUTER_BOUNDARY_TAG",
]
