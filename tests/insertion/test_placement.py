"""Placing an electrode-array mesh along a trajectory (eq. 4-5) and its measures.

The test array is a closed tube of radius 0.4 mm along +z (tip at z = 0), the contact side
+x. Oracles: rigid motion along a straight line, the bending of a thin tube along a circle
(inner side shortened by r/R, outer lengthened, mean area kept), the Bishop frame of a
helix, exact depths and contact counts, and the distance to a sphere.
"""

import re

import numpy as np
import pytest

from cimodel.anatomy.measures import cochlear_angles
from cimodel.errors import ConfigError, InsertionError
from cimodel.geometry.curves import arc_length, curve_length, nearest_on_polyline, point_at
from cimodel.geometry.frames import validate_frames
from cimodel.geometry.surface import TriSurface, triangle_areas
from cimodel.insertion.placement import (
    Placement,
    angular_insertion_depth,
    area_change,
    contact_measures,
    length_change_percent,
    max_penetration,
    place_array,
    signed_distance,
)

RADIUS = 0.4  # mm, tube radius of the test array
LENGTH = 20.0  # mm
Z_AXIS = (np.zeros(3), np.array([0.0, 0.0, 1.0]))


def tube(radius=RADIUS, length=LENGTH, n_theta=32, n_rings=101):
    """A closed tube along +z: rings of ``n_theta`` points plus a centre vertex per cap."""
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    z = np.linspace(0.0, length, n_rings)
    ring = np.c_[radius * np.cos(theta), radius * np.sin(theta)]
    pts = np.c_[np.tile(ring, (n_rings, 1)), np.repeat(z, n_theta)]
    j, i = np.meshgrid(np.arange(n_rings - 1), np.arange(n_theta), indexing="ij")
    a = (j * n_theta + i).ravel()
    b = (j * n_theta + (i + 1) % n_theta).ravel()
    faces = [np.c_[a, b, b + n_theta], np.c_[a, b + n_theta, a + n_theta]]
    tip, end = len(pts), len(pts) + 1
    pts = np.vstack([pts, [0.0, 0.0, 0.0], [0.0, 0.0, length]])
    i = np.arange(n_theta)
    last = (n_rings - 1) * n_theta
    faces += [np.c_[np.full(n_theta, tip), (i + 1) % n_theta, i]]
    faces += [np.c_[np.full(n_theta, end), last + i, last + (i + 1) % n_theta]]
    return pts, np.vstack(faces)


def straight_centreline(length=LENGTH, spacing=0.1):
    s = np.linspace(0.0, length, int(round(length / spacing)) + 1)
    return np.c_[np.zeros_like(s), np.zeros_like(s), s], s


CONTACTS = np.linspace(1.0, 17.5, 12)  # contact centres from the tip (mm)


def circle_trajectory(R, phi_tip, n=400, extension=30.0):
    """From the tip at angle ``phi_tip`` back to angle 0 (the round window), then straight."""
    phi = np.linspace(phi_tip, 0.0, n)
    arc = np.c_[R * np.cos(phi), R * np.sin(phi), np.zeros(n)]
    line = arc[-1] + np.outer(np.linspace(0.5, extension, 60), [0.0, -1.0, 0.0])
    return np.vstack([arc, line]), curve_length(arc)


def helix_trajectory(a, b, t_tip, n=600, t_out=-6.0):
    """A helix about z from the tip (t = t_tip) down past the round window (t = 0)."""
    n_in = int(round(n * t_tip / (t_tip - t_out)))
    t = np.concatenate([np.linspace(t_tip, 0.0, n_in), np.linspace(0.0, t_out, n - n_in + 1)[1:]])
    x = np.c_[a * np.cos(t), a * np.sin(t), b * t]
    return x, arc_length(x)[n_in - 1]


def kabsch(p, q):
    """Best rotation and translation taking p onto q, and the residual."""
    pc, qc = p.mean(axis=0), q.mean(axis=0)
    u, _, vt = np.linalg.svd((p - pc).T @ (q - qc))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    residual = np.abs((p - pc) @ rot.T + qc - q).max()
    return rot, residual


# --- rigid motion ---------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_placing_along_a_straight_trajectory_is_a_rigid_motion(seed):
    rng = np.random.default_rng(seed)
    pts, faces = tube()
    cl, cs = straight_centreline()
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    start = rng.uniform(-5, 5, 3)
    # Short of the array length beyond the round window: the rest is extrapolated.
    traj = start + np.outer(np.sort(np.r_[0.0, rng.uniform(0, 25, 40), 25.0]), u)
    pl = place_array(pts, cl, cs, traj, entry_s=12.0, depth_mm=9.5, orientation=rng.normal(size=3))
    rot, residual = kabsch(pts, pl.points)
    assert residual < 1e-9
    assert np.isclose(np.linalg.det(rot), 1.0)
    assert np.allclose(rot @ [0.0, 0.0, 1.0], u, atol=1e-12)
    assert np.allclose(
        triangle_areas(pl.points, faces), triangle_areas(pts, faces), rtol=0, atol=1e-9
    )
    assert abs(length_change_percent(cl, pl.centreline)) < 1e-9
    change = area_change(pts, pl.points, faces)
    assert abs(change.mean_percent) < 1e-9 and change.std_percent < 1e-9
    validate_frames(pl.frames, tangents=np.tile(u, (len(cs), 1)), atol=1e-12)


# --- bending along a circle -----------------------------------------------------------


def test_bending_along_a_wide_circle_keeps_length_and_mean_area():
    R = 10.0
    pts, faces = tube()
    cl, cs = straight_centreline()
    traj, entry_s = circle_trajectory(R, phi_tip=2.0)  # 20 mm of arc before the window
    pl = place_array(pts, cl, cs, traj, entry_s=entry_s, depth_mm=18.0, modiolar_axis=Z_AXIS)
    assert abs(length_change_percent(cl, pl.centreline)) < 0.5
    change = area_change(pts, pl.points, faces)
    assert abs(change.mean_percent) < 2.0
    # Thin-tube bending: the side at distance r cos(ψ) from the centreline toward the
    # centre of curvature scales by 1 - (r / R) cos(ψ), so |change| <= 100 r / R = 4 %.
    assert np.abs(change.per_triangle_percent).max() < 100 * RADIUS / R * 1.05
    assert change.std_percent > 1.0  # the tube really bends
    # Contacts on the centreline stay on the circle; the contact side faces the centre.
    inside = pl.contacts_inside
    assert np.allclose(np.hypot(*pl.contact_positions[inside, :2].T), R, rtol=1e-4)
    ring = np.flatnonzero(np.isclose(pts[:, 0], RADIUS) & (pts[:, 2] < 18.0))
    assert np.allclose(np.hypot(*pl.points[ring, :2].T), R - RADIUS, rtol=1e-4)
    assert np.allclose(
        pl.points[:, 2][np.isclose(pts[:, 1], 0) & (pts[:, 2] < 18)], 0.0, atol=1e-12
    )


def test_angular_depth_and_contact_angles_on_a_circle():
    R, depth = 4.0, 15.0
    pts, _ = tube()
    cl, cs = straight_centreline()
    traj, entry_s = circle_trajectory(R, phi_tip=4.5)  # more than 180°: tests unwrapping
    rw = np.array([R, 0.0, 0.0])
    pl = place_array(
        pts, cl, cs, traj, entry_s=entry_s, depth_mm=depth, contact_s=CONTACTS, modiolar_axis=Z_AXIS
    )
    expected = np.degrees(depth / R)  # 214.9°
    assert np.isclose(
        angular_insertion_depth(pl, modiolar_axis=Z_AXIS, round_window=rw), expected, rtol=1e-4
    )
    m = contact_measures(pl, modiolar_axis=Z_AXIS, round_window=rw)
    inside = CONTACTS < depth
    assert np.allclose(
        m.angle_deg[inside], np.degrees((depth - CONTACTS[inside]) / R), rtol=1e-4, atol=1e-3
    )
    assert np.all(m.angle_deg[~inside] < 0)  # outside the round window
    assert np.allclose(m.distance_to_axis_mm[inside], R, rtol=1e-4)
    # A mirrored (other-ear) cochlea gives the same positive angles.
    mirror = np.diag([1.0, -1.0, 1.0])
    pl_m = place_array(
        pts, cl, cs, traj @ mirror, entry_s=entry_s, depth_mm=depth, modiolar_axis=Z_AXIS
    )
    assert np.isclose(
        angular_insertion_depth(pl_m, modiolar_axis=Z_AXIS, round_window=rw), expected, rtol=1e-4
    )
    # The generic path version agrees.
    path = traj[:400][::-1]  # the arc, from the window to the tip
    assert np.isclose(
        cochlear_angles(path, modiolar_axis=Z_AXIS, round_window=rw)[-1], np.degrees(4.5), rtol=1e-6
    )


# --- helix: the Bishop frame in placement ---------------------------------------------


def test_contacts_on_a_helix_stay_at_the_expected_radius():
    a, b = 2.5, 0.4
    c = np.hypot(a, b)
    tau = b / c**2
    pts, _ = tube()
    cl, cs = straight_centreline()
    traj, entry_s = helix_trajectory(a, b, t_tip=9.0)
    depth = 18.0
    pl = place_array(
        pts, cl, cs, traj, entry_s=entry_s, depth_mm=depth, contact_s=CONTACTS, modiolar_axis=Z_AXIS
    )
    inside = pl.contacts_inside
    sag = a * (1 - np.cos(0.5 * 15.0 / 599))  # chord sagitta of the sampled helix
    assert np.allclose(np.hypot(*pl.contact_positions[inside, :2].T), a, atol=1.5 * sag)
    # The contact side starts toward the axis (the Frenet normal N) and the Bishop frame
    # turns away from N at the rate τ: E_a = cos(ψ) N ∓ sin(ψ) B with ψ = τ (distance from
    # the round window). B has no radial part, so a contact-side surface point is at
    # sqrt((a - r cos ψ)² + (r sin ψ b / c)²) from the axis.
    side = np.flatnonzero(np.isclose(pts[:, 0], RADIUS) & (pts[:, 2] < depth))
    psi = tau * (depth - pts[side, 2])
    expected = np.hypot(a - RADIUS * np.cos(psi), RADIUS * np.sin(psi) * b / c)
    assert np.allclose(np.hypot(*pl.points[side, :2].T), expected, atol=2 * sag)
    # Without the frame's rotation the error would be visible: the sin term matters.
    assert np.abs(expected - (a - RADIUS)).max() > 20 * sag


# --- depth control --------------------------------------------------------------------


@pytest.mark.parametrize("depth", [3.0, 11.25, 19.9])
def test_the_tip_lands_at_depth_from_the_round_window(depth):
    pts, _ = tube()
    cl, cs = straight_centreline()
    traj, entry_s = helix_trajectory(2.5, 0.4, t_tip=8.5)
    pl = place_array(pts, cl, cs, traj, entry_s=entry_s, depth_mm=depth, modiolar_axis=Z_AXIS)
    tip_vertex = np.flatnonzero(np.all(pts == 0.0, axis=1))[0]
    assert np.allclose(pl.points[tip_vertex], point_at(traj, entry_s - depth), atol=1e-12)
    assert np.allclose(pl.centreline[0], point_at(traj, entry_s - depth), atol=1e-12)
    assert np.isclose(pl.trajectory_s[0], entry_s - depth)
    assert np.allclose(pl.entry_point, point_at(traj, entry_s), atol=1e-12)
    # Along the trajectory, the tip is `depth` deeper than the window.
    assert np.isclose(entry_s - nearest_on_polyline(traj, pl.centreline[:1]).s[0], depth, atol=1e-9)
    assert pl.depth_mm == depth


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_contacts_out_leaves_exactly_k_contacts_outside(k):
    pts, _ = tube()
    cl, cs = straight_centreline()
    traj, entry_s = circle_trajectory(4.0, phi_tip=5.0)
    pl = place_array(
        pts, cl, cs, traj, entry_s=entry_s, contacts_out=k, contact_s=CONTACTS, modiolar_axis=Z_AXIS
    )
    assert pl.n_contacts_outside == k
    assert np.array_equal(pl.contacts_inside, np.arange(12) < 12 - k)
    # Geometrically: the inside contacts project deeper than the round window, by at
    # least half a contact pitch.
    s_on_traj = nearest_on_polyline(traj, pl.contact_positions).s
    pitch = CONTACTS[1] - CONTACTS[0]
    margin = entry_s - s_on_traj
    assert np.all(margin[pl.contacts_inside] >= 0.5 * pitch - 1e-9)
    assert np.all(margin[~pl.contacts_inside] <= -0.5 * pitch + 1e-9)
    if k == 0:
        assert pl.depth_mm == min(entry_s, LENGTH)


def test_full_insertion_is_limited_by_the_trajectory_or_the_array():
    pts, _ = tube()
    cl, cs = straight_centreline()
    short, entry_short = circle_trajectory(4.0, phi_tip=3.0)  # 12 mm inside
    assert (
        place_array(pts, cl, cs, short, entry_s=entry_short, modiolar_axis=Z_AXIS).depth_mm
        == entry_short
    )
    long, entry_long = circle_trajectory(4.0, phi_tip=6.0)  # 24 mm inside > 20 mm array
    assert (
        place_array(pts, cl, cs, long, entry_s=entry_long, modiolar_axis=Z_AXIS).depth_mm == LENGTH
    )


def test_the_part_outside_continues_straight_when_the_trajectory_ends_early():
    R = 4.0
    pts, _ = tube()
    cl, cs = straight_centreline()
    phi = np.linspace(3.0, 0.0, 300)
    traj = np.c_[R * np.cos(phi), R * np.sin(phi), np.zeros_like(phi)]  # ends at the window
    pl = place_array(
        pts, cl, cs, traj, entry_s=curve_length(traj), depth_mm=10.0, modiolar_axis=Z_AXIS
    )
    u = (traj[-1] - traj[-2]) / np.linalg.norm(traj[-1] - traj[-2])
    out = cs > 10.0 + 1e-9
    offset = pl.centreline[out] - traj[-1]
    assert np.allclose(np.cross(offset, u), 0.0, atol=1e-12)
    assert np.allclose(offset @ u, cs[out] - 10.0, atol=1e-9)
    assert np.allclose(pl.frames[out, 0], u, atol=1e-12)


# --- orientation ----------------------------------------------------------------------


def contact_side_at_entry(pl, pts, depth):
    """Unit vector from the centreline to the +x surface at the round-window station."""
    i = np.flatnonzero(np.isclose(pts[:, 0], RADIUS) & np.isclose(pts[:, 2], depth))[0]
    j = np.flatnonzero(np.isclose(pl.centreline_s, depth))[0]
    v = pl.points[i] - pl.centreline[j]
    return v / np.linalg.norm(v), pl.frames[j, 0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_orientation_puts_the_contact_side_toward_the_requested_direction(seed):
    rng = np.random.default_rng(seed)
    depth = 12.0  # on a ring of the tube mesh (spacing 0.2 mm) and the centreline
    pts, _ = tube()
    cl, cs = straight_centreline()
    traj, entry_s = helix_trajectory(2.5, 0.4, t_tip=8.0)
    want = rng.normal(size=3)
    pl = place_array(pts, cl, cs, traj, entry_s=entry_s, depth_mm=depth, orientation=want)
    side, t = contact_side_at_entry(pl, pts, depth)
    perp = want - (want @ t) * t
    assert np.allclose(side, perp / np.linalg.norm(perp), atol=1e-12)
    # Default: toward the modiolar axis (the helix axis): horizontal, pointing inward.
    pl = place_array(pts, cl, cs, traj, entry_s=entry_s, depth_mm=depth, modiolar_axis=Z_AXIS)
    side, t = contact_side_at_entry(pl, pts, depth)
    inward = -pl.entry_point * [1.0, 1.0, 0.0]
    inward -= (inward @ t) * t
    assert np.allclose(side, inward / np.linalg.norm(inward), atol=1e-12)
    # An angle rolls it from there, right-handed about the trajectory tangent.
    angle = rng.uniform(-np.pi, np.pi)
    pl2 = place_array(
        pts, cl, cs, traj, entry_s=entry_s, depth_mm=depth, modiolar_axis=Z_AXIS, orientation=angle
    )
    side2, _ = contact_side_at_entry(pl2, pts, depth)
    n = inward / np.linalg.norm(inward)
    assert np.allclose(side2, np.cos(angle) * n + np.sin(angle) * np.cross(t, n), atol=1e-12)


# --- validation -----------------------------------------------------------------------


def test_depth_beyond_the_trajectory_is_an_insertion_error():
    pts, _ = tube()
    cl, cs = straight_centreline()
    traj, entry_s = circle_trajectory(4.0, phi_tip=2.0)  # 8 mm available
    msg = (
        "depth_mm=9 mm exceeds the insertion depth available along the trajectory: "
        f"{entry_s:.6g} mm from the round window (entry_s) to the trajectory's tip"
    )
    with pytest.raises(InsertionError, match=re.escape(msg)):
        place_array(pts, cl, cs, traj, entry_s=entry_s, depth_mm=9.0, modiolar_axis=Z_AXIS)
    with pytest.raises(InsertionError, match=re.escape("contacts_out=1 (depth 16.75 mm) exceeds")):
        place_array(
            pts,
            cl,
            cs,
            traj,
            entry_s=entry_s,
            contacts_out=1,
            contact_s=CONTACTS,
            modiolar_axis=Z_AXIS,
        )
    with pytest.raises(
        InsertionError,
        match=re.escape(
            f"contacts_out=0: the deepest possible insertion ({entry_s:.6g} mm) "
            "leaves 7 contact(s) outside"
        ),
    ):
        place_array(
            pts,
            cl,
            cs,
            traj,
            entry_s=entry_s,
            contacts_out=0,
            contact_s=CONTACTS,
            modiolar_axis=Z_AXIS,
        )
    long, entry_long = circle_trajectory(4.0, phi_tip=6.0)
    with pytest.raises(
        InsertionError, match=re.escape("depth_mm=21 mm exceeds the array length 20 mm")
    ):
        place_array(pts, cl, cs, long, entry_s=entry_long, depth_mm=21.0, modiolar_axis=Z_AXIS)


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        (
            {"depth_mm": 5.0, "contacts_out": 1, "contact_s": CONTACTS},
            "depth_mm, contacts_out: expected at most one of them, "
            "got depth_mm=5.0 and contacts_out=1",
        ),
        ({"contacts_out": 2}, "contact_s: required with contacts_out=2, got no contacts"),
        (
            {"contacts_out": 12, "contact_s": CONTACTS},
            "contacts_out: expected an integer in [0, 11] "
            "(the array has 12 contacts given in contact_s), got 12",
        ),
        (
            {"contacts_out": 1.5, "contact_s": CONTACTS},
            "contacts_out: expected an integer in [0, 11]",
        ),
        ({"depth_mm": -1.0}, "depth_mm: expected a positive number (mm), got -1.0"),
        ({"depth_mm": 5.0, "entry_s": 1e3}, "entry_s: expected a value in (0, "),
        (
            {"depth_mm": 5.0, "contact_s": [1.0, 25.0]},
            "contact_s: expected values in [0, 20] mm (on the array), got the range [1, 25]",
        ),
        (
            {"depth_mm": 5.0, "orientation": [1.0, 2.0]},
            "orientation: expected a non-zero direction of shape (3,) or an angle (rad), "
            "got [1.0, 2.0]",
        ),
        (
            {"depth_mm": 5.0, "modiolar_axis": [0.0, 0.0, 1.0]},
            "modiolar_axis: expected (point, direction), two 3-vectors (shape (2, 3)), "
            "got shape (3,)",
        ),
    ],
)
def test_bad_arguments_are_named(kwargs, msg):
    pts, _ = tube(n_rings=11)
    cl, cs = straight_centreline()
    traj, entry_s = circle_trajectory(4.0, phi_tip=3.0)
    kwargs = {"entry_s": entry_s, **kwargs}
    with pytest.raises(ConfigError, match=re.escape(msg)):
        place_array(pts, cl, cs, traj, **kwargs)


def test_bad_centreline_orientation_and_axis_are_named():
    pts, _ = tube(n_rings=11)
    cl, cs = straight_centreline()
    traj, entry_s = circle_trajectory(4.0, phi_tip=3.0)
    kw = {"entry_s": entry_s, "depth_mm": 5.0}
    cases = [
        ((cl, cs[::-1]), {}, "centreline_s: expected strictly increasing arc lengths"),
        ((cl, cs - 1.0), {}, "centreline_s: expected arc lengths >= 0 from the tip, got -1.0"),
        ((cl[:, [2, 1, 0]], cs), {"modiolar_axis": Z_AXIS},
         "centreline: expected the reference array along +z with the contact side toward +x"),
        ((cl, cs), {"orientation": np.inf}, "orientation: expected a finite angle (rad), got inf"),
        # The round window is crossed at (4, 0, 0): an axis through it gives no direction.
        ((cl, cs), {"modiolar_axis": (np.array([4.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))},
         "modiolar_axis: the round-window crossing lies on the modiolar axis"),
    ]
    for (centreline, centreline_s), extra, msg in cases:
        with pytest.raises(ConfigError, match=re.escape(msg)):
            place_array(pts, centreline, centreline_s, traj, **kw, **extra)


def test_orientation_along_the_trajectory_is_rejected():
    pts, _ = tube(n_rings=11)
    cl, cs = straight_centreline()
    traj = np.outer(np.linspace(0.0, 30.0, 31), [0.0, 0.6, 0.8])
    msg = (
        "orientation: expected a direction not parallel to the trajectory at the round "
        "window (tangent [0.0, 0.6, 0.8]), got [0.0, -1.2, -1.6]"
    )
    with pytest.raises(ConfigError, match=re.escape(msg)):
        place_array(pts, cl, cs, traj, entry_s=10.0, depth_mm=5.0, orientation=[0.0, -1.2, -1.6])


def test_the_result_is_frozen_and_read_only():
    pts, _ = tube(n_rings=11)
    cl, cs = straight_centreline()
    traj, entry_s = circle_trajectory(4.0, phi_tip=3.0)
    pl = place_array(pts, cl, cs, traj, entry_s=entry_s, depth_mm=5.0, modiolar_axis=Z_AXIS)
    assert isinstance(pl, Placement)
    with pytest.raises(AttributeError):
        pl.depth_mm = 1.0
    with pytest.raises(ValueError):
        pl.points[0, 0] = 1.0


# --- penetration ----------------------------------------------------------------------


def fibonacci_sphere(n, radius):
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z**2)
    return radius * np.c_[r * np.cos(phi), r * np.sin(phi), z]


@pytest.fixture(scope="module")
def sphere():
    trimesh = pytest.importorskip("trimesh")
    pytest.importorskip("vtkmodules")
    s = trimesh.creation.icosphere(subdivisions=4, radius=2.0)
    return TriSurface(points=s.vertices, faces=s.faces)


# The icosphere is inscribed in the true sphere; its faces sag by at most ~1e-3 R.
SAG = 2e-3 * 2.0


@pytest.mark.parametrize("radius", [0.5, 1.0, 1.9])
def test_points_inside_the_sphere_do_not_penetrate(sphere, radius):
    assert max_penetration(fibonacci_sphere(2000, radius), sphere) == 0.0


@pytest.mark.parametrize("radius", [2.1, 2.5, 3.0])
def test_penetration_of_an_outer_sphere_is_the_radial_gap(sphere, radius):
    pts = fibonacci_sphere(2000, radius)
    d = signed_distance(pts, sphere)
    assert np.all(d > 0)
    assert np.allclose(d, radius - 2.0, atol=SAG)
    assert abs(max_penetration(pts, sphere) - (radius - 2.0)) < SAG


def test_penetration_is_the_deepest_point_and_ignores_face_orientation(sphere):
    rng = np.random.default_rng(4)
    radii = rng.uniform(0.2, 2.35, 3000)
    pts = fibonacci_sphere(3000, 1.0) * radii[:, None]
    expected = radii.max() - 2.0
    flipped = TriSurface(points=sphere.points, faces=sphere.faces[:, ::-1])
    for surface in (sphere, flipped):
        assert abs(max_penetration(pts, surface) - expected) < SAG
        d = signed_distance(pts, surface)
        assert np.all(d[radii < 1.95] < 0)  # inside is negative


def test_contacts_out_in_a_short_duct_goes_as_deep_as_it_can():
    # contacts_out=1 asks for the window half-way between the last two contacts (16.75 mm);
    # a duct 16.4 mm long still keeps the 11th contact 0.4 mm inside, so the array goes to
    # the end of the duct with exactly one contact outside.
    pts, _ = tube()
    cl, cs = straight_centreline()
    traj, entry_s = circle_trajectory(4.0, phi_tip=16.4 / 4.0)
    assert np.isclose(entry_s, 16.4, atol=1e-6)
    pl = place_array(pts, cl, cs, traj, entry_s=entry_s, contacts_out=1, contact_s=CONTACTS,
                     modiolar_axis=Z_AXIS)
    assert np.isclose(pl.depth_mm, entry_s)
    assert pl.n_contacts_outside == 1
    # 16.2 mm leaves the 11th contact's centre 0.2 mm inside: too close, refused.
    traj, entry_s = circle_trajectory(4.0, phi_tip=16.2 / 4.0)
    with pytest.raises(InsertionError, match=re.escape("contacts_out=1 (depth 16.75 mm) exceeds")):
        place_array(pts, cl, cs, traj, entry_s=entry_s, contacts_out=1, contact_s=CONTACTS,
                    modiolar_axis=Z_AXIS)


def test_signed_distance_is_the_surface_signed_distance(sphere):
    pts = fibonacci_sphere(500, 1.0) * np.linspace(0.2, 3.0, 500)[:, None]
    flipped = TriSurface(points=sphere.points, faces=sphere.faces[:, ::-1])
    for surface in (sphere, flipped):
        assert np.array_equal(signed_distance(pts, surface), sphere.signed_distance(pts))
    assert signed_distance(np.zeros((0, 3)), sphere).shape == (0,)
    with pytest.raises(ConfigError, match=re.escape("closed_surface: expected a TriSurface")):
        signed_distance(pts, sphere.points)
    empty = TriSurface(points=sphere.points, faces=np.zeros((0, 3), dtype=np.int64))
    with pytest.raises(ConfigError, match=re.escape("closed_surface: expected a closed surface")):
        signed_distance(pts, empty)
