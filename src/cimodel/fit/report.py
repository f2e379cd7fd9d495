"""Pictures of a fit: three orthogonal slices through the cochlea with the fitted contour."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import SimpleITK as sitk

from ..anatomy.generator import Cochlea
from ..geometry.surface import TriSurface
from ..geometry.vtk_objects import polydata

__all__ = ["plot_slices"]

_AXES = ("x", "y", "z")


def _section(surface: TriSurface, axis: int, value: float) -> list[np.ndarray]:
    """Line segments ``(2, 3)`` where the plane ``coord[axis] = value`` cuts the surface."""
    normal = np.zeros(3)
    normal[axis] = 1.0
    origin = np.zeros(3)
    origin[axis] = value
    cut = polydata(surface).slice(normal=normal, origin=origin)
    if cut.n_points == 0:
        return []
    lines = np.asarray(cut.lines).reshape(-1, 3)[:, 1:]
    return [np.asarray(cut.points)[seg] for seg in lines]


def _to_index_frame(surface: TriSurface, image) -> TriSurface:
    """The surface in the image's scaled index frame (index × spacing, mm)."""
    origin = np.asarray(image.GetOrigin())
    direction = np.asarray(image.GetDirection()).reshape(3, 3)
    return surface.with_points((surface.points - origin) @ direction)  # Dᵀ (p - o)


def plot_slices(out: str | os.PathLike, cochlea: Cochlea, result, *, image=None,
                data: TriSurface | None = None) -> Path:
    """Write a PNG of three orthogonal slices through the fitted cochlea's centre.

    With a CT ``image``: the CT slices (in the image's voxel axes, mm) with the fitted lumen
    contour in red. With a ``data`` surface: the data's section in black and the fit's in red.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    fitted = cochlea.lumen if result.kind == "lumen" else cochlea.scala_tympani
    fig, axs = plt.subplots(1, 3, figsize=(15, 5.4))
    if image is not None:
        arr = sitk.GetArrayFromImage(image)  # (z, y, x)
        sp = np.asarray(image.GetSpacing())
        fit_idx = _to_index_frame(fitted, image)
        centre = 0.5 * (fit_idx.points.min(axis=0) + fit_idx.points.max(axis=0))
        ci = np.clip(np.round(centre / sp).astype(int), 0, np.array(arr.shape[::-1]) - 1)
        lo, hi = np.percentile(arr, [1, 99.5])
        for ax, axis in zip(axs, (2, 1, 0)):
            plane = [a for a in range(3) if a != axis]
            sl = [slice(None)] * 3
            sl[2 - axis] = ci[axis]
            img2 = arr[tuple(sl)]  # rows: the slower remaining axis
            ext = [-0.5 * sp[plane[0]], (img2.shape[1] - 0.5) * sp[plane[0]],
                   (img2.shape[0] - 0.5) * sp[plane[1]], -0.5 * sp[plane[1]]]
            ax.imshow(img2, cmap="gray", vmin=lo, vmax=hi, extent=ext, interpolation="nearest")
            for seg in _section(fit_idx, axis, ci[axis] * sp[axis]):
                ax.plot(seg[:, plane[0]], seg[:, plane[1]], color="red", lw=1.2)
            ax.set_xlabel(f"voxel axis {_AXES[plane[0]]} (mm)")
            ax.set_ylabel(f"voxel axis {_AXES[plane[1]]} (mm)")
            ax.set_title(f"slice {_AXES[axis]} index {ci[axis]}")
            ax.set_aspect("equal")
    else:
        centre = 0.5 * (fitted.points.min(axis=0) + fitted.points.max(axis=0))
        for ax, axis in zip(axs, (2, 1, 0)):
            plane = [a for a in range(3) if a != axis]
            for surf, colour, lab in ((data, "black", "data"), (fitted, "red", "fit")):
                if surf is None:
                    continue
                segs = _section(surf, axis, centre[axis])
                for i, seg in enumerate(segs):
                    ax.plot(seg[:, plane[0]], seg[:, plane[1]], color=colour, lw=1.0,
                            label=lab if i == 0 else None)
            ax.set_xlabel(f"{_AXES[plane[0]]} (mm)")
            ax.set_ylabel(f"{_AXES[plane[1]]} (mm)")
            ax.set_title(f"section {_AXES[axis]} = {centre[axis]:.2f} mm")
            ax.set_aspect("equal")
            ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{result.kind} fit: mean surface distance {result.mean_residual_mm:.3f} mm, "
                 f"p95 {result.p95_residual_mm:.3f} mm (red: fitted model)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
