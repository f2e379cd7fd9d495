"""An offscreen picture of the nerve fibres in their cochlea, in the manner of Fig. 4."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._files import atomic_file
from ..anatomy.generator import Cochlea
from ..errors import ConfigError
from ..geometry.vtk_objects import polydata, pyvista
from .fibers import FiberBundle

__all__ = ["render_fibers"]

LUMEN = (0.93, 0.85, 0.70)
FIBRE_BLUE = (0.10, 0.25, 0.85)
OC_RED = (0.85, 0.05, 0.05)


def render_fibers(
    cochlea: Cochlea,
    bundle: FiberBundle,
    out_png: str | os.PathLike,
    *,
    window_size: tuple[int, int] = (1000, 800),
    lumen_opacity: float = 0.2,
    show_middle: bool = True,
    title: str | None = None,
) -> Path:
    """Render the translucent lumen, the organ-of-Corti curve (red) and the fibres (blue).

    Parameters
    ----------
    cochlea : Cochlea
        The cochlea the fibres were built in.
    bundle : FiberBundle
        The fibres.
    out_png : str or os.PathLike
        The picture, ending in ``.png``; written to a temporary file, then renamed.
    window_size : (int, int)
        Width and height in pixels.
    lumen_opacity : float
        Opacity of the lumen surface, in (0, 1].
    show_middle : bool
        Also mark the fibres' middle construction points (Fig. 4A, blue dots) and the
        common target (black).
    title : str, optional
        A caption in the top-left corner.

    Returns
    -------
    Path
        ``out_png``.

    Raises
    ------
    ConfigError
        If the file name does not end in ``.png`` or an argument is of the wrong kind.
    """
    if not isinstance(cochlea, Cochlea):
        raise ConfigError(f"cochlea: expected a Cochlea, got {type(cochlea).__name__}")
    if not isinstance(bundle, FiberBundle):
        raise ConfigError(f"bundle: expected a FiberBundle, got {type(bundle).__name__}")
    path = Path(out_png)
    if path.suffix.lower() != ".png":
        raise ConfigError(f"out_png: expected a file name ending in .png, got {str(path)!r}")
    if not 0.0 < float(lumen_opacity) <= 1.0:
        raise ConfigError(f"lumen_opacity: expected a number in (0, 1], got {lumen_opacity!r}")
    pv = pyvista()
    lumen = polydata(cochlea.lumen)

    n = bundle.n_nodes
    pts = np.concatenate([bundle.points[i, : n[i]] for i in range(bundle.count)])
    offsets = np.concatenate(([0], np.cumsum(n)))
    lines = np.concatenate(
        [np.concatenate(([n[i]], np.arange(offsets[i], offsets[i + 1]))) for i in range(bundle.count)]
    )
    fibres = pv.PolyData(pts, lines=lines.astype(np.int64))

    pl = pv.Plotter(off_screen=True, window_size=list(window_size))
    pl.set_background("white")
    pl.add_mesh(lumen, color=LUMEN, opacity=float(lumen_opacity), smooth_shading=True)
    pl.add_mesh(fibres, color=FIBRE_BLUE, line_width=2, label="nerve fibres")
    oc = pv.lines_from_points(np.asarray(cochlea.landmarks["organ_of_corti"]))
    pl.add_mesh(oc, color=OC_RED, line_width=5, label="organ of Corti")
    if show_middle:
        pl.add_mesh(pv.PolyData(np.asarray(bundle.middle)), color=FIBRE_BLUE, point_size=8,
                    render_points_as_spheres=True, label="middle points")
        pl.add_mesh(pv.PolyData(np.unique(np.asarray(bundle.end), axis=0)), color="black",
                    point_size=14, render_points_as_spheres=True, label="target")
    axis = np.asarray(cochlea.landmarks["modiolar_axis"])
    pl.add_mesh(pv.Line(axis[0], axis[-1]), color="black", line_width=2, label="modiolar axis")
    # Away from the window edge: VTK's legend box lets the longest label run past its border.
    pl.add_legend(bcolor="white", size=(0.22, 0.15), loc="lower center", face="line")
    pl.add_axes(color="black")
    if title:
        pl.add_text(title, font_size=12, color="black")
    pl.view_vector((0.35, -1.0, 0.9), viewup=(0, 0, 1))
    pl.reset_camera()
    pl.camera.zoom(1.25)

    try:
        with atomic_file(path) as tmp:
            pl.screenshot(str(tmp))
    finally:
        pl.close()
    return path
