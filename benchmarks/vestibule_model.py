"""The volume model with the vestibule: how much labyrinth to keep, and does it mesh.

Four studies (``python benchmarks/vestibule_model.py seams|impedance|patients|patients-cochlea``):

``seams [N]``
    N shape-model ears (default 30, seeds 0 …): the cochlea's wall remeshed, the fluid body
    cut at the default ``canal_mm`` and its seams remeshed, as the pipeline does; the
    smallest triangle mean ratio against the wall's own, and the time.

``impedance``
    The mean patient (FLEX28, reference insertion) built with the cochlea alone, then with
    the vestibule and each semicircular canal kept ``canal_mm`` from either end (0.5, 1,
    2, 4 mm and whole), each model solved for all 12 contacts (``cimodel.simulate.solve``).
    Every model has the same bone box (the whole labyrinth's bounds plus 2 mm): the
    grounded outer boundary's distance changes monopolar impedances by itself.
    Prints the fluid volume, the mesh and the monopolar impedance of every contact, and
    the change of the impedances against the cochlea alone and against the whole
    labyrinth: the cut is chosen where keeping more no longer changes them.

``patients [N]``
    The mean and N random patients (default 25) with the vestibule on (default
    ``canal_mm``): all quality thresholds, label volumes within 1 %, every fibre node in a
    bone tetrahedron, and the time, two patients at a time.

``patients-cochlea [N]``
    The same patients without the vestibule (``cimodel generate``'s default).

All are population-scale or slow runs (minutes), so they are benchmarks, not tests.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

THRESH = {"mean": 0.8, "min": 0.1, "p01": 0.4}


def seam_study(n: int = 30) -> list[dict]:
    from cimodel.geometry.quality import triangle_mean_ratio
    from cimodel.pipeline import GenerateConfig, _labyrinth_fluid, _wall_for_mesh
    from cimodel.ssm import default_model

    model = default_model()
    rows = []
    for seed in range(n):
        ear = model.sample_inner_ear(seed)
        t = time.perf_counter()
        wall, _ = _wall_for_mesh(ear.cochlea)  # the pipeline's route: the wall, then the seams
        t_wall = time.perf_counter() - t
        fluid, _ = _labyrinth_fluid(ear.cochlea, wall, GenerateConfig(seed=seed, vestibule=True), model)
        rows.append({"seed": seed, "after": float(triangle_mean_ratio(fluid.points, fluid.faces).min()),
                     "wall": float(triangle_mean_ratio(wall.points, wall.faces).min()),
                     "wall_s": t_wall, "s": time.perf_counter() - t})
        print(json.dumps(rows[-1]), flush=True)
    reached = sum(r["after"] >= r["wall"] - 1e-9 for r in rows)
    print(f"{reached} of {n} reached the remeshed wall's own smallest mean ratio "
          f"({min(r['wall'] for r in rows):.3f}-{max(r['wall'] for r in rows):.3f}); fluid's smallest "
          f"{min(r['after'] for r in rows):.3f}-{max(r['after'] for r in rows):.3f}; "
          f"wall + clip + seams {min(r['s'] for r in rows):.1f}-{max(r['s'] for r in rows):.1f} s an ear")
    return rows


def _box_of_the_whole_labyrinth(margin: float = 2.0) -> tuple:
    from cimodel.anatomy import clip_labyrinth
    from cimodel.ssm import default_model

    model = default_model()
    cochlea = model.instance()
    fluid = clip_labyrinth(cochlea, model.labyrinth.parts(cochlea), None)
    lo, hi = fluid.points.min(axis=0) - margin - 0.05, fluid.points.max(axis=0) + margin + 0.05
    return (tuple(lo.tolist()), tuple(hi.tolist()))


def _impedances(canal_mm: float | None) -> dict:
    import functools

    from cimodel import pipeline
    from cimodel.pipeline import GenerateConfig, build_model
    from cimodel.simulate import solve
    from cimodel.volume.surfaces import SoupOptions

    # one bone box for every case (the pipeline sizes it to what it holds)
    pipeline.SoupOptions = functools.partial(SoupOptions, box_bounds=_box_of_the_whole_labyrinth())
    cfg = GenerateConfig(fibers=0) if canal_mm is None else \
        GenerateConfig(fibers=0, vestibule=True, canal_mm=canal_mm)
    t = time.perf_counter()
    res = build_model(cfg)
    t_build = time.perf_counter() - t
    sol = solve(res.mesh, res.materials)
    s = res.summary
    return {"canal_mm": canal_mm, "fluid_mm3": s["mesh"]["labels"]["cochlea"]["volume_mm3"],
            "tetrahedra": s["mesh"]["tetrahedra"], "q_min": s["mesh"]["quality"]["min"],
            "build_s": t_build, "impedance_ohm": np.diag(sol.transimpedance).tolist()}


def impedance_study(cases=(None, 0.5, 1.0, 2.0, 4.0, 30.0)) -> list[dict]:
    cases = list(cases)
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        rows = list(pool.map(_impedances, cases))
    base = np.array(rows[0]["impedance_ohm"])
    whole = np.array(rows[-1]["impedance_ohm"])
    print("| kept | fluid mm³ | tetrahedra | Q_tet min | impedance, Ω (contact 1 … 12) | change vs cochlea alone | change vs whole labyrinth |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        z = np.array(r["impedance_ohm"])
        d0 = 100 * (z - base) / base
        d1 = 100 * (z - whole) / whole
        kept = "cochlea alone" if r["canal_mm"] is None else (
            "whole labyrinth" if r["canal_mm"] >= 30 else f"vestibule + {r['canal_mm']:g} mm of each canal")
        print(f"| {kept} | {r['fluid_mm3']:.1f} | {r['tetrahedra']:,} | {r['q_min']:.3f} | "
              f"{z[0]:.0f} … {z[-1]:.0f} | {d0.min():+.2f} to {d0.max():+.2f} % | "
              f"{d1.min():+.2f} to {d1.max():+.2f} % |")
    return rows


def _patient(job: tuple[int | None, bool]) -> dict:
    from cimodel.geometry.vtk_objects import tet_grid
    from cimodel.pipeline import GenerateConfig, build_model

    seed, vestibule = job
    t = time.perf_counter()
    try:
        res = build_model(GenerateConfig(seed=seed, fibers=20, vestibule=vestibule))
    except Exception as exc:  # a benchmark records every failure, of any kind
        return {"seed": seed, "error": f"{type(exc).__name__}: {exc}"[:300], "s": time.perf_counter() - t}
    s = res.summary["mesh"]
    q = s["quality"]
    nodes = res.fibers.points[np.isfinite(res.fibers.points[..., 0])]
    cells = np.asarray(tet_grid(res.mesh).find_containing_cell(nodes), dtype=np.int64).reshape(-1)
    names = {res.mesh.label_names[int(k)] for k in res.mesh.labels[cells[cells >= 0]]}
    lab = res.summary.get("labyrinth", {})
    return {"seed": seed, "tetrahedra": s["tetrahedra"], "q": q,
            "thresholds": q["mean"] >= THRESH["mean"] and q["min"] >= THRESH["min"] and q["p01"] >= THRESH["p01"],
            "volume_error_max_pct": max(abs(v["volume_error_pct"]) for v in s["labels"].values()),
            "fibres_in_bone": bool(np.all(cells >= 0)) and names <= {"bone"},
            "fibres_left_out": len(lab.get("fibres_left_out_oc_fraction", ())),
            "fluid_mm3": lab.get("fluid_volume_mm3"), "cochlea_mm3": lab.get("cochlea_volume_mm3"),
            "depth_mm": res.summary["insertion"]["depth_mm"],
            "mesh_s": res.summary["timing_s"]["mesh"], "s": time.perf_counter() - t}


def patient_study(n: int = 25, vestibule: bool = True) -> list[dict]:
    seeds = [(s, vestibule) for s in (None, *range(n))]
    t = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        for r in pool.map(_patient, seeds):
            print(json.dumps(r), flush=True)
            rows.append(r)
    wall = time.perf_counter() - t
    ok = [r for r in rows if "error" not in r]
    if not ok:
        print(f"built 0 of {len(rows)}")
        return rows
    good = [r for r in ok if r["thresholds"] and r["volume_error_max_pct"] <= 1.0 and r["fibres_in_bone"]]
    print(f"built {len(ok)} of {len(rows)}; all checks met {len(good)} of {len(rows)}; "
          f"Q_tet min {min(r['q']['min'] for r in ok):.3f}, p01 {min(r['q']['p01'] for r in ok):.3f}, "
          f"mean {min(r['q']['mean'] for r in ok):.3f} (worst of each); "
          f"tetrahedra {int(np.median([r['tetrahedra'] for r in ok])):,} median; "
          f"build {np.median([r['s'] for r in ok]):.1f} s median, {max(r['s'] for r in ok):.1f} s max; "
          f"wall {wall:.0f} s on 2 workers")
    return rows


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "patients"
    if what == "seams":
        seam_study(int(sys.argv[2]) if len(sys.argv) > 2 else 30)
    elif what == "impedance":  # optional: the canal_mm values ("none" = the cochlea alone, 30 = whole)
        impedance_study([None if x == "none" else float(x) for x in sys.argv[2].split(",")]
                        if len(sys.argv) > 2 else (None, 0.5, 1.0, 2.0, 4.0, 30.0))
    elif what in ("patients", "patients-cochlea"):  # with the vestibule, or the cochlea alone
        patient_study(int(sys.argv[2]) if len(sys.argv) > 2 else 25, vestibule=what == "patients")
    else:
        raise SystemExit(f"expected 'seams', 'impedance', 'patients' or 'patients-cochlea', got {what!r}")
