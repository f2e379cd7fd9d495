"""The population table and report of a batch: the quantities of the paper's Results.

``population.csv`` has one row per case (failed ones with their error); ``population.html``
shows each quantity as mean ± SD beside the paper's figure (Mangado et al. 2018, section 3:
25 random SSM shapes) and a histogram per quantity (``population.png``).
"""

from __future__ import annotations

import csv
import html
import io
import json
import logging
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .._files import atomic_file
from .._version import __version__

__all__ = ["COLUMNS", "PAPER", "population_rows", "population_stats", "write_population"]

logger = logging.getLogger(__name__)

#: Columns of ``population.csv``: name → (summary.json path, unit, description).
COLUMNS: Mapping[str, tuple[tuple[str, ...], str, str]] = {
    "trajectory_length_mm": (("insertion", "trajectory_length_mm"), "mm", "trajectory length inside the round window"),
    "trajectory_turns": (("insertion", "trajectory_turns"), "turns", "trajectory turns"),
    "depth_mm": (("insertion", "depth_mm"), "mm", "insertion depth"),
    "angular_depth_deg": (("insertion", "angular_depth_deg"), "deg", "angular insertion depth"),
    "contacts_inside": (("insertion", "contacts_inside"), "", "contacts inside"),
    "area_change_pct": (("insertion", "area_change_pct_mean"), "%", "electrode element area change"),
    "cdl_oc_mm": (("anatomy", "cdl_oc_mm"), "mm", "cochlear duct length (organ of Corti)"),
    "turns": (("anatomy", "turns"), "turns", "cochlear turns"),
    "tetrahedra": (("mesh", "tetrahedra"), "", "tetrahedra"),
    "labels": (("mesh", "labels"), "", "labelled bodies"),
    "q_mean": (("mesh", "quality", "mean"), "", "Q_tet mean (eq. 6)"),
    "q_std": (("mesh", "quality", "std"), "", "Q_tet SD"),
    "q_min": (("mesh", "quality", "min"), "", "Q_tet minimum"),
    "q_p01": (("mesh", "quality", "p01"), "", "Q_tet 1st percentile"),
    "time_s": (("timing_s", "total"), "s", "time per model"),
    "retries": (("retries", "count"), "", "retries (the wall remeshed again, optimiser passes beyond the first, the array moved at the round window or withdrawn from the wall, a full insertion stopped short inserted again with a thinner film)"),
    "draws_rejected": (("draws_rejected",), "", "shape draws rejected as no anatomy (reasons in summary.json)"),
}

#: The paper's Results (section 3), mean and SD, where it gives them.
PAPER: Mapping[str, tuple[float, float, str]] = {
    "trajectory_length_mm": (20.84, 1.64, "trajectory curve length, 25 shapes"),
    "trajectory_turns": (1.80, 0.08, "trajectory turns"),
    "depth_mm": (18.4, 1.1, "full insertion depth"),
    "area_change_pct": (-25.0, 0.3, "average element area reduction"),
    "q_mean": (0.8, 0.15, "final mesh quality, eq. 6"),
    "time_s": (94.0, 11.0, "model generation time"),
}

_CASE_COLUMNS = ("case", "patient", "seed", "insertion", "status")


def _get(d: Mapping[str, Any], path: Sequence[str]) -> Any:
    for k in path:
        if not isinstance(d, Mapping) or k not in d:
            return None
        d = d[k]
    return d


def population_rows(out: Path, cases: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per case: the case's identity, then :data:`COLUMNS` from its ``summary.json``."""
    rows = []
    for c in cases:
        row = {k: c.get(k) for k in _CASE_COLUMNS}
        summary = None
        if c.get("status") == "done":
            try:
                summary = json.loads((Path(out) / c["case"] / "summary.json").read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError):
                summary = None
        for name, (path, _, _) in COLUMNS.items():
            v = _get(summary, path) if summary is not None else None
            sized = name in ("labels", "draws_rejected") and isinstance(v, (Mapping, list))
            row[name] = len(v) if sized else v
        row["error"] = (str(c.get("error") or "").splitlines() or [""])[0]
        rows.append(row)
    return rows


def population_stats(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """Mean, SD, min, max and count of every column, per insertion (and ``"all"``)."""
    groups: dict[str, list[Mapping[str, Any]]] = {"all": [r for r in rows if r["status"] == "done"]}
    for r in groups["all"]:
        groups.setdefault(str(r["insertion"]), []).append(r)
    stats: dict[str, dict[str, dict[str, float]]] = {}
    for g, rs in groups.items():
        stats[g] = {}
        for name in COLUMNS:
            v = np.array([r[name] for r in rs if r.get(name) is not None], dtype=float)
            if v.size:
                stats[g][name] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
                                  "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}
    return stats


def _atomic_write(path: Path, data: bytes) -> None:
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)


def _plot(path: Path, rows: Sequence[Mapping[str, Any]], synthetic: bool = True) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    names = [n for n in COLUMNS if n not in ("labels", "q_std", "draws_rejected", "retries")]
    insertions = sorted({str(r["insertion"]) for r in rows if r["status"] == "done"},
                        key=lambda s: (s != "full", s))
    ncol = 4
    nrow = int(np.ceil(len(names) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 2.8 * nrow), squeeze=False)
    for ax, name in zip(axes.ravel(), names):
        data = [np.array([r[name] for r in rows if r["status"] == "done" and str(r["insertion"]) == ins
                          and r.get(name) is not None], dtype=float) for ins in insertions]
        allv = np.concatenate(data) if data else np.zeros(0)
        if allv.size:
            bins = np.histogram_bin_edges(allv, bins=min(20, max(5, allv.size // 2)))
            ax.hist(data, bins=bins, stacked=True, label=[("full" if i == "full" else f"{i} out") for i in insertions])
        if name in PAPER:
            m, s, _ = PAPER[name]
            ax.axvspan(m - s, m + s, color="tab:red", alpha=0.15)
            ax.axvline(m, color="tab:red", lw=1.5, label="paper mean ± SD")
        unit = COLUMNS[name][1]
        ax.set_title(COLUMNS[name][2] + (f" ({unit})" if unit else ""), fontsize=9)
        ax.tick_params(labelsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(5))
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    for ax in axes.ravel()[1:len(names)]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower right", fontsize=9)
    fig.suptitle(f"{sum(r['status'] == 'done' for r in rows)} models of "
                 f"{len({r['patient'] for r in rows})} {'synthetic ' if synthetic else ''}virtual patients "
                 f"(cimodel {__version__})")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    _atomic_write(path, buf.getvalue())


def _fmt(st: Mapping[str, float] | None) -> str:
    if not st:
        return "–"
    return f"{st['mean']:.4g} ± {st['std']:.2g} (n={st['n']})"


def write_population(out: Path, cases: Sequence[Mapping[str, Any]], *, synthetic: bool = True) -> dict[str, Any]:
    """Write ``population.csv``, ``population.png`` and ``population.html``; return the stats.

    ``synthetic``: whether the shape model is synthetic (the manifest's flag); the report
    says so, or names the model as the user's own.
    """
    out = Path(out)
    rows = population_rows(out, cases)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else list(_CASE_COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    _atomic_write(out / "population.csv", buf.getvalue().encode())
    stats = population_stats(rows)
    _plot(out / "population.png", rows, synthetic)
    groups = [g for g in stats if g != "all"]
    head = "".join(f"<th>{html.escape('full' if g == 'full' else g + ' out')}</th>" for g in groups)
    body = []
    for name, (_, unit, desc) in COLUMNS.items():
        paper = PAPER.get(name)
        p = f"{paper[0]:g} ± {paper[1]:g}" if paper else "–"
        cells = "".join(f"<td>{_fmt(stats[g].get(name))}</td>" for g in groups)
        body.append(f"<tr><td>{html.escape(desc)}</td><td>{html.escape(unit)}</td>{cells}<td>{p}</td></tr>")
    failed = [r for r in rows if r["status"] == "failed"]
    fail_rows = "".join(f"<tr><td>{html.escape(r['case'])}</td><td>{r['seed']}</td><td>{html.escape(r['error'])}</td></tr>"
                        for r in failed)
    n_done = sum(r["status"] == "done" for r in rows)
    views = [r["case"] for r in rows if r["status"] == "done" and (out / r["case"] / "view3d.html").is_file()]
    view_links = ("<h2>Cases in 3D</h2><p>Each case's interactive view (with <code>--pictures</code>; offline): "
                  + ", ".join(f'<a href="{html.escape(c)}/view3d.html">{html.escape(c)}</a>' for c in views)
                  + "</p>") if views else ""
    origin = ("Synthetic virtual patients: mode weights of cimodel's shape model (trained on a parametric "
              "cochlea calibrated to published anatomy, not on scans) drawn within ±3 SD." if synthetic else
              "Virtual patients: mode weights of the batch's shape model (not marked synthetic: built from "
              "the user's segmentations) drawn within ±3 SD.")
    doc = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>cimodel population</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:auto}} td,th{{padding:2px 8px;border-bottom:1px solid #ddd}}
table{{border-collapse:collapse}}</style></head><body>
<h1>Population: {n_done} of {len(rows)} models built</h1>
<p>{origin} cimodel {__version__}.
Paper: Mangado et al. 2018, section 3 (25 random SSM shapes).</p>
<table><tr><th>quantity</th><th>unit</th>{head}<th>paper</th></tr>{''.join(body)}</table>
<p><img src="population.png" style="max-width:100%"></p>
{view_links}
<h2>Failed cases ({len(failed)})</h2>
<table><tr><th>case</th><th>seed</th><th>error</th></tr>{fail_rows}</table>
<p>Table: <a href="population.csv">population.csv</a>; every case: <a href="manifest.json">manifest.json</a>.</p>
</body></html>
"""
    _atomic_write(out / "population.html", doc.encode())
    return stats
