"""Run directories: writing what the runner returned, reading it back.

One directory per trace and method: ``<out>/<trace>/<method>/<YYYYmmdd-HHMMSS>/`` with ``config.json``
(resolved run config, trace, method, front-end and back-end settings), ``trajectory.tum`` (estimated
**radar** poses: body states × ``T_body_radar``; world = the estimator's gravity-aligned start frame),
``groundtruth.tum`` (ground-truth radar poses, the dataset's world), ``trajectory_body.tum`` (the raw body/IMU
states), ``measurements.npz`` (per-frame measurements with covariances and ground-truth velocity),
``metrics.json`` (status and counts from the runner, plus whatever evaluation the caller passes — evo
APE/RPE, velocity metrics), ``timings.json``, ``error.txt`` for a method that raised; and
``<out>/<trace>/<method>/latest`` → the newest run.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import unrio
from unrio.errors import FormatError
from unrio.odometry.state import EstimatedTrajectory
from unrio.runner.loop import MethodRun, TraceRun

FILES = {"trajectory.tum": "estimated radar poses (body states × T_body_radar), estimator world frame",
         "trajectory_body.tum": "estimated body (IMU) poses, estimator world frame",
         "groundtruth.tum": "ground-truth radar poses, dataset world frame",
         "measurements.npz": "per-frame v_radar (m/s, radar frame), cov (m/s)², valid, reason, v_gt"}


def json_clean(o):
    """``o`` with NaN/inf floats replaced by None and numpy scalars/arrays by Python values (strict JSON)."""
    if isinstance(o, dict):
        return {str(k): json_clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_clean(v) for v in o]
    if hasattr(o, "tolist"):
        return json_clean(o.tolist())
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    return o


def _safe(o):
    return json.loads(json.dumps(o, default=str))


def git_revision() -> str | None:
    """Short git revision of the checkout unrio runs from (None outside a checkout)."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parent, timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def write_method_run(out: str | Path, run: TraceRun, mr: MethodRun, metrics: dict | None = None) -> Path:
    """Write one method's run directory under ``out``; ``metrics`` (evaluation results) are merged into
    ``metrics.json`` after the runner's summary. Returns the directory."""
    tr = run.trace
    base = Path(out) / run.name / mr.method.name
    run_dir = base / run.created_utc
    i = 1
    while run_dir.exists():
        run_dir = base / f"{run.created_utc}-{i}"
        i += 1
    run_dir.mkdir(parents=True)
    config = {
        "unrio_version": unrio.__version__, "git_rev": git_revision(), "created_utc": run.created_utc,
        "host": platform.node(),
        "trace": {"path": str(Path(tr.path).resolve()), "name": run.name, "kind": tr.meta.kind,
                  "n_frames": int(tr.n_frames),
                  "radar": None if tr.radar is None else tr.radar.model_dump(mode="json"),
                  "T_body_radar": np.asarray(tr.T_body_radar).tolist(), "meta": _safe(tr.meta.extra)},
        "method": mr.method.to_dict(), "run": run.config.model_dump(mode="json"),
        "frontend": None if mr.frontend_config is None else _safe(mr.frontend_config),
        "backend": _safe(mr.backend_config), "files": FILES,
    }
    (run_dir / "config.json").write_text(json.dumps(json_clean(config), indent=2))
    if mr.trajectory is not None and mr.trajectory_body is not None:
        mr.trajectory.to_tum(run_dir / "trajectory.tum")
        mr.trajectory_body.to_tum(run_dir / "trajectory_body.tum")
    if run.groundtruth is not None:
        run.groundtruth.to_tum(run_dir / "groundtruth.tum")
    ms = mr.measurements
    np.savez_compressed(run_dir / "measurements.npz", t_s=ms.t_s, v_radar=ms.v_radar, cov=ms.cov, valid=ms.valid,
                        reason=ms.reason, v_gt=run.v_gt)
    (run_dir / "metrics.json").write_text(json.dumps(json_clean({**mr.summary(run.name), **(metrics or {})}),
                                                     indent=2))
    (run_dir / "timings.json").write_text(json.dumps(json_clean(mr.timings), indent=2))
    if mr.traceback:
        (run_dir / "error.txt").write_text(mr.traceback)
    link = base / "latest"
    try:
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(run_dir.name, link, target_is_directory=True)
    except OSError:  # pragma: no cover - filesystems without symlinks
        (base / "latest.txt").write_text(run_dir.name)
    return run_dir


def write_trace_run(out: str | Path, run: TraceRun, metrics: dict[str, dict] | None = None) -> dict[str, Path]:
    """Every method's run directory (``metrics``: per method, merged into its ``metrics.json``)."""
    return {name: write_method_run(out, run, mr, (metrics or {}).get(name)) for name, mr in run.methods.items()}


@dataclass
class RunRecord:
    """A run directory read back: its config, metrics, timings and trajectories (radar frame)."""

    path: Path
    trace: str
    method: str
    config: dict
    metrics: dict
    timings: dict

    @property
    def ok(self) -> bool:
        return self.metrics.get("status") == "ok"

    def trajectory(self) -> EstimatedTrajectory | None:
        f = self.path / "trajectory.tum"
        return EstimatedTrajectory.from_tum(f, "radar") if f.is_file() else None

    def groundtruth(self) -> EstimatedTrajectory | None:
        f = self.path / "groundtruth.tum"
        return EstimatedTrajectory.from_tum(f, "radar") if f.is_file() else None

    def measurements(self) -> dict[str, np.ndarray]:
        with np.load(self.path / "measurements.npz", allow_pickle=False) as z:
            return {k: z[k] for k in z.files}


def load_run(path: str | Path) -> RunRecord:
    """Read one run directory; :class:`FormatError` naming the folder if it is not one."""
    p = Path(path)
    try:
        cfg = json.loads((p / "config.json").read_text())
        met = json.loads((p / "metrics.json").read_text())
        tim = json.loads((p / "timings.json").read_text()) if (p / "timings.json").is_file() else {}
        return RunRecord(p, cfg["trace"]["name"], cfg["method"]["name"], cfg, met, tim)
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise FormatError(f"{p}: not a unrio run directory (expected config.json with trace.name and "
                          f"method.name, and metrics.json): {exc}") from exc


def discover_runs(paths) -> list[RunRecord]:
    """Every run directory under ``paths``; where a method folder has a ``latest`` link, only that run; one
    record per (trace, method): the newest."""
    found: dict[Path, RunRecord] = {}
    for root in map(Path, paths):
        if (root / "metrics.json").is_file() and (root / "config.json").is_file():
            r = load_run(root)
            found[r.path.resolve()] = r
            continue
        for mj in sorted(root.rglob("metrics.json")):
            d = mj.parent
            if not (d / "config.json").is_file():
                continue
            latest = d.parent / "latest"
            if latest.exists() and latest.resolve() != d.resolve():
                continue
            found[d.resolve()] = load_run(d)
    best: dict[tuple[str, str], RunRecord] = {}
    for r in found.values():
        k = (r.trace, r.method)
        if k not in best or r.config.get("created_utc", "") > best[k].config.get("created_utc", ""):
            best[k] = r
    return sorted(best.values(), key=lambda r: (r.trace, r.method))
