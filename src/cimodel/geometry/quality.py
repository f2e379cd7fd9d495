"""Element quality: one home for every quality measure of triangles and tetrahedra.

Each measure is named for what it is; all are dimensionless, 1 for the equilateral triangle
or the regular tetrahedron and 0 for a degenerate one.

* :func:`tetrahedron_quality`, the project's :math:`Q_\\text{tet}`: the interpolation quality
  measure of Mangado et al. (section 2.4.1, eq. 6, after Shewchuk)

  .. math::

      Q_\\text{tet} = 3^{7/4} \\, \\frac{V}{\\left(\\sum_{i=1}^{4} A_i^2\\right)^{3/4}}

  with :math:`V` the signed volume and :math:`A_i` the four face areas. The paper reports
  0.8 ± 0.15 for its models.
* :func:`tet_volume_length_ratio`, :math:`6\\sqrt{2}\\,V / l_\\text{rms}^3` with
  :math:`l_\\text{rms}` the root mean square of the six edge lengths: stricter than eq. 6 for
  slivers; the volume mesher's own default.
* :func:`triangle_mean_ratio`, :math:`4\\sqrt{3}\\,A / (l_1^2 + l_2^2 + l_3^2)` (the mean
  ratio of a triangle).
* :func:`triangle_radius_ratio`, :math:`2 r_\\text{in} / r_\\text{circ}`.

:class:`QualityThresholds` bounds one tetrahedron measure, which it names
(:data:`TET_MEASURES`); :class:`QualityStats` summarises a quality array.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from .._validation import as_faces, as_points, check_range
from ..errors import ConfigError
from .surface import triangle_areas

__all__ = [
    "tet_volumes",
    "tetrahedron_quality",
    "tet_volume_length_ratio",
    "triangle_mean_ratio",
    "triangle_radius_ratio",
    "TET_MEASURES",
    "MEASURE_FORMULAS",
    "QualityStats",
    "QualityThresholds",
]


def tet_volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volumes of tetrahedra.

    Parameters
    ----------
    points : (n, 3) float, mm
    tets : (m, 4) int

    Returns
    -------
    (m,) float, mm³
        Positive for positively oriented tetrahedra.
    """
    a, b, c, d = (points[tets[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


#: The constant of eq. 6, :math:`3^{7/4}`, which makes the regular tetrahedron score 1.
_Q_SCALE = 3.0**1.75

#: Tetrahedra with sum A_i² <= this times (sum of squared edge lengths)² are degenerate.
_DEGENERATE = 1e-12


def tetrahedron_quality(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Quality :math:`Q_\\text{tet}` (eq. 6 of Mangado et al.) of every tetrahedron.

    Parameters
    ----------
    points : (n, 3) float, mm
        Node coordinates.
    tets : (m, 4) int
        0-based node indices of each tetrahedron.

    Returns
    -------
    (m,) float64
        :math:`Q = 3^{7/4} V / (\\sum_i A_i^2)^{3/4}` (eq. 6): 1 for a regular tetrahedron,
        0 for a flat or collapsed one, negative for an inverted one (signed :math:`V`).
        Dimensionless, so invariant to scaling, rotation and translation. Tetrahedra whose
        nodes lie on a line to within about 1e-6 of their size get exactly 0, since their
        face areas are lost in rounding.

    Raises
    ------
    ConfigError
        If ``points`` is not ``(n, 3)`` finite or ``tets`` not ``(m, 4)`` valid indices.

    Notes
    -----
    With edge vectors :math:`e_1 = b - a`, :math:`e_2 = c - a`, :math:`e_3 = d - a` the face
    normals (twice the area vectors) are :math:`e_1 \\times e_2`, :math:`e_1 \\times e_3`,
    :math:`e_2 \\times e_3` and, for the face opposite :math:`a`,
    :math:`(c - b) \\times (d - b) = e_1 \\times e_2 - e_1 \\times e_3 + e_2 \\times e_3`;
    :math:`6V = e_1 \\cdot (e_2 \\times e_3)`.

    Examples
    --------
    >>> import numpy as np
    >>> corner = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    >>> float(tetrahedron_quality(corner, np.array([[0, 1, 2, 3]]))[0])  # 2**-0.25
    0.8408964152537145
    """
    pts = as_points(points, "points")
    cells = as_faces(tets, "tets", n_points=len(pts), k=4)
    if len(cells) == 0:
        return np.zeros(0, dtype=np.float64)
    a = pts[cells[:, 0]]
    e1 = pts[cells[:, 1]] - a
    e2 = pts[cells[:, 2]] - a
    e3 = pts[cells[:, 3]] - a
    n12 = np.cross(e1, e2)
    n13 = np.cross(e1, e3)
    n23 = np.cross(e2, e3)
    n_opp = n12 - n13 + n23
    volume = np.einsum("ij,ij->i", e1, n23) / 6.0
    # sum_i A_i^2 with A_i = |n_i| / 2
    sum_a2 = 0.25 * (
        np.einsum("ij,ij->i", n12, n12)
        + np.einsum("ij,ij->i", n13, n13)
        + np.einsum("ij,ij->i", n23, n23)
        + np.einsum("ij,ij->i", n_opp, n_opp)
    )
    # Sum of the six squared edge lengths: |e1|²+|e2|²+|e3|²+|e2-e1|²+|e3-e1|²+|e3-e2|².
    d11, d22, d33 = (np.einsum("ij,ij->i", e, e) for e in (e1, e2, e3))
    d12, d13, d23 = (np.einsum("ij,ij->i", a_, b_) for a_, b_ in ((e1, e2), (e1, e3), (e2, e3)))
    sum_l2 = 3.0 * (d11 + d22 + d33) - 2.0 * (d12 + d13 + d23)
    q = np.zeros(len(cells), dtype=np.float64)
    # Degenerate (all nodes on a line or in one point): the face areas are then rounding
    # noise and Q would be too; their true |Q| is below ~1e-3 and they get 0.
    ok = sum_a2 > _DEGENERATE * sum_l2**2
    q[ok] = _Q_SCALE * volume[ok] / sum_a2[ok] ** 0.75  # eq. (6)
    return np.clip(q, -1.0, 1.0, out=q)  # |Q| <= 1 exactly; remove rounding overshoot


def tet_volume_length_ratio(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Shape quality :math:`6\\sqrt{2}\\,V / l_\\text{rms}^3` of every tetrahedron.

    Parameters
    ----------
    points : (n, 3) float, mm
    tets : (m, 4) int

    Returns
    -------
    (m,) float
        ``V`` the signed volume and ``l_rms`` the root mean square of the six edge lengths:
        1 for the regular tetrahedron, 0 for a degenerate one, negative if inverted.

    Examples
    --------
    >>> import numpy as np
    >>> regular = np.array([[1, 1, 1], [-1, 1, -1], [1, -1, -1], [-1, -1, 1]], float)
    >>> round(float(tet_volume_length_ratio(regular, np.array([[0, 1, 2, 3]]))[0]), 12)
    1.0
    """
    p = points[tets]
    vol = tet_volumes(points, tets)
    pairs = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
    l2 = sum(((p[:, i] - p[:, j]) ** 2).sum(axis=1) for i, j in pairs) / 6.0
    return 6.0 * np.sqrt(2.0) * vol / np.maximum(l2, 1e-300) ** 1.5


def _triangle_corners(points: np.ndarray, faces: np.ndarray):
    a, b, c = (points[faces[:, i]] for i in range(3))
    return a, b, c, triangle_areas(points, faces)


def triangle_mean_ratio(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mean ratio ``4 sqrt(3) A / (l1² + l2² + l3²)`` of every triangle.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int

    Returns
    -------
    (m,) float
        1 for the equilateral triangle, 0 for a degenerate one.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0, 0, 0], [1, 0, 0], [0.5, 3**0.5 / 2, 0]])
    >>> round(float(triangle_mean_ratio(pts, np.array([[0, 1, 2]]))[0]), 12)
    1.0
    """
    a, b, c, area = _triangle_corners(points, faces)
    l2 = ((b - a) ** 2).sum(1) + ((c - b) ** 2).sum(1) + ((a - c) ** 2).sum(1)
    return 4.0 * np.sqrt(3.0) * area / np.maximum(l2, 1e-300)


def triangle_radius_ratio(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Normalised radius ratio ``2 r_in / r_circ`` of every triangle.

    Parameters
    ----------
    points : (n, 3) float, mm
    faces : (m, 3) int

    Returns
    -------
    (m,) float
        1 for the equilateral triangle, 0 for a degenerate one (also for zero-length edges).

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)  # right isosceles
    >>> round(float(triangle_radius_ratio(pts, np.array([[0, 1, 2]]))[0]), 6)
    0.828427
    """
    a, b, c, area = _triangle_corners(points, faces)
    la = np.linalg.norm(b - c, axis=1)
    lb = np.linalg.norm(c - a, axis=1)
    lc = np.linalg.norm(a - b, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = 8.0 * area**2 / (la * lb * lc * (la + lb + lc) / 2.0)
    return np.nan_to_num(q, nan=0.0)


#: The tetrahedron quality measures a :class:`QualityThresholds` can bound, by name.
TET_MEASURES: Mapping[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = MappingProxyType(
    {"q_tet": tetrahedron_quality, "volume_length": tet_volume_length_ratio}
)

#: The formula of every measure of :data:`TET_MEASURES`, for reports.
MEASURE_FORMULAS: Mapping[str, str] = MappingProxyType(
    {"q_tet": "Q_tet (eq. 6)", "volume_length": "6*sqrt(2)*V/l_rms^3"}
)


@dataclass(frozen=True)
class QualityStats:
    """Summary of element qualities.

    Attributes
    ----------
    n : int
        Number of elements.
    mean, std, min, p01 : float
        Mean, standard deviation, minimum and 1st percentile (numpy's default linear
        interpolation between order statistics); NaN when ``n`` is 0.
    """

    n: int
    mean: float
    std: float
    min: float
    p01: float

    @classmethod
    def of(cls, q: np.ndarray) -> "QualityStats":
        """Summarise qualities ``(m,)``."""
        q = np.asarray(q, dtype=np.float64).ravel()
        if len(q) == 0:
            return cls(0, float("nan"), float("nan"), float("nan"), float("nan"))
        return cls(
            len(q), float(q.mean()), float(q.std()), float(q.min()), float(np.percentile(q, 1))
        )

    def meets(self, t: "QualityThresholds") -> bool:
        """Whether these statistics satisfy the thresholds (of the same measure)."""
        return self.mean >= t.mean and self.min >= t.min and self.p01 >= t.p01

    def __str__(self) -> str:
        return f"mean {self.mean:.3f}, min {self.min:.3f}, p01 {self.p01:.3f} (n = {self.n})"


@dataclass(frozen=True)
class QualityThresholds:
    """Acceptance limits on one tetrahedron quality measure.

    Parameters
    ----------
    mean : float
        Lowest acceptable mean quality, in [0, 1]. Default 0.8: the mean the paper reports
        for its final models (0.8 ± 0.15, section 3).
    min : float
        Lowest acceptable quality of any single tetrahedron, in [0, 1]. Default 0.1: below
        this an element is close to a sliver and spoils the conditioning of the FE system.
    p01 : float
        Lowest acceptable 1st percentile, in [0, 1]. Default 0.4: at most 1 % of the
        elements may be worse, so a few bad elements pass but a bad region does not.
    measure : str
        The measure these limits bound, a key of :data:`TET_MEASURES`: ``"q_tet"`` (eq. 6,
        the default) or ``"volume_length"``.
    """

    mean: float = 0.8
    min: float = 0.1
    p01: float = 0.4
    measure: str = "q_tet"

    def __post_init__(self) -> None:
        for name in ("mean", "min", "p01"):
            object.__setattr__(self, name, check_range(getattr(self, name), name, 0.0, 1.0))
        if self.measure not in TET_MEASURES:
            raise ConfigError(
                f"measure: expected one of {sorted(TET_MEASURES)}, got {self.measure!r}"
            )

    @property
    def function(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """``quality(points (n, 3), tets (m, 4)) -> (m,)`` of :attr:`measure`."""
        return TET_MEASURES[self.measure]

    @property
    def formula(self) -> str:
        """The formula of :attr:`measure`, for reports."""
        return MEASURE_FORMULAS[self.measure]
