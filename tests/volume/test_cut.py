"""Unit tests of the round-window cut and the soup assembly helpers (small, fast inputs)."""

from __future__ import annotations

import numpy as np
import pytest

from cimodel.errors import MeshingError
from cimodel.geometry.planar import plane_basis
from cimodel.volume.cut import (
    _clip_polygons,
    _plane_crossings,
    _PlaneFrame,
    _triangulate_polygons,
    _vertices_to_snap,
    cut_electrode,
    round_window_plane,
)
from cimodel.volume.soup import BONE, COCHLEA, CONTACT_BASE, OUTSIDE, SILICONE, SoupOptions
from cimodel.volume.surfaces import ElectrodeSurface, _body_labels

try:  # tests/volume may or may not be a package
    from ._synthetic import implanted_cochlea
except ImportError:
    from _synthetic import implanted_cochlea


def _z_plane(ring_radius: float = 1.0) -> _PlaneFrame:
    """The plane z = 0, outward normal +z, with a square ring of half-width ``ring_radius``."""
    normal = np.array([0.0, 0.0, 1.0])
    basis = plane_basis(normal)
    r = ring_radius
    ring = np.array([[-r, -r, 0.0], [r, -r, 0.0], [r, r, 0.0], [-r, r, 0.0]])
    return _PlaneFrame(np.zeros(3), normal, basis, ring @ basis.T)


def test_array_inside_the_cochlea_is_not_cut():
    case = implanted_cochlea()
    el = case.surfaces.electrode
    moved = ElectrodeSurface(el.points - 4.0 * case.rw_normal, el.faces, el.face_bodies)
    rw = round_window_plane(case.surfaces.cochlea)
    assert ((moved.points - rw.point) @ rw.normal).max() < 0
    ring_xyz = case.surfaces.cochlea.points[rw.ring]
    cut = cut_electrode(moved, rw, ring_xyz, SoupOptions())
    assert not cut.cut and cut.loops == [] and cut.removed_contacts == () and cut.n_snapped == 0
    np.testing.assert_array_equal(cut.points, moved.points)
    np.testing.assert_array_equal(cut.faces, moved.faces)
    np.testing.assert_array_equal(cut.bodies, moved.face_bodies)


def test_plane_crossings_tell_inside_from_outside_the_ring():
    pts = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [3.0, 0.0, 1.0], [3.0, 0.0, -1.0]])
    edges = np.array([[0, 1], [2, 3], [1, 3]])  # the last one does not cross
    d = pts[:, 2]
    e, inside = _plane_crossings(pts, edges, d, _z_plane())
    np.testing.assert_array_equal(e, [[0, 1], [2, 3]])
    np.testing.assert_array_equal(inside, [True, False])


def test_clipping_shares_the_new_vertex_of_a_crossed_edge():
    # two triangles sharing the edge 1-2, which crosses z = 0 (vertex 2 outside)
    pts = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [0.5, 1.0, 1.0], [1.5, 1.0, -1.0]])
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    d = pts[:, 2].copy()
    st = np.where(d > 0, 1, -1)[faces]
    polys, all_pts = _clip_polygons(faces, st, pts, d, _z_plane())
    assert [len(p) for p in polys] == [4, 4]
    assert len(all_pts) == len(pts) + 3  # edges 0-2, 1-2 (shared) and 3-2
    (shared,) = (set(polys[0]) & set(polys[1])) - {1}
    np.testing.assert_allclose(all_pts[shared], [0.75, 0.5, 0.0])  # midpoint of 1-2
    np.testing.assert_allclose(all_pts[len(pts) :, 2], 0.0, atol=1e-15)
    assert all(2 not in p for p in polys)


def test_snapping_never_lays_a_triangle_in_the_plane_nor_collapses_an_edge():
    """A small triangle across z = 0 with every corner within the global snapping distance
    (0.032 mm, from a larger median crossing edge) keeps its corners (each is nearer than
    0.3 of its shortest edge: no edge shrinks below 0.4 of its length); a large triangle's
    corner within 0.032 mm moves; of a large triangle parallel to the plane, the farthest
    corner stays."""
    pts = np.array([
        [0.0, 0.0, -0.03], [0.05, 0.0, 0.026], [0.02, 0.05, -0.03],  # small, across the plane
        [1.0, 0.0, -0.02], [1.3, 0.0, 0.2], [1.0, 0.3, -0.3],        # large, one corner near
        [3.0, 0.0, 0.01], [4.0, 0.0, 0.012], [3.0, 1.0, 0.011],      # large, parallel, near
    ])
    faces = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    edges = np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    d = pts[:, 2]
    near = np.ones(len(pts), dtype=bool)
    snap = _vertices_to_snap(pts, faces, edges, near, d, 0.032, 0.3)
    np.testing.assert_array_equal(snap, [False, False, False, True, False, False, True, False, True])
    assert not snap[faces].all(axis=1).any()
    # outside the neighbourhood nothing moves
    assert not _vertices_to_snap(pts, faces, edges, np.zeros(len(pts), dtype=bool), d, 0.032, 0.3).any()


def test_quadrilaterals_are_split_along_the_better_diagonal():
    # a kite: the diagonal 1-3 is short, the split along it gives two slivers
    pts = np.array([[0.0, 0.0, 0.0], [1.0, -0.1, 0.0], [2.0, 0.0, 0.0], [1.0, 0.1, 0.0]])
    tris = _triangulate_polygons([[0, 1, 2, 3], [0, 1, 3]], pts)
    assert tris == [[0, 1, 3], [1, 2, 3], [0, 1, 3]]


def test_body_labels_follow_the_channels_and_need_a_contact():
    el = implanted_cochlea(n_contacts=3, pitch=1.8).surfaces.electrode
    sides = np.array(
        [[COCHLEA, BONE], [SILICONE, COCHLEA], [CONTACT_BASE + 2, SILICONE], [BONE, OUTSIDE]]
    )
    instances, body_label, removed = _body_labels(sides, el)
    channel = int(el.contact_channel[1])
    assert instances == [BONE, COCHLEA, SILICONE, CONTACT_BASE + 2]
    assert body_label == {BONE: BONE, COCHLEA: COCHLEA, SILICONE: SILICONE,
                          CONTACT_BASE + 2: 3 + channel}
    assert removed == tuple(sorted(set(el.contact_channel.tolist()) - {channel}))
    with pytest.raises(MeshingError, match="no contact is left inside the cochlea"):
        _body_labels(sides[[0, 1, 3]], el)
