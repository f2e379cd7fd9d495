"""Surface remeshing with MMG (``remesh_surface``): analytic surfaces, the labyrinth's seams,
the shape model's lumen as the pipeline remeshes it."""

import dataclasses
import math

import manifold3d
import numpy as np
import pytest
from scipy.spatial import cKDTree

from cimodel.anatomy import clip_labyrinth
from cimodel.errors import ConfigError
from cimodel.geometry.intersections import find_intersections
from cimodel.geometry.quality import triangle_mean_ratio
from cimodel.geometry.rays import wall_thickness
from cimodel.geometry.surface import TriSurface
from cimodel.ssm import default_model
from cimodel.volume.remesh import MIN_GAP_MM, open_gaps, refinement_sizes, remesh_surface


def _kept(out, points, faces):
    """Whether each triangle ``faces`` of ``points`` is a triangle of ``out`` (its points within
    1e-8 mm: the remesher puts its input on a 2^-30 mm grid)."""
    d, idx = cKDTree(out.points).query(points)
    tri = np.sort(idx[faces], axis=1)
    have = {tuple(t) for t in np.sort(out.faces, axis=1)}
    close = (d[faces] < 1e-8).all(axis=1)
    return close & np.array([tuple(t) in have for t in tri])


def _uv_sphere(n_lon: int = 48, n_lat: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """The unit sphere as a latitude-longitude grid: fans of needles at the poles."""
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    pts = [[0.0, 0.0, 1.0]]
    pts += [[np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)] for t in th for p in ph]
    pts.append([0.0, 0.0, -1.0])
    f = [[0, 1 + j, 1 + (j + 1) % n_lon] for j in range(n_lon)]
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + (j + 1) % n_lon
            f += [[a, a + n_lon, b + n_lon], [a, b + n_lon, b]]
    last, base = len(pts) - 1, 1 + (n_lat - 2) * n_lon
    f += [[last, base + (j + 1) % n_lon, base + j] for j in range(n_lon)]
    return np.asarray(pts), np.asarray(f)


def test_a_poor_sphere_is_remeshed_onto_the_sphere_its_cap_kept():
    """Analytic oracle: the unit sphere's grid (needles at the poles) remeshed at 0.1 mm
    with a 0.002 mm Hausdorff bound. MMG's new vertices lie on the smooth surface through
    the grid (not on its chords): on the sphere, enclosing nearly the ball's volume, and the
    kept cap's triangles are kept exactly."""
    pts, faces = _uv_sphere()
    surf = TriSurface(pts, faces, {"north": np.flatnonzero(pts[faces].mean(axis=1)[:, 2] > 0.6)})
    assert triangle_mean_ratio(pts, faces).min() < 0.25
    out = remesh_surface(surf, size=0.1, min_size=0.02, hausdorff=0.002)
    assert np.all(out.edges_unique_counts == 2)
    assert out.volume > 0  # the orientation kept
    ball = 4.0 / 3.0 * math.pi
    assert surf.volume < 0.96 * ball  # the grid's chords
    assert out.volume == pytest.approx(ball, rel=0.01)
    r = np.linalg.norm(out.points, axis=1)
    assert np.abs(r - 1.0).max() < 1.0 - np.cos(np.pi / 8)  # within the grid's own sag
    assert np.median(np.abs(r - 1.0)) < 0.005
    q = triangle_mean_ratio(out.points, out.faces)
    assert q.min() > 0.4 and q.mean() > 0.9
    edges = np.linalg.norm(out.points[out.faces[:, [1, 2, 0]]] - out.points[out.faces], axis=-1)
    assert edges.max() < 0.1 * 1.5
    # the region carried over: the new triangles within the old region's latitude
    north = out.points[out.faces[out.regions["north"]]].mean(axis=1)
    assert set(out.regions) == {"north"} and len(north) > 0
    assert north[:, 2].min() > 0.5 and np.count_nonzero(out.points[out.faces].mean(axis=1)[:, 2] > 0.75) <= len(north)


def test_two_spheres_joined_are_mended_on_the_union_of_spheres():
    """Analytic oracle: two overlapping spheres (R = 1 and 0.8 mm, centres 1.3 mm apart),
    joined by a boolean (slivers along the seam), the big one's triangles kept (``fixed``),
    as the labyrinth's seams are mended. The remeshed union lies on the spheres, encloses
    the lens formula's volume and keeps the fixed sphere's triangles away from the seam."""
    r1, r2, d = 1.0, 0.8, 1.3
    a = manifold3d.Manifold.sphere(r1, 96)
    ma = a.to_mesh64()
    pa, fa = np.asarray(ma.vert_properties)[:, :3].copy(), np.asarray(ma.tri_verts).astype(np.int64)
    b = manifold3d.Manifold.sphere(r2, 48).translate((d, 0.0, 0.0))
    u = (a + b).to_mesh64()
    union = TriSurface(np.asarray(u.vert_properties)[:, :3].copy(), np.asarray(u.tri_verts).astype(np.int64))
    assert triangle_mean_ratio(union.points, union.faces).min() < 0.1  # the boolean's seam slivers
    out = remesh_surface(union, fixed=TriSurface(pa, fa), size=0.1, min_size=0.03, hausdorff=0.005,
                         min_quality=0.3)
    assert np.all(out.edges_unique_counts == 2)
    assert triangle_mean_ratio(out.points, out.faces).min() >= 0.3
    x = out.points
    dev = np.minimum(np.abs(np.linalg.norm(x, axis=1) - r1), np.abs(np.linalg.norm(x - [d, 0, 0], axis=1) - r2))
    assert dev.max() < 0.03
    lens = (math.pi * (r1 + r2 - d) ** 2 * (d ** 2 + 2 * d * r2 - 3 * r2 ** 2 + 2 * d * r1 + 6 * r1 * r2 - 3 * r1 ** 2)
            / (12 * d))
    exact = 4 / 3 * math.pi * (r1 ** 3 + r2 ** 3) - lens
    assert union.volume == pytest.approx(exact, rel=0.02)
    assert out.volume == pytest.approx(union.volume, rel=0.01)
    far = np.linalg.norm(pa[fa].mean(axis=1) - [d, 0, 0], axis=1) > r2 + 0.3
    assert _kept(out, pa, fa[far]).all()


@pytest.fixture(scope="module")
def cochlea():
    """The shape model's mean cochlea, as the pipeline builds a patient."""
    model = default_model()
    return model.instance(np.zeros(model.n_modes))


def _check_as_the_pipeline_needs(before, after, on_old=0.01):
    """Closed, well shaped, the basal cap whole and flat, on the old surface."""
    assert np.all(after.edges_unique_counts == 2)
    free = np.setdiff1d(np.arange(len(after.faces)), after.regions["basal_cap"])
    assert triangle_mean_ratio(after.points, after.faces[free]).min() >= 0.3
    assert after.volume == pytest.approx(before.volume, rel=0.005)
    cap = before.regions["basal_cap"]
    assert _kept(after, before.points, before.faces[cap]).all()
    assert len(after.regions["basal_cap"]) == len(cap)
    assert set(after.regions) == {"basal_cap"}
    # the new wall within twice the Hausdorff bound of the old
    assert np.abs(before.signed_distance(after.points)).max() < on_old


def test_the_lumen_as_the_pipeline_remeshes_it(cochlea):
    """The shape model's grid of rings and sections (needles at the apex, mean ratio
    0.73) becomes near-equilateral triangles within 0.01 mm of it."""
    lumen = cochlea.lumen
    q0 = triangle_mean_ratio(lumen.points, lumen.faces)
    assert lumen.faces.shape == (21792, 3)
    assert q0.min() < 0.3 and q0.mean() < 0.8
    out = remesh_surface(lumen, regions=("basal_cap",), keep=("basal_cap",))
    _check_as_the_pipeline_needs(lumen, out)
    assert triangle_mean_ratio(out.points, out.faces).mean() > 0.95


def test_the_same_bits_from_a_surface_one_ulp_away(cochlea):
    """The input is put on the soup's grid: the same lumen built in another process (a last
    bit different in a third of its coordinates) gives the same remeshed surface."""
    lumen = cochlea.lumen
    rng = np.random.default_rng(0)
    pts = lumen.points.copy()
    pick = rng.random(pts.shape) < 1 / 3
    pts[pick] = np.nextafter(pts[pick], np.where(rng.random(int(pick.sum())) < 0.5, -np.inf, np.inf))
    a = remesh_surface(lumen, regions=("basal_cap",), keep=("basal_cap",))
    b = remesh_surface(TriSurface(pts, lumen.faces, lumen.regions), regions=("basal_cap",), keep=("basal_cap",))
    assert np.array_equal(a.points, b.points) and np.array_equal(a.faces, b.faces)


def test_the_labyrinths_seams_are_mended_the_walls_triangles_kept(cochlea):
    """As the pipeline builds the fluid with the vestibule: the labyrinth joined to the
    remeshed wall, then its seams mended, the wall's own triangles kept."""
    wall = remesh_surface(cochlea.lumen, regions=("basal_cap", "round_window"), keep=("basal_cap",))
    model = default_model()
    parts = model.labyrinth.parts(cochlea, np.zeros(model.labyrinth.n_modes))
    fluid = clip_labyrinth(dataclasses.replace(cochlea, lumen=wall), parts, 2.0)
    assert triangle_mean_ratio(fluid.points, fluid.faces).min() < 0.05  # the seams before
    out = remesh_surface(fluid, fixed=wall, size=0.25, min_size=0.06, hausdorff=0.03, min_quality=0.3,
                         regions=("basal_cap",), keep=("basal_cap",))
    _check_as_the_pipeline_needs(fluid, out, on_old=0.1)
    assert np.count_nonzero(_kept(out, wall.points, wall.faces)) > 0.97 * len(wall.faces)


def test_remesh_surface_validation(cochlea):
    lumen = cochlea.lumen
    with pytest.raises(ConfigError, match="surface: expected a TriSurface"):
        remesh_surface("lumen")
    with pytest.raises(ConfigError, match="size: expected a positive"):
        remesh_surface(lumen, size=-1.0)
    with pytest.raises(ConfigError, match="min_size: expected at most size"):
        remesh_surface(lumen, size=0.1, min_size=0.2)
    with pytest.raises(ConfigError, match="gradation"):
        remesh_surface(lumen, gradation=0.5)
    with pytest.raises(ConfigError, match=r"regions: .*unknown \['nope'\]"):
        remesh_surface(lumen, regions=("nope",))
    with pytest.raises(ConfigError, match="keep: expected names among the regions carried over"):
        remesh_surface(lumen, regions=("basal_cap",), keep=("round_window",))
    with pytest.raises(ConfigError, match="fixed: expected None or a TriSurface"):
        remesh_surface(lumen, fixed=lumen.points)
    with pytest.raises(ConfigError, match="rings: expected a non-negative integer"):
        remesh_surface(lumen, rings=-1)
    with pytest.raises(ConfigError, match="min_quality"):
        remesh_surface(lumen, min_quality=2.0)
    with pytest.raises(ConfigError, match="expected a closed surface"):
        remesh_surface(TriSurface(lumen.points, lumen.faces[1:]))
    with pytest.raises(ConfigError, match="min_gap: expected a positive"):
        remesh_surface(lumen, min_gap=0.0)
    with pytest.raises(ConfigError, match=r"max_sizes: expected \(\d+,\) positive mm"):
        remesh_surface(lumen, max_sizes=np.ones(3))
    with pytest.raises(ConfigError, match="gap: expected a positive"):
        open_gaps(lumen, -0.01)
    with pytest.raises(ConfigError, match="fixed_vertices: expected a"):
        open_gaps(lumen, fixed_vertices=np.ones(3, dtype=bool))
    with pytest.raises(ConfigError, match="factor"):
        refinement_sizes(lumen, lumen, np.zeros((1, 3)), factor=2.0)


def _ico(centre, radius=1.0, subdivisions=4, inward=False):
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    faces = ico.faces[:, ::-1] if inward else ico.faces
    return np.asarray(ico.vertices) + centre, np.asarray(faces)


def _thinnest(surface, side):
    return float(wall_thickness(surface.points, surface.faces, surface.vertex_normals, max_mm=0.05,
                                side=side).min())


def test_open_gaps_opens_a_septum_between_two_spheres_and_a_thin_shell():
    """Oracles: (1) two unit spheres whose centres are 2.004 mm apart (a septum of 0.004 mm
    outside the surface, at one spot) are moved apart near that spot only, to at least 0.95 of
    the gap, by no more than 0.005 mm, and do not cross; (2) a shell between spheres of
    radius 1 and 0.996 (the inner one turned inwards: a body 0.004 mm thick inside the
    surface everywhere) becomes at least 0.0095 mm thick, each wall moved by about 0.003 mm;
    with the outer sphere's vertices fixed, only the inner one moves, by about 0.006 mm; (3) a
    surface without a thin body comes back as it was."""
    a, fa = _ico(np.zeros(3))
    b, fb = _ico(np.array([2.004, 0.0, 0.0]))
    pair = TriSurface(np.vstack([a, b]), np.vstack([fa, fb + len(a)]))
    assert _thinnest(pair, "outside") < 0.0045
    opened, info = open_gaps(pair)
    assert info["thinnest_mm"] < 0.0045 and info["thinnest_after_mm"] >= 0.95 * MIN_GAP_MM
    assert _thinnest(opened, "outside") >= 0.95 * MIN_GAP_MM
    move = np.linalg.norm(opened.points - pair.points, axis=1)
    assert 0.002 < move.max() <= 0.5 * MIN_GAP_MM + 1e-9
    far = np.linalg.norm(pair.points - [1.002, 0.0, 0.0], axis=1) > 0.5
    assert np.all(move[far] == 0.0)
    assert len(find_intersections(opened.points, opened.faces).pairs) == 0

    outer, fo = _ico(np.zeros(3), 1.0)
    inner, fi = _ico(np.zeros(3), 0.996, inward=True)
    shell = TriSurface(np.vstack([outer, inner]), np.vstack([fo, fi + len(outer)]))
    opened, info = open_gaps(shell)
    assert _thinnest(opened, "inside") >= 0.95 * MIN_GAP_MM
    r = np.linalg.norm(opened.points, axis=1)
    assert r[: len(outer)].mean() == pytest.approx(1.003, abs=5e-4)
    assert r[len(outer):].mean() == pytest.approx(0.993, abs=5e-4)
    still = np.zeros(len(shell.points), dtype=bool)
    still[: len(outer)] = True
    held, _ = open_gaps(shell, fixed_vertices=still)
    np.testing.assert_array_equal(held.points[: len(outer)], shell.points[: len(outer)])
    assert np.linalg.norm(held.points[len(outer):], axis=1).mean() == pytest.approx(0.990, abs=5e-4)

    one = TriSurface(*_ico(np.zeros(3)))
    same, info = open_gaps(one)
    assert same is one and info["vertices_moved"] == 0 and info["rounds"] == 0 and info["thinnest_mm"] is None


def test_remeshing_refined_round_failed_tetrahedra():
    """``refinement_sizes`` halves the edges of a remeshed sphere within 0.25 mm of one point
    (and leaves the rest unbounded); remeshed with them, the edges there are about half as
    long as elsewhere. (The bounds sit on the input's vertices, MMG's background mesh: the
    icosphere's edges are 0.08 mm.)"""
    sphere = TriSurface(*_ico(np.zeros(3)))
    first = remesh_surface(sphere, size=0.2, min_size=0.02, hausdorff=0.005)
    spot = np.array([[1.0, 0.0, 0.0]])
    bounds = refinement_sizes(sphere, first, spot)
    near = np.linalg.norm(sphere.points - spot, axis=1) <= 0.25
    assert np.all(np.isfinite(bounds[near]))
    assert np.isfinite(bounds).sum() <= near.sum() + 3 and np.all(bounds[np.isfinite(bounds)] < 0.15)
    assert np.all(np.isinf(refinement_sizes(sphere, first, np.zeros((0, 3)))))
    again = remesh_surface(sphere, size=0.2, min_size=0.02, hausdorff=0.005, max_sizes=bounds)
    e = again.edges_unique
    mid = again.points[e].mean(axis=1)
    length = np.linalg.norm(again.points[e[:, 0]] - again.points[e[:, 1]], axis=1)
    close = np.linalg.norm(mid - spot, axis=1) < 0.1
    away = np.linalg.norm(mid - spot, axis=1) > 1.0
    assert np.median(length[close]) < 0.65 * np.median(length[away])
