"""The statistical shape model: Procrustes, PCA, instances, bounds, projection, I/O, metrics."""

import re
import warnings

import numpy as np
import pytest

from cimodel.anatomy import measure_cochlea
from cimodel.errors import ShapeModelError
from cimodel.ssm import (
    WeightsClippedWarning,
    build_synthetic_model,
    default_model,
    default_model_path,
    fit_transform,
    generalised_procrustes,
    load_shape_model,
    model_metrics,
)
from cimodel.ssm.procrustes import apply_transform


def _rotation(rng):
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.fixture(scope="module")
def full_model():
    return build_synthetic_model(8, seed=5, variance_kept=1.0, labyrinth=False)


def test_fit_transform_recovers_rigid_and_similarity():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((50, 3))
    r, t = _rotation(rng), rng.standard_normal(3)
    y = x @ r.T + t
    m = fit_transform(x, y, "rigid")
    np.testing.assert_allclose(apply_transform(m, x), y, atol=1e-12)
    m = fit_transform(x, 2.5 * y, "similarity")
    np.testing.assert_allclose(apply_transform(m, x), 2.5 * y, atol=1e-12)


def test_gpa_removes_poses():
    rng = np.random.default_rng(1)
    base = rng.standard_normal((40, 3))
    shapes = np.stack([base @ _rotation(rng).T + rng.standard_normal(3) for _ in range(6)])
    aligned, mean, mats = generalised_procrustes(shapes, "rigid")
    np.testing.assert_allclose(aligned, np.broadcast_to(mean, aligned.shape), atol=1e-9)
    np.testing.assert_allclose(mean, base @ fit_transform(base, shapes[0])[:3, :3].T
                               + fit_transform(base, shapes[0])[:3, 3], atol=1e-9)


def test_training_shape_reconstructed_to_1e6_mm(full_model):
    for i in range(len(full_model.training)):
        w, _, resid = full_model.project(full_model.training[i], align=False)
        x = full_model.instance_points(w, bound=np.inf)
        assert np.abs(x - full_model.training[i]).max() < 1e-6
        assert resid < 1e-6


def test_save_load_round_trip(full_model, tmp_path):
    path = full_model.save(tmp_path / "m.npz")
    m2 = load_shape_model(path)
    np.testing.assert_array_equal(m2.mean, full_model.mean)
    np.testing.assert_array_equal(m2.std, full_model.std)
    np.testing.assert_allclose(m2.training, full_model.training, atol=1e-9)
    assert m2.metadata["synthetic"] is True and m2.metadata["units"] == "mm"
    assert m2.metadata["alignment"] == "rigid" and "version" in m2.metadata
    np.testing.assert_array_equal(m2.instance([1, -1]).lumen.points, full_model.instance([1, -1]).lumen.points)


def test_weights_beyond_bound_refused_with_mode_and_bound(full_model):
    with pytest.raises(ShapeModelError, match=re.escape("mode 2 has weight 3.5 SD, beyond the bound of ±3 SD")):
        full_model.instance([0.0, 3.5])
    with pytest.raises(ShapeModelError, match="expected at most 7 values"):
        full_model.instance(np.zeros(8))


def test_weights_clipped_with_warning(full_model):
    with pytest.warns(WeightsClippedWarning, match="mode 1 has weight -4 SD"):
        c = full_model.instance([-4.0], clip=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ref = full_model.instance([-3.0])
    np.testing.assert_allclose(c.lumen.points, ref.lumen.points)


def test_instance_carries_landmarks_and_moves_them(full_model):
    a, b = full_model.instance([2.0]), full_model.instance([-2.0])
    assert set(a.landmarks) == {"modiolar_axis", "lateral_wall", "organ_of_corti", "st_centreline", "round_window"}
    assert not np.allclose(a.landmarks["lateral_wall"], b.landmarks["lateral_wall"])
    assert a.metadata["source"] == "ssm" and a.metadata["synthetic"] is True
    m = measure_cochlea(a)
    assert 20 < m.cdl_oc_mm < 45


def test_projection_of_rotated_instance(full_model):
    rng = np.random.default_rng(3)
    w = np.array([1.2, -0.7, 0.4])
    x = full_model.instance_points(w)
    r, t = _rotation(rng), np.array([3.0, -2.0, 1.0])
    w2, pose, resid = full_model.project(x @ r.T + t)
    np.testing.assert_allclose(w2[:3], w, atol=1e-6)
    np.testing.assert_allclose(w2[3:], 0.0, atol=1e-6)
    assert resid < 1e-6


def test_mean_of_modes_is_zero_sum_and_orthonormal(full_model):
    k = full_model.n_modes
    flat = full_model.modes.reshape(k, -1)
    np.testing.assert_allclose(flat @ flat.T, np.eye(k), atol=1e-9)
    assert np.all(np.diff(full_model.std) <= 0)


def test_variance_kept_chooses_modes():
    m = build_synthetic_model(8, seed=5, variance_kept=0.9, labyrinth=False)
    assert m.explained_variance_ratio.sum() >= 0.9
    assert m.explained_variance_ratio[:-1].sum() < 0.9


def test_similarity_alignment_removes_size():
    def size_spread(model):
        sizes = np.array([np.sqrt(((t - t.mean(0)) ** 2).sum(1).mean()) for t in model.training])
        return sizes.std() / sizes.mean()

    sim = build_synthetic_model(6, seed=2, alignment="similarity", variance_kept=1.0, labyrinth=False)
    rigid = build_synthetic_model(6, seed=2, alignment="rigid", variance_kept=1.0, labyrinth=False)
    assert size_spread(rigid) > 0.02  # the sizes of the training cochleae differ
    assert size_spread(sim) < 0.25 * size_spread(rigid)  # least-squares scaling evens them out


def test_metrics(full_model):
    mm = model_metrics(full_model, n_samples=30, seed=1)
    assert np.all(np.diff(mm.compactness) >= 0) and mm.compactness[-1] == pytest.approx(1.0)
    assert np.all(np.diff(mm.generalisation_mm) <= 1e-9)  # more modes generalise better
    assert np.all(mm.generalisation_mm > 0) and np.all(mm.specificity_mm > 0)


def test_default_model_shipped_and_synthetic():
    m = default_model()
    assert default_model_path().is_file()
    assert m.metadata["synthetic"] is True and m.metadata["n_training"] == 17
    assert m.metadata["seed"] == 2018
    assert "no scans" in m.metadata["training_set"]


@pytest.mark.slow  # 19 s: the shipped file against a rebuild from the generator (CI's slow tier)
def test_default_model_matches_rebuild():
    rebuilt = build_synthetic_model()
    shipped = default_model()
    np.testing.assert_allclose(shipped.mean, rebuilt.mean, atol=1e-9)
    np.testing.assert_allclose(shipped.std, rebuilt.std, rtol=1e-9)
    lab, ref = shipped.labyrinth, rebuilt.labyrinth
    np.testing.assert_allclose(lab.mean, ref.mean, atol=1e-9)
    np.testing.assert_allclose(lab.std, ref.std, rtol=1e-9)
    # the file keeps the labyrinth's modes in float32
    np.testing.assert_allclose(lab.modes, ref.modes, atol=1e-7)


def test_load_errors(tmp_path):
    with pytest.raises(ShapeModelError, match="no shape-model file"):
        load_shape_model(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(ShapeModelError, match="not a cimodel shape-model file"):
        load_shape_model(bad)


# --------------------------------------------------------------------------------------
# sampling virtual patients: draws whose lumen intersects itself are drawn again
# --------------------------------------------------------------------------------------
def test_a_self_intersecting_draw_is_rejected_and_drawn_again():
    from cimodel.batch import patient_seed
    from cimodel.geometry.intersections import find_intersections

    model = default_model()
    seed = patient_seed(2018, 10)  # its first draw (w1 = 2.9) brings two turns into contact
    first = model.sample_weights(seed, valid=False)
    lumen = model.instance_surface(first)
    n_bad = len(find_intersections(lumen.points, lumen.faces).pairs)
    assert n_bad > 50
    drawn = model.sample(seed)
    assert drawn.redraws == 1
    assert np.array_equal(drawn.rejected[0][0], first)
    assert drawn.rejected[0][1] == f"its lumen intersects itself ({n_bad} pairs of triangles)"
    assert not np.array_equal(drawn.weights, first) and np.all(np.abs(drawn.weights) <= 3.0)
    lumen = model.instance_surface(drawn.weights)
    assert find_intersections(lumen.points, lumen.faces).ok
    # reproducible, and the same weights whichever entry point is used
    assert np.array_equal(model.sample_weights(seed), drawn.weights)


def test_a_draw_whose_lumen_reaches_the_modiolar_axis_is_rejected():
    from cimodel.anatomy.generator import MIN_BONE_MM
    from cimodel.batch import patient_seed

    model = default_model()

    def axis_distance(w):
        c = model.instance(w)
        p, d = c.modiolar_axis
        v = c.lumen.points - p
        return np.linalg.norm(v - np.outer(v @ d, d), axis=1).min()

    seed = patient_seed(2018, 52)  # its first draw leaves 0.045 mm of bone at the modiolus
    first = model.sample_weights(seed, valid=False)
    assert axis_distance(first) < MIN_BONE_MM
    drawn = model.sample(seed)
    assert drawn.redraws == 1 and "from the modiolar axis" in drawn.rejected[0][1]
    assert axis_distance(drawn.weights) >= MIN_BONE_MM


def test_a_draw_whose_wall_folds_onto_itself_is_rejected_a_thin_septum_or_duct_is_not():
    """Patient 687 of batch seed 2018: its first draw's wall folds into a pleat near the apex
    (vertices with fluid 0.002 mm and bone 0.0045 mm on either side): rejected, drawn
    again, and the new draw has no vertex thin on both sides. Patients 380 (the apical duct
    pinched to 0.0002 mm, fluid alone) and 752 (two turns 0.0002 mm apart, bone alone) keep
    their first draws: the volume model opens those (``tests/volume/test_remesh.py``)."""
    from cimodel.batch import patient_seed
    from cimodel.geometry.rays import wall_thickness
    from cimodel.ssm.model import FOLD_MM

    model = default_model()

    def thin(w):
        lumen = model.instance(w).lumen
        args = (lumen.points, lumen.faces, lumen.vertex_normals)
        return (wall_thickness(*args, max_mm=FOLD_MM, side="outside"),
                wall_thickness(*args, max_mm=FOLD_MM, side="inside"))

    seed = patient_seed(2018, 687)
    first = model.sample_weights(seed, valid=False)
    bone, fluid = thin(first)
    assert np.any(np.isfinite(bone) & np.isfinite(fluid))
    drawn = model.sample(seed)
    assert drawn.redraws == 1 and "folds onto itself" in drawn.rejected[0][1]
    bone, fluid = thin(drawn.weights)
    assert not np.any(np.isfinite(bone) & np.isfinite(fluid))
    for patient, side in ((380, "fluid"), (752, "bone")):
        drawn = model.sample(patient_seed(2018, patient))
        assert drawn.redraws == 0
        bone, fluid = thin(drawn.weights)
        assert (fluid if side == "fluid" else bone).min() < 0.001, patient


def test_a_valid_first_draw_is_kept_unchanged():
    model = default_model()
    for seed in (0, 1, 2):
        drawn = model.sample(seed)
        assert drawn.redraws == 0
        assert np.array_equal(drawn.weights, model.sample_weights(seed, valid=False))
        assert np.array_equal(drawn.weights, model.sample(np.random.default_rng(seed)).weights)


@pytest.mark.parametrize("bad", [0, -1, 2.5, True])
def test_sample_max_draws_is_validated(bad):
    with pytest.raises(ShapeModelError, match="max_draws: expected an integer >= 1"):
        default_model().sample(0, max_draws=bad)


def test_sampling_gives_up_with_a_clear_error_when_no_draw_is_valid():
    # with max_draws=1 the seed whose first draw self-intersects cannot be drawn again
    from cimodel.batch import patient_seed

    with pytest.raises(ShapeModelError, match="no draw of 1 within ±3.0 SD gave a valid anatomy"):
        default_model().sample(patient_seed(2018, 10), max_draws=1)
