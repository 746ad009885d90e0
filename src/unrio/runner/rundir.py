"""Run directories: writing what the runner returned, reading it back.

One directory per trace and method: ``<out>/<trace>/<method>/<YYYYmmdd-HHMMSS>/`` with ``config.json``
(resolved run config, trace, method, front-end and back-end settings), ``trajectory.tum`` (estimated
**radar** poses: body states × ``T_body_radar``; world = the estimator's gravity-aligned start frame),
``groundtruth.tum`` (ground-truth radar poses, the dataset's world), ``trajectory_body.tum`` (the raw body/IMU
states), ``measurements.npz`` (per-frame measurements with covariances and ground-truth velocity),
``metrics.json`` (status and counts from the runner, plus whatever evaluation the caller passes — evo
APE/RPE, velocity metrics), ``timings.json``, ``error.txt`` for a method that raised; and
``<out>/<trace>/<method>/latest`` → the newest run.

Nothing is lost: :class:`RunStream` creates the directories before the pass (``metrics.json`` says
``status: running``) and appends every state to ``trajectory.tum`` / ``trajectory_body.tum`` and every
measurement to ``measurements.partial.csv`` as the pass goes, flushed per line; a run killed mid-pass leaves
what it had, and ``unrio evaluate`` flags it as incomplete. Status values: ``ok``, ``degraded`` (a result,
with the reason), ``failed``, ``interrupted`` (Ctrl-C: the results up to there), ``running``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

import unrio
from unrio.datasets.trace import Trace
from unrio.errors import ConfigError, FormatError
from unrio.odometry.state import EstimatedTrajectory, State
from unrio.runner.config import RunConfig
from unrio.runner.loop import MethodRun, TraceRun, trace_name
from unrio.velocity.measurement import Measurement, VelocityMeasurement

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


def ensure_writable(out: str | Path, option: str = "--out") -> Path:
    """Create ``out`` if needed and prove a file can be written there, before any long pass;
    :class:`ConfigError` naming the option and the folder otherwise."""
    p = Path(out)
    try:
        if p.exists() and not p.is_dir():
            raise ConfigError(f"{option} {p}: expected a folder, found a file")
        p.mkdir(parents=True, exist_ok=True)
        probe = p / f".unrio-write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{option} {p}: not writable ({exc.strerror or exc}); choose another folder") from None
    return p


def _new_run_dir(base: Path, stamp: str) -> Path:
    run_dir = base / stamp
    i = 1
    while run_dir.exists():
        run_dir = base / f"{stamp}-{i}"
        i += 1
    run_dir.mkdir(parents=True)
    return run_dir


def _tum_line(t_s: float, p: np.ndarray, R: np.ndarray) -> str:
    q = Rotation.from_matrix(R).as_quat()
    return " ".join(f"{x:.9f}" for x in (t_s, *p, *q)) + "\n"


class RunStream:
    """The :class:`~unrio.runner.loop.RunSink` that streams a pass into its run directories (module
    docstring). ``dirs``: method → run directory, created at construction."""

    def __init__(self, out: str | Path, trace: Trace, config: RunConfig):
        self.T_body_radar = np.asarray(trace.T_body_radar, float)
        stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
        name = trace_name(trace)
        self.dirs: dict[str, Path] = {}
        self._files: dict[str, tuple] = {}
        for m in config.resolved_methods():
            d = self.dirs[m.name] = _new_run_dir(Path(out) / name / m.name, stamp)
            (d / "config.json").write_text(json.dumps(json_clean({
                "unrio_version": unrio.__version__, "created_utc": stamp, "method": m.to_dict(),
                "trace": {"path": str(Path(trace.path).resolve()), "name": name, "kind": trace.meta.kind,
                          "n_frames": int(trace.n_frames)}, "run": config.model_dump(mode="json")}), indent=2))
            (d / "metrics.json").write_text(json.dumps({"status": "running", "trace": name, "method": m.name,
                                                        "error": "the pass has not finished (still running, or killed)"}))
            _point_latest(d)
            self._files[m.name] = tuple(open(d / f, "w", buffering=1) for f in  # noqa: SIM115 - closed in close()
                                        ("trajectory.tum", "trajectory_body.tum", "measurements.partial.csv"))
            self._files[m.name][2].write("t_s,vx,vy,vz,cov_xx,cov_yy,cov_zz,reason\n")

    def state(self, method: str, state: State) -> None:
        f = self._files.get(method)
        if f is None:
            return
        R_b, p_b = np.asarray(state.R_world_body, float), np.asarray(state.p_world_body, float)
        f[1].write(_tum_line(state.t_s, p_b, R_b))
        f[0].write(_tum_line(state.t_s, R_b @ self.T_body_radar[:3, 3] + p_b, R_b @ self.T_body_radar[:3, :3]))

    def measurement(self, method: str, m: Measurement) -> None:
        f = self._files.get(method)
        if f is None or m is None:
            return
        if isinstance(m, VelocityMeasurement):
            v, c = np.asarray(m.v_radar, float), np.diagonal(np.asarray(m.cov, float))
            f[2].write(f"{m.t_s:.6f},{v[0]:.6g},{v[1]:.6g},{v[2]:.6g},{c[0]:.6g},{c[1]:.6g},{c[2]:.6g},\n")
        else:
            f[2].write(f"{m.t_s:.6f},,,,,,,{m.reason[:80].replace(',', ';')}\n")

    def close(self) -> None:
        for fs in self._files.values():
            for f in fs:
                f.close()
        self._files.clear()


def write_method_run(out: str | Path, run: TraceRun, mr: MethodRun, metrics: dict | None = None,
                     run_dir: Path | None = None) -> Path:
    """Write one method's run directory under ``out`` (or into ``run_dir``, made by :class:`RunStream`);
    ``metrics`` (evaluation results) are merged into ``metrics.json`` after the runner's summary. Returns the
    directory."""
    tr = run.trace
    base = Path(out) / run.name / mr.method.name
    if run_dir is None:
        run_dir = _new_run_dir(base, run.created_utc)
    base = run_dir.parent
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
    else:
        for f in ("trajectory.tum", "trajectory_body.tum"):
            (run_dir / f).unlink(missing_ok=True)
    (run_dir / "measurements.partial.csv").unlink(missing_ok=True)
    if run.groundtruth is not None:
        run.groundtruth.to_tum(run_dir / "groundtruth.tum")
    ms = mr.measurements
    np.savez_compressed(run_dir / "measurements.npz", t_s=ms.t_s, v_radar=ms.v_radar, cov=ms.cov, valid=ms.valid,
                        reason=ms.reason, v_gt=run.v_gt)
    summary = {**mr.summary(run.name), "n_frames_trace": int(tr.n_frames),
               "max_frames": run.config.runner.max_frames, "mode": run.config.mode,
               "trace_findings": [{"severity": f.severity, "field": f.field, "message": f.message, "hint": f.hint}
                                  for f in run.findings]}
    (run_dir / "metrics.json").write_text(json.dumps(json_clean({**summary, **(metrics or {})}), indent=2))
    (run_dir / "timings.json").write_text(json.dumps(json_clean(mr.timings), indent=2))
    if mr.traceback:
        (run_dir / "error.txt").write_text(mr.traceback)
    _point_latest(run_dir)
    return run_dir


def _point_latest(run_dir: Path) -> None:
    """``<method>/latest`` → ``run_dir`` (set when a streamed run starts, so a killed run is what evaluate sees)."""
    base = run_dir.parent
    link = base / "latest"
    try:
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(run_dir.name, link, target_is_directory=True)
    except OSError:  # pragma: no cover - filesystems without symlinks
        (base / "latest.txt").write_text(run_dir.name)


def write_trace_run(out: str | Path, run: TraceRun, metrics: dict[str, dict] | None = None,
                    run_dirs: dict[str, Path] | None = None) -> dict[str, Path]:
    """Every method's run directory (``metrics``: per method, merged into its ``metrics.json``; ``run_dirs``:
    the directories a :class:`RunStream` made)."""
    return {name: write_method_run(out, run, mr, (metrics or {}).get(name), (run_dirs or {}).get(name))
            for name, mr in run.methods.items()}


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
        """A result worth scoring: ``ok`` or ``degraded``."""
        return self.metrics.get("status") in ("ok", "degraded")

    def trajectory(self) -> EstimatedTrajectory | None:
        f = self.path / "trajectory.tum"
        return read_tum(f) if f.is_file() else None

    def groundtruth(self) -> EstimatedTrajectory | None:
        f = self.path / "groundtruth.tum"
        return read_tum(f) if f.is_file() else None

    def measurements(self) -> dict[str, np.ndarray]:
        with np.load(self.path / "measurements.npz", allow_pickle=False) as z:
            return {k: z[k] for k in z.files}


def read_tum(path: Path, frame: str = "radar") -> EstimatedTrajectory:
    """A TUM file; :class:`FormatError` naming it when it is not numeric or not 8 columns."""
    try:
        return EstimatedTrajectory.from_tum(path, frame)
    except ValueError as exc:
        raise FormatError(f"{path}: expected numeric TUM rows 't x y z qx qy qz qw': {exc}") from None


def load_run(path: str | Path) -> RunRecord:
    """Read one run directory; :class:`FormatError` naming the folder if it is not one."""
    p = Path(path)
    try:
        cfg = json.loads((p / "config.json").read_text())
        met = (json.loads((p / "metrics.json").read_text()) if (p / "metrics.json").is_file() else
               {"status": "incomplete", "error": f"metrics.json missing (the run never finished): {p}"})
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
        for cj in sorted(root.rglob("config.json")):
            d = cj.parent
            if d.name == "eval" or not ((d / "metrics.json").is_file() or (d / "measurements.npz").is_file()
                                        or (d / "trajectory.tum").is_file()):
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
