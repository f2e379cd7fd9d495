"""Element quality of a tetrahedral mesh: the interpolation quality measure of eq. 6.

Mangado et al. verify every generated model with the tetrahedron quality measure (their
section 2.4.1, eq. 6, after their ref. [34], Shewchuk's interpolation quality measure)

.. math::

    Q_\\text{tet} = 3^{7/4} \\, \\frac{V}{\\left(\\sum_{i=1}^{4} A_i^2\\right)^{3/4}}

with :math:`V` the volume and :math:`A_i` the four face areas. It is 1 for the regular
tetrahedron and tends to 0 for every kind of degenerate one (needles, wedges, caps and
slivers). The paper reports a final quality of 0.8 ± 0.15 for its models.

Here :math:`V` is the *signed* volume, so an inverted tetrahedron gets a negative quality and
fails any minimum threshold; for positively oriented meshes (the :class:`TetMesh` convention)
this is exactly eq. 6.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError, QualityError
from ..geometry.quality import QualityStats, QualityThresholds, tetrahedron_quality
from .mesh import TetMesh

__all__ = [
    "tetrahedron_quality",
    "tet_quality",
    "LabelQuality",
    "QualityReport",
    "QualityThresholds",
    "quality_report",
    "check_quality",
]

logger = logging.getLogger(__name__)


def tet_quality(mesh: TetMesh) -> np.ndarray:
    """Quality :math:`Q_\\text{tet}` (eq. 6) of every tetrahedron of ``mesh``.

    Parameters
    ----------
    mesh : TetMesh
        The labelled tetrahedral mesh.

    Returns
    -------
    (m,) float64
        One value per tetrahedron, in the order of ``mesh.tets``; see
        :func:`tetrahedron_quality`.
    """
    if not isinstance(mesh, TetMesh):
        raise TypeError(f"mesh: expected a TetMesh, got {type(mesh).__name__}")
    return mesh.quality


@dataclass(frozen=True)
class LabelQuality:
    """Quality statistics of the tetrahedra of one label.

    Attributes
    ----------
    label : int
        Label id.
    name : str
        Label name (for example ``"bone"``).
    n_tets : int
        Number of tetrahedra with this label.
    mean, std, min, p01 : float
        Mean, standard deviation, minimum and 1st percentile of :math:`Q_\\text{tet}`.
    """

    label: int
    name: str
    n_tets: int
    mean: float
    std: float
    min: float
    p01: float


@dataclass(frozen=True)
class QualityReport:
    """Summary of the tetrahedron quality :math:`Q_\\text{tet}` (eq. 6) of a mesh.

    Attributes
    ----------
    n_tets : int
        Number of tetrahedra.
    mean, std, min, p01 : float
        Mean, standard deviation, minimum and 1st percentile of :math:`Q_\\text{tet}`
        over all tetrahedra.
    n_inverted : int
        Number of tetrahedra with negative signed volume (:math:`Q < 0`).
    histogram : (k,) int64
        Counts of :math:`Q` in ``k`` equal bins over [0, 1]; inverted tetrahedra are counted
        in the first bin.
    bin_edges : (k + 1,) float64
        Bin edges of ``histogram``.
    per_label : Mapping[int, LabelQuality]
        Statistics per label id, in increasing id order.
    """

    n_tets: int
    mean: float
    std: float
    min: float
    p01: float
    n_inverted: int
    histogram: np.ndarray
    bin_edges: np.ndarray
    per_label: Mapping[int, LabelQuality] = field(default_factory=dict)

    def __post_init__(self) -> None:
        hist = np.asarray(self.histogram, dtype=np.int64)
        edges = np.asarray(self.bin_edges, dtype=np.float64)
        if hist.ndim != 1 or edges.shape != (len(hist) + 1,):
            raise ConfigError(
                f"bin_edges: expected shape ({len(hist) + 1},) for {len(hist)} histogram bins, "
                f"got {edges.shape}"
            )
        hist.setflags(write=False)
        edges.setflags(write=False)
        object.__setattr__(self, "histogram", hist)
        object.__setattr__(self, "bin_edges", edges)
        object.__setattr__(self, "per_label", MappingProxyType(dict(self.per_label)))

    def summary(self) -> str:
        """One line of text: ``"Q_tet (eq. 6) over 1234 tets: mean 0.85 ± 0.09, ..."``."""
        return (
            f"Q_tet (eq. 6) over {self.n_tets} tets: mean {self.mean:.3f} ± {self.std:.3f}, "
            f"min {self.min:.3f}, p01 {self.p01:.3f}, inverted {self.n_inverted}"
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python representation (JSON serialisable)."""
        return {
            "n_tets": self.n_tets,
            "mean": self.mean,
            "std": self.std,
            "min": self.min,
            "p01": self.p01,
            "n_inverted": self.n_inverted,
            "histogram": self.histogram.tolist(),
            "bin_edges": self.bin_edges.tolist(),
            "per_label": {
                lq.name: {
                    "label": lq.label,
                    "n_tets": lq.n_tets,
                    "mean": lq.mean,
                    "std": lq.std,
                    "min": lq.min,
                    "p01": lq.p01,
                }
                for lq in self.per_label.values()
            },
        }


def quality_report(mesh: TetMesh, *, bins: int = 20) -> QualityReport:
    """Evaluate :math:`Q_\\text{tet}` (eq. 6) on ``mesh`` and summarise it.

    Parameters
    ----------
    mesh : TetMesh
        The labelled tetrahedral mesh (at least one tetrahedron).
    bins : int
        Number of histogram bins over [0, 1] (>= 1). 20 bins of width 0.05 resolve the
        0.1 and 0.4 thresholds of :class:`QualityThresholds`.

    Returns
    -------
    QualityReport

    Raises
    ------
    ConfigError
        If the mesh has no tetrahedra or ``bins`` is not a positive integer.
    """
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 1:
        raise ConfigError(f"bins: expected a positive integer, got {bins!r}")
    q = tet_quality(mesh)
    if q.size == 0:
        raise ConfigError("mesh: expected at least one tetrahedron, got 0")
    total = QualityStats.of(q)
    hist, edges = np.histogram(np.clip(q, 0.0, 1.0), bins=int(bins), range=(0.0, 1.0))
    per_label: dict[int, LabelQuality] = {}
    for lab in np.unique(mesh.labels).tolist():
        ql = q[mesh.labels == lab]
        st = QualityStats.of(ql)
        per_label[int(lab)] = LabelQuality(
            label=int(lab),
            name=mesh.label_names[lab],
            n_tets=st.n,
            mean=st.mean,
            std=st.std,
            min=st.min,
            p01=st.p01,
        )
    report = QualityReport(
        n_tets=int(q.size),
        mean=total.mean,
        std=total.std,
        min=total.min,
        p01=total.p01,
        n_inverted=int(np.count_nonzero(q < 0.0)),
        histogram=hist,
        bin_edges=edges,
        per_label=per_label,
    )
    logger.info("%s", report.summary())
    if report.n_inverted:
        logger.warning("%d inverted tetrahedra (negative volume)", report.n_inverted)
    return report


def check_quality(report: QualityReport, thresholds: QualityThresholds | None = None) -> None:
    """Raise if ``report`` misses any of ``thresholds``.

    Parameters
    ----------
    report : QualityReport
        From :func:`quality_report`.
    thresholds : QualityThresholds, optional
        The limits, of the measure ``"q_tet"``; the defaults of :class:`QualityThresholds`
        if omitted.

    Raises
    ------
    QualityError
        Naming every missed criterion with the measured value and its limit, and the worst
        label.
    """
    if not isinstance(report, QualityReport):
        raise TypeError(f"report: expected a QualityReport, got {type(report).__name__}")
    th = QualityThresholds() if thresholds is None else thresholds
    if not isinstance(th, QualityThresholds):
        raise TypeError(f"thresholds: expected QualityThresholds, got {type(th).__name__}")
    if th.measure != "q_tet":
        raise ConfigError(
            f"thresholds.measure: expected 'q_tet' (the report is of eq. 6), got {th.measure!r}"
        )
    failed = [
        f"{name} {value:.4g} < {limit:.4g}"
        for name, value, limit in (
            ("mean", report.mean, th.mean),
            ("min", report.min, th.min),
            ("p01", report.p01, th.p01),
        )
        if value < limit
    ]
    if failed:
        worst = min(report.per_label.values(), key=lambda lq: lq.min, default=None)
        where = f" (worst label '{worst.name}': min {worst.min:.4g})" if worst else ""
        raise QualityError(
            f"mesh quality Q_tet (eq. 6) over {report.n_tets} tetrahedra misses its thresholds: "
            + "; ".join(failed)
            + where
        )
    logger.debug("mesh quality passes %s", th)
