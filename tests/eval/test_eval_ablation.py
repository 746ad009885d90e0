"""Sequences-won counting of the ablation table."""

from __future__ import annotations

import math

from unrio.eval.ablation import ablation_markdown, ablation_rows, wins


def test_wins_counts_failures_as_losses_and_skips_double_failures():
    rpe = {"a": {"x": 0.1, "y": 0.2}, "b": {"x": 0.3, "y": 0.2}, "c": {"x": None, "y": 0.5},
           "d": {"x": math.nan, "y": None}, "e": {"x": 0.4}}
    assert wins(rpe, "x", "y") == (1, 2, 3)


def test_ablation_rows_and_markdown():
    rpe = {f"t{i}": {"unrio-velocity": 0.1, "unrio-velocity@sigma-net": 0.2 if i else 0.05,
                     "unrio-velocity@sigma-emp": 0.3} for i in range(3)}
    rows = ablation_rows(rpe)
    assert [(r["ablated"], r["wins"], r["losses"]) for r in rows] == [("Σ̄_net", 2, 1), ("Σ̄_emp", 3, 0)]
    md = ablation_markdown({"sim": rows})
    assert "**2 / 1**" in md and "**3 / 0**" in md
