"""How thin do the shape model's bodies get? Bone and fluid beside the lumen's wall in many draws.

    python benchmarks/thin_walls.py --n 1000 --seed 2018 --workers 2

Patient i is the shipped shape model's draw for ``patient_seed(seed, i)`` (as ``cimodel
batch`` numbers them; invalid draws, now including walls folded onto themselves, drawn
again), or with ``--first-draws`` its first draw whatever it is. For each lumen: the thinnest
bone outside the wall and the thinnest fluid inside it (``wall_thickness``, to 0.067 mm:
the remesher's thickness sizing), whether any vertex is thin on both sides (a fold,
``FOLD_MM``), and what ``open_gaps`` does to it (vertices moved, the largest move, the
thinnest body after). Prints counts and the draws that need opening. The patients are
synthetic.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

_REACH_MM = 0.2 / 3.0  # remesh_surface's thickness reach: size / per_thickness


def _one(args: tuple[int, int, bool]) -> dict:
    i, seed, first = args
    from cimodel.geometry.rays import wall_thickness
    from cimodel.ssm import default_model
    from cimodel.ssm.model import FOLD_MM
    from cimodel.volume.remesh import MIN_GAP_MM, open_gaps

    model = default_model()
    w = model.sample_weights(seed, valid=not first)
    lumen = model.instance(w).lumen
    args_ = (lumen.points, lumen.faces, lumen.vertex_normals)
    bone = wall_thickness(*args_, max_mm=_REACH_MM, side="outside")
    fluid = wall_thickness(*args_, max_mm=_REACH_MM, side="inside")
    _, info = open_gaps(lumen, MIN_GAP_MM)
    return {"i": i, "bone": float(bone.min()), "fluid": float(fluid.min()),
            "folded": int(np.sum((bone < FOLD_MM) & (fluid < FOLD_MM))), **info}


def main(argv: list[str] | None = None) -> int:
    from cimodel.batch.runner import patient_seed
    from cimodel.volume.remesh import MIN_GAP_MM

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2018)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--first-draws", action="store_true", help="each patient's first draw, valid or not")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    jobs = [(i, patient_seed(a.seed, i), a.first_draws) for i in range(a.n)]
    with ProcessPoolExecutor(a.workers) as pool:
        rows = list(pool.map(_one, jobs, chunksize=8))
    bone = np.array([r["bone"] for r in rows])
    fluid = np.array([r["fluid"] for r in rows])
    moved = [r for r in rows if r["vertices_moved"]]
    print(f"{a.n} draws (batch seed {a.seed}{', first draws' if a.first_draws else ''}), "
          f"{time.perf_counter() - t0:.0f} s with {a.workers} workers")
    for name, t in (("bone", bone), ("fluid", fluid)):
        print(f"  thinnest {name}: below {MIN_GAP_MM} mm in {int(np.sum(t < MIN_GAP_MM))}, below "
              f"{_REACH_MM:.3f} mm in {int(np.sum(np.isfinite(t)))}; smallest {t.min():.5f} mm")
    print(f"  a vertex thin on both sides (a fold): {sum(1 for r in rows if r['folded'])} "
          f"{[r['i'] for r in rows if r['folded']]}")
    if moved:
        m = np.array([r["max_move_mm"] for r in moved])
        after = np.array([r["thinnest_after_mm"] for r in moved])
        print(f"  opened: {len(moved)} draws; largest move {np.median(m):.4f} mm median, {m.max():.4f} max; "
              f"thinnest after {after.min():.4f} mm; rounds up to {max(r['rounds'] for r in moved)}")
        print("  " + ", ".join(f"{r['i']} ({r['thinnest_mm']:.5f} -> {r['thinnest_after_mm']:.4f})" for r in moved))
    return 0


if __name__ == "__main__":
    sys.exit(main())
