"""Pictures of an inserted array: frames along the trajectory (Fig. 7 of Mangado et al.),
triangle area change along the array (Fig. 6) and insertion force against depth."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..geometry.vtk_objects import polydata, pyvista
from .scenes import BLUE, _check_png

__all__ = ["render_insertion", "plot_area_change", "plot_insertion_force"]


def render_insertion(cochlea, implanted, out: str | os.PathLike, *, frame_every_mm: float = 1.5,
                     window_size: tuple[int, int] = (1200, 900)) -> Path:
    """The scala tympani (translucent), the placed array (contacts gold) and its frames."""
    pv = pyvista()
    path = _check_png(out)
    pl = pv.Plotter(off_screen=True, window_size=list(window_size))
    pl.set_background("white")
    pl.add_mesh(polydata(cochlea.scala_tympani), color=BLUE, opacity=0.18, smooth_shading=True)
    surf = implanted.surface()
    mesh = polydata(surf)
    body = np.zeros(len(surf.faces))
    for name, idx in surf.regions.items():
        if name.startswith("contact"):
            body[idx] = 1
    mesh.cell_data["contact"] = body
    pl.add_mesh(mesh, scalars="contact", cmap=["#d9d9d9", "#d4a017"], show_scalar_bar=False,
                smooth_shading=True)
    pm = implanted.placement
    s = pm.centreline_s
    picks = np.unique(np.searchsorted(s, np.arange(0.0, s[-1], frame_every_mm)))
    scale = 0.6
    for color, row in (("red", 0), ("green", 1), ("blue", 2)):
        starts = pm.centreline[picks]
        dirs = pm.frames[picks, row]
        pts = pv.PolyData(starts)
        pts["v"] = dirs
        pl.add_mesh(pts.glyph(orient="v", scale=False, factor=scale, geom=pv.Arrow()), color=color)
    pl.add_mesh(pv.lines_from_points(implanted.trajectory), color="black", line_width=2)
    m = implanted.measures
    pl.add_text(f"{implanted.design.name}: depth {m['depth_mm']:.1f} mm, {m['angular_depth_deg']:.0f}°, "
                f"contacts {m['contacts_inside']} in / {m['contacts_outside']} out\n"
                "frames: T red, E1 (contact side) green, E2 blue", font_size=10, color="black")
    pl.view_vector((0.35, -1.0, 1.2), viewup=(0, 0, 1))
    pl.reset_camera()
    pl.camera.zoom(1.3)
    pl.screenshot(str(path))
    pl.close()
    return path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_area_change(implanted, out: str | os.PathLike) -> Path:
    """Triangle area change (%) against position along the array, and its histogram."""
    plt = _plt()
    path = _check_png(out)
    mesh = implanted.mesh
    z = mesh.points[mesh.faces].mean(axis=1)[:, 2]
    d = implanted.area_change_pct
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8), dpi=120, gridspec_kw={"width_ratios": [2.2, 1]})
    a1.scatter(z, d, s=2, alpha=0.35, color=BLUE)
    a1.axvline(implanted.measures["depth_mm"], color="k", ls="--", lw=1, label="round window")
    a1.set_xlabel("position along the array from the tip (mm)")
    a1.set_ylabel("triangle area change (%)")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    a2.hist(d, bins=60, color=BLUE)
    m = implanted.measures
    a2.set_title(f"mean {m['area_change_pct_mean']:+.2f} % ± {m['area_change_pct_std']:.2f} %\n"
                 "(Mangado et al.: −25.0 ± 0.3 %)", fontsize=9)
    a2.set_xlabel("area change (%)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_insertion_force(implanted, out: str | os.PathLike) -> Path:
    """Insertion force against depth (from the simulation that gave the trajectory)."""
    plt = _plt()
    path = _check_png(out)
    fig, ax = plt.subplots(figsize=(6.4, 4), dpi=120)
    ax.plot(implanted.force_depth_mm, 1e3 * np.asarray(implanted.force_N), color=BLUE, lw=2)
    ax.set_xlabel("insertion depth (mm)")
    ax.set_ylabel("insertion force (mN)")
    src = "the shape model's reference" if implanted.insertion == "reference" else "this cochlea"
    ax.set_title(f"{implanted.design.name}: quasi-static insertion in {src}", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path



