"""Paper-style result tables (Tables I/II of the paper): one row per trace, distance travelled, APE and RPE per
method, best and second best marked; a wins summary and the median over traces.

A method that failed on a trace (an exception, a diverged filter, no matched poses) is a :class:`Cell` with
``failed=True``: it prints as ``fail``, is never ranked and never counted as best. A metric that is
undefined (RPE on a path shorter than one segment) prints as ``—`` and is not ranked either.
Reference methods (``reference=True`` in :data:`unrio.runner.methods.METHODS`, the ground-truth-velocity upper bound) are
shown but not ranked.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import asdict, dataclass, field

from unrio.runner.methods import is_reference, label, sort_methods
from unrio.runner.rundir import json_clean

METRICS = ("ape", "rpe")
METRIC_TITLES = {"ape": "APE", "rpe": "RPE"}


@dataclass
class Cell:
    """One (trace, method) result: ``ape``/``rpe`` RMSE (m) or None; ``failed`` with its ``error``."""

    ape: float | None = None
    rpe: float | None = None
    failed: bool = False
    error: str | None = None
    n_matched: int | None = None
    #: why a result is shown but not ranked (``too short``, ``partial``, ``interrupted``, ``degraded``, …)
    flag: str | None = None

    def value(self, metric: str) -> float | None:
        """The rankable value (None when failed, flagged or undefined)."""
        if self.flag:
            return None
        return self.shown(metric)

    def shown(self, metric: str) -> float | None:
        if self.failed:
            return None
        v = getattr(self, metric)
        return None if v is None or not math.isfinite(v) else float(v)

    @classmethod
    def from_metrics(cls, m) -> Cell:
        """From a :class:`unrio.eval.metrics.TrajectoryMetrics` (or its dict)."""
        d = m if isinstance(m, dict) else m.to_dict()
        n = d.get("n_matched")
        return cls(ape=d.get("ape_rmse_m"), rpe=d.get("rpe_rmse_m"), n_matched=None if n is None else int(n))

    @classmethod
    def failure(cls, error: str | BaseException) -> Cell:
        msg = f"{type(error).__name__}: {error}" if isinstance(error, BaseException) else str(error)
        return cls(failed=True, error=msg)


@dataclass
class Row:
    trace: str
    distance_m: float
    cells: dict[str, Cell] = field(default_factory=dict)
    group: str = ""


@dataclass
class ResultTable:
    """Rows of traces × methods. Build with :meth:`add`; print with :meth:`to_markdown`/:meth:`to_csv`."""

    rows: list[Row] = field(default_factory=list)
    methods: list[str] = field(default_factory=list)
    title: str = ""

    def add(self, trace: str, distance_m: float, cells: dict[str, Cell], group: str = "") -> None:
        self.rows.append(Row(trace, float(distance_m), dict(cells), group))
        self.methods = sort_methods(set(self.methods) | set(cells))

    @property
    def ranked_methods(self) -> list[str]:
        return [m for m in self.methods if not is_reference(m)]

    def marks(self, row: Row, metric: str) -> dict[str, str]:
        """``{method: 'best'|'second'}`` among the ranked methods with a finite value (ties share a mark)."""
        vals = {m: row.cells[m].value(metric) for m in self.ranked_methods if m in row.cells}
        vals = {m: v for m, v in vals.items() if v is not None}
        distinct = sorted(set(vals.values()))
        out = {}
        for m, v in vals.items():
            if v == distinct[0]:
                out[m] = "best"
            elif len(distinct) > 1 and v == distinct[1]:
                out[m] = "second"
        return out

    def wins(self, metric: str = "rpe") -> dict[str, int]:
        """Traces on which each ranked method is best on ``metric`` (ties count for every tied method)."""
        w = {m: 0 for m in self.ranked_methods}
        for row in self.rows:
            for m, mk in self.marks(row, metric).items():
                if mk == "best":
                    w[m] += 1
        return w

    def medians(self, metric: str) -> dict[str, float | None]:
        """Median over the traces where the method did not fail (None if it failed everywhere)."""
        out = {}
        for m in self.methods:
            v = sorted(x for r in self.rows if m in r.cells and (x := r.cells[m].value(metric)) is not None)
            out[m] = None if not v else (v[len(v) // 2] if len(v) % 2 else 0.5 * (v[len(v) // 2 - 1] + v[len(v) // 2]))
        return out

    def failures(self) -> dict[str, int]:
        return {m: sum(1 for r in self.rows if m in r.cells and r.cells[m].failed) for m in self.methods}

    # ------------------------------------------------------------------ formatting

    @staticmethod
    def _fmt(cell: Cell | None, metric: str, digits: int) -> str:
        if cell is None:
            return ""
        if cell.failed:
            return "fail"
        v = cell.shown(metric)
        s = "—" if v is None else f"{v:.{digits}f}"
        if metric == "ape" and cell.n_matched is not None:
            s += f" ({cell.n_matched})"
        return s + (f" ⚑ {cell.flag}" if cell.flag else "")

    def to_markdown(self, digits: int = 3, summary: bool = True) -> str:
        """GitHub Markdown: **best**, _second best_; ``fail`` for failed runs, ``—`` for undefined metrics."""
        head = ["Trace", "Dist (m)"] + [f"{METRIC_TITLES[k]} {label(m)}" for k in METRICS for m in self.methods]
        lines = []
        if self.title:
            lines += [f"**{self.title}**", ""]
        lines += ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
        for row in self.rows:
            cells = [row.trace, f"{row.distance_m:.0f}"]
            for k in METRICS:
                mk = self.marks(row, k)
                for m in self.methods:
                    s = self._fmt(row.cells.get(m), k, digits)
                    if mk.get(m) == "best":
                        s = f"**{s}**"
                    elif mk.get(m) == "second":
                        s = f"_{s}_"
                    cells.append(s)
            lines.append("| " + " | ".join(cells) + " |")
        lines += ["", "APE / RPE (10 m) translation RMSE in m. **bold** = best, _italic_ = second best; "
                  "`fail` = the method failed on the trace; `—` = undefined (path shorter than one RPE segment); "
                  "(n) = poses matched with ground truth; ⚑ = shown but not ranked (too short, partial, "
                  "interrupted, degraded, incomplete or stale run)."
                  + (" " + ", ".join(label(m) for m in self.methods if m not in self.ranked_methods)
                     + " is a reference (not ranked)." if len(self.ranked_methods) < len(self.methods) else "")]
        fails = self.failure_reasons()
        if fails:
            lines += ["", "Failures: " + "; ".join(f"{label(m)} on {n} trace(s) — {why}"
                                                   for m, (n, why) in fails.items())]
        if summary:
            lines += ["", self.summary_markdown(digits)]
        return "\n".join(lines)

    def failure_reasons(self, width: int = 140) -> dict[str, tuple[int, str]]:
        """``{method: (n failed, first error, shortened)}`` for methods that failed somewhere."""
        out = {}
        for m in self.methods:
            errs = [r.cells[m].error or "failed" for r in self.rows if m in r.cells and r.cells[m].failed]
            if errs:
                e = " ".join(errs[0].split())
                out[m] = (len(errs), e if len(e) <= width else e[: width - 1] + "…")
        return out

    def summary_markdown(self, digits: int = 3) -> str:
        wa, wr = self.wins("ape"), self.wins("rpe")
        ma, mr = self.medians("ape"), self.medians("rpe")
        fl = self.failures()
        n = len(self.rows)
        lines = ["| Method | APE wins | RPE wins | median APE (m) | median RPE (m) | failed |",
                 "|---|---:|---:|---:|---:|---:|"]
        def f(v):
            return "—" if v is None else f"{v:.{digits}f}"

        for m in self.methods:
            ref = m not in self.ranked_methods
            lines.append(f"| {label(m)} | {'ref' if ref else f'{wa[m]} / {n}'} | {'ref' if ref else f'{wr[m]} / {n}'}"
                         f" | {f(ma[m])} | {f(mr[m])} | {fl[m]} |")
        return "\n".join(lines)

    def to_csv(self) -> str:
        """One line per trace: ``trace, dist_m, ape_<method>…, rpe_<method>…`` (``fail`` / empty)."""
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["trace", "dist_m"] + [f"{k}_{m}" for k in METRICS for m in self.methods])
        for row in self.rows:
            w.writerow([row.trace, f"{row.distance_m:.2f}"]
                       + [("fail" if (c := row.cells.get(m)) is not None and c.failed else
                           ("" if c is None or c.value(k) is None else f"{c.value(k):.6f}"))
                          for k in METRICS for m in self.methods])
        return buf.getvalue()

    def to_dict(self) -> dict:
        return {
            "title": self.title, "methods": self.methods, "ranked_methods": self.ranked_methods,
            "rows": [{"trace": r.trace, "distance_m": r.distance_m, "group": r.group,
                      "cells": {m: asdict(c) for m, c in r.cells.items()},
                      "marks": {k: self.marks(r, k) for k in METRICS}} for r in self.rows],
            "wins": {k: self.wins(k) for k in METRICS},
            "median": {k: self.medians(k) for k in METRICS},
            "failures": self.failures(),
        }

    def to_json(self) -> str:
        return json.dumps(json_clean(self.to_dict()), indent=2, allow_nan=False)

    @classmethod
    def from_dict(cls, d: dict) -> ResultTable:
        t = cls(title=d.get("title", ""))
        for r in d["rows"]:
            t.add(r["trace"], r["distance_m"], {m: Cell(**c) for m, c in r["cells"].items()}, r.get("group", ""))
        return t


def markdown_table(header: list[str], rows: list[list], align: str | None = None) -> str:
    """A plain Markdown table (``align``: one of l/r per column, default first left, rest right)."""
    align = align or ("l" + "r" * (len(header) - 1))
    sep = "|" + "|".join("---" if a == "l" else "---:" for a in align) + "|"
    return "\n".join(["| " + " | ".join(map(str, header)) + " |", sep]
                     + ["| " + " | ".join(map(str, r)) + " |" for r in rows])
