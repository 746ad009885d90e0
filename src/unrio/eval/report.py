"""From run directories to the paper-style results: tables (Markdown/CSV/JSON), figures, a one-page report.

``evaluate_runs(paths, out_dir)`` is what ``unrio evaluate`` calls: it reads every run directory under
``paths`` (:func:`unrio.runner.rundir.discover_runs`), builds the per-trace APE/RPE table from each run's
``metrics.json`` (recomputing it from the TUM files when asked), the velocity-level table pooled over
traces (from ``measurements.npz``), the trajectory / velocity-error / calibration figures, and writes them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from unrio.errors import DatasetError, EstimationError
from unrio.eval.metrics import (
    TrajectoryMetrics,
    aligned_trajectory,
    evaluate_trajectory,
    evaluate_velocity,
    reliability_curve,
)
from unrio.eval.plots import (
    TrajectoryPanel,
    VelocitySeries,
    plot_calibration,
    plot_trajectories,
    plot_velocity_errors,
)
from unrio.eval.tables import Cell, ResultTable, markdown_table
from unrio.runner.methods import label, sort_methods
from unrio.runner.rundir import discover_runs, json_clean


def _group(rec) -> str:
    meta = rec.config.get("trace", {}).get("meta", {}) or {}
    sim = meta.get("sim") or {}
    return str(sim.get("suite") or rec.config.get("trace", {}).get("kind", ""))


#: fewer matched poses than this and APE/RPE mean nothing (a 2-pose trajectory aligns to APE 0.000)
MIN_MATCHED_POSES = 10


def run_flags(rec) -> list[str]:
    """Why a run directory's result must be shown but not ranked: interrupted, degraded, a ``--max-frames``
    rerun (partial), a missing ``trajectory.tum``, metrics older than the trajectory (stale)."""
    m = rec.metrics
    out = []
    st = m.get("status")
    if st in ("interrupted", "degraded"):
        out.append(st)
    n, n_trace = m.get("n_frames"), m.get("n_frames_trace") or (rec.config.get("trace") or {}).get("n_frames")
    if m.get("max_frames") or (n is not None and n_trace and n < 0.95 * n_trace):
        out.append(f"partial ({n} of {n_trace} frames)")
    traj, met = rec.path / "trajectory.tum", rec.path / "metrics.json"
    if st in ("ok", "degraded", "interrupted") and not traj.is_file():
        out.append("trajectory.tum missing")
    elif traj.is_file() and met.is_file() and traj.stat().st_mtime > met.stat().st_mtime + 1.0:
        out.append("stale metrics (trajectory.tum is newer)")
    return out


def record_mode(rec, mode: str) -> str:
    """``mode``, or for ``auto`` the mode the run was evaluated in (``eval_mode``; 2-D if unknown)."""
    return (rec.metrics.get("eval_mode") or "2d") if mode == "auto" else mode


def _cell(rec, mode: str) -> Cell:
    m = rec.metrics
    mode = record_mode(rec, mode)
    st = m.get("status")
    if st not in ("ok", "degraded", "interrupted"):
        return Cell.failure(m.get("error") or st or "failed")
    tm = m.get(mode)
    flags = run_flags(rec)
    if not tm:
        if flags:
            return Cell(flag=", ".join(flags))
        return Cell.failure(f"no {mode} metrics")
    cell = Cell.from_metrics(tm)
    if cell.n_matched is not None and cell.n_matched < MIN_MATCHED_POSES:
        flags.insert(0, f"too short ({cell.n_matched} poses)")
        cell.ape = cell.rpe = None
    cell.flag = ", ".join(flags) or None
    return cell


def build_table(records, *, mode: str = "2d", title: str = "", recompute: bool = False) -> ResultTable:
    """Per-trace APE/RPE table from run records (``recompute``: evaluate the TUM files again with evo)."""
    by_trace: dict[str, dict] = {}
    dist: dict[str, float] = {}
    group: dict[str, str] = {}
    for r in records:
        cell = _cell(r, mode)
        if recompute and r.ok:
            est, gt = r.trajectory(), r.groundtruth()
            if est is None or gt is None:
                missing = "trajectory.tum" if est is None else "groundtruth.tum"
                raise DatasetError(f"{r.path / missing}: missing (needed by --recompute)")
            try:
                cell = Cell.from_metrics(evaluate_trajectory(est, gt, mode=record_mode(r, mode)))
            except EstimationError as exc:
                cell = Cell.failure(exc)
        by_trace.setdefault(r.trace, {})[r.method] = cell
        d = r.metrics.get("distance_m")
        if d is not None and math.isfinite(d):
            dist[r.trace] = max(dist.get(r.trace, 0.0), float(d))
        group[r.trace] = _group(r)
    t = ResultTable(title=title)
    for name in sorted(by_trace, key=lambda n: (group.get(n, ""), n)):
        t.add(name, dist.get(name, float("nan")), by_trace[name], group.get(name, ""))
    return t


# ------------------------------------------------------------------------------------------- velocity

@dataclass
class VelocityRow:
    method: str
    metrics: dict


def pooled_velocity(records) -> dict[str, dict]:
    """Velocity metrics per method pooled over all its runs' frames (``measurements.npz``)."""

    pools: dict[str, list] = {}
    for r in records:
        try:
            z = r.measurements()
        except (OSError, KeyError, ValueError):
            continue
        pools.setdefault(r.method, []).append(z)
    out = {}
    for m, zs in pools.items():
        v = np.concatenate([z["v_radar"] for z in zs])
        g = np.concatenate([z["v_gt"] for z in zs])
        c = np.concatenate([z["cov"] for z in zs])
        out[m] = evaluate_velocity(v, g, c).to_dict()
    return out


def velocity_markdown(vel: dict[str, dict]) -> str:
    def f(x, d=3):
        return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{d}f}"

    rows = []
    for m in sort_methods(vel):
        v = vel[m]
        cov1 = "—" if v.get("coverage_1s") is None else "/".join(f"{100 * x:.0f}" for x in v["coverage_1s"])
        cov2 = "—" if v.get("coverage_2s") is None else "/".join(f"{100 * x:.0f}" for x in v["coverage_2s"])
        rows.append([label(m), f"{v['n_valid']} / {v['n_frames']}", *(f(x) for x in v["rmse"]), f(v["rmse_norm"]),
                     cov1, cov2, f(v.get("nll"), 2)])
    return markdown_table(["Method", "frames with v", "RMSE x", "RMSE y", "RMSE z", "RMSE ‖·‖",
                           "1σ cover % (x/y/z)", "2σ cover % (x/y/z)", "NLL"], rows) + (
        "\n\nVelocity in the radar frame (m/s), pooled over all frames of all traces that have a measurement. "
        "Coverage = share of per-axis errors within ±1σ / ±2σ of the reported covariance (ideal 68 / 95 %); "
        "NLL = mean 3-D Gaussian negative log-likelihood (nats, lower is better).")


# ------------------------------------------------------------------------------------------- figures

def trajectory_figure(records, path, *, mode: str = "2d", traces: list[str] | None = None, cols=None):
    """One panel per trace: ground truth dashed, each method aligned with its own stored alignment."""

    by: dict[str, list] = {}
    for r in records:
        by.setdefault(r.trace, []).append(r)
    names = traces or sorted(by, key=lambda n: (_group(by[n][0]), n))
    panels = []
    for name in names:
        recs = by.get(name, [])
        gt = next((g for r in recs if (g := r.groundtruth()) is not None), None)
        if gt is None:
            continue
        p = TrajectoryPanel(name, gt)
        for r in recs:
            tm = r.metrics.get(record_mode(r, mode))
            est = r.trajectory() if r.ok else None
            if est is None or not tm:
                p.failed[r.method] = r.metrics.get("error") or "failed"
                continue
            p.estimates[r.method] = aligned_trajectory(est, TrajectoryMetrics.from_dict(tm))
        panels.append(p)
    return plot_trajectories(panels, path, cols=cols)


def velocity_figure(records, trace: str, path):

    series = {}
    for r in records:
        if r.trace != trace:
            continue
        try:
            z = r.measurements()
        except (OSError, KeyError, ValueError):
            continue
        err = z["v_radar"] - z["v_gt"]
        sig = np.sqrt(np.clip(np.diagonal(z["cov"], axis1=1, axis2=2), 0, None))
        series[r.method] = VelocitySeries(z["t_s"], err, sig if np.isfinite(sig).any() else None)
    if not series:
        return None
    return plot_velocity_errors(series, path, title=trace)


def calibration_figure(records, path):

    pools: dict[str, tuple[list, list]] = {}
    for r in records:
        try:
            z = r.measurements()
        except (OSError, KeyError, ValueError):
            continue
        sig = np.sqrt(np.clip(np.diagonal(z["cov"], axis1=1, axis2=2), 0, None))
        if not np.isfinite(sig).any():
            continue
        e, s = pools.setdefault(r.method, ([], []))
        e.append(z["v_radar"] - z["v_gt"])
        s.append(sig)
    curves = {m: reliability_curve(np.concatenate(e), np.concatenate(s)) for m, (e, s) in pools.items()}
    if not curves:
        return None
    return plot_calibration(curves, path)


# ------------------------------------------------------------------------------------------- evaluate

@dataclass
class Evaluation:
    table: ResultTable
    velocity: dict
    files: dict[str, Path] = field(default_factory=dict)
    records: list = field(default_factory=list)
    table_3d: ResultTable | None = None

    def markdown(self) -> str:
        parts = [self.table.to_markdown(), "", "**Velocity-level metrics**", "", velocity_markdown(self.velocity)]
        if self.table_3d is not None:
            parts += ["", "**3-D evaluation**", "", self.table_3d.to_markdown(summary=True)]
        return "\n".join(parts)


def runtime_markdown(records) -> str:
    """Per-method per-frame timings from ``timings.json`` (median over frames, averaged over traces)."""
    acc: dict[str, dict[str, list]] = {}
    for r in records:
        t = r.timings or {}
        a = acc.setdefault(r.method, {"fe": [], "be": [], "tot": [], "period": []})
        for k, key in (("fe", "frontend"), ("be", "backend"), ("tot", "total_per_frame")):
            v = (t.get(key) or {}).get("median_ms")
            if v is not None:
                a[k].append(v)
        if t.get("frame_period_ms"):
            a["period"].append(t["frame_period_ms"])
    def f(xs):
        return f"{np.mean(xs):.1f}" if xs else "—"

    rows = []
    for m in sort_methods(acc):
        a = acc[m]
        share = (f"{100 * np.mean(a['tot']) / np.mean(a['period']):.0f} %" if a["tot"] and a["period"] else "—")
        rows.append([label(m), f(a["fe"]), f(a["be"]), f(a["tot"]), share])
    return markdown_table(["Method", "front end (ms)", "back end (ms)", "total (ms)", "share of frame period"],
                          rows) + ("\n\nMedian per-frame time in this run (2 shared CPU cores); a front end "
                                   "shared by two methods (PC, EKF-RIO) is counted for both.")


def evaluate_runs(paths, out_dir: str | Path | None = None, *, mode: str = "2d", title: str = "",
                  recompute: bool = False, figures: bool = True, with_3d: bool = False,
                  max_velocity_figures: int = 4) -> Evaluation:
    """Read run directories, build tables and figures, write them under ``out_dir`` (if given)."""

    records = discover_runs(paths)
    if not records:
        raise DatasetError(f"{', '.join(map(str, paths))}: no run directories found (expected folders holding "
                           f"config.json and metrics.json, as written by `unrio run`)")
    table = build_table(records, mode=mode, title=title, recompute=recompute)
    ev = Evaluation(table, pooled_velocity(records), records=records,
                    table_3d=build_table(records, mode="3d", title=title + " (3-D)") if with_3d else None)
    if out_dir is None:
        return ev
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.md").write_text(ev.markdown() + "\n\n**Runtime**\n\n" + runtime_markdown(records) + "\n")
    (out / "results.csv").write_text(table.to_csv())
    (out / "results.json").write_text(json.dumps(json_clean({"table": table.to_dict(), "velocity": ev.velocity,
                                                             "mode": mode}), indent=2))
    ev.files.update({"markdown": out / "results.md", "csv": out / "results.csv", "json": out / "results.json"})
    if figures:
        ev.files["trajectories"] = trajectory_figure(records, out / "trajectories.png", mode=mode)
        cal = calibration_figure(records, out / "calibration.png")
        if cal is not None:
            ev.files["calibration"] = cal
        for name in [r.trace for r in table.rows][:max_velocity_figures]:
            p = velocity_figure(records, name, out / f"velocity_{name}.png")
            if p is not None:
                ev.files[f"velocity_{name}"] = p
    return ev


def write_report(ev: Evaluation, path: str | Path, *, title: str = "unrio results", intro: str = "",
                 sections: list[tuple[str, str]] | None = None) -> Path:
    """A one-page Markdown report: table, wins, velocity metrics, figures (relative links), extra sections."""
    path = Path(path)
    rel = {k: Path(p).relative_to(path.parent) if Path(p).is_relative_to(path.parent) else Path(p)
           for k, p in ev.files.items() if str(p).endswith(".png")}
    lines = [f"# {title}", ""]
    if intro:
        lines += [intro, ""]
    lines += ["## Odometry (APE / RPE at 10 m)", "", ev.table.to_markdown(), ""]
    if "trajectories" in rel:
        lines += ["## Trajectories", "", f"![trajectories]({rel['trajectories']})", ""]
    lines += ["## Velocity", "", velocity_markdown(ev.velocity), ""]
    for k, p in rel.items():
        if k.startswith("velocity_"):
            lines += [f"![{k}]({p})", ""]
    if "calibration" in rel:
        lines += ["## Calibration", "", f"![calibration]({rel['calibration']})", ""]
    lines += ["## Runtime", "", runtime_markdown(ev.records), ""]
    for head, body in sections or []:
        lines += [f"## {head}", "", body, ""]
    path.write_text("\n".join(lines))
    return path
