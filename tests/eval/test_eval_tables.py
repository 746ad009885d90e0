"""The paper-style table marks best / second best, shows failures as failed and never ranks them."""

from __future__ import annotations

import json
import math

from unrio.eval.tables import Cell, ResultTable


def _table():
    t = ResultTable(title="test")
    t.add("fwd.1", 64.2, {"pc": Cell(0.30, 0.40), "ekf-rio": Cell.failure(RuntimeError("EKF diverged")),
                          "grt": Cell(0.20, 0.50), "unrio-velocity": Cell(0.25, 0.10),
                          "gt-velocity": Cell(0.01, 0.01)})
    t.add("lat.1", 82.0, {"pc": Cell(1.4, 0.8), "ekf-rio": Cell(0.05, 0.9), "grt": Cell(1.7, math.nan),
                          "unrio-velocity": Cell(0.7, 0.5), "gt-velocity": Cell(0.02, 0.02)})
    return t


def test_marks_best_and_second_and_skips_failed_and_reference():
    t = _table()
    r0, r1 = t.rows
    assert t.marks(r0, "ape") == {"grt": "best", "unrio-velocity": "second"}
    assert t.marks(r0, "rpe") == {"unrio-velocity": "best", "pc": "second"}
    assert t.marks(r1, "ape") == {"ekf-rio": "best", "unrio-velocity": "second"}
    assert t.marks(r1, "rpe") == {"unrio-velocity": "best", "pc": "second"}  # grt NaN is not ranked
    assert t.wins("rpe") == {"pc": 0, "ekf-rio": 0, "grt": 0, "unrio-velocity": 2}
    assert "gt-velocity" not in t.wins("ape")
    assert t.failures()["ekf-rio"] == 1
    assert t.medians("ape")["ekf-rio"] == 0.05 and abs(t.medians("rpe")["pc"] - 0.6) < 1e-12


def test_markdown_csv_json():
    t = _table()
    md = t.to_markdown()
    row0 = next(line for line in md.splitlines() if line.startswith("| fwd.1"))
    cells = [c.strip() for c in row0.strip("|").split("|")]
    # columns: trace, dist, APE pc, ekf, grt, unrio-velocity, gt, RPE pc, ekf, grt, unrio-velocity, gt
    assert cells[:7] == ["fwd.1", "64", "0.300", "fail", "**0.200**", "_0.250_", "0.010"]
    assert cells[7:] == ["_0.400_", "fail", "0.500", "**0.100**", "0.010"]
    assert "| UNRIO velocity | 0 / 2 | 2 / 2 |" in md
    row1 = next(line for line in md.splitlines() if line.startswith("| lat.1"))
    assert "—" in row1
    csv = t.to_csv().splitlines()
    assert csv[0].startswith("trace,dist_m,ape_pc,ape_ekf-rio")
    assert csv[1].split(",")[3] == "fail"
    d = json.loads(t.to_json())
    assert d["rows"][0]["cells"]["ekf-rio"]["failed"] is True
    assert "diverged" in d["rows"][0]["cells"]["ekf-rio"]["error"]
    assert d["rows"][1]["cells"]["grt"]["rpe"] is None
    assert ResultTable.from_dict(d).wins("rpe") == t.wins("rpe")


def test_all_failed_row_does_not_crash():
    t = ResultTable()
    t.add("x", 10, {"pc": Cell.failure("boom"), "grt": Cell.failure("boom")})
    assert t.marks(t.rows[0], "ape") == {}
    assert "fail" in t.to_markdown()
    assert t.medians("ape") == {"pc": None, "grt": None}
