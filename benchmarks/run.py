"""Speed benchmarks of cimodel; writes BENCHMARKS.md (the machine, the command, the figures).

Run with ``make bench`` (or ``python benchmarks/run.py --out BENCHMARKS.md``). Each figure is
the median of several runs, after one warm-up run.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np

BENCHES: list[tuple[str, str, Callable[[], Callable[[], object]], int, float | None]] = []


def bench(name: str, target: str, repeats: int = 5, limit_s: float | None = None):
    """Register a benchmark: ``setup()`` returns the function to time."""

    def deco(setup):
        BENCHES.append((name, target, setup, repeats, limit_s))
        return setup

    return deco


@bench("generator instance (parametric cochlea, default resolution)", "≤ 0.2 s", 10, 0.2)
def _gen():
    from cimodel.anatomy import sample_cochlea

    seeds = iter(range(10_000))
    return lambda: sample_cochlea(next(seeds))


@bench("SSM instance (default model, all modes)", "≤ 50 ms", 20, 0.05)
def _ssm_instance():
    from cimodel.ssm import default_model

    m = default_model()
    rng = np.random.default_rng(0)
    return lambda: m.instance(m.sample_weights(rng))


@bench("build the default SSM (17 samples, seed 2018)", "≤ 10 s", 3, 10.0)
def _ssm_build():
    from cimodel.ssm import build_synthetic_model

    return build_synthetic_model


@bench("load the shipped SSM file", "", 5, None)
def _ssm_load():
    from cimodel.ssm import default_model_path, load_shape_model

    return lambda: load_shape_model(default_model_path())


@bench("SSM metrics (compactness, generalisation, specificity; 100 samples)", "", 1, None)
def _metrics():
    from cimodel.ssm import default_model, model_metrics

    m = default_model()
    return lambda: model_metrics(m)


@bench("mesh the FLEX28 array with gmsh (no cache; about 10k outer triangles)", "", 3, None)
def _electrode_mesh():
    from cimodel.electrode import mesh_electrode

    return lambda: mesh_electrode("FLEX28", cache=False)


@bench("place the cached FLEX28 mesh in a new patient (trajectory carried + placement + measures)", "≤ 0.5 s", 5, 0.5)
def _place():
    from cimodel.electrode import mesh_electrode
    from cimodel.insertion.pipeline import insert_array
    from cimodel.ssm import default_model

    m = default_model()
    mesh = mesh_electrode("FLEX28")
    insert_array(m.instance(), "FLEX28", mesh=mesh)  # warm the reference lookup
    rng = np.random.default_rng(1)
    return lambda: insert_array(m.instance(m.sample_weights(rng)), "FLEX28", mesh=mesh)


@bench("one-off reference insertion simulation (FLEX28, 28 mm, E 470 MPa, mu 0.24)", "≤ 5 min", 1, 300.0)
def _reference():
    from cimodel.insertion.reference import simulate_reference
    from cimodel.ssm import default_model

    m = default_model()
    return lambda: simulate_reference(m, "FLEX28")


@bench("cimodel generate: the mean patient end to end (FLEX28, 100 fibres, 4 formats, report)", "", 2, None)
def _generate():
    import tempfile

    from cimodel.pipeline import GenerateConfig, generate

    tmp = tempfile.mkdtemp()
    return lambda: generate(GenerateConfig(), f"{tmp}/model")


def _machine() -> str:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    return f"{cpu}, {os.cpu_count()} cores{mem}; {platform.system()} {platform.release()}; Python {platform.python_version()}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("BENCHMARKS.md"))
    ap.add_argument("--only", default="", help="run only benchmarks whose name contains this")
    args = ap.parse_args(argv)
    import cimodel

    rows = []
    for name, target, setup, repeats, limit in BENCHES:
        if args.only and args.only not in name:
            continue
        fn = setup()
        fn()  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        med = statistics.median(times)
        ok = "" if limit is None else ("yes" if med <= limit else "**no**")
        rows.append((name, med, min(times), max(times), repeats, target, ok))
        print(f"{name}: median {med * 1e3:.1f} ms", file=sys.stderr)
    lines = [
        "# Benchmarks",
        "",
        f"Machine: {_machine()}.",
        f"cimodel {cimodel.__version__}, numpy {np.__version__}; written "
        f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC by `make bench` "
        "(`python benchmarks/run.py --out BENCHMARKS.md`).",
        "Each figure: median of the runs after one warm-up run, wall-clock, one process.",
        "",
        "| benchmark | median | min | max | runs | target | met |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, med, lo, hi, n, target, ok in rows:
        lines.append(f"| {name} | {_fmt(med)} | {_fmt(lo)} | {_fmt(hi)} | {n} | {target} | {ok} |")
    args.out.write_text("\n".join(lines) + "\n")
    return 0


def _fmt(t: float) -> str:
    return f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.2f} s"


if __name__ == "__main__":
    raise SystemExit(main())
