"""Correspondence for uncorresponded segmentations: re-meshed generator samples, whose own
vertex order is the truth; and ``ssm build --segmentations``."""

import numpy as np
import pytest
import SimpleITK as sitk

from cimodel.anatomy import sample_cochlea
from cimodel.cli import main
from cimodel.fit import correspond_surface, label_image_surface
from cimodel.geometry.surface import TriSurface
from cimodel.geometry.vtk_objects import polydata
from cimodel.ssm import load_shape_model


def _remeshed(cochlea, seed=0):
    """Other vertices, other triangles, shuffled order."""
    m = polydata(cochlea.lumen).subdivide(1).decimate(0.7)
    perm = np.random.default_rng(seed).permutation(m.n_points)
    faces = np.argsort(perm)[np.asarray(m.faces).reshape(-1, 4)[:, 1:]]
    return TriSurface(np.asarray(m.points)[perm], faces)


def _label_image(cochlea, path, h=0.05):
    import pyvista as pv

    pts = cochlea.lumen.points
    lo = pts.min(axis=0) - 0.3
    dims = np.ceil((pts.max(axis=0) + 0.3 - lo) / h).astype(int) + 1
    ref = pv.ImageData(dimensions=tuple(int(d) for d in dims), spacing=(h, h, h), origin=tuple(lo))
    mask = polydata(cochlea.lumen).voxelize_binary_mask(reference_volume=ref)
    arr = np.asarray(mask.point_data["mask"], dtype=np.uint8).reshape(dims[::-1])
    img = sitk.GetImageFromArray(arr * 3)  # label value 3
    img.SetSpacing((h, h, h))
    img.SetOrigin(tuple(lo))
    sitk.WriteImage(img, str(path))
    return path


def test_correspondence_of_a_remeshed_sample():
    c = sample_cochlea(np.random.default_rng(103))  # not a training shape of the model
    x = correspond_surface(_remeshed(c))
    err = np.linalg.norm(x - c.lumen.points, axis=1)
    assert err.mean() <= 0.1, err.mean()


def test_label_image_surface(tmp_path):
    c = sample_cochlea(np.random.default_rng(5))
    s = label_image_surface(_label_image(c, tmp_path / "lab.nii.gz"))
    assert s.volume == pytest.approx(c.lumen.volume, rel=0.03)


@pytest.mark.slow
def test_build_from_uncorresponded_segmentations(tmp_path):
    seeds = [101, 103, 104, 105, 106]
    truths = []
    for i, s in enumerate(seeds):
        c = sample_cochlea(np.random.default_rng(s))
        truths.append(c.lumen.points)
        if i % 2:
            _label_image(c, tmp_path / f"ear{i}.nii.gz")
        else:
            from cimodel.io import write_surface

            write_surface(tmp_path / f"ear{i}.stl", _remeshed(c, seed=i))
    errs = []
    for i in range(len(seeds)):
        f = next(tmp_path.glob(f"ear{i}.*"))
        from cimodel.fit.correspondence import _read_segmentation

        x = correspond_surface(_read_segmentation(f))
        errs.append(np.linalg.norm(x - truths[i], axis=1).mean())
    print("correspondence error per sample (mm):", np.round(errs, 4))
    assert np.mean(errs) <= 0.1
    out = tmp_path / "model.npz"
    assert main(["ssm", "build", "--segmentations", str(tmp_path), "--out", str(out)]) == 0
    model = load_shape_model(out)
    assert model.n_modes >= 2 and len(model.training) == len(seeds)
    assert model.mean.shape == truths[0].shape
    assert "uncorresponded segmentations" in model.metadata["training_set"]
