"""Benchmarks of ``cimodel batch``: models per minute with 1 and 2 workers, and robustness.

``python benchmarks/batch_bench.py [--n 4] [--robustness 200]``. The efficiency runs build the
same ``n`` patients (full insertion, no fibres, one mesh format, no pictures) once with one
worker process and once with two; parallel efficiency = speed-up / 2. The robustness run builds
``--robustness`` patients drawn within ±3 SD and reports how many succeed, and why the others
failed.
"""

from __future__ import annotations

import argparse
import tempfile
from collections import Counter


def bench_batch(n: int = 4) -> dict:
    """Models per minute with 1 and 2 local workers on the same ``n`` patients."""
    from cimodel.batch import BatchConfig, run_batch
    from cimodel.pipeline import GenerateConfig

    base = GenerateConfig(fibers=0, formats=("vtu",))
    out = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(prefix="cimodel-bench-batch-") as tmp:
            res = run_batch(BatchConfig(n=n, seed=100, workers=workers, base=base), tmp)
            out[workers] = {"models_per_min": res.models_per_minute, "elapsed_s": res.elapsed_s,
                            "done": res.n_done}
    out["efficiency"] = out[2]["models_per_min"] / (2 * out[1]["models_per_min"])
    out["n"] = n
    return out


def bench_robustness(n: int = 200, out_dir: str | None = None) -> dict:
    """Build ``n`` random patients (full insertion) with two workers; count successes."""
    from cimodel.batch import BatchConfig, population_rows, population_stats, run_batch
    from cimodel.pipeline import GenerateConfig

    tmp = None
    if out_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="cimodel-bench-pop-")
        out_dir = tmp.name
    res = run_batch(BatchConfig(n=n, seed=2018, workers=2, base=GenerateConfig(fibers=0, formats=("vtu",))),
                    out_dir)
    rows = population_rows(res.out, res.cases)
    stats = population_stats(rows)["all"]
    errors = Counter(str(c["error"]).split(":")[0] + ": " + str(c["error"]).split(":", 1)[1][:70]
                     for c in res.cases if c["status"] == "failed")
    return {"n": n, "done": res.n_done, "failed": res.n_failed, "elapsed_s": res.elapsed_s,
            "models_per_min": res.models_per_minute, "stats": stats, "errors": dict(errors)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=4)
    ap.add_argument("--robustness", type=int, default=0)
    ap.add_argument("--out", default=None, help="folder for the robustness batch (kept)")
    args = ap.parse_args()
    r = bench_batch(args.n)
    print(f"1 worker: {r[1]['models_per_min']:.2f} models/min; 2 workers: {r[2]['models_per_min']:.2f}; "
          f"efficiency {100 * r['efficiency']:.0f} %")
    if args.robustness:
        rb = bench_robustness(args.robustness, args.out)
        print(f"robustness: {rb['done']} of {rb['n']} built, {rb['failed']} failed, {rb['elapsed_s']:.0f} s")
        for k, v in rb["errors"].items():
            print(f"  {v} x {k}")


if __name__ == "__main__":
    main()
