"""``cimodel generate``: the whole pipeline (issue: the finite-element model)."""

import json
import re
import time

import numpy as np
import pytest

from cimodel.cli import main
from cimodel.errors import ConfigError
from cimodel.export import read
from cimodel.pipeline import GenerateConfig, build_model, generate

THRESH = {"mean": 0.8, "min": 0.1, "p01": 0.4}


def _check_model(summary, *, full: bool, n_channels: int = 12):
    m = summary["mesh"]
    names = set(m["labels"])
    every = range(1, n_channels + 1)
    if full:
        assert names == {"bone", "cochlea", "silicone", *(f"contact_{k}" for k in every)}
    else:
        removed = summary["insertion"]["channels_removed_with_cut"]
        assert names == {"bone", "cochlea", "silicone"} | {f"contact_{k}" for k in every if k not in removed}
    for name, lab in m["labels"].items():
        assert abs(lab["volume_error_pct"]) <= 1.0, name  # tetrahedra fill the surface's volume
    assert m["intersections"] == 0
    q = m["quality"]
    assert q["mean"] >= THRESH["mean"] and q["min"] >= THRESH["min"] and q["p01"] >= THRESH["p01"]


@pytest.fixture(scope="module")
def mean_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "mean"
    res = generate(GenerateConfig(fibers=20), out)
    return out, res


def test_generate_writes_every_file(mean_model):
    out, res = mean_model
    for name in ("mesh.msh", "mesh.vtu", "mesh.xdmf", "mesh.h5", "mesh.inp", "cochlea.stl", "electrode.stl",
                 "fibers.vtp", "fibers.csv", "materials.json", "summary.json", "report.html", "model.png",
                 "cut.png", "quality.png", "fibres_section.png", "inner_ear.png", "view3d.html"):
        assert (out / name).is_file(), name
    assert 'src="inner_ear.png"' in (out / "report.html").read_text(encoding="utf-8")
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    for key in ("version", "seed", "mode_weights", "anatomy", "insertion", "fibers", "mesh", "timing_s"):
        assert key in s
    for key in ("cdl_oc_mm", "cdl_lw_mm", "turns"):
        assert key in s["anatomy"]
    for key in ("depth_mm", "angular_depth_deg", "contacts_inside", "contacts_outside", "length_change_pct",
                "area_change_pct_mean", "area_change_pct_std", "max_penetration_mm"):
        assert key in s["insertion"]
    assert s["fibers"] == {"count": 20, "compartments": 50}
    assert {"nodes", "tetrahedra", "labels", "quality", "intersections"} <= set(s["mesh"])
    assert {"total", "anatomy", "insertion", "fibers", "mesh", "export"} <= set(s["timing_s"])
    r = s["retries"]  # the mean patient meshes in one pass
    assert r == {"count": 0, "remeshed_with_the_array_moved": [], "optimizers": [], "wall_remeshed_again": [],
                 "array_withdrawn_from_the_wall_mm": 0.0, "inserted_again_with_a_film_of_mm": None}
    assert res.mesh_report.optimizers_run == ()
    assert s["synthetic"] is True
    import gmsh
    assert s["software"]["gmsh"] == gmsh.__version__ and s["software"]["numpy"] == np.__version__
    _check_model(s, full=True)
    mat = json.loads((out / "materials.json").read_text(encoding="utf-8"))
    assert "bone" in json.dumps(mat) and "version" in json.dumps(mat).lower()


@pytest.mark.slow  # 14 s: three Chromium starts (CI installs Chromium and runs the slow tier)
def test_the_reports_3d_view_draws_offline_in_a_real_browser(mean_model, tmp_path):
    """report.html frames view3d.html, which Chromium (headless, every request refused)
    draws: the page says so, and its scene holds far more than the empty scene's pixels."""
    from cimodel.geometry.web_view import DRAWN_ATTRIBUTE, SurfaceLayer, write_web_view
    from helpers import browse_offline, drawn_fraction, headless_chromium

    exe = headless_chromium()
    out, res = mean_model
    report = (out / "report.html").read_text(encoding="utf-8")
    assert '<iframe src="view3d.html"' in report
    page = (out / "view3d.html").read_text(encoding="utf-8")
    assert "contacts (channel)" in page and "fibres" in page and "synthetic" in page
    dom = browse_offline(exe, out / "view3d.html", png=tmp_path / "view.png")
    assert f'{DRAWN_ATTRIBUTE}="drawn"' in dom and "<canvas" in dom
    empty = write_web_view(tmp_path / "empty.html", [SurfaceLayer("hidden", res.cochlea.lumen.points,
                                                                  res.cochlea.lumen.faces, visible=False)])
    browse_offline(exe, empty, png=tmp_path / "empty.png")
    drawn, control = drawn_fraction(tmp_path / "view.png"), drawn_fraction(tmp_path / "empty.png")
    assert drawn > 0.08 and control < 0.02, (drawn, control)


def test_the_reports_inner_ear_is_the_patients():
    """The picture's labyrinth is attached to the model's own cochlea: seeded or by weights."""
    from cimodel.pipeline import patient_inner_ear
    from cimodel.ssm import default_model

    model = default_model()
    seeded = patient_inner_ear(GenerateConfig(seed=5), {})
    np.testing.assert_array_equal(seeded.cochlea.lumen.points,
                                  model.instance(model.sample(5).weights).lumen.points)
    given = patient_inner_ear(GenerateConfig(weights=(0.5, -0.5)), {"mode_weights": [0.5, -0.5]})
    np.testing.assert_array_equal(given.cochlea.lumen.points, model.instance([0.5, -0.5]).lumen.points)
    assert given.metadata["labyrinth_weights"] == [0.0] * model.labyrinth.n_modes


def test_every_fibre_compartment_lies_in_bone_tetrahedra(mean_model):
    """The fibres run in bone: each compartment node's containing tetrahedron is labelled
    bone (tests/pipeline/test_vestibule.py: with the vestibule's fluid in the model too)."""
    _, res = mean_model
    assert_fibres_in_bone(res)


def assert_fibres_in_bone(res):
    from cimodel.geometry.vtk_objects import tet_grid

    mesh, fibers = res.mesh, res.fibers
    nodes = fibers.points[np.isfinite(fibers.points[..., 0])]
    assert len(nodes), "no fibres"
    cells = np.asarray(tet_grid(mesh).find_containing_cell(nodes), dtype=np.int64)
    assert np.all(cells >= 0), f"{int((cells < 0).sum())} nodes outside the mesh"
    # check the locator: barycentric coordinates of each node in its tetrahedron
    t = mesh.points[mesh.tets[cells]]  # (n, 4, 3)
    lam = np.linalg.solve(np.transpose(t[:, 1:] - t[:, :1], (0, 2, 1)), (nodes - t[:, 0])[..., None])[..., 0]
    assert lam.min() > -1e-2 and lam.sum(axis=1).max() < 1 + 1e-2  # within the locator's tolerance
    names = np.array([mesh.label_names[int(k)] for k in mesh.labels[cells]])
    assert set(names) == {"bone"}, dict(zip(*np.unique(names, return_counts=True)))


@pytest.mark.parametrize("fname", ["mesh.msh", "mesh.vtu", "mesh.xdmf", "mesh.inp"])
def test_every_format_reads_back(mean_model, fname):
    out, res = mean_model
    back = read(out / fname)
    mesh = res.mesh
    assert len(back.tets) == len(mesh.tets)
    assert len(back.points) == len(mesh.points)
    # same labels with the same counts
    a = dict(zip(*np.unique(mesh.labels, return_counts=True)))
    b = dict(zip(*np.unique(back.labels, return_counts=True)))
    assert a == b
    # same tetrahedra (as sets of node coordinates)
    key = lambda m: np.sort(np.round(m.points[m.tets].mean(axis=1), 6).view("f8,f8,f8").ravel())  # noqa: E731
    assert np.array_equal(key(back), key(mesh))


@pytest.mark.slow  # two full builds of seed 3: 110 s on 2 cores
def test_same_seed_same_mesh():
    a = build_model(GenerateConfig(seed=3, fibers=0))
    b = build_model(GenerateConfig(seed=3, fibers=0))
    np.testing.assert_array_equal(a.mesh.points, b.mesh.points)
    np.testing.assert_array_equal(a.mesh.tets, b.mesh.tets)
    np.testing.assert_array_equal(a.mesh.labels, b.mesh.labels)


@pytest.mark.slow  # a full build, 18 s; the rejection itself is tested fast in tests/ssm
def test_a_patient_whose_first_draw_intersects_itself_is_drawn_again_and_built():
    # Before shape draws were checked, this patient failed in the mesher ("218 pairs of
    # triangles intersect (cochlea|bone (itself))"); now it is drawn again, and says so.
    from cimodel.batch import patient_seed

    res = build_model(GenerateConfig(seed=patient_seed(2018, 10), fibers=0))
    s = res.summary
    assert len(s["draws_rejected"]) == 1
    assert re.fullmatch(r"its lumen intersects itself \(\d+ pairs of triangles\)", s["draws_rejected"][0]["reason"])
    assert s["draws_rejected"][0]["mode_weights"][0] == pytest.approx(2.9, abs=0.01)
    assert s["mode_weights"] != s["draws_rejected"][0]["mode_weights"]
    # the second draw (a long cochlea: CDL_OC 34.4 mm) takes the full insertion
    assert s["insertion"]["channels_removed_with_cut"] == []
    assert s["insertion"]["depth_mm"] == pytest.approx(27.0, abs=0.01)
    _check_model(s, full=True)


def test_config_validation(tmp_path):
    with pytest.raises(ConfigError, match="formats: expected names from"):
        GenerateConfig(formats=("stl",))
    with pytest.raises(ConfigError, match=r"contacts_out: expected a whole number in \[1, 3\]"):
        GenerateConfig(contacts_out=5)
    cfg = tmp_path / "c.toml"
    cfg.write_text('electrode = "FLEX24"\nfibers = 10\nnonsense = 1\n')
    with pytest.raises(ConfigError, match=r"unknown keys \['nonsense'\]"):
        GenerateConfig.from_toml(cfg)
    cfg.write_text('electrode = "FLEX24"\nfibers = 10\n[stimulation]\nactive = {"2" = 2e-4}\n')
    c = GenerateConfig.from_toml(cfg, fibers=5)
    assert c.electrode == "FLEX24" and c.fibers == 5 and c.stimulation["active"] == {2: 2e-4}


def test_cli_generate_bad_arguments(tmp_path, capsys):
    assert main(["generate", "--contacts-out", "7", "--out", str(tmp_path / "x")]) == 1
    assert main(["generate", "--formats", "msh,stl", "--out", str(tmp_path / "x")]) == 1
    assert "formats: expected names from" in capsys.readouterr().err.replace("\n", " ")
    assert main(["generate", "--config", str(tmp_path / "none.toml"), "--out", str(tmp_path / "x")]) == 1
    capsys.readouterr()
    # --vestibule and --canal-mm reach the config (validated there)
    assert main(["generate", "--vestibule", "--canal-mm", "0.1", "--out", str(tmp_path / "x")]) == 1
    assert "--canal-mm: expected a number in [0.5, 10] mm, got 0.1" in capsys.readouterr().err.replace("\n", " ")
    cfg = tmp_path / "v.toml"
    cfg.write_text("vestibule = true\ncanal_mm = 0.2\n")
    assert main(["generate", "--config", str(cfg), "--canal-mm", "0.3", "--out", str(tmp_path / "x")]) == 1
    assert "got 0.3" in capsys.readouterr().err.replace("\n", " ")  # the option wins over the file
    assert not (tmp_path / "x").exists()
    # a fibre count beyond any cochlea, and an output under a file: refused at the door
    t0 = time.perf_counter()
    assert main(["generate", "--fibers", "100000000", "--out", str(tmp_path / "x")]) == 1
    assert time.perf_counter() - t0 < 1.0  # refused as the option is parsed, before any stage runs
    assert "--fibers: expected a whole number in [0, 35000]" in capsys.readouterr().err.replace("\n", " ")
    (tmp_path / "afile").write_text("keep")
    assert main(["generate", "--out", str(tmp_path / "afile" / "x")]) == 1
    assert "under the file" in capsys.readouterr().err.replace("\n", " ")
    assert (tmp_path / "afile").read_text(encoding="utf-8") == "keep" and not (tmp_path / "x").exists()


def test_cli_generate_mean_patient(tmp_path):
    """The command line end to end on the mean patient, a partial insertion (fast twin of
    test_cli_generate)."""
    out = tmp_path / "p"
    assert main(["generate", "--contacts-out", "2", "--fibers", "10", "--formats", "vtu",
                 "--no-pictures", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert s["seed"] is None and s["insertion"]["channels_outside"] == [11, 12]
    assert (out / "mesh.vtu").is_file() and not (out / "mesh.msh").exists()
    _check_model(s, full=False)


@pytest.mark.slow  # 37 s on 2 cores; test_cli_generate_mean_patient is its fast twin
def test_cli_generate(tmp_path):
    out = tmp_path / "p"
    assert main(["generate", "--seed", "4", "--contacts-out", "2", "--fibers", "10", "--formats", "vtu",
                 "--no-pictures", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert s["seed"] == 4 and s["insertion"]["channels_outside"] == [11, 12]
    assert (out / "mesh.vtu").is_file() and not (out / "mesh.msh").exists()
    _check_model(s, full=False)


def _paper_study(n_patients: int, max_failures: int) -> None:
    """As the paper: random patients ``0 … n_patients - 1``, FLEX28, full insertion and 1, 2,
    3 contacts out, in two worker processes.

    Every model that is built meets the acceptance (labels, volumes, no intersections,
    quality). A case may still fail with a named cimodel error (a cochlea too short for the
    requested partial insertion, a mesher refusal): at most ``max_failures``.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from cimodel.pipeline import summary_or_error

    cases = [(seed, k) for seed in range(n_patients) for k in (None, 1, 2, 3)]
    configs = [GenerateConfig(seed=seed, fibers=0, contacts_out=k) for seed, k in cases]
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        results = list(pool.map(summary_or_error, configs))
    failures = []
    for (seed, k), (summary, error) in zip(cases, results):
        if summary is None:
            failures.append((seed, k, error[:120]))
            continue
        full = k is None and summary["insertion"]["contacts_outside"] == 0
        _check_model(summary, full=full)
    assert len(failures) <= max_failures, failures


@pytest.mark.acceptance
def test_25_random_patients_full_and_partial():
    """The paper's study in full: 25 patients × 4 insertions, at most 3 of the 100 failing
    (the batch study of 25 × 4 other patients in the README built 100 of 100)."""
    _paper_study(25, max_failures=3)


@pytest.mark.slow
def test_3_random_patients_full_and_partial():
    """A representative of the paper's study for CI: its first 3 patients × 4 insertions,
    every one built."""
    _paper_study(3, max_failures=0)


@pytest.mark.slow  # a surface fit and a full build: 39 s on 2 cores
def test_generate_from_a_fit_in_the_images_frame(tmp_path, capsys):
    """`generate --from-fit` builds the fitted patient (its weights, its pose recorded) and
    writes it where the data is: a left ear (a mirrored, rotated and moved right one) fitted
    as a surface; the written lumen overlays the data, every tetrahedron keeps a positive
    volume, and the fibres lie in the written lumen's bone."""
    from cimodel.fit import fit_surface, random_pose, write_fit
    from cimodel.io import read_surface
    from cimodel.ssm import default_model

    model = default_model()
    w = np.zeros(model.n_modes)
    w[:2] = [1.0, -0.5]
    pose = random_pose(np.random.default_rng(11), 180.0, 20.0) @ np.diag([-1.0, 1.0, 1.0, 1.0])
    surface = model.instance(w).lumen.transformed(pose)
    res = fit_surface(surface, kind="lumen", mirror=True)
    assert res.mirrored
    write_fit(tmp_path / "fit", res, data=surface, pictures=False)
    out = tmp_path / "model"
    assert main(["generate", "--from-fit", str(tmp_path / "fit"), "--fibers", "10", "--formats", "vtu",
                 "--no-pictures", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    np.testing.assert_allclose(s["mode_weights"], res.weights)
    np.testing.assert_allclose(s["mode_weights"][:2], [1.0, -0.5], atol=0.05)
    np.testing.assert_allclose(s["fit"]["pose_model_to_image"], res.pose)
    assert s["frame"]["name"] == "image" and s["frame"]["mirrored"] is True
    assert "surface file's own coordinates" in s["frame"]["convention"]
    assert s["config"]["from_fit"] == str(tmp_path / "fit")
    _check_model(s, full=s["insertion"]["contacts_outside"] == 0)
    # the written files overlay the data
    lumen = read_surface(out / "cochlea.stl")
    assert np.abs(surface.signed_distance(lumen.points)).mean() < 0.05
    mesh = read(out / "mesh.vtu")
    assert np.all(mesh.volumes > 0)
    lo, hi = surface.points.min(axis=0), surface.points.max(axis=0)
    centre = mesh.points.mean(axis=0)
    assert np.all(centre > lo - 3.0) and np.all(centre < hi + 3.0)  # the box around the data, not the model
    from cimodel.fibers import read_fibers_vtp

    fib = read_fibers_vtp(out / "fibers.vtp")
    assert lumen.signed_distance(fib.start).min() > 0.0  # outside the fluid, in bone
    assert main(["generate", "--from-fit", str(tmp_path / "fit"), "--seed", "2", "--out", str(tmp_path / "x")]) == 1
    assert main(["generate", "--from-fit", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")]) == 1
    assert "from_fit: expected a fit folder with fit.json" in capsys.readouterr().err.replace("\n", " ")
    assert not (tmp_path / "x").exists()


def test_the_written_frame_follows_the_fit():
    from cimodel.pipeline import written_frame

    pose = np.diag([-1.0, 1.0, 1.0, 1.0])
    pose[:3, 3] = [5.0, 0.0, 0.0]
    fit = {"pose_model_to_image": pose.tolist(), "kind_of_data": "ct"}
    f = written_frame(GenerateConfig(from_fit="somewhere"), {"fit": fit})
    assert f["name"] == "image" and f["mirrored"] and "LPS" in f["convention"]
    np.testing.assert_array_equal(f["pose_model_to_written"], pose)
    assert written_frame(GenerateConfig(from_fit="somewhere", frame="model"), {"fit": fit})["name"] == "model"
    assert written_frame(GenerateConfig(), {"fit": None})["pose_model_to_written"] == np.eye(4).tolist()
    with pytest.raises(ConfigError, match="frame: 'image' is the frame of a fitted patient"):
        GenerateConfig(frame="image")
    with pytest.raises(ConfigError, match="frame: expected 'image' or 'model'"):
        GenerateConfig(from_fit="x", frame="ras")


def test_typed_errors_survive_the_trip_from_a_worker_process():
    """A pipeline's workers send their errors back pickled: the type and what it carries stay."""
    import pickle

    from cimodel.errors import DuctTooNarrowError, IntersectionError

    back = pickle.loads(pickle.dumps(DuctTooNarrowError("y", nodes=(3, 1))))
    assert type(back) is DuctTooNarrowError and back.nodes == (3, 1) and str(back) == "y"
    # the typed errors survive the trip from a worker process
    back = pickle.loads(pickle.dumps(IntersectionError("x", kinds={"a x b": 2})))
    assert type(back) is IntersectionError and back.kinds == {"a x b": 2} and str(back) == "x"


def test_every_retry_is_recorded_and_a_quality_failure_is_not_retried_here(monkeypatch):
    """Within one wall: a ring in the round-window plane (found before meshing), then a mesh
    (here faked to report two optimiser passes): 1 array moved + the pass beyond the first;
    a mesh with the first pass alone has no retry. A quality failure is
    raised at once, without moving the array (the one retry for quality is a wall remeshed
    differently, :func:`_mesh_within_wall`)."""
    from types import SimpleNamespace

    import cimodel.pipeline as pl
    from cimodel.errors import QualityError, RoundWindowPlaneError
    from cimodel.insertion.pipeline import insert_array
    from cimodel.ssm import default_model, default_model_path

    calls = []

    def fake_mesh_model(surfaces, options):
        calls.append(options.optimizers)
        out = outcomes.pop(0)
        if isinstance(out, Exception):
            raise out
        return out

    monkeypatch.setattr(pl, "mesh_model", fake_mesh_model)
    model = default_model()
    cochlea = model.instance(np.zeros(model.n_modes))
    config = GenerateConfig(fibers=0)
    path = default_model_path()  # the shipped reference insertion, not simulated again
    implanted = insert_array(cochlea, config.electrode, model=model, model_path=path,
                             wall_margin_mm=config.wall_margin_mm)
    wall, _ = pl._wall_for_mesh(cochlea)
    outcomes = [RoundWindowPlaneError("ring"),
                SimpleNamespace(report=SimpleNamespace(optimizers_run=("Relocate3D", "")))]
    moved, _, shift, retries = pl._volume_mesh(cochlea, implanted, config, model, path, wall)
    assert shift == pl._DEPTH_SHIFTS_MM[1] == -0.03
    np.testing.assert_allclose(moved.measures["depth_mm"], implanted.measures["depth_mm"] + shift, atol=1e-6)
    assert calls == [pl._OPTIMIZERS] * 2 and pl._OPTIMIZERS == ("Relocate3D",)
    assert retries == {  # the array moved once, and the optimiser pass beyond the first
        "count": 2,
        "remeshed_with_the_array_moved": [{"depth_shift_mm": 0.0, "error": "RoundWindowPlaneError", "optimizers": []}],
        "optimizers": ["Relocate3D", ""]}
    outcomes, calls[:] = [SimpleNamespace(report=SimpleNamespace(optimizers_run=("Relocate3D",)))], []
    *_, retries = pl._volume_mesh(cochlea, implanted, config, model, path, wall)
    assert retries["count"] == 0 and retries["optimizers"] == ["Relocate3D"]  # the first pass: no retry
    outcomes, calls[:] = [QualityError("slivers"), None], []
    with pytest.raises(QualityError, match="slivers"):
        pl._volume_mesh(cochlea, implanted, config, model, path, wall)
    assert len(calls) == 1
    # the cut still fails after the one shift: raised
    outcomes = [RoundWindowPlaneError("ring"), RoundWindowPlaneError("ring again")]
    with pytest.raises(RoundWindowPlaneError, match="ring again"):
        pl._volume_mesh(cochlea, implanted, config, model, path, wall)


def test_a_mesh_that_misses_the_thresholds_is_made_once_more_on_a_wall_remeshed_differently(monkeypatch):
    """The one retry for a failed mesh: the wall remeshed with the second Hausdorff bound
    (finer round the failed tetrahedra when the error says where), meshed again (recorded,
    counted); a second failure is raised. The wall's basal cap is
    flattened onto its plane first."""
    import cimodel.pipeline as pl
    from cimodel.errors import MeshingError, QualityError

    walls, outcomes = [], []

    def fake_volume_mesh(cochlea, implanted, config, model, model_path, wall):
        walls.append(wall)
        out = outcomes.pop(0)
        if isinstance(out, Exception):
            raise out
        return implanted, "result", 0.0, {"count": 0, "remeshed_with_the_array_moved": [], "optimizers": []}

    monkeypatch.setattr(pl, "_volume_mesh", fake_volume_mesh)
    from cimodel.ssm import default_model

    model = default_model()
    cochlea = model.instance(np.zeros(model.n_modes))
    config = GenerateConfig(fibers=0)
    outcomes[:] = [QualityError("a sliver"), "ok"]
    fluid, _, _, _, result, _, retries, gaps = pl._mesh_within_wall(cochlea, None, None, config, model, None)
    assert gaps["vertices_moved"] == 0 and gaps["thinnest_mm"] is None  # the mean shape has no thin body
    assert result == "result" and fluid is None and len(walls) == 2
    assert pl._WALL_HAUSDORFF_MM == (0.005, 0.004)
    assert retries == {"count": 1, "remeshed_with_the_array_moved": [], "optimizers": [],
                       "wall_remeshed_again": [{"hausdorff_mm": 0.005, "error": "QualityError",
                                                "refined_round_tetrahedra": 0}]}
    # the two walls: the same surface, each within 0.01 mm of the lumen (tests/volume),
    # triangulated differently
    assert len(walls[0].faces) != len(walls[1].faces)
    assert np.abs(walls[0].signed_distance(walls[1].points)).max() < 0.02
    # a QualityError that says where: the wall is remeshed finer there
    walls.clear()
    spot = cochlea.lumen.points[cochlea.lumen.faces[len(cochlea.lumen.faces) // 3]].mean(axis=0)
    outcomes[:] = [QualityError("a sliver", where=[spot]), "ok"]
    *_, retries, _ = pl._mesh_within_wall(cochlea, None, None, config, model, None)
    assert retries["wall_remeshed_again"][0]["refined_round_tetrahedra"] == 1

    def edge_near(wall):
        e = wall.edges_unique
        mid = wall.points[e].mean(axis=1)
        length = np.linalg.norm(wall.points[e[:, 0]] - wall.points[e[:, 1]], axis=1)
        return np.median(length[np.linalg.norm(mid - spot, axis=1) < 0.1])

    assert edge_near(walls[1]) < 0.75 * edge_near(walls[0])
    walls.clear()
    outcomes[:] = [MeshingError("HXT 3D mesh failed"), QualityError("another")]
    with pytest.raises(QualityError, match="another"):
        pl._mesh_within_wall(cochlea, None, None, config, model, None)
    assert len(walls) == 2
    # the wall's basal cap lies in its plane (the round-window cut's), the rest remeshed
    from cimodel.volume.cut import round_window_plane

    bent = cochlea.lumen.points.copy()
    cap_v = np.unique(cochlea.lumen.faces[cochlea.lumen.regions["basal_cap"]])
    bent[cap_v[::3]] += 0.06 * np.array([0.3, 0.5, 0.8])  # a cap bent by 0.06 mm
    from dataclasses import replace

    from cimodel.geometry.surface import TriSurface

    bent_cochlea = replace(cochlea, lumen=TriSurface(bent, cochlea.lumen.faces, cochlea.lumen.regions))
    rw = lambda s: round_window_plane(TriSurface(s.points, s.faces, {"round_window": s.regions["basal_cap"]}))  # noqa: E731
    assert rw(bent_cochlea.lumen).deviation > 0.02  # beyond the cut's tolerance
    assert rw(pl._wall_for_mesh(bent_cochlea)[0]).deviation < 1e-8


def test_an_array_that_crosses_the_wall_is_withdrawn_past_the_crossing():
    """Seed 9: the rod's nodes clear the swept lumen, but within 0.5 mm of its tip the
    array's surface crossed the meshed wall by 0.03 mm (where the lumen's sections turn fast
    near the helicotrema). The volume model withdraws it past the crossing."""
    import cimodel.pipeline as pl
    from cimodel.insertion.pipeline import insert_array
    from cimodel.ssm import default_model, default_model_path

    model, path = default_model(), default_model_path()
    cochlea = model.instance(model.sample(9).weights)
    config = GenerateConfig(seed=9)
    placed = insert_array(cochlea, config.electrode, model=model, model_path=path,
                          wall_margin_mm=config.wall_margin_mm)
    s = pl._wall_crossing_s(cochlea, placed)
    assert s is not None and 0.0 < s < 1.0  # the tip crosses
    implanted, withdrawn = pl._insertion(cochlea, config, model, path)
    assert pl._wall_crossing_s(cochlea, implanted) is None
    assert withdrawn >= s + pl._WITHDRAW_PAST_MM - 1e-9
    np.testing.assert_allclose(implanted.measures["depth_mm"], placed.measures["depth_mm"] - withdrawn, atol=1e-6)


@pytest.mark.slow  # three full builds, about 30 s on 2 cores
@pytest.mark.parametrize("patient, retries", [(380, 0), (752, 0), (364, 1)])
def test_draws_with_sheets_microns_apart_build(patient, retries):
    """Patients of batch seed 2018 that failed before the wall's gaps were opened: 380 (the
    apical duct pinched to 0.0002 mm) and 752 (two turns 0.0002 mm apart) now mesh in one
    pass; 364 (its duct pinched to 0.0015 mm) needs the one retry, the wall remeshed finer
    round the first mesh's worst tetrahedra (Q_tet min 0.099). Each meets every threshold,
    its labels fill their surfaces and nothing intersects."""
    from cimodel.batch import patient_seed
    from cimodel.geometry.quality import QualityThresholds

    result = build_model(GenerateConfig(seed=patient_seed(2018, patient), fibers=0, formats=("vtu",)))
    report = result.mesh_report
    assert report.quality.meets(QualityThresholds())
    assert max(report.volume_error.values()) < 0.01
    assert report.intersections is not None and report.intersections.ok
    assert result.summary["retries"]["count"] == retries
    gaps = result.summary["mesh"]["wall_gaps"]
    assert gaps["vertices_moved"] > 0 and gaps["thinnest_mm"] < 0.002 and gaps["thinnest_after_mm"] >= 0.0095
    assert gaps["max_move_mm"] < 0.0065


@pytest.mark.slow  # two insertions and a full build, about 20 s on 2 cores
def test_a_full_insertion_that_stops_short_is_inserted_again_with_a_thinner_film():
    """Patient 604 of batch seed 2018: its scala tympani leaves the FLEX28 0.019-0.026 mm
    of room beside it over most of its length, less than the 0.03 mm film the volume model
    asks at least, so the rod jams and the full insertion stops at 7.95 mm with 15 of 19
    contacts outside. The pipeline inserts it again with the film down to 0.015 mm where
    the sections ask for it: more than 20 mm deep, at most 4 contacts outside, counted as a
    retry, and the model meets the thresholds."""
    import cimodel.pipeline as pl
    from cimodel.batch import patient_seed
    from cimodel.geometry.quality import QualityThresholds
    from cimodel.insertion.pipeline import insert_array

    config = GenerateConfig(seed=patient_seed(2018, 604), fibers=0, formats=("vtu",))
    model, path, w, _, _ = pl._shape_model(config)
    cochlea = model.instance(w)
    first = insert_array(cochlea, config.electrode, model=model, model_path=path,
                         wall_margin_mm=config.wall_margin_mm)
    assert first.measures["depth_mm"] < 9.0 and first.measures["contacts_outside"] == 15
    result = build_model(config)
    s = result.summary
    assert s["retries"]["inserted_again_with_a_film_of_mm"] == pl._THIN_FILM_MM == 0.015
    assert s["retries"]["count"] == 1
    assert s["insertion"]["depth_mm"] > 20.0 and s["insertion"]["contacts_outside"] <= 4
    assert result.mesh_report.quality.meets(QualityThresholds())


@pytest.mark.slow  # a build with its optimiser pass, about 12 s on 2 cores
def test_a_sliver_by_the_bone_box_is_mended_by_the_first_optimiser_pass():
    """Patient 371 of batch seed 2018: HXT's mesh misses Q_tet min 0.1 at a bone
    tetrahedron 3.7 mm from the wall, by the bone box (0.061; 0.063 with the wall remeshed
    again, which is not where it failed). The mesher's one Relocate3D pass, run only when
    HXT's mesh misses the thresholds, mends it in the same meshing run: no retry (the issue
    counts optimiser passes beyond the first), the pass recorded."""
    from cimodel.batch import patient_seed
    from cimodel.geometry.quality import QualityThresholds

    result = build_model(GenerateConfig(seed=patient_seed(2018, 371), fibers=0, formats=("vtu",)))
    retries = result.summary["retries"]
    assert retries["count"] == 0 and retries["optimizers"] == ["Relocate3D"] and retries["wall_remeshed_again"] == []
    assert result.mesh_report.quality.meets(QualityThresholds())
    assert result.mesh_report.quality.min > 0.2
