"""``cimodel insert`` and ``cimodel electrode``."""

import csv
import json

from cimodel.cli import main
from cimodel.io import read_surface


def _text(capsys) -> str:
    r = capsys.readouterr()
    return (r.out + r.err).replace("\n", " ")


def test_insert_writes_outputs(tmp_path):
    out = tmp_path / "p"
    assert main(["insert", "--seed", "2", "--contacts-out", "1", "--out", str(out)]) == 0
    rec = json.loads((out / "insertion.json").read_text())
    for key in ("depth_mm", "angular_depth_deg", "contacts_inside", "contacts_outside", "length_change_pct",
                "area_change_pct_mean", "area_change_pct_std", "max_penetration_mm"):
        assert key in rec
    assert rec["contacts_outside"] == 2 and rec["seed"] == 2 and rec["version"]  # channel 12, a pair
    s = read_surface(out / "electrode.stl")
    assert len(s.faces) > 5000
    rows = list(csv.DictReader(open(out / "trajectory.csv")))
    assert len(rows) > 100 and float(rows[0]["s_mm_from_tip"]) == 0.0
    for png in ("frames.png", "area_change.png", "force.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"


def test_insert_bad_arguments(tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["insert", "--contacts-out", "4", "--out", str(out)]) == 1
    assert "--contacts-out: expected 1, 2 or 3, got 4" in _text(capsys)
    assert main(["insert", "--depth", "10", "--contacts-out", "1", "--out", str(out)]) == 1
    assert main(["insert", "--electrode", "FLEX99", "--out", str(out)]) == 1
    assert "FLEX28" in _text(capsys)  # the valid names are listed
    assert main(["insert", "--depth", "50", "--no-pictures", "--out", str(out)]) == 1
    assert "depth_mm: expected a depth in" in _text(capsys)
    assert main(["insert", "--insertion", "magic", "--out", str(out)]) == 1
    assert not out.exists()


def test_electrode_commands(tmp_path, capsys):
    assert main(["electrode", "list"]) == 0
    assert "FLEX28" in _text(capsys)
    assert main(["electrode", "show", "FLEX24"]) == 0
    assert main(["electrode", "show", "nope"]) == 1
    assert main(["electrode", "mesh", "FLEX20", "--out", str(tmp_path / "e.stl")]) == 0
    assert read_surface(tmp_path / "e.stl").volume > 0
    assert main(["electrode", "mesh", "FLEX20", "--triangles", "10", "--out", str(tmp_path / "e.stl")]) == 1
