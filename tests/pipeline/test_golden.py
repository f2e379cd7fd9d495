"""Golden outputs of four patients: a refactor must give the same models.

Recorded on the code before the geometry consolidation (``golden_outputs.json`` beside this
file, written by ``CIMODEL_RECORD_GOLDEN=1 pytest tests/pipeline/test_golden.py``), and again
whenever a change of the model itself is meant to change them (last: the cochlea's wall
remeshed for the mesher, which changes every soup; all four now mesh without an optimiser
pass). What is
fixed by the surfaces is compared exactly: SHA-256 of the surface soup handed to the mesher
(points, triangles, the bodies on either side of each triangle and their labels), of
``fibers.csv`` and ``electrode.stl``, and every anatomy and insertion number and surface
volume of ``summary.json``. The tetrahedra depend on where the mesher's objects lie in memory
(see ``cimodel.volume.mesher._fill_isolated``), so they are compared within tolerances: node
and tetrahedron counts within 0.5 %, Q_tet statistics within :data:`QUALITY_TOLERANCE` (both only if
the mesher ran the same optimiser passes as recorded), label volumes within 1e-9
relative (the tetrahedra fill their surfaces exactly, so these are fixed by the surfaces).

The exact hashes hold for the library versions recorded with them (``summary.json``'s
``software``); with other versions only the tolerances are checked.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from cimodel.pipeline import GenerateConfig, generate

GOLDEN = Path(__file__).with_name("golden_outputs.json")
RECORD = os.environ.get("CIMODEL_RECORD_GOLDEN") == "1"

CASES = {
    "mean": GenerateConfig(formats=("vtu",)),
    "seed3": GenerateConfig(seed=3, formats=("vtu",)),
    "seed11": GenerateConfig(seed=11, formats=("vtu",)),
    "seed7_2out": GenerateConfig(seed=7, contacts_out=2, formats=("vtu",)),
}

#: How far each Q_tet statistic may move when the tetrahedra differ (absolute). The mean,
#: SD and 1st percentile of some 300,000 tetrahedra move by a few thousandths; the minimum
#: is one tetrahedron and moves more: the mean patient's was 0.2424 here and 0.2545 on a CI
#: machine of the same kind (2 cores of an AMD EPYC), with node and tetrahedron counts
#: within 0.5 %. The pipeline itself refuses a mesh below its thresholds.
QUALITY_TOLERANCE = {"mean": 0.005, "std": 0.005, "p01": 0.01, "min": 0.04}

pytestmark = pytest.mark.slow  # four full models: about 2.5 minutes on 2 cores


def _sha(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _record(res, out: Path) -> dict:
    soup = res.soup
    labels = np.array(sorted(soup.body_label.items()), dtype=np.int64)
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    m = s["mesh"]
    return {
        "software": s["software"],
        "exact": {
            "soup_sha256": _sha(soup.points, soup.faces, soup.sides, labels),
            "fibers_csv_sha256": hashlib.sha256((out / "fibers.csv").read_bytes()).hexdigest(),
            "electrode_stl_sha256": hashlib.sha256((out / "electrode.stl").read_bytes()).hexdigest(),
            "mode_weights": s["mode_weights"],
            "anatomy": s["anatomy"],
            "insertion": s["insertion"],
            "surface_volume_mm3": {k: v["surface_volume_mm3"] for k, v in m["labels"].items()},
            "surface_triangles": m["surface_triangles"],
            "intersections": m["intersections"],
        },
        "mesh": {
            "nodes": m["nodes"],
            "tetrahedra": m["tetrahedra"],
            "optimizers": list(res.mesh_report.optimizers_run),
            "quality": {k: m["quality"][k] for k in ("mean", "std", "min", "p01")},
            "label_volume_mm3": {k: v["volume_mm3"] for k, v in m["labels"].items()},
            # not compared: whether the tetrahedra stayed bit-identical, for the record
            "tetrahedra_sha256": _sha(res.mesh.points, res.mesh.tets, res.mesh.labels),
        },
    }


@pytest.fixture(scope="module")
def golden() -> dict:
    if RECORD:
        return {}
    return json.loads(GOLDEN.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def recorded(golden):
    seen: dict = {}
    yield seen
    if RECORD and seen:
        GOLDEN.write_text(json.dumps(dict(sorted(seen.items())), indent=1, sort_keys=True) + "\n")


@pytest.mark.parametrize("case", sorted(CASES))
def test_same_outputs_as_recorded(case, golden, recorded, tmp_path):
    out = tmp_path / case
    res = generate(CASES[case], out, pictures=False)
    now = _record(res, out)
    recorded[case] = now
    if RECORD:
        pytest.skip("recording the golden outputs")
    ref = golden[case]
    # tolerances: the tetrahedra, if the mesher took the same optimiser passes (a first mesh
    # near a threshold meets it in one process and needs Netgen in another: seed 7 with 2
    # contacts out, 45,975 nodes after Relocate3D, the default optimiser and Netgen in one
    # checkout, 46,699 after Relocate3D alone in a clean clone of the same commit)
    if now["mesh"]["optimizers"] == ref["mesh"]["optimizers"]:
        for key in ("nodes", "tetrahedra"):
            assert now["mesh"][key] == pytest.approx(ref["mesh"][key], rel=0.005), key
        for key, v in ref["mesh"]["quality"].items():
            assert now["mesh"]["quality"][key] == pytest.approx(v, abs=QUALITY_TOLERANCE[key]), key
    else:
        print(f"{case}: optimisers {now['mesh']['optimizers']}, recorded {ref['mesh']['optimizers']}: "
              "tetrahedra not compared")
    assert now["mesh"]["label_volume_mm3"].keys() == ref["mesh"]["label_volume_mm3"].keys()
    for key, v in ref["mesh"]["label_volume_mm3"].items():
        assert now["mesh"]["label_volume_mm3"][key] == pytest.approx(v, rel=1e-9), key
    same = now["mesh"]["tetrahedra_sha256"] == ref["mesh"]["tetrahedra_sha256"]
    print(f"{case}: tetrahedra bit-identical to the recording: {same}")  # shown with -s
    # exact: what the surfaces fix, with the same libraries
    if now["software"] != ref["software"]:
        pytest.skip(f"libraries {now['software']} differ from the recorded {ref['software']}: "
                    "exact hashes not compared")
    for key, v in ref["exact"].items():
        assert now["exact"][key] == v, key
