"""Does a full insertion fit? The reference trajectory carried into many virtual patients.

    python benchmarks/insertion_fit.py --n 200 --seed 2018 --design FLEX28 --workers 2 \
        --wall-margin 0.06

Patient i is the shipped shape model's draw for ``patient_seed(seed, i)`` (as ``cimodel
batch`` numbers them; mode weights within ±3 SD, invalid draws drawn again). A full insertion
fits when the carried trajectory holds the array's length less the 1 mm lead left outside
the round window. ``--wall-margin`` is the fluid film asked between the array and the wall
(0.06 mm, the volume model's default, ``cimodel generate``; 0.01 mm is the rod model's own).
Prints the share that fits, the depth and the angular depth (mean ± SD,
range). The patients are synthetic.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _one(args: tuple[int, str, float]) -> tuple[float, float, int, int]:
    seed, design, margin = args
    from cimodel.errors import InsertionError
    from cimodel.insertion.pipeline import insert_array
    from cimodel.ssm import default_model

    model = default_model()
    cochlea = model.instance(model.sample(seed).weights)
    try:
        imp = insert_array(cochlea, design, wall_margin_mm=margin)
    except InsertionError:  # e.g. a duct too narrow for the array: counted as not fitting
        return float("nan"), float("nan"), 0, 1
    m = imp.measures
    return float(m["depth_mm"]), float(m["angular_depth_deg"]), int(m["contacts_inside"]), int(
        m["contacts_inside"] + m["contacts_outside"])


def main(argv: list[str] | None = None) -> int:
    from cimodel.batch.runner import patient_seed
    from cimodel.electrode import load_design
    from cimodel.insertion.pipeline import LEAD_OUTSIDE_MM
    from cimodel.pipeline import GenerateConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=2018)
    ap.add_argument("--design", default="FLEX28")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--wall-margin", type=float, default=GenerateConfig().wall_margin_mm)
    args = ap.parse_args(argv)
    design = load_design(args.design)
    full = design.length_mm - LEAD_OUTSIDE_MM
    jobs = [(patient_seed(args.seed, i), design.name, args.wall_margin) for i in range(args.n)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as ex:
        rows = np.array(list(ex.map(_one, jobs)))
    depth, angle, inside, total = rows.T
    failed = np.isnan(depth)
    fits = np.nan_to_num(depth) >= full - 1e-6
    depth, angle = depth[~failed], angle[~failed]
    print(f"{design.name}, {args.n} patients (seed {args.seed}), wall margin {args.wall_margin:g} mm: full insertion ({full:g} mm "
          f"inside) fits in {fits.sum():.0f} ({100 * fits.mean():.1f} %); all contacts inside in "
          f"{(inside == total).sum():.0f}; the insertion failed in {failed.sum():.0f}")
    print(f"depth {depth.mean():.2f} ± {depth.std(ddof=1):.2f} mm (min {depth.min():.2f}); "
          f"angular depth {angle.mean():.0f} ± {angle.std(ddof=1):.0f}° "
          f"({angle.min():.0f}–{angle.max():.0f}°)")
    print(f"{time.perf_counter() - t0:.0f} s with {args.workers} workers")
    return 0


if __name__ == "__main__":
    sys.exit(main())
