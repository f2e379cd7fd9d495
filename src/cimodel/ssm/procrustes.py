"""Generalised Procrustes alignment of corresponded point sets."""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..errors import ConfigError

__all__ = ["Alignment", "fit_transform", "apply_transform", "generalised_procrustes"]

Alignment = Literal["rigid", "similarity"]


def fit_transform(source: np.ndarray, target: np.ndarray, alignment: Alignment = "rigid") -> np.ndarray:
    """The 4×4 matrix moving ``source`` onto ``target`` in the least-squares sense (Umeyama 1991).

    Parameters
    ----------
    source, target : (n, 3) float, mm
        Corresponded points.
    alignment : {"rigid", "similarity"}
        Rotation and translation, or also a uniform scale.
    """
    if alignment not in ("rigid", "similarity"):
        raise ConfigError(f"alignment: expected 'rigid' or 'similarity', got {alignment!r}")
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    xs, xt = source - mu_s, target - mu_t
    cov = xt.T @ xs / len(source)
    u, d, vt = np.linalg.svd(cov)
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1.0
    r = u @ s @ vt
    scale = 1.0
    if alignment == "similarity":
        var_s = (xs**2).sum() / len(source)
        scale = float(np.trace(np.diag(d) @ s) / var_s)
    m = np.eye(4)
    m[:3, :3] = scale * r
    m[:3, 3] = mu_t - scale * r @ mu_s
    return m


def apply_transform(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4×4 matrix to points ``(n, 3)``."""
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def generalised_procrustes(
    shapes: np.ndarray,
    alignment: Alignment = "rigid",
    *,
    reference: np.ndarray | None = None,
    tol: float = 1e-10,
    max_iter: int = 100,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Align shapes to their common mean (Gower 1975).

    Parameters
    ----------
    shapes : (N, n, 3) float, mm
        Corresponded shapes.
    alignment : {"rigid", "similarity"}
    reference : (n, 3) float, optional
        The frame the final mean is put in (rigidly): by default the first shape, so the
        aligned set stays in the coordinates the shapes were given in.

    Returns
    -------
    aligned : (N, n, 3) float
    mean : (n, 3) float
    transforms : (N, 4, 4) float
        The matrix that took each input shape to its aligned position.
    """
    x = np.asarray(shapes, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3 or len(x) < 2:
        raise ConfigError(f"shapes: expected an array of shape (N >= 2, n, 3), got {x.shape}")
    ref = x[0] if reference is None else np.asarray(reference, dtype=np.float64)
    mean = ref.copy()
    for _ in range(max_iter):
        mats = np.stack([fit_transform(s, mean, alignment) for s in x])
        aligned = np.stack([apply_transform(m, s) for m, s in zip(mats, x)])
        new_mean = aligned.mean(axis=0)
        # keep the mean in the reference frame (and, for similarity, at the reference size)
        fix = fit_transform(new_mean, ref, alignment)
        new_mean = apply_transform(fix, new_mean)
        change = float(np.sqrt(((new_mean - mean) ** 2).sum(axis=1).mean()))
        mean = new_mean
        if change < tol:
            break
    mats = np.stack([fit_transform(s, mean, alignment) for s in x])
    aligned = np.stack([apply_transform(m, s) for m, s in zip(mats, x)])
    return aligned, mean, mats
