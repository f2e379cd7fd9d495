"""Electrode arrays: parametric designs, their surface meshes and centrelines.

* :mod:`~cimodel.electrode.designs`: :class:`ElectrodeDesign` (a straight, tapered
  lateral-wall array with one-sided contacts, tip at z = 0, contacts on +x) and the built-in
  table (FLEX28 default, FLEXsoft, FLEX26, FLEX24, FLEX20, HiFocus).
* :mod:`~cimodel.electrode.mesh`: :func:`mesh_electrode`, the gmsh/OpenCASCADE surface mesh of
  the silicone carrier and every contact with conforming interfaces, cached on disk.
* :mod:`~cimodel.electrode.centreline`: the exact design axis and the heat-diffusion
  centreline of Mangado et al.
"""

from .centreline import (
    cotangent_laplacian,
    design_centreline,
    harmonic_coordinate,
    heat_centreline,
    project_onto_centreline,
)
from .designs import (
    DEFAULT_DESIGN,
    ElectrodeDesign,
    design_from_mapping,
    list_designs,
    load_design,
)
from .mesh import (
    OUTSIDE,
    SILICONE,
    ElectrodeMesh,
    electrode_cache_dir,
    mesh_cache_key,
    mesh_electrode,
)

__all__ = [
    "DEFAULT_DESIGN",
    "ElectrodeDesign",
    "design_from_mapping",
    "list_designs",
    "load_design",
    "ElectrodeMesh",
    "mesh_electrode",
    "electrode_cache_dir",
    "mesh_cache_key",
    "OUTSIDE",
    "SILICONE",
    "cotangent_laplacian",
    "harmonic_coordinate",
    "heat_centreline",
    "design_centreline",
    "project_onto_centreline",
]
