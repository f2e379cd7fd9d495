"""Benchmark of ``cimodel.fit``: one CT fit's time, and the accuracy over voxel sizes.

Run ``python benchmarks/fit_bench.py [--cases N]``. Synthetic CTs (``cimodel.fit.synthetic_ct``:
an SSM instance, 60 HU noise, PSF FWHM max(0.3 mm, 2 voxels), random pose up to 15° and
2 mm); the error is the symmetric surface distance between the fitted and the true lumen.
The fit function can also be called from ``benchmarks/run.py`` (``bench_fit()``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _case(voxel_mm: float, seed: int) -> tuple[float, float, float]:
    from cimodel.fit import fit_ct, surface_distances, synthetic_ct

    ct = synthetic_ct(seed=seed, voxel_mm=voxel_mm)
    t = time.perf_counter()
    res = fit_ct(ct.image)
    dt = time.perf_counter() - t
    d1, d2 = surface_distances(res.cochlea().lumen, ct.truth.lumen)
    return 0.5 * (d1.mean() + d2.mean()), float(np.percentile(np.concatenate([d1, d2]), 95)), dt


def bench_fit(cases: int = 3, voxels: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4)) -> dict:
    """One CT fit's time (0.3 mm voxels) and the accuracy table over voxel sizes.

    Returns ``{"fit_time_s": float, "table": [{"voxel_mm", "mean_mm", "p95_mm",
    "worst_mean_mm", "worst_p95_mm", "fit_time_s"}, ...]}``.
    """
    _case(0.3, 999)  # warm-up (imports, model load)
    table = []
    for v in voxels:
        rows = [_case(v, 200 + i) for i in range(cases)]
        m, p, t = (np.array(x) for x in zip(*rows))
        table.append({"voxel_mm": v, "mean_mm": float(m.mean()), "p95_mm": float(p.mean()),
                      "worst_mean_mm": float(m.max()), "worst_p95_mm": float(p.max()),
                      "fit_time_s": float(np.median(t))})
    t03 = next(r["fit_time_s"] for r in table if r["voxel_mm"] == 0.3) if 0.3 in voxels else _case(0.3, 0)[2]
    return {"fit_time_s": t03, "table": table}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", type=int, default=3, help="synthetic CTs per voxel size")
    args = ap.parse_args()
    res = bench_fit(args.cases)
    print(f"one CT fit (0.3 mm voxels): {res['fit_time_s']:.1f} s (target <= 30 s)")
    print("| voxel (mm) | mean distance (mm) | p95 (mm) | worst mean | worst p95 | fit time (s) |")
    print("|---|---|---|---|---|---|")
    for r in res["table"]:
        print(f"| {r['voxel_mm']:.1f} | {r['mean_mm']:.3f} | {r['p95_mm']:.3f} | {r['worst_mean_mm']:.3f} | "
              f"{r['worst_p95_mm']:.3f} | {r['fit_time_s']:.1f} |")


if __name__ == "__main__":
    main()
