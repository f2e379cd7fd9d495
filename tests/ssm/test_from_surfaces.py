"""Shape models from a folder of corresponded surfaces (STL, PLY, VTK)."""

import numpy as np
import pytest

from cimodel.anatomy import Resolution, sample_cochlea
from cimodel.errors import ShapeModelError
from cimodel.io import read_surface, write_surface
from cimodel.ssm import build_model_from_surfaces

RES = Resolution(lumen_sections=40, lumen_profile=16, st_sections=30, st_floor=8, st_roof=4)


@pytest.mark.parametrize("ext", [".stl", ".ply", ".vtk"])
def test_surface_round_trip(tmp_path, ext):
    s = sample_cochlea(0, RES).lumen
    p = write_surface(tmp_path / f"a{ext}", s)
    r = read_surface(p)
    assert len(r.points) == len(s.points) and len(r.faces) == len(s.faces)
    tol = 1e-5 if ext == ".stl" else 1e-12  # STL stores float32
    np.testing.assert_allclose(r.points[r.faces], s.points[s.faces], atol=tol)


def test_stl_order_is_corresponded(tmp_path):
    a, b = sample_cochlea(0, RES).lumen, sample_cochlea(1, RES).lumen
    ra = read_surface(write_surface(tmp_path / "a.stl", a))
    rb = read_surface(write_surface(tmp_path / "b.stl", b))
    np.testing.assert_array_equal(ra.faces, rb.faces)


@pytest.mark.parametrize("ext", [".stl", ".ply"])
def test_build_from_folder(tmp_path, ext):
    shapes = [sample_cochlea(i, RES).lumen for i in range(5)]
    for i, s in enumerate(shapes):
        write_surface(tmp_path / f"ear{i:02d}{ext}", s)
    m = build_model_from_surfaces(tmp_path, variance_kept=1.0)
    assert not m.has_cochlea and m.metadata["synthetic"] is False
    assert m.n_modes == 4
    inst = m.instance_surface()
    assert inst.volume > 0
    with pytest.raises(ShapeModelError, match="plain surfaces"):
        m.instance()
    # a training shape is reproduced by its projection
    w, _, resid = m.project(read_surface(next(tmp_path.glob(f"ear00{ext}"))).points)
    assert resid < 1e-4


def test_build_from_folder_refuses_mismatch(tmp_path):
    write_surface(tmp_path / "a.stl", sample_cochlea(0, RES).lumen)
    write_surface(tmp_path / "b.stl", sample_cochlea(1, RES).lumen)
    write_surface(tmp_path / "c.stl", sample_cochlea(2).lumen)  # other resolution
    with pytest.raises(ShapeModelError, match="does not have the connectivity"):
        build_model_from_surfaces(tmp_path)
    with pytest.raises(ShapeModelError, match="expected a folder"):
        build_model_from_surfaces(tmp_path / "nope")
