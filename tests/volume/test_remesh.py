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
from cimodel.geometry.quality import triangle_mean_ratio
from cimodel.geometry.surface import TriSurface
from cimodel.ssm import default_model
from cimodel.volume.remesh import remesh_surface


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
