"""Triangle/triangle intersection (cimodel.geometry.intersections) on tiny exact cases."""

import numpy as np
import pytest

from cimodel.geometry.intersections import find_intersections

_TRI = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@pytest.mark.parametrize(
    "offset, shared, expected",
    [
        ([0.2, 0.2, -0.5], False, 1),  # a vertical triangle piercing the first
        ([0.2, 0.2, 0.5], False, 0),  # above it
        ([0.0, 0.0, 0.0], True, 0),  # piercing, but sharing a vertex: ignored
    ],
)
def test_find_intersections_crossing(offset, shared, expected):
    second = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.7, 0.7, 0.3]]) + offset
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    if shared:  # vertex 0 is a corner of both
        second = np.array([[9.0, 9.0, 9.0], [0.3, 0.3, -0.5], [0.3, 0.3, 0.5]])
        faces = np.array([[0, 1, 2], [0, 4, 5]])
    pts = np.concatenate([_TRI, second])
    rep = find_intersections(pts, faces)
    assert len(rep.pairs) == expected


def test_find_intersections_coplanar_overlap():
    pts = np.concatenate([_TRI, _TRI * 0.8 + [0.1, 0.1, 0.0]])
    rep = find_intersections(pts, np.array([[0, 1, 2], [3, 4, 5]]))
    assert rep.pairs.tolist() == [[0, 1]]
