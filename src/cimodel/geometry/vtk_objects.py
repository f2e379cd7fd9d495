"""The project's arrays as pyvista (VTK) objects.

For the filters VTK does well (implicit distance, voxelisation, slicing, collision) and for
the pictures. pyvista and VTK are imported on first use, not with this module: importing
them takes about 1.4 s (pyvista 0.39 s, vtk 0.98 s, measured with ``python -X importtime``
on 2 cores), which a command that neither renders nor calls a VTK filter does not pay.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["pyvista", "polydata", "tet_grid"]


def pyvista():
    """The ``pyvista`` module, set up for offscreen rendering (EGL where there is no screen)."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    pv.OFF_SCREEN = True
    return pv


def polydata(surface):
    """A ``pyvista.PolyData`` of a triangle surface.

    Parameters
    ----------
    surface : TriSurface
        ``points`` (n, 3) float, mm; ``faces`` (m, 3) int, 0-based.
    """
    faces = np.asarray(surface.faces)
    cells = np.hstack([np.full((len(faces), 1), 3), faces]).ravel()
    return pyvista().PolyData(np.asarray(surface.points), cells)


def tet_grid(mesh):
    """A ``pyvista.UnstructuredGrid`` of a tetrahedral mesh, with cell data ``label``.

    Parameters
    ----------
    mesh : TetMesh
        ``points`` (n, 3) float, mm; ``tets`` (m, 4) int, 0-based; ``labels`` (m,) int.
    """
    pv = pyvista()
    tets = np.asarray(mesh.tets)
    cells = np.hstack([np.full((len(tets), 1), 4), tets]).ravel()
    types = np.full(len(tets), pv.CellType.TETRA, dtype=np.uint8)
    grid = pv.UnstructuredGrid(cells, types, np.asarray(mesh.points))
    grid.cell_data["label"] = np.asarray(mesh.labels)
    return grid
