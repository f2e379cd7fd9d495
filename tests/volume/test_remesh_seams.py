"""Seam remeshing with MMG (``remesh_seams``): the labyrinth's boolean seams mended, the
cochlea's own triangles kept."""

import math

import manifold3d
import numpy as np
import pytest

from cimodel.anatomy import build_cochlea, clip_labyrinth, labyrinth_parts
from cimodel.errors import ConfigError
from cimodel.geometry.quality import triangle_mean_ratio
from cimodel.geometry.surface import TriSurface
from cimodel.volume.remesh import remesh_seams


def _triangle_keys(points, faces):
    """One hashable key per triangle: its three points, sorted, rounded to 1e-9 mm."""
    tri = np.round(points[faces], 9)
    return {tuple(sorted(map(tuple, t))) for t in tri}


def _sphere(radius, centre, n=48):
    m = manifold3d.Manifold.sphere(radius, n).translate(tuple(centre))
    mesh = m.to_mesh64()
    return m, np.asarray(mesh.vert_properties)[:, :3].copy(), np.asarray(mesh.tri_verts).astype(np.int64)


def test_two_spheres_joined_are_mended_on_the_union_of_spheres():
    """Analytic oracle: two overlapping spheres (R = 1 and 0.8 mm, centres 1.3 mm apart),
    one kept fixed. The remeshed union lies on the spheres, encloses the lens formula's
    volume, and keeps the fixed sphere's triangles away from the seam."""
    r1, r2, d = 1.0, 0.8, 1.3
    a, pa, fa = _sphere(r1, (0.0, 0.0, 0.0), 96)
    b, _, _ = _sphere(r2, (d, 0.0, 0.0), 48)
    u = (a + b).to_mesh64()
    pts = np.asarray(u.vert_properties)[:, :3].copy()
    fcs = np.asarray(u.tri_verts).astype(np.int64)
    union = TriSurface(pts, fcs)
    assert triangle_mean_ratio(pts, fcs).min() < 0.1  # the boolean's seam slivers
    out = remesh_seams(union, TriSurface(pa, fa), size=0.1, min_size=0.03, hausdorff=0.005)
    # closed, and well shaped everywhere
    assert np.all(out.edges_unique_counts == 2)
    assert triangle_mean_ratio(out.points, out.faces).min() >= 0.3
    # every vertex on one of the spheres (the seam may be rounded within a few hausd)
    x = out.points
    dev = np.minimum(np.abs(np.linalg.norm(x, axis=1) - r1), np.abs(np.linalg.norm(x - [d, 0, 0], axis=1) - r2))
    assert dev.max() < 0.03
    # the volume of the union of two balls (the lens formula), less the polygon's shortfall
    # on the sphere (the same for the union before remeshing)
    lens = (math.pi * (r1 + r2 - d) ** 2 * (d ** 2 + 2 * d * r2 - 3 * r2 ** 2 + 2 * d * r1 + 6 * r1 * r2 - 3 * r1 ** 2)
            / (12 * d))
    exact = 4 / 3 * math.pi * (r1 ** 3 + r2 ** 3) - lens
    assert union.volume == pytest.approx(exact, rel=0.02)
    assert out.volume == pytest.approx(union.volume, rel=0.01)
    # the fixed sphere's triangles are kept exactly, bar those near the seam
    kept = _triangle_keys(out.points, out.faces) & _triangle_keys(pa, fa)
    far = np.linalg.norm(pa[fa].mean(axis=1) - [d, 0, 0], axis=1) > r2 + 0.3
    assert _triangle_keys(pa, fa[far]) <= kept


@pytest.fixture(scope="module")
def clipped():
    cochlea = build_cochlea()
    return cochlea, clip_labyrinth(cochlea, labyrinth_parts(cochlea), 2.0)


def test_the_labyrinths_seams_are_mended_and_the_cochleas_triangles_kept(clipped):
    cochlea, fluid = clipped
    lumen = cochlea.lumen
    q_lumen = triangle_mean_ratio(lumen.points, lumen.faces).min()
    assert triangle_mean_ratio(fluid.points, fluid.faces).min() < 0.05  # the seams before
    out = remesh_seams(fluid, lumen, regions=("basal_cap",), keep=("basal_cap",))  # as the pipeline does
    assert np.all(out.edges_unique_counts == 2)
    assert triangle_mean_ratio(out.points, out.faces).min() >= min(0.3, q_lumen) - 1e-9
    assert out.volume == pytest.approx(fluid.volume, rel=0.005)
    # the cochlea's triangles are kept exactly but for a band at the duct to the vestibule
    out_keys = _triangle_keys(out.points, out.faces)
    kept = len(out_keys & _triangle_keys(lumen.points, lumen.faces))
    assert kept > 0.97 * len(lumen.faces)
    # the basal cap (the array's way in, kept though the band reaches it) whole, in its
    # plane, with its area: the round-window cut needs a flat cap
    assert _triangle_keys(lumen.points, lumen.faces[lumen.regions["basal_cap"]]) <= out_keys
    def cap_of(surface):
        f = surface.faces[surface.regions["basal_cap"]]
        return surface.points[np.unique(f)], surface.face_areas[surface.regions["basal_cap"]].sum()

    old_pts, old_area = cap_of(lumen)
    centre = old_pts.mean(axis=0)
    normal = np.linalg.svd(old_pts - centre)[2][-1]
    new_pts, new_area = cap_of(out)
    assert np.abs((new_pts - centre) @ normal).max() < 1e-9
    assert new_area == pytest.approx(old_area, rel=1e-3)
    assert set(out.regions) == {"basal_cap"}
    # the new vertices lie on the old surface, within a few times the Hausdorff bound
    assert np.abs(fluid.signed_distance(out.points)).max() < 0.1


def test_a_canal_cap_that_meets_the_vestibule_is_one_more_seam():
    """On a shape-model ear whose canals run along the vestibule, the 2 mm cuts' discs
    meet it (the union splits their faces): the seams are mended like the others, to the
    cochlea's own smallest triangle quality."""
    from cimodel.ssm import default_model

    model = default_model()
    ear = model.sample_inner_ear(36)  # its 2 mm discs meet the vestibule most (249 cap faces)
    lumen = ear.cochlea.lumen
    fluid = clip_labyrinth(ear.cochlea, model.labyrinth.parts(ear.cochlea, ear.metadata["labyrinth_weights"]), 2.0)
    # a disc meets the vestibule: the union split some of its faces (six fans of 28 else)
    assert len(fluid.regions["canal_cap"]) > 6 * 28
    out = remesh_seams(fluid, lumen, regions=("basal_cap",), keep=("basal_cap",))
    assert np.all(out.edges_unique_counts == 2)
    assert triangle_mean_ratio(out.points, out.faces).min() >= triangle_mean_ratio(lumen.points, lumen.faces).min() - 1e-9


def test_remesh_seams_validation(clipped):
    cochlea, fluid = clipped
    with pytest.raises(ConfigError, match="fixed: expected a TriSurface, got str"):
        remesh_seams(fluid, "lumen")
    with pytest.raises(ConfigError, match="size: expected a positive number"):
        remesh_seams(fluid, cochlea.lumen, size=-1.0)
    with pytest.raises(ConfigError, match="min_size: expected at most size"):
        remesh_seams(fluid, cochlea.lumen, size=0.1, min_size=0.2)
    with pytest.raises(ConfigError, match=r"regions: expected names of the surface's regions .* unknown \['nope'\]"):
        remesh_seams(fluid, cochlea.lumen, regions=("nope",))
    with pytest.raises(ConfigError, match=r"keep: expected names among the regions carried over \['basal_cap'\]"):
        remesh_seams(fluid, cochlea.lumen, regions=("basal_cap",), keep=("round_window",))
    with pytest.raises(ConfigError, match="rings: expected a non-negative integer"):
        remesh_seams(fluid, cochlea.lumen, rings=-1)
