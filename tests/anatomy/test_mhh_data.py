"""The real mean scala tympani (MHH) in ../shared: the tabulated profile matches its length."""

import zipfile

import pytest

from cimodel.anatomy.parameters import MHH_PATH_LENGTH_MM, MHH_ST_PROFILE


def test_profile_table_consistent():
    depths = [d for d, _ in MHH_ST_PROFILE]
    assert depths == sorted(depths) and depths[-1] == MHH_PATH_LENGTH_MM
    diam = [d for _, d in MHH_ST_PROFILE]
    assert all(a >= b for a, b in zip(diam, diam[1:]))  # tapers to the apex


def test_uncoiled_model_length(shared_dir, tmp_path):
    gmsh = pytest.importorskip("gmsh")
    z = shared_dir / "data" / "mhh" / "uncoiled_st_ipath.zip"
    if not z.exists():
        pytest.skip("MHH data absent")
    with zipfile.ZipFile(z) as f:
        f.extractall(tmp_path)
    step = next(tmp_path.glob("*.step"))
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.occ.importShapes(str(step))
        gmsh.model.occ.synchronize()
        xmin, ymin, zmin, xmax, ymax, zmax = gmsh.model.getBoundingBox(-1, -1)
    finally:
        gmsh.finalize()
    longest = max(xmax - xmin, ymax - ymin, zmax - zmin)
    assert longest == pytest.approx(MHH_PATH_LENGTH_MM, rel=0.05)
