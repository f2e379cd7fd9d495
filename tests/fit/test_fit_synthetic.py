"""The synthetic CT: classes where they belong, the truth in the image frame, seeded."""

import numpy as np
import pytest
import SimpleITK as sitk

from cimodel.errors import ConfigError
from cimodel.fit import random_pose, synthetic_ct
from cimodel.fit.synthetic import BONE_HU, FLUID_HU, SOFT_TISSUE_HU
from cimodel.ssm import default_model


@pytest.fixture(scope="module")
def ct():
    return synthetic_ct(seed=4, voxel_mm=0.3)


def _value_at(image, point):
    idx = image.TransformPhysicalPointToIndex(tuple(float(v) for v in point))
    return image.GetPixel(idx)


def test_geometry_and_truth(ct):
    img = ct.image
    assert img.GetDimension() == 3
    assert img.GetSpacing() == pytest.approx((0.3, 0.3, 0.3))
    # the truth is the model instance moved rigidly by the pose: same volume, rigid pose
    model = default_model()
    inst = model.instance(ct.weights)
    assert ct.truth.lumen.volume == pytest.approx(inst.lumen.volume, rel=1e-9)
    r = ct.pose[:3, :3]
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-12) and np.linalg.det(r) == pytest.approx(1.0)
    angle = np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))
    assert angle <= 15.0 + 1e-9 and np.linalg.norm(ct.pose[:3, 3]) <= 2.0 + 1e-9
    moved = inst.lumen.points @ r.T + ct.pose[:3, 3]
    assert np.allclose(moved, ct.truth.lumen.points)
    # the whole cochlea is inside the field of view
    size = np.array(img.GetSize())
    for p in ct.truth.lumen.points[::500]:
        idx = np.array(img.TransformPhysicalPointToContinuousIndex(tuple(p)))
        assert np.all(idx > 2) and np.all(idx < size - 3)


def test_intensity_classes(ct):
    img = ct.image
    # deep inside the fluid (the scala tympani centreline) the CT is dark; in the corner, soft
    # tissue; beside the lumen, bone
    centre = ct.truth.landmarks["st_centreline"][20:120:10]
    fluid = np.median([_value_at(img, p) for p in centre])
    assert abs(fluid - FLUID_HU) < 350  # partial volume of a 0.6 mm PSF in a ~1 mm scala
    assert abs(img.GetPixel((0, 0, 0)) - SOFT_TISSUE_HU) < 5 * ct.noise_hu
    arr = sitk.GetArrayFromImage(img)
    assert np.percentile(arr, 99) == pytest.approx(BONE_HU, abs=4 * ct.noise_hu)


def test_reproducible_by_seed():
    a = synthetic_ct(seed=2, voxel_mm=0.4)
    b = synthetic_ct(seed=2, voxel_mm=0.4)
    assert np.array_equal(sitk.GetArrayFromImage(a.image), sitk.GetArrayFromImage(b.image))
    assert np.array_equal(a.pose, b.pose) and np.array_equal(a.weights, b.weights)


def test_random_pose_bounds():
    rng = np.random.default_rng(0)
    for _ in range(50):
        m = random_pose(rng, 15.0, 2.0)
        ang = np.degrees(np.arccos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1)))
        assert ang <= 15 + 1e-9 and np.linalg.norm(m[:3, 3]) <= 2 + 1e-9


@pytest.mark.parametrize("kw, name", [({"voxel_mm": 2.0}, "voxel_mm"), ({"noise_hu": -1.0}, "noise_hu"),
                                      ({"max_rotation_deg": 400.0}, "max_rotation_deg")])
def test_bad_settings(kw, name):
    with pytest.raises(ConfigError, match=name):
        synthetic_ct(**kw)
