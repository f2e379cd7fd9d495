"""Keeping the carried array clear of the wall: a clearance per node, lowered only where the
section has no room for it, a jammed tip dropped, and section frames that stay continuous
where a ring's plane faces the modiolar axis (issue: first-time-right meshing)."""

import numpy as np
import pytest

from cimodel.errors import ConfigError, DuctTooNarrowError
from cimodel.geometry.intersections import find_intersections
from cimodel.insertion.lumen import SweptLumen
from cimodel.insertion.patient import _section_frames, clear_of_wall, scala_tympani_lumen
from cimodel.insertion.pipeline import (
    FACETED_WALL_MM,
    MIN_WALL_MARGIN_MM,
    _cleared,
    insert_array,
    node_wall_margins,
)
from cimodel.ssm import default_model

# A 64-gon's wall lies up to R (1 - cos(pi/64)) inside the circle it approximates.
_CHORD = 0.6 * (1 - np.cos(np.pi / 64))


@pytest.fixture(scope="module")
def tube():
    return SweptLumen.straight_tube(10.0, 0.6, section_spacing_mm=0.25)


def _off_centre(n=12, seed=0):
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = rng.uniform(0.0, 0.55, n)
    return np.column_stack([rad * np.cos(ang), rad * np.sin(ang), np.linspace(2.0, 8.0, n)])


def test_each_node_gets_its_own_clearance(tube):
    pts = _off_centre()
    r = np.full(len(pts), 0.3)
    margins = np.linspace(0.02, 0.25, len(pts))  # 0.3 + 0.25 < 0.6: every one is reachable
    moved = clear_of_wall(tube, pts, r, margin_mm=margins)
    dist_axis = np.hypot(moved[:, 0], moved[:, 1])
    # analytic: a node at distance d from the axis of a tube of radius R is R - d from its wall
    assert np.all(0.6 - dist_axis >= r + margins - 0.005 - _CHORD)
    # a node already clear by its margin is not moved
    centred = np.column_stack([np.zeros(5), np.zeros(5), np.linspace(2, 8, 5)])
    np.testing.assert_array_equal(clear_of_wall(tube, centred, np.full(5, 0.3), margin_mm=0.2), centred)


def test_a_clearance_the_section_cannot_give_is_lowered_to_the_floor_and_no_further(tube):
    pts = _off_centre()
    r = np.full(len(pts), 0.5)  # 0.1 mm of room at best, on the axis
    moved = clear_of_wall(tube, pts, r, margin_mm=0.12, min_margin_mm=0.05)
    assert np.all(0.6 - np.hypot(moved[:, 0], moved[:, 1]) >= r + 0.05 - 0.005 - _CHORD)
    with pytest.raises(DuctTooNarrowError) as err:  # a floor beyond the room: every node jams
        clear_of_wall(tube, pts, r, margin_mm=0.15, min_margin_mm=0.15, iterations=60)
    assert err.value.nodes == tuple(range(len(pts)))
    with pytest.raises(ConfigError, match="margin_mm: expected a float or shape"):
        clear_of_wall(tube, pts, r, margin_mm=np.zeros(3))
    with pytest.raises(ConfigError, match="min_margin_mm: expected finite values >= 0"):
        clear_of_wall(tube, pts, r, min_margin_mm=-1.0)


def test_node_margins_follow_the_room_in_the_section(tube):
    pts = _off_centre()
    for r, expected in ((0.3, 0.06), (0.55, 0.6 - 0.55 - 0.01), (0.59, MIN_WALL_MARGIN_MM)):
        m = node_wall_margins(tube, pts, np.full(len(pts), r), 0.06)
        np.testing.assert_allclose(m, expected, atol=2e-3)  # the 64-gon's half-extent


def test_a_jammed_tip_is_dropped_and_the_rest_cleared():
    # a spiral duct whose section tapers from 1.0 mm to 0.4 mm: a 0.25 mm rod jams where the
    # half-height falls below 0.25 mm plus the floor
    duct = SweptLumen.spiral(turns=1.5, width_mm=(1.2, 0.7), height_mm=(1.0, 0.4))
    centre = duct.centerline[::-4][:-1]  # tip (apex) first, entrance last
    r = np.full(len(centre), 0.25)
    with pytest.raises(DuctTooNarrowError):
        clear_of_wall(duct, centre, r, margin_mm=0.06, min_margin_mm=FACETED_WALL_MM)
    x, rk = _cleared(duct, duct, centre, r, 0.06, FACETED_WALL_MM)
    assert 2 <= len(x) < len(centre) and len(rk) == len(x)
    np.testing.assert_array_equal(rk, r[-len(x):])
    assert np.all(duct.gap(x) + rk + FACETED_WALL_MM <= 0.005)
    # the new tip stands where the duct still has room for the rod and the floor, and the
    # dropped nodes where it had not, within the few nodes the rod's smoothing couples
    prof = duct.profiles
    half = 0.5 * (prof.max(axis=1) - prof.min(axis=1)).min(axis=1)
    u_tip = duct.locate(x[:1])[0]
    assert np.interp(u_tip, np.arange(duct.n_sections), half) >= 0.25 + FACETED_WALL_MM - 0.005
    u_gone = duct.locate(centre[: len(centre) - len(x) - 3])
    assert np.all(np.interp(u_gone, np.arange(duct.n_sections), half) < 0.25 + FACETED_WALL_MM + 0.02)


def _rings(normals, centres, rho=0.3, m=32):
    a = np.cross(normals, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(normals, a)
    th = np.linspace(0, 2 * np.pi, m, endpoint=False)
    return centres[:, None, :] + rho * (np.cos(th)[None, :, None] * a[:, None, :]
                                        + np.sin(th)[None, :, None] * b[:, None, :])


def test_section_frames_are_transported_where_a_ring_faces_the_axis():
    # rings along a circle of radius 2 about z, their planes normal to the circle, except
    # sections 20-24, turned to within 20° of the radius and rocked about it by ±15° (as
    # rings near the helicotrema can be): there the radius projected into the plane is short
    # and swings from one side to the other
    phi = np.linspace(0, 2.0, 40)
    centres = np.column_stack([2 * np.cos(phi), 2 * np.sin(phi), 0.1 * phi])
    tangent = np.column_stack([-np.sin(phi), np.cos(phi), np.full_like(phi, 0.05)])
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    radial = np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])
    normals = tangent.copy()
    rock = 0.25 * np.array([1, -1, 1, -1, 1])
    normals[20:25] = 0.15 * tangent[20:25] + 0.95 * radial[20:25] + rock[:, None] * [0, 0, 1.0]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    origins, frames, profiles = _section_frames(_rings(normals, centres), np.zeros(3), np.array([0, 0, 1.0]))
    t, e1 = frames[:, 0], frames[:, 1]
    np.testing.assert_allclose(np.linalg.norm(e1, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", e1, t), 0.0, atol=1e-12)
    # the radius projected into each plane (e1 before) turns by more than 90° somewhere ...
    proj = radial - np.einsum("ij,ij->i", radial, t)[:, None] * t
    proj /= np.linalg.norm(proj, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", proj[1:], proj[:-1]).min() < 0.0
    # ... e1 never does (it turns by about as much as the planes do)
    assert np.einsum("ij,ij->i", e1[1:], e1[:-1]).min() > 0.1
    # and away from the tilted rings e1 is the radial direction in the plane, as before
    straight = np.r_[0:20, 25:40]
    np.testing.assert_allclose(e1[straight], proj[straight], atol=1e-9)
    SweptLumen(origins=origins, frames=frames, profiles=profiles)  # accepted by the lumen


@pytest.fixture(scope="module")
def model():
    return default_model()


def test_the_scala_tympani_of_a_patient_with_rings_facing_the_axis_builds(model):
    # seed 12: its last rings' planes come within 30° of the radius (e1 turned by 172°
    # between sections 196 and 197 before)
    lumen = scala_tympani_lumen(model.instance(model.sample(12).weights))
    e1 = lumen.frames[:, 1]
    assert np.all(np.einsum("ij,ij->i", e1[1:], e1[:-1]) > 0.5)


@pytest.mark.parametrize("seed", [6, 13, 12])
def test_the_placed_array_does_not_cross_the_cochleas_wall(model, seed):
    """Seeds that failed to mesh: the array crossed the wall at its tip in a narrow apex (6),
    or at its base with the film thinned for the whole array (13), or the lumen's frames
    flipped (12). With the 0.06 mm film of the volume model, the array's triangles cross no
    triangle of the cochlea's wall but the basal cap it leaves through."""
    cochlea = model.instance(model.sample(seed).weights)
    imp = insert_array(cochlea, "FLEX28", wall_margin_mm=0.06)
    wall = cochlea.lumen
    side = np.delete(wall.faces, wall.regions["basal_cap"], axis=0)
    pts = np.vstack([wall.points, imp.placement.points])
    faces = np.vstack([side, imp.mesh.faces + len(wall.points)])
    pairs = find_intersections(pts, faces).pairs
    assert not np.any((pairs[:, 0] < len(side)) != (pairs[:, 1] < len(side)))
    assert imp.measures["depth_mm"] > 24.0  # a shallower stop, not a failure
