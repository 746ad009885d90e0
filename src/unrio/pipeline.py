"""The odometry runner: one pass over a trace's frames drives every requested method.

Algorithms are stateful objects with one per-frame call and no I/O (front ends: ``(t_s, iq) →
VelocityMeasurement | Rejection``; back ends: ``step(imu, measurement | None, t_s) → State``). This module
owns the loop, the timing, the files and the progress bar (DESIGN.md, "Rules of the house").

Per radar frame (from :class:`unrio.datasets.sync.Synchronizer`) the IQ is read once, each *distinct* front
end runs once (``pc`` and ``ekf-rio`` share the CFAR/RANSAC measurement; the ablation arms of a branch share
its network pass), and each method steps its own back end. A method whose back end throws or diverges is
stopped and recorded as failed with the error; the others go on.

Methods (:data:`METHODS`):

==================== ============================================ ======================================
method               front end                                    back end
==================== ============================================ ======================================
``unrio-velocity``   network velocity head + per-frame Σ          pose graph
``unrio-doppler``    network Doppler image + depth-log-var WLS    pose graph
``unrio-doppler-unc`` network Doppler image + Doppler-log-var WLS pose graph
``grt``              GRT velocity, fixed Σ = 0.01·I               pose graph
``pc``               CFAR point cloud → RANSAC/LSQ                pose graph
``ekf-rio``          CFAR point cloud → RANSAC/LSQ                EKF-RIO
``gt-velocity``      ground-truth v_radar + N(0, 0.05²) noise     pose graph (upper bound)
==================== ============================================ ======================================

Run directory (one per trace and method): ``<out>/<trace>/<method>/<YYYYmmdd-HHMMSS>/`` with ``config.json``
(resolved), ``trajectory.tum`` (estimated **radar** poses: body states × ``T_body_radar``; world = the
estimator's gravity-aligned start frame), ``groundtruth.tum`` (ground-truth radar poses, the dataset's world),
``trajectory_body.tum`` (the raw body/IMU states), ``measurements.npz`` (per-frame measurements with
covariances and ground-truth velocity), ``metrics.json`` (status, evo APE/RPE in 2-D and 3-D, velocity
metrics), ``timings.json``; and ``<out>/<trace>/<method>/latest`` → the newest run.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import subprocess
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from unrio.errors import ConfigError, EstimationError
from unrio.velocity.measurement import Rejection, VelocityMeasurement

log = logging.getLogger("unrio.pipeline")

Mode = Literal["2d", "3d"]


# --------------------------------------------------------------------------------------------- methods

@dataclass(frozen=True)
class MethodSpec:
    """What a method is: a front end (``frontend``, its output ``variant``), a back end (``pgo`` | ``ekf``),
    and optionally a constant covariance that replaces the front end's own (``cov_override``, 3×3, (m/s)²;
    used by the ablations)."""

    name: str
    frontend: str
    backend: Literal["pgo", "ekf"] = "pgo"
    variant: str = "default"
    cov_override: tuple | None = None
    description: str = ""

    def with_cov(self, name: str, cov: np.ndarray, description: str = "") -> MethodSpec:
        c = np.asarray(cov, dtype=float).reshape(3, 3)
        return MethodSpec(name, self.frontend, self.backend, self.variant, tuple(map(tuple, c.tolist())),
                          description or self.description)

    def to_dict(self) -> dict:
        return {"name": self.name, "frontend": self.frontend, "backend": self.backend, "variant": self.variant,
                "cov_override": None if self.cov_override is None else [list(r) for r in self.cov_override],
                "description": self.description}


METHODS: dict[str, MethodSpec] = {
    "unrio-velocity": MethodSpec("unrio-velocity", "net:velocity", "pgo",
                                 description="network velocity + per-frame Σ → pose graph"),
    "unrio-doppler": MethodSpec("unrio-doppler", "net:doppler", "pgo",
                                description="network Doppler image + depth-log-variance WLS → pose graph"),
    "unrio-doppler-unc": MethodSpec("unrio-doppler-unc", "net:doppler", "pgo", variant="unc",
                                    description="network Doppler image + Doppler-log-variance WLS → pose graph "
                                                "(same network pass as unrio-doppler)"),
    "grt": MethodSpec("grt", "net:grt", "pgo", description="GRT velocity, fixed Σ = 0.01·I → pose graph"),
    "pc": MethodSpec("pc", "cfar", "pgo", description="CFAR point cloud → RANSAC/LSQ velocity → pose graph"),
    "ekf-rio": MethodSpec("ekf-rio", "cfar", "ekf", description="CFAR point cloud → RANSAC/LSQ → EKF-RIO"),
    "gt-velocity": MethodSpec("gt-velocity", "gt", "pgo",
                              description="ground-truth v_radar + N(0, σ²I) noise → pose graph (upper bound)"),
}
NETWORK_METHODS = ("unrio-velocity", "unrio-doppler", "unrio-doppler-unc", "grt")
#: GRT's fixed covariance (paper, Baselines): diag(0.01, 0.01, 0.01) (m/s)²
GRT_COV = np.diag([0.01, 0.01, 0.01])


def resolve_methods(methods: list[str | MethodSpec] | tuple | str) -> list[MethodSpec]:
    """Names (or ``'all'``) and specs → specs. ``'all'`` = every method in :data:`METHODS`."""
    if isinstance(methods, str):
        methods = [methods]
    out: list[MethodSpec] = []
    for m in methods:
        if isinstance(m, MethodSpec):
            out.append(m)
        elif m == "all":
            out += [s for s in METHODS.values() if s.name not in {o.name for o in out}]
        elif m in METHODS:
            out.append(METHODS[m])
        else:
            raise ConfigError(f"method: expected one of {sorted(METHODS)} or 'all', found {m!r}")
    seen, uniq = set(), []
    for s in out:
        if s.name not in seen:
            seen.add(s.name)
            uniq.append(s)
    return uniq


class PipelineConfig(BaseModel):
    """Runner settings (written resolved into every run directory)."""

    model_config = ConfigDict(extra="forbid")

    mode: Mode = "2d"
    #: network weights: None = shipped defaults; 'random' = randomly initialised (plumbing tests);
    #: a path = one checkpoint for the branch; a dict branch → path
    weights: str | dict[str, str] | None = None
    gt_sigma_mps: float = Field(0.05, gt=0, description="noise σ of the gt-velocity front end (m/s)")
    seed: int = 0
    imu_preset: str | None = Field(None, description="estimator IMU preset; None = from the trace")
    window_s: float = Field(3.0, gt=0)
    skip_invalid: bool = True
    max_frames: int | None = None
    #: position norm (m) beyond which a back end counts as diverged
    divergence_m: float = 1e4
    device: str = "cpu"
    dtype: Literal["fp32", "bf16"] = "fp32"
    num_threads: int | None = None
    #: model preset of ``weights='random'`` checkpoints
    random_model: str = "tiny"


# --------------------------------------------------------------------------------------------- front ends

@dataclass
class FrameContext:
    """What a front end sees of one frame. ``iq()`` reads and decodes the frame once (cached)."""

    trace: Any
    bundle: Any
    _iq: np.ndarray | None = None
    io_s: float = 0.0

    @property
    def t_s(self) -> float:
        return float(self.bundle.t_s)

    def iq(self) -> np.ndarray:
        if self._iq is None:
            t0 = time.perf_counter()
            self._iq = self.trace.iq(self.bundle.index)
            self.io_s += time.perf_counter() - t0
        return self._iq


class FrontEnd:
    """A per-frame velocity source; returns ``{variant: VelocityMeasurement | Rejection}``."""

    name = "frontend"

    def __call__(self, ctx: FrameContext) -> dict[str, VelocityMeasurement | Rejection]:  # pragma: no cover
        raise NotImplementedError

    def describe(self) -> dict:
        return {"name": self.name}


class GroundTruthFrontEnd(FrontEnd):
    """Ground-truth radar velocity plus isotropic Gaussian noise σ, reported with covariance σ²·I."""

    name = "gt"

    def __init__(self, sigma_mps: float = 0.05, seed: int = 0):
        self.sigma = float(sigma_mps)
        self.rng = np.random.default_rng(seed)

    def __call__(self, ctx):
        g = ctx.bundle.gt
        if g is None or not np.isfinite(g["v_radar"]).all():
            return {"default": Rejection(ctx.t_s, f"no_ground_truth:{ctx.bundle.gt_status}", self.name)}
        v = np.asarray(g["v_radar"], dtype=float) + self.rng.normal(0.0, self.sigma, 3)
        return {"default": VelocityMeasurement(ctx.t_s, v, self.sigma ** 2 * np.eye(3), self.name)}

    def describe(self):
        return {"name": self.name, "sigma_mps": self.sigma}


class CfarFrontEnd(FrontEnd):
    """Classical CFAR/RANSAC (:class:`unrio.velocity.pointcloud.CfarVelocityEstimator`); point-cloud traces
    (no IQ) go through ``from_points``."""

    name = "cfar"

    def __init__(self, trace):
        from unrio.velocity.pointcloud import CfarVelocityEstimator

        self.est = CfarVelocityEstimator(trace.radar) if trace.has_iq else None
        if self.est is None:
            from unrio.velocity.pointcloud import PointCloudVelocityEstimator

            self.pc = PointCloudVelocityEstimator()

    def __call__(self, ctx):
        if self.est is not None:
            return {"default": self.est(ctx.t_s, ctx.iq())}
        pts = ctx.trace.points(ctx.bundle.index)
        return {"default": self.pc.estimate(pts)}

    def describe(self):
        e = self.est
        d = {"name": self.name}
        for k in ("extractor", "velocity"):
            cfg = getattr(getattr(e, k, None), "config", None) if e is not None else None
            if cfg is not None and hasattr(cfg, "model_dump"):
                d[k] = cfg.model_dump(mode="json")
        return d


class NetworkFrontEnd(FrontEnd):
    """A branch of the learned front end (:class:`unrio.velocity.network.NetworkVelocityEstimator`).

    Variants: ``default`` — the estimator's measurement; for Doppler branches also ``uniform`` — the same
    predicted Doppler image solved with uniform weights and Σ = (DᵀD)⁻¹ over the visible bins (paper
    Table III, "no learned uncertainty anywhere"). ``weights='random'`` builds a randomly initialised
    checkpoint of model preset ``random_model`` (plumbing checks without trained weights).
    """

    def __init__(self, branch: str, trace, weights=None, device: str = "cpu", random_model: str = "tiny",
                 seed: int = 0, dtype: str = "fp32"):
        from unrio.velocity.network import NetworkVelocityEstimator

        self.branch = branch
        self.name = f"net:{branch}"
        if weights == "random":
            weights = random_checkpoint(branch, trace.radar, model=random_model, seed=seed)
        self.est = NetworkVelocityEstimator(branch=branch, weights=weights, radar_cfg=trace.radar, device=device,
                                            dtype=dtype)
        self.weights = self.est.weights
        self._uniform_cov = None
        cal = self.est.meta.get("calibration") or {}
        self._unc_scale = float((cal.get("wls_scale") or {}).get("doppler", 1.0))

    def __call__(self, ctx):
        from unrio.errors import EstimationError as _EE

        t = ctx.t_s
        try:
            r = self.est.predict(np.asarray(ctx.iq())[None])
        except _EE as exc:
            return {"default": Rejection(t, f"wls: {exc}", self.est.name)}
        m = VelocityMeasurement(t, np.asarray(r["v_radar"][0], float), np.asarray(r["cov"][0], float),
                                self.est.name)
        out: dict[str, VelocityMeasurement | Rejection] = {
            "default": m if m.is_valid() else Rejection(t, "non-finite or non-PD network output", self.est.name)}
        if "doppler_mps" in r:
            out["uniform"] = self._uniform(t, r["doppler_mps"][0])
            if self.branch == "doppler" and "doppler_logvar" in r:
                out["unc"] = self._wls(t, r["doppler_mps"][0], r["doppler_logvar"][0], self._unc_scale, "unc")
        return out

    def _wls(self, t_s, doppler, log_var, scale, tag):
        """WLS with weights exp(−log_var) on the predicted Doppler image (the ``doppler-unc`` read-out)."""
        from unrio.geometry import wls_velocity

        try:
            v, c = wls_velocity(np.asarray(doppler, float), np.asarray(log_var, float),
                                self.est.dirs.double().numpy(), self.est.visible.numpy(), scale=scale,
                                ridge=self.est.wls_ridge)
        except EstimationError as exc:
            return Rejection(t_s, f"wls: {exc}", f"{self.name}:{tag}")
        m = VelocityMeasurement(t_s, np.asarray(v, float), 0.5 * (c + c.T), f"unrio-doppler-{tag}")
        return m if m.is_valid() else Rejection(t_s, "non-finite or non-PD WLS", f"{self.name}:{tag}")

    def _uniform(self, t_s, doppler):
        """OLS on the predicted Doppler image (weights uniform), Σ = (DᵀD)⁻¹ over the visible bins."""
        from unrio.geometry import uniform_covariance, wls_velocity

        dirs = self.est.dirs.double().numpy()
        vis = self.est.visible.numpy()
        try:
            v, _ = wls_velocity(np.asarray(doppler, float), np.zeros_like(doppler, dtype=float), dirs, vis)
            if self._uniform_cov is None:
                self._uniform_cov = uniform_covariance(dirs, vis)
        except EstimationError as exc:
            return Rejection(t_s, f"uniform_wls: {exc}", self.name + ":uniform")
        m = VelocityMeasurement(t_s, np.asarray(v, float), np.asarray(self._uniform_cov, float),
                                self.est.name + ":uniform")
        return m if m.is_valid() else Rejection(t_s, "non-finite uniform WLS", self.name + ":uniform")

    def describe(self):
        return {"name": self.name, "branch": self.branch, "weights": str(self.weights),
                "dtype": self.est.dtype, "cov_scale": self.est.cov_scale,
                "model": self.est.model.cfg.model_dump(mode="json"),
                "checkpoint": {k: self.est.meta.get(k) for k in ("branch", "stage", "git_revision", "calibration")}}


def random_checkpoint(branch: str, radar, *, model: str = "tiny", seed: int = 0, directory=None) -> Path:
    """A randomly initialised checkpoint for ``branch`` on ``radar`` (cached per process in a temp folder)."""
    import tempfile

    import torch

    from unrio.model.checkpoint import save_checkpoint
    from unrio.model.config import load_model_config
    from unrio.model.network import UnrioNet

    directory = Path(directory or tempfile.gettempdir()) / "unrio-random-weights"
    path = directory / f"{branch}-{radar.name}-{model}-{seed}.safetensors"
    if path.is_file():
        return path
    over = {"encoding": "grt", "uncertainty": False, "doppler_uncertainty": False} if branch == "grt" else {}
    cfg = load_model_config(model, **over)
    torch.manual_seed(seed)
    net = UnrioNet(cfg)
    trained = {"velocity": "velocity", "grt": "grt"}.get(branch, "doppler")
    meta = {"branch": trained, "stage": 3, "random_init": True,
            "radar_presets": {radar.name: {"radar": radar.model_dump(mode="json")}}}
    return save_checkpoint(net, path, meta)


# --------------------------------------------------------------------------------------------- back ends

def default_imu_preset(trace) -> str:
    extra = getattr(trace.meta, "extra", {}) or {}
    sim = extra.get("sim") or {}
    for name in (sim.get("imu_preset"), extra.get("imu_preset")):
        if name:
            return str(name)
    kind = getattr(trace.meta, "kind", "")
    return {"coloradar": "gx5", "rosbag": "rio-handheld"}.get(kind, "mti3")


def make_backend(kind: str, trace, cfg: PipelineConfig):
    """A fresh back end for one method: ``pgo`` (:class:`unrio.odometry.smoother.Odometry`) or ``ekf``
    (:class:`unrio.odometry.ekf_rio.EkfRio`). Returns ``(backend, resolved config dict)``."""
    from unrio.odometry.imu import imu_params

    params = imu_params(cfg.imu_preset or default_imu_preset(trace))
    T = np.asarray(trace.T_body_radar, dtype=float)
    if kind == "pgo":
        from unrio.odometry.smoother import Odometry, PoseGraphConfig

        fields = getattr(PoseGraphConfig, "model_fields", {})
        want = {"mode": cfg.mode, "window_s": cfg.window_s, "imu_preset": params.name}
        pg = PoseGraphConfig(**{k: v for k, v in want.items() if k in fields or not fields})
        be = Odometry(pg, T, params)
        return be, {"kind": "pgo", "pose_graph": _dump(pg), "imu": params.model_dump(mode="json")}
    if kind == "ekf":
        from unrio.odometry.ekf_rio import EkfRio

        be = EkfRio(params, T, cfg.mode)
        return be, {"kind": "ekf", "mode": cfg.mode, "imu": params.model_dump(mode="json"),
                    "ekf": _dump(getattr(be, "cfg", None))}
    raise ConfigError(f"backend: expected 'pgo' or 'ekf', found {kind!r}")


def _dump(obj) -> Any:
    if obj is None:
        return None
    if hasattr(obj, "model_dump"):
        return obj.model_dump(mode="json")
    if hasattr(obj, "__dataclass_fields__"):
        from dataclasses import asdict

        return asdict(obj)
    return str(obj)


# --------------------------------------------------------------------------------------------- results

@dataclass
class RunResult:
    """One (trace, method) run: ``status`` ``ok`` | ``failed``; trajectories in the radar frame."""

    trace: str
    method: str
    status: str
    run_dir: Path | None
    error: str | None = None
    trajectory: Any = None
    groundtruth: Any = None
    metrics: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@dataclass
class _MethodState:
    spec: MethodSpec
    backend: Any = None
    backend_cfg: dict = field(default_factory=dict)
    failed: str | None = None
    traceback: str | None = None
    states: list = field(default_factory=list)
    frame_idx: list = field(default_factory=list)
    backend_s: list = field(default_factory=list)
    meas_used: list = field(default_factory=list)
    failed_at: float | None = None


def _stats_ms(xs: list[float]) -> dict:
    if not xs:
        return {"n": 0, "mean_ms": None, "median_ms": None, "p99_ms": None, "total_s": 0.0}
    a = np.asarray(xs) * 1e3
    return {"n": int(a.size), "mean_ms": float(a.mean()), "median_ms": float(np.median(a)),
            "p99_ms": float(np.percentile(a, 99)), "total_s": float(a.sum() / 1e3)}


def _git_rev() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parent, timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def trace_name(trace) -> str:
    return str(getattr(trace.meta, "name", None) or Path(trace.path).name)


def _apply_override(spec: MethodSpec, m):
    if spec.cov_override is None or not isinstance(m, VelocityMeasurement):
        return m
    return VelocityMeasurement(m.t_s, m.v_radar, np.asarray(spec.cov_override, float), m.source + "@const", m.info)


def build_frontends(specs: list[MethodSpec], trace, cfg: PipelineConfig) -> tuple[dict, dict]:
    """Instantiate each distinct front end once. Returns ``(frontends, errors)`` keyed by front-end name;
    a front end that cannot be built (e.g. no weights) fails only the methods that need it."""
    fes, errs = {}, {}
    for key in dict.fromkeys(s.frontend for s in specs):
        try:
            if key == "gt":
                fes[key] = GroundTruthFrontEnd(cfg.gt_sigma_mps, seed=cfg.seed)
            elif key == "cfar":
                fes[key] = CfarFrontEnd(trace)
            elif key.startswith("net:"):
                branch = key.split(":", 1)[1]
                w = cfg.weights.get(branch) if isinstance(cfg.weights, dict) else cfg.weights
                fes[key] = NetworkFrontEnd(branch, trace, w, cfg.device, cfg.random_model, cfg.seed, cfg.dtype)
            else:
                raise ConfigError(f"frontend: unknown front end {key!r}")
        except Exception as exc:  # noqa: BLE001 - recorded per method, not fatal for the others
            errs[key] = f"{type(exc).__name__}: {exc}"
            log.warning("front end %s unavailable: %s", key, errs[key])
    return fes, errs


def run_methods(trace, methods, out_dir: str | Path | None, *, mode: Mode = "2d", progress: bool = True,
                config: PipelineConfig | None = None, frontends: dict | None = None,
                backends: dict | None = None, evaluate: bool = True) -> dict[str, RunResult]:
    """Run ``methods`` on ``trace`` in one pass over its frames and write one run directory per method.

    ``trace``: a :class:`unrio.datasets.trace.Trace` or a path (opened with ``open_trace``). ``methods``:
    names, ``'all'`` or :class:`MethodSpec` s. ``out_dir`` None writes nothing. ``frontends`` lets a caller
    reuse built front ends (e.g. one network across traces of the same radar preset); ``backends`` adds
    back-end kinds: ``{kind: factory(trace, cfg) -> (backend, config dict)}``.
    Returns ``{method: RunResult}``; a failing method never raises here.
    """
    from unrio.datasets.sync import Synchronizer

    if not hasattr(trace, "radar_t_s"):
        from unrio.datasets.registry import open_trace

        trace = open_trace(trace)
    cfg = (config or PipelineConfig()).model_copy(update={"mode": mode})
    if cfg.num_threads:
        _set_threads(cfg.num_threads)
    specs = resolve_methods(methods)
    name = trace_name(trace)
    fes = dict(frontends or {})
    need = [s for s in specs if s.frontend not in fes]
    built, fe_err = build_frontends(need, trace, cfg)
    fes.update(built)

    ms: dict[str, _MethodState] = {}
    for s in specs:
        st = _MethodState(s)
        if s.frontend in fe_err:
            st.failed = f"front end {s.frontend} unavailable: {fe_err[s.frontend]}"
        else:
            try:
                factory = (backends or {}).get(s.backend)
                st.backend, st.backend_cfg = (factory(trace, cfg) if factory is not None
                                              else make_backend(s.backend, trace, cfg))
            except Exception as exc:  # noqa: BLE001
                st.failed, st.traceback = f"{type(exc).__name__}: {exc}", traceback.format_exc()
        ms[s.name] = st

    sync = Synchronizer(trace, skip_invalid=cfg.skip_invalid)
    n_total = len(sync) if cfg.max_frames is None else min(len(sync), cfg.max_frames)
    active_fe = [k for k in fes if any(st.spec.frontend == k and not st.failed for st in ms.values())]
    needs_iq = bool(trace.has_iq) and any(k == "cfar" or k.startswith("net:") for k in active_fe)
    fe_meas: dict[str, list] = {k: [] for k in fes}
    fe_s: dict[str, list] = {k: [] for k in fes}
    fe_errors: dict[str, Counter] = {k: Counter() for k in fes}
    io_s, t_rows, gt_v, gt_rows = [], [], [], []
    bar = _progress(n_total, name, progress)
    wall0 = time.perf_counter()
    try:
        for k, b in enumerate(sync):
            if k >= n_total:
                break
            ctx = FrameContext(trace, b)
            t_rows.append(b.t_s)
            g = b.gt
            gt_v.append(np.asarray(g["v_radar"], float) if g is not None else np.full(3, np.nan))
            gt_rows.append(None if g is None else (np.asarray(g["p_world_radar"], float),
                                                   np.asarray(g["R_world_radar"], float)))
            if needs_iq:
                ctx.iq()  # read + decode once, timed as I/O, before any front end's clock starts
            outs = {}
            for key in active_fe:
                if not any(st.spec.frontend == key and not st.failed for st in ms.values()):
                    fe_meas[key].append({})
                    continue
                t0 = time.perf_counter()
                try:
                    o = fes[key](ctx)
                except Exception as exc:  # noqa: BLE001 - one bad frame is a rejection, counted
                    o = {"default": Rejection(b.t_s, f"error:{type(exc).__name__}: {exc}", key)}
                    fe_errors[key][type(exc).__name__] += 1
                fe_s[key].append(time.perf_counter() - t0)
                o = {v: (m if isinstance(m, Rejection) or (isinstance(m, VelocityMeasurement) and m.is_valid())
                         else Rejection(b.t_s, f"invalid_measurement:{type(m).__name__}", key))
                     for v, m in o.items()}
                outs[key] = o
                fe_meas[key].append(o)
            io_s.append(ctx.io_s)
            for st in ms.values():
                if st.failed:
                    continue
                o = outs.get(st.spec.frontend, {})
                m = o.get(st.spec.variant)
                if m is None and st.spec.variant != "default":
                    m = Rejection(b.t_s, f"variant_unavailable:{st.spec.variant}", st.spec.frontend)
                m = _apply_override(st.spec, m)
                st.meas_used.append(m)
                t0 = time.perf_counter()
                try:
                    state = st.backend.step(b.imu, m if isinstance(m, VelocityMeasurement) else None, b.t_s)
                except Exception as exc:  # noqa: BLE001 - recorded as failed, the others go on
                    st.failed, st.traceback, st.failed_at = (f"{type(exc).__name__}: {exc}", traceback.format_exc(),
                                                             b.t_s)
                    continue
                st.backend_s.append(time.perf_counter() - t0)
                if state is None or not np.isfinite(state.t_s):
                    continue  # not initialised yet
                if st.states and state.t_s <= st.states[-1].t_s:
                    continue  # the back end rejected this step and returned its last state
                p = np.asarray(state.p_world_body, float)
                if not (np.isfinite(p).all() and np.isfinite(state.R_world_body).all()):
                    st.failed, st.failed_at = f"diverged: non-finite state at t={b.t_s:.3f} s", b.t_s
                    continue
                if np.linalg.norm(p) > cfg.divergence_m:
                    st.failed, st.failed_at = (f"diverged: |p| = {np.linalg.norm(p):.3g} m > {cfg.divergence_m:g} m "
                                               f"at t={b.t_s:.3f} s"), b.t_s
                    continue
                st.states.append(state)
                st.frame_idx.append(k)
            bar.update(1)
            if k % 20 == 0:
                bar.set_postfix_str(_postfix(ms), refresh=False)
    finally:
        bar.close()
    wall_s = time.perf_counter() - wall0
    for st in ms.values():
        if not st.failed and st.spec.variant != "default" and st.meas_used and all(
                isinstance(m, Rejection) and m.reason.startswith("variant_unavailable") for m in st.meas_used):
            st.failed = (f"front end {st.spec.frontend} gives no '{st.spec.variant}' output (e.g. a checkpoint "
                         f"without that head)")
    for key, errs in fe_errors.items():
        n_err = sum(errs.values())
        if n_err and n_err >= 0.5 * max(len(fe_s[key]), 1):
            first = next((m.reason for fo in fe_meas[key] for m in fo.values()
                          if isinstance(m, Rejection) and m.reason.startswith("error:")), "")
            for st in ms.values():
                if st.spec.frontend == key and not st.failed:
                    st.failed = f"front end {key} raised on {n_err} of {len(fe_s[key])} frames; first: {first[6:]}"

    gt_traj = _gt_trajectory(t_rows, gt_rows)
    results = {}
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    for st in ms.values():
        shared = [o.spec.name for o in ms.values() if o.spec.frontend == st.spec.frontend and o is not st]
        results[st.spec.name] = _finish(shared, trace, name, st, cfg, fes, fe_meas, fe_s, fe_errors, io_s, t_rows, gt_v,
                                        gt_traj, out_dir, stamp, wall_s, n_total, evaluate)
    return results


def _postfix(ms) -> str:
    bad = [n for n, s in ms.items() if s.failed]
    return f"{len(ms) - len(bad)}/{len(ms)} methods ok" + (f" (failed: {', '.join(bad)})" if bad else "")


def _progress(total: int, desc: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="frame", disable=not enabled, leave=True, dynamic_ncols=True)


def _set_threads(n: int) -> None:
    try:
        import torch

        torch.set_num_threads(int(n))
    except ImportError:  # pragma: no cover
        pass


def _gt_trajectory(t_rows, gt_rows):
    from scipy.spatial.transform import Rotation

    from unrio.odometry.state import EstimatedTrajectory

    idx = [i for i, g in enumerate(gt_rows) if g is not None and np.isfinite(g[0]).all()]
    if not idx:
        return None
    p = np.array([gt_rows[i][0] for i in idx])
    q = Rotation.from_matrix(np.array([gt_rows[i][1] for i in idx])).as_quat()
    return EstimatedTrajectory(np.asarray(t_rows, float)[idx], p, np.roll(q, 1, axis=1), "radar")


def _meas_arrays(meas: list, n: int):
    v = np.full((n, 3), np.nan)
    c = np.full((n, 3, 3), np.nan)
    ok = np.zeros(n, bool)
    reason = np.array([""] * n, dtype=object)
    for i, m in enumerate(meas[:n]):
        if isinstance(m, VelocityMeasurement):
            v[i], c[i], ok[i] = m.v_radar, m.cov, True
        elif isinstance(m, Rejection):
            reason[i] = m.reason[:120]
        elif m is None:
            reason[i] = "none"
    return v, c, ok, reason.astype(str)


def _finish(shared, trace, name, st: _MethodState, cfg, fes, fe_meas, fe_s, fe_errors, io_s, t_rows, gt_v, gt_traj,
            out_dir, stamp, wall_s, n_total, evaluate) -> RunResult:
    from unrio.odometry.state import EstimatedTrajectory

    spec = st.spec
    n = len(t_rows)
    traj = traj_body = None
    if st.states:
        traj_body = EstimatedTrajectory.from_states(st.states)
        traj = traj_body.transformed(np.asarray(trace.T_body_radar, float))
        traj.frame = "radar"
    status, error = ("failed", st.failed) if st.failed else ("ok", None)
    if status == "ok" and (traj is None or len(traj.t_s) < 2):
        status, error = "failed", "back end produced fewer than 2 states"

    # measurements as the back end saw them (after any covariance override)
    used = st.meas_used if st.meas_used else [fo.get(spec.variant) for fo in fe_meas.get(spec.frontend, [])]
    v, c, ok, reason = _meas_arrays(used, n)
    gtv = np.asarray(gt_v, float).reshape(-1, 3)

    metrics: dict[str, Any] = {"status": status, "error": error, "trace": name, "method": spec.name,
                               "n_frames": n, "n_states": len(st.states), "n_measurements": int(ok.sum()),
                               "rejections": dict(Counter(str(r) for r, o in zip(reason, ok, strict=True) if not o))}
    if st.failed_at is not None:
        metrics["failed_at_s"] = st.failed_at
    metrics["backend_counters"] = _backend_counters(st.backend)
    if evaluate:
        from unrio.eval.metrics import evaluate_velocity

        metrics["velocity"] = evaluate_velocity(v, gtv, c).to_dict()
        metrics["distance_m"] = None if gt_traj is None else _path_len(gt_traj.p)
        if status == "ok" and gt_traj is not None:
            metrics.update(_trajectory_metrics(traj, gt_traj, cfg.mode))
            if metrics.get("trajectory_error"):
                status, error = "failed", metrics["trajectory_error"]
                metrics["status"], metrics["error"] = status, error

    fe_t = fe_s.get(spec.frontend, [])
    timings = {
        "frontend": {"name": spec.frontend, **_stats_ms(fe_t)},
        "backend": {"name": spec.backend, **_stats_ms(st.backend_s)},
        "io": _stats_ms(io_s),
        "total_per_frame": _stats_ms([a + b for a, b in zip(fe_t, st.backend_s, strict=False)]),
        "frame_period_ms": None if trace.radar is None else 1e3 * trace.radar.frame_period_s,
        "pass_wall_s": wall_s, "n_frames": n_total, "frontend_shared_with": shared,
        "frontend_errors": dict(fe_errors.get(spec.frontend, {})),
    }

    run_dir = None
    if out_dir is not None:
        run_dir = _write_run(Path(out_dir), name, stamp, trace, spec, st, cfg, fes, traj, traj_body, gt_traj,
                             t_rows, v, c, ok, reason, gtv, metrics, timings)
    return RunResult(name, spec.name, status, run_dir, error, traj, gt_traj, metrics, timings)


def _backend_counters(be) -> dict:
    out = {}
    for k in ("n_steps", "n_measurements", "n_rejected", "n_recovered", "n_init_frames", "n_gated", "n_updates"):
        v = getattr(be, k, None)
        if isinstance(v, (int, np.integer)):
            out[k] = int(v)
    rej = getattr(be, "rejections", None)
    if isinstance(rej, Counter):
        out["rejections"] = dict(rej)
    elif isinstance(rej, list):
        out["rejections"] = dict(Counter(str(getattr(r, "reason", r))[:60] for r in rej))
    return out


def _path_len(p) -> float:
    from unrio.eval.metrics import path_length_m

    return path_length_m(p)


def _trajectory_metrics(traj, gt_traj, mode) -> dict:
    from unrio.eval.metrics import evaluate_trajectory

    out = {"eval_mode": mode}
    for md in ("2d", "3d"):
        try:
            out[md] = evaluate_trajectory(traj, gt_traj, mode=md).to_dict()
        except EstimationError as exc:
            out[md] = None
            if md == mode:
                out["trajectory_error"] = f"evaluation: {exc}"
    return out


def _write_run(out: Path, name, stamp, trace, spec, st, cfg, fes, traj, traj_body, gt_traj, t_rows, v, c, ok,
               reason, gtv, metrics, timings) -> Path:
    from unrio.eval.tables import json_clean

    base = out / name / spec.name
    run_dir = base / stamp
    i = 1
    while run_dir.exists():
        run_dir = base / f"{stamp}-{i}"
        i += 1
    run_dir.mkdir(parents=True)
    fe = fes.get(spec.frontend)
    config = {
        "unrio_version": _version(), "git_rev": _git_rev(), "created_utc": stamp, "host": platform.node(),
        "trace": {"path": str(Path(trace.path).resolve()), "name": name, "kind": trace.meta.kind,
                  "n_frames": int(trace.n_frames),
                  "radar": None if trace.radar is None else trace.radar.model_dump(mode="json"),
                  "T_body_radar": np.asarray(trace.T_body_radar).tolist(),
                  "meta": json_clean(_safe(trace.meta.extra))},
        "method": spec.to_dict(), "pipeline": cfg.model_dump(mode="json"),
        "frontend": None if fe is None else json_clean(_safe(fe.describe())),
        "backend": json_clean(_safe(st.backend_cfg)),
        "files": {"trajectory.tum": "estimated radar poses (body states × T_body_radar), estimator world frame",
                  "trajectory_body.tum": "estimated body (IMU) poses, estimator world frame",
                  "groundtruth.tum": "ground-truth radar poses, dataset world frame",
                  "measurements.npz": "per-frame v_radar (m/s, radar frame), cov (m/s)², valid, reason, v_gt"},
    }
    (run_dir / "config.json").write_text(json.dumps(json_clean(config), indent=2))
    if traj is not None:
        traj.to_tum(run_dir / "trajectory.tum")
        traj_body.to_tum(run_dir / "trajectory_body.tum")
    if gt_traj is not None:
        gt_traj.to_tum(run_dir / "groundtruth.tum")
    np.savez_compressed(run_dir / "measurements.npz", t_s=np.asarray(t_rows, float), v_radar=v, cov=c, valid=ok,
                        reason=reason, v_gt=gtv)
    (run_dir / "metrics.json").write_text(json.dumps(json_clean(metrics), indent=2))
    (run_dir / "timings.json").write_text(json.dumps(json_clean(timings), indent=2))
    if st.traceback:
        (run_dir / "error.txt").write_text(st.traceback)
    link = base / "latest"
    try:
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(run_dir.name, link, target_is_directory=True)
    except OSError:  # pragma: no cover - filesystems without symlinks
        (base / "latest.txt").write_text(run_dir.name)
    return run_dir


def _safe(o):
    try:
        json.dumps(o, default=str)
        return json.loads(json.dumps(o, default=str))
    except (TypeError, ValueError):
        return str(o)


def _version() -> str:
    import unrio

    return getattr(unrio, "__version__", "unknown")


# --------------------------------------------------------------------------------------------- run dirs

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

    def trajectory(self):
        from unrio.odometry.state import EstimatedTrajectory

        f = self.path / "trajectory.tum"
        return EstimatedTrajectory.from_tum(f, "radar") if f.is_file() else None

    def groundtruth(self):
        from unrio.odometry.state import EstimatedTrajectory

        f = self.path / "groundtruth.tum"
        return EstimatedTrajectory.from_tum(f, "radar") if f.is_file() else None

    def measurements(self) -> dict:
        with np.load(self.path / "measurements.npz", allow_pickle=False) as z:
            return {k: z[k] for k in z.files}


def load_run(path: str | Path) -> RunRecord:
    p = Path(path)
    try:
        cfg = json.loads((p / "config.json").read_text())
        met = json.loads((p / "metrics.json").read_text())
        tim = json.loads((p / "timings.json").read_text()) if (p / "timings.json").is_file() else {}
    except (OSError, json.JSONDecodeError) as exc:
        from unrio.errors import FormatError

        raise FormatError(f"{p}: not a unrio run directory (expected config.json and metrics.json): {exc}") from exc
    return RunRecord(p, cfg["trace"]["name"], cfg["method"]["name"], cfg, met, tim)


def discover_runs(paths) -> list[RunRecord]:
    """Every run directory under ``paths``; where a method folder has a ``latest`` link, only that run."""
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
            r = load_run(d)
            found[d.resolve()] = r
    # one record per (trace, method): the newest
    best: dict[tuple[str, str], RunRecord] = {}
    for r in found.values():
        k = (r.trace, r.method)
        if k not in best or r.config.get("created_utc", "") > best[k].config.get("created_utc", ""):
            best[k] = r
    return sorted(best.values(), key=lambda r: (r.trace, r.method))


