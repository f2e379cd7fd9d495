"""Electrode arrays: parametric designs, their surface meshes and centrelines.

* :mod:`~cimodel.electrode.designs`: :class:`ElectrodeDesign` (a straight, tapered
  lateral-wall array with one-sided contacts, tip at z = 0, contacts on +x) and the built-in
  table (FLEX28 default, FLEXsoft, FLEX26, FLEX24, FLEX20, HiFocus).
* :mod:`~cimodel.electrode.mesh`: :func:`mesh_electrode`, the gmsh/OpenCASCADE surface mesh of
  the silicone carrier and every contact with conforming interfaces, cached on disk.
* :mod:`~cimodel.electrode.centreline`: the exact design axis and the heat-diffusion
  centreline of Mangado et al.
"""

from . import centreline, designs, mesh
from .centreline import *  # noqa: F403
from .designs import *  # noqa: F403
from .mesh import *  # noqa: F403

__all__ = [*designs.__all__, *mesh.__all__, *centreline.__all__]
