"""A labelled tetrahedral mesh as a frozen dataclass of plain arrays."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .._validation import as_faces, as_points
from ..errors import ConfigError

__all__ = ["TetMesh", "LABEL_NAMES", "tet_volumes"]

#: The 15 bodies of the implanted-cochlea model, label id -> name. Contact 1 is the most
#: apical; the two contacts of a paired channel share its label.
LABEL_NAMES: Mapping[int, str] = MappingProxyType(
    {1: "bone", 2: "cochlea", 3: "silicone", **{3 + k: f"contact_{k}" for k in range(1, 13)}}
)


def tet_volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volumes of tetrahedra ``(m,)`` mm³ (> 0 for positive orientation)."""
    a, b, c, d = (points[tets[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


@dataclass(frozen=True, repr=False)
class TetMesh:
    """A tetrahedral mesh with one integer label per tetrahedron.

    Attributes
    ----------
    points : (n, 3) float64, mm
    tets : (m, 4) int64
        0-based node indices, positively oriented (volume > 0).
    labels : (m,) int32
        Body id of each tetrahedron (see :data:`LABEL_NAMES`).
    label_names : Mapping[int, str]
        Name of every id that occurs in ``labels``.
    """

    points: np.ndarray
    tets: np.ndarray
    labels: np.ndarray
    label_names: Mapping[int, str] = field(default_factory=lambda: dict(LABEL_NAMES))

    def __post_init__(self) -> None:
        pts = as_points(self.points, "points")
        tets = as_faces(self.tets, "tets", n_points=len(pts), k=4)
        labels = np.asarray(self.labels).astype(np.int32).ravel()
        if labels.shape != (len(tets),):
            raise ConfigError(
                f"labels: expected shape ({len(tets)},) (one per tetrahedron), got {labels.shape}"
            )
        names = {int(k): str(v) for k, v in dict(self.label_names).items()}
        missing = sorted(set(np.unique(labels).tolist()) - set(names))
        if missing:
            raise ConfigError(f"label_names: no name given for label ids {missing}")
        for a in (pts, tets, labels):
            a.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "tets", tets)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "label_names", MappingProxyType(names))

    def __repr__(self) -> str:
        return f"TetMesh(points={len(self.points)}, tets={len(self.tets)}, labels={sorted(set(self.labels.tolist()))})"

    @property
    def volumes(self) -> np.ndarray:
        """Signed volume of every tetrahedron ``(m,)`` mm³."""
        return tet_volumes(self.points, self.tets)

    def label_volume(self, label: int) -> float:
        """Total volume (mm³) of the tetrahedra with this label."""
        return float(self.volumes[self.labels == label].sum())
