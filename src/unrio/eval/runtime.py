"""Per-frame runtime of the UNRIO pipeline stages (paper Table IV, issue #12's budget of 25 ms per frame on one
thread): FFT front end, network, spectral refinement, pose graph.

Two ways, batch 1, one radar frame at a time as the online system runs:

* :func:`bench_trace` (``unrio bench``): each method as ``unrio run`` builds it, over ``frames`` consecutive frames
  of a trace after ``warmup`` untimed ones, every stage timed per frame (mean / median / p95) and the refiner's
  path per frame (at rest / prior accepted / starts agreed / searched, and the frames it kept the prior on). The refiner's cost
  depends on the frame: the grid search runs when no start's own cells are clearly consistent — on the held-out
  indoor-forward test trace every moving frame (the network prior's inlier share median 0.53 against the 0.85
  needed), on indoor-lateral 1–3 of 120 (2026-12-20, ``benchmarks/RESULTS_model.md`` H6).
* :func:`bench_runtime` (``unrio bench --synthetic``): the paper's table layout on one synthetic frame. The FFT
  front end is the estimator's torch spectrum (:class:`unrio.radar.spectrum_torch.TorchSpectrum`, fp32);
  "network" is the transformer forward pass plus the branch's read-out (velocity head, or Doppler image → WLS),
  in fp32 and under bf16 autocast; the pose graph is one :meth:`unrio.odometry.smoother.Odometry.step` with a
  full 3 s window (2-D mode, velocity factor every frame). Medians over ``n`` timed repetitions after ``warmup``
  untimed ones on a synthetic point-target frame (:mod:`unrio.radar.synth`); the refinement on a synthetic static
  world seen by a moving radar (200 scatterers, 0.6·v_max forward + 0.3·v_max lateral) with the network's own
  prior — one frame, so that row is indicative only.
"""

from __future__ import annotations

import os
import platform
import statistics
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from unrio.constants import GRAVITY_MPS2
from unrio.datasets.registry import open_trace
from unrio.datasets.sync import Synchronizer
from unrio.datasets.trace import Trace
from unrio.errors import ConfigError, ModelError
from unrio.eval.tables import markdown_table
from unrio.odometry.backend import make_backend
from unrio.odometry.imu import imu_params
from unrio.odometry.smoother import Odometry, PoseGraphConfig
from unrio.radar.config import RadarConfig, preset
from unrio.radar.synth import example_targets, point_targets_iq, static_scene_targets
from unrio.runner.config import RunConfig
from unrio.runner.frontends import build_frontend
from unrio.runner.loop import default_imu_preset, resolve_mode, trace_name
from unrio.runner.methods import method as method_named
from unrio.sim.suites import load_suite, simulate_trace
from unrio.timing import time_calls_ms
from unrio.types import ImuSamples
from unrio.velocity.measurement import Frame, VelocityMeasurement
from unrio.velocity.network import (
    NetworkVelocityEstimator,
    device_synchronizer,
    random_checkpoint,
    set_torch_threads,
    torch_threads,
)


@dataclass
class StageTimes:
    radar: str
    branch: str
    dtype: str
    fft_ms: float
    network_ms: float
    backend_ms: float
    frame_period_ms: float
    weights: str = ""
    #: the refined read-out on top of the network's (0 for GRT, which has none)
    refine_ms: float = 0.0

    @property
    def total_ms(self) -> float:
        return self.fft_ms + self.network_ms + self.refine_ms + self.backend_ms

    def to_dict(self) -> dict:
        return {**asdict(self), "total_ms": self.total_ms}


@dataclass
class _Report:
    """What every runtime report holds: its rows (each with ``to_dict``) and where they were timed."""

    rows: list = field(default_factory=list)
    threads: int = 1
    device: str = "cpu"
    cpu: str = ""

    def to_dict(self) -> dict:
        return {"rows": [r.to_dict() for r in self.rows], "threads": self.threads, "device": self.device,
                "cpu": self.cpu}


@dataclass
class RuntimeReport(_Report):
    rows: list[StageTimes] = field(default_factory=list)


def _median_ms(fn, n: int, warmup: int) -> float:
    return float(np.median(time_calls_ms(fn, n, warmup)))


def bench_backend(radar_cfg: RadarConfig, *, n: int = 60, mode: str = "2d", window_s: float = 3.0) -> float:
    """Median ms of one pose-graph step with a full window (stationary IMU, zero-velocity measurement)."""
    dt = radar_cfg.frame_period_s
    odo = Odometry(PoseGraphConfig(mode=mode, window_s=window_s), np.eye(4))
    rng = np.random.default_rng(0)
    t = 0.0
    times = []
    n_fill = int(np.ceil((window_s + 2.5) / dt))
    for k in range(n_fill + n):
        ti = t + np.arange(1, 6) * dt / 5
        acc = np.tile([0.0, 0.0, GRAVITY_MPS2], (5, 1)) + rng.normal(0, 0.01, (5, 3))
        gyro = rng.normal(0, 1e-3, (5, 3))
        t = float(ti[-1])
        m = VelocityMeasurement(t, rng.normal(0, 0.02, 3), 4e-4 * np.eye(3), "bench")
        t0 = time.perf_counter()
        odo.step(ImuSamples(ti, acc, gyro), m, t)
        if k >= n_fill:
            times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def bench_network(radar_cfg, branch: str, dtype: str, weights=None, *, n: int = 30, warmup: int = 5,
                  device: str = "cpu", random_model: str = "cpu") -> tuple[float, float, str, float]:
    """``(fft_ms, network_ms, weights, refine_ms)`` for one branch and dtype, batch 1 (``refine_ms``: the
    ``refined`` read-out minus the ``default`` one, 0 where the branch has no refined read-out)."""
    if weights == "random":
        weights = random_checkpoint(branch, radar_cfg, model=random_model)
    est = NetworkVelocityEstimator(branch=branch, weights=weights, radar_cfg=radar_cfg, device=device, dtype=dtype)
    iq = point_targets_iq(radar_cfg, example_targets(radar_cfg), noise_std=0.05)[None]
    fft_ms = _median_ms(lambda: est.spectrum(iq), n, warmup)
    total_ms = _median_ms(lambda: est.predict(iq), n, warmup)
    refine_ms = 0.0
    if "refined" in est.readouts():
        v = np.array([0.6, 0.3, 0.0]) * radar_cfg.max_velocity_mps
        world = point_targets_iq(radar_cfg, static_scene_targets(200, 0, v), noise_std=0.05)[None]
        out = est.infer(world)
        refine_ms = max(_median_ms(lambda: est.readout(out, "refined"), n, warmup)
                        - _median_ms(lambda: est.readout(out, "default"), n, warmup), 0.0)
    return fft_ms, max(total_ms - fft_ms, 0.0), str(est.weights), refine_ms


def bench_runtime(radar_names=("iq1m-indoor",), branches=("doppler", "velocity"), dtypes=("fp32", "bf16"), *,
                  weights=None, n: int = 30, warmup: int = 5, threads: int | None = None, device: str = "cpu",
                  progress: bool = True, random_model: str = "cpu") -> RuntimeReport:
    """Time every (radar, branch, dtype); ``weights``: None (shipped), 'random' (untrained cpu preset — same
    cost), a path, or ``{branch: path}``."""
    if threads:
        set_torch_threads(threads)
    rep = RuntimeReport(threads=torch_threads(), device=device, cpu=platform.processor() or platform.machine())
    jobs = [(r, b, d) for r in radar_names for b in branches for d in dtypes]
    be_cache: dict[str, float] = {}
    for r, b, d in tqdm(jobs, desc="bench", unit="config", disable=not progress):
        cfg = preset(r)
        w = weights.get(b) if isinstance(weights, dict) else weights
        try:
            fft, net, wpath, ref = bench_network(cfg, b, d, w, n=n, warmup=warmup, device=device,
                                                 random_model=random_model)
        except ModelError:  # no trained weights for this radar: same architecture, same cost
            fft, net, wpath, ref = bench_network(cfg, b, d, "random", n=n, warmup=warmup, device=device,
                                                 random_model=random_model)
            wpath = f"random {random_model} (no trained weights for {r})"
        if r not in be_cache:
            be_cache[r] = bench_backend(cfg, n=max(20, n))
        rep.rows.append(StageTimes(r, b, d, fft, net, be_cache[r], 1e3 * cfg.frame_period_s, wpath, ref))
    return rep


def runtime_markdown(rep: RuntimeReport) -> str:
    """The paper's runtime-table layout: per radar, FFT, then Network / PGO / Total rows; columns fp32 and
    bf16 × (Doppler, Vel); plus the total as a share of the frame period."""
    dtypes = [d for d in ("fp32", "bf16") if any(r.dtype == d for r in rep.rows)]
    branches = [b for b in ("doppler", "velocity", "doppler-unc", "grt") if any(r.branch == b for r in rep.rows)]
    short = {"doppler": "Doppler", "velocity": "Vel", "doppler-unc": "Doppler-unc", "grt": "GRT"}
    head = ["Radar", "FFT (ms)", "Stage"] + [f"{d} {short[b]}" for d in dtypes for b in branches]
    body = []
    for radar in dict.fromkeys(r.radar for r in rep.rows):
        rows = {(r.branch, r.dtype): r for r in rep.rows if r.radar == radar}
        fft = np.median([r.fft_ms for r in rows.values()])
        period = next(iter(rows.values())).frame_period_ms

        def cells(fn, rows=rows):
            return [("—" if (x := rows.get((b, d))) is None else fn(x)) for d in dtypes for b in branches]

        body.append([radar, f"{fft:.2f}", "Network", *cells(lambda x: f"{x.network_ms:.2f}")])
        body.append(["", "", "Refine", *cells(lambda x: f"{x.refine_ms:.2f}")])
        body.append(["", "", "PGO", *cells(lambda x: f"{x.backend_ms:.2f}")])
        body.append(["", "", "**Total**", *cells(lambda x: f"**{x.total_ms:.2f}**")])
        body.append(["", "", f"share of {period:.0f} ms frame",
                     *cells(lambda x, p=period: f"{100 * x.total_ms / p:.0f} %")])
    notes = sorted({f"{r.radar}: {r.weights}" for r in rep.rows if r.weights.startswith("random")})
    return markdown_table(head, body, align="lrl" + "r" * (len(head) - 3)) + (
        ("\n\nTimed with randomly initialised weights (identical cost): " + "; ".join(notes) if notes else "") + (
        f"\n\nPer-frame median, batch 1, {rep.device} ({rep.cpu}, {rep.threads} torch thread(s)). FFT = torch "
        f"spectrum front end (fp32); Network = transformer + read-out (Doppler: WLS); Refine = the spectral "
        f"refinement of that read-out (the methods' default; synthetic static world, indicative); PGO = one fixed-lag "
        f"pose-graph step (3 s window, 2-D)."))


# ---- over the frames of a trace ----------------------------------------------------------------------------
#: the default trace of :func:`bench_trace`: a simulated held-out-style indoor-forward trace (static start, then
#: 0.3–1.8 m/s along the boresight), simulated once per duration into the temp folder
DEFAULT_BENCH_SUITE = "indoor-forward"
#: stage names in table order (a method shows the ones its pipeline has; a front end without a network is one
#: stage, "CFAR/RANSAC" for the classical one, "front end" for any other, e.g. gt-velocity's)
STAGES = ("input gate", "FFT", "network", "refine", "CFAR/RANSAC", "front end", "back end")
#: the refiner's paths per frame, in table order (:func:`_refine_path`)
REFINE_PATHS = ("at rest", "prior accepted", "starts agreed", "searched")


class _Probe:
    """Wraps one bound method of one instance: adds each call's wall time to :attr:`s`, counts the calls and keeps
    the last return value (reset per frame). Installed as an instance attribute, so the class is untouched.
    ``sync`` (e.g. ``torch.cuda.synchronize`` on a GPU) runs before each clock reading, so queued kernels are
    counted in the stage that launched them."""

    def __init__(self, obj: object, name: str, sync=None) -> None:
        self.fn = getattr(obj, name)
        self.sync = sync or (lambda: None)
        self.s, self.calls, self.last = 0.0, 0, None
        setattr(obj, name, self)

    def __call__(self, *args, **kwargs):
        self.sync()
        t0 = time.perf_counter()
        try:
            self.last = self.fn(*args, **kwargs)
            return self.last
        finally:
            self.sync()
            self.s += time.perf_counter() - t0
            self.calls += 1

    def reset(self) -> None:
        self.s, self.calls, self.last = 0.0, 0, None


def _stats(ms: np.ndarray) -> dict:
    a = np.asarray(ms, dtype=float)
    return {"mean_ms": float(a.mean()), "median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95))}


@dataclass
class TraceStageTimes:
    """One method's per-frame stage times (ms) over ``frames`` timed frames of a trace (frame indices
    ``frame_index``), the refiner's path per frame (``refine_path``: ``at rest`` / ``prior accepted`` / ``starts agreed`` /
    ``searched``, "" without a refiner) and its answer (``refine_reason``: ``refined``, ``at_rest`` or why it kept
    the prior)."""

    method: str
    dtype: str
    trace: str
    frame_period_ms: float
    weights: str
    warmup: int
    frame_index: list[int] = field(default_factory=list)
    stages: dict[str, list[float]] = field(default_factory=dict)
    refine_path: list[str] = field(default_factory=list)
    refine_reason: list[str] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return len(self.frame_index)

    def total_ms(self) -> np.ndarray:
        """Per-frame sum of the stages ``(frames,)``."""
        return np.sum([np.asarray(v) for v in self.stages.values()], axis=0)

    def path_counts(self) -> dict[str, int]:
        return {p: self.refine_path.count(p) for p in REFINE_PATHS}

    def kept_counts(self) -> dict[str, int]:
        """Frames whose refiner kept the prior, by reason."""
        return dict(Counter(r for r in self.refine_reason if r and r not in ("refined", "at_rest")))

    def path_refine_ms(self) -> dict[str, float]:
        """Median refine ms per path (NaN for a path no frame took)."""
        ref = np.asarray(self.stages.get("refine", []))
        out = {}
        for p in REFINE_PATHS:
            m = np.array([q == p for q in self.refine_path], dtype=bool)
            out[p] = float(np.median(ref[m])) if len(ref) and m.any() else float("nan")
        return out

    def to_dict(self) -> dict:
        return {**asdict(self), "frames": self.frames,
                "stats": {**{s: _stats(v) for s, v in self.stages.items()}, "total": _stats(self.total_ms())},
                "refine_paths": self.path_counts(), "refine_kept": self.kept_counts(),
                # null for a path no frame took (NaN is not JSON)
                "refine_ms_by_path": {p: (x if np.isfinite(x) else None) for p, x in self.path_refine_ms().items()}}


@dataclass
class TraceRuntimeReport(_Report):
    rows: list[TraceStageTimes] = field(default_factory=list)
    trace: str = ""
    load_average: tuple[float, float] = (float("nan"), float("nan"))   #: 1-min load average before and after
    blas_threads: str = ""

    def to_dict(self) -> dict:
        return {**super().to_dict(), "trace": self.trace, "load_average": list(self.load_average),
                "blas_threads": self.blas_threads}


def default_bench_trace(n_frames: int, directory: str | Path | None = None) -> Path:
    """The default trace of :func:`bench_trace`: :data:`DEFAULT_BENCH_SUITE`, test split, index 0, seed 0, long
    enough for ``n_frames`` radar frames (+ 1 s), simulated once into ``directory`` (default: the temp folder)."""
    suite = load_suite(DEFAULT_BENCH_SUITE)
    dur = float(np.ceil(n_frames * preset(suite.radar_preset).frame_period_s + 1.0))
    root = Path(directory or tempfile.gettempdir()) / "unrio-bench-trace" / f"{dur:.0f}s"
    path = root / suite.name / "test" / f"{suite.name}-test-000"
    if (path / "_sim" / "complete.json").is_file():
        return path
    return simulate_trace(root, suite, split="test", index=0, seed=0, duration_s=dur, force=True)


def _unwrap(fe: object) -> object:
    while hasattr(fe, "inner"):   # SanityGate, ConstantCovariance
        fe = fe.inner
    return fe


def _refine_path(result, searched: bool, starts_agreed: bool = False) -> str:
    """Which way the refiner went on a frame: ``at rest`` (the at-rest test answered, before any cell),
    ``searched`` (no start was clearly consistent: the grid search ran), ``starts agreed`` (no start was clearly
    consistent, but the two starts of the interval the IMU track picked landed on one answer: no search,
    ``RefineSettings.start_agree_mps``), else ``prior accepted`` (a prior's own cells were clearly consistent: no
    search). A frame it kept the prior on is counted by its gate reason too."""
    if result is not None and result.reason == "at_rest":
        return "at rest"
    if searched:
        return "searched"
    return "starts agreed" if starts_agreed else "prior accepted"


def bench_trace(trace: Trace | str | Path | None = None, methods=("unrio-velocity", "unrio-doppler"),
                dtypes=("fp32",), *, frames: int = 100, warmup: int = 60, weights=None, threads: int | None = 1,
                device: str = "cpu", random_model: str = "cpu", config: RunConfig | None = None,
                progress: bool = True) -> TraceRuntimeReport:
    """Per-frame stage times of ``methods`` (names of :data:`unrio.runner.methods.METHODS`) over ``frames``
    consecutive frames of ``trace`` (None: :func:`default_bench_trace`), after ``warmup`` untimed frames from the
    trace's start (default 60 = the pose graph's 3 s window at 20 Hz: the timed steps have a full window).

    Each method runs as in ``unrio run`` — its front end from :func:`unrio.runner.frontends.build_frontend`
    (input gate, network or CFAR/RANSAC, read-out, the refiner with its tracked prior) and its back end, fed the
    frame's IMU and measurement — one method at a time, every frame's IQ read before any clock starts. Stages per
    frame: ``input gate`` (:func:`unrio.velocity.sanity.iq_sanity`), ``FFT`` (the estimator's torch spectrum),
    ``refine`` (:meth:`SpectralRefiner.refine`), ``network`` (the rest of the front end: the network pass, the
    zero-Doppler FFT and the default read-out, Doppler: WLS), ``CFAR/RANSAC`` (the classical front end) or
    ``front end`` (any other front end without a network, e.g. gt-velocity's) and ``back end`` (one step). On a
    CUDA ``device`` the clocks are read after ``torch.cuda.synchronize()``. ``weights``: None (shipped), 'random' (``random_model``), a path or ``{branch:
    path}``. :class:`ConfigError` for an unknown method or a trace with fewer than ``warmup + frames`` frames."""
    if frames < 1 or warmup < 0:
        raise ConfigError(f"bench: fields 'frames', 'warmup': expected ≥ 1 and ≥ 0, found {frames}, {warmup}")
    for d in dtypes:
        if d not in ("fp32", "bf16"):
            raise ConfigError(f"bench: field 'dtype': expected 'fp32' or 'bf16', found {d!r}")
    ms = [method_named(m) for m in methods]
    if trace is None:
        trace = default_bench_trace(warmup + frames)
    if not isinstance(trace, Trace):
        p = Path(trace)
        if not p.exists():
            raise ConfigError(f"{p}: field 'trace': no such file or folder")
        trace = open_trace(p)
    if trace.radar is None and any(m.frontend != "gt" for m in ms):
        raise ConfigError(f"{trace.path}: field 'radar': the bench times IQ front ends; the trace has no raw IQ")
    sync = Synchronizer(trace, skip_invalid=True)
    need = warmup + frames
    if len(sync) < need:
        raise ConfigError(f"{trace.path}: field 'frames': expected ≥ {need} radar frames (warm-up {warmup} + timed "
                          f"{frames}), found {len(sync)}; pass fewer frames or a longer trace")
    if threads:
        set_torch_threads(threads)
    cuda_sync = device_synchronizer(device)
    clock = (lambda: (cuda_sync(), time.perf_counter())[1]) if cuda_sync is not None else time.perf_counter
    base = config or RunConfig()
    net = {"num_threads": threads, "device": device, "random_model": random_model}
    if weights is not None:
        net["weights"] = weights
    period = 1e3 * trace.radar.frame_period_s if trace.radar is not None else float("nan")
    rep = TraceRuntimeReport(threads=torch_threads(), device=device, cpu=platform.processor() or platform.machine(),
                             trace=str(trace.path), blas_threads=os.environ.get("OMP_NUM_THREADS", "unset"))
    load0 = os.getloadavg()[0]
    jobs = [(m, d) for m in ms for d in (dtypes if m.frontend.startswith("net:") else ("fp32",))]
    for m, d in tqdm(jobs, desc="bench", unit="method", disable=not progress):
        data = base.model_dump(mode="json")
        data["methods"] = [m.name]
        data["frontends"]["network"].update({**net, "dtype": d})
        cfg, _ = resolve_mode(trace, RunConfig.model_validate(data))
        fe = build_frontend(cfg.resolved_methods()[0], trace, cfg, {}, {})
        params = imu_params(cfg.backends.imu_preset or default_imu_preset(trace))
        builtin = {"pgo": cfg.backends.pgo, "ekf": cfg.backends.ekf}
        own = builtin[m.backend].model_copy(update={"imu_preset": params.name}) if m.backend in builtin else None
        backend = make_backend(m.backend, own, trace.T_body_radar, params)
        inner = _unwrap(fe)
        est = getattr(inner, "estimator", None)
        est = est if isinstance(est, NetworkVelocityEstimator) else None
        fft = refine = search = None
        if est is not None:
            fft = _Probe(est, "spectrum", cuda_sync)
            if m.readout in ("refined", "unc-refined"):
                ref = est.refiner("default" if m.readout == "refined" else "unc")
                refine, search = _Probe(ref, "refine", cuda_sync), _Probe(ref, "search", cuda_sync)
        other = "CFAR/RANSAC" if m.frontend == "cfar" else "front end"   # the one stage of a front end without a net
        row = TraceStageTimes(m.name, d if est is not None else "—", trace_name(trace), period,
                              str(est.weights) if est is not None else "", warmup)
        stages: dict[str, list[float]] = {s: [] for s in STAGES}
        for k, b in enumerate(sync):
            if k >= need:
                break
            frame = Frame(trace, b)
            if trace.has_iq:
                frame.iq()   # read and decoded before the clocks start (I/O is not a stage)
            for p in (fft, refine, search):
                if p is not None:
                    p.reset()
            agreed0 = ref.prior_counts["starts_agreed"] if refine is not None else 0
            t0 = clock()
            meas = fe(frame)
            t1 = clock()
            backend.step(b.imu, meas if isinstance(meas, VelocityMeasurement) else None, b.t_s)
            t2 = clock()
            if k < warmup:
                continue
            gate = sum(v for key, v in frame.memo_s.items() if isinstance(key, tuple) and key[0] == "iq_sanity")
            f_s = fft.s if fft is not None else 0.0
            r_s = refine.s if refine is not None else 0.0
            rest = (t1 - t0) - gate - f_s - r_s
            stages["input gate"].append(1e3 * gate)
            stages["FFT"].append(1e3 * f_s)
            stages["refine"].append(1e3 * r_s)
            stages["network"].append(1e3 * rest if est is not None else 0.0)
            stages[other].append(0.0 if est is not None else 1e3 * rest)
            stages["back end"].append(1e3 * (t2 - t1))
            row.frame_index.append(int(b.index))
            if refine is not None:
                res = refine.last
                agreed = ref.prior_counts["starts_agreed"] > agreed0
                row.refine_path.append(_refine_path(res, search.calls > 0, agreed) if refine.calls else "")
                row.refine_reason.append(res.reason if res is not None else "")
        keep = ["input gate"] + (["FFT", "network"] if est is not None else [other])
        keep += (["refine"] if refine is not None else []) + ["back end"]
        row.stages = {s: stages[s] for s in keep}
        rep.rows.append(row)
    rep.load_average = (load0, os.getloadavg()[0])
    return rep


def trace_runtime_markdown(rep: TraceRuntimeReport) -> str:
    """Per method: each stage's mean / median / p95 ms per frame and the per-frame total (its median as a share of
    the frame period); then the refiner's paths (at rest / prior accepted / starts agreed / searched, frames it kept the prior on
    by reason, median refine ms per path)."""
    head = ["Method", "dtype", "Stage", "mean ms", "median ms", "p95 ms", "share of frame (median)"]
    body = []
    for r in rep.rows:
        first = True
        for s, v in [*r.stages.items(), ("**Total**", r.total_ms())]:
            st = _stats(v)
            bold = (lambda x: f"**{x}**") if s == "**Total**" else str
            body.append([r.method if first else "", r.dtype if first else "", s,
                         bold(f"{st['mean_ms']:.2f}"), bold(f"{st['median_ms']:.2f}"), bold(f"{st['p95_ms']:.2f}"),
                         f"{100 * st['median_ms'] / r.frame_period_ms:.0f} %"])
            first = False
    out = markdown_table(head, body, align="lll" + "r" * 4)
    ref = [r for r in rep.rows if r.refine_path]
    if ref:
        ph = ["Method", "dtype", "frames", *REFINE_PATHS, "kept the prior (reason)",
              "refine median ms: " + " / ".join(REFINE_PATHS)]
        pb = []
        for r in ref:
            c, kept, pm = r.path_counts(), r.kept_counts(), r.path_refine_ms()
            kept_s = (f"{sum(kept.values())} (" + ", ".join(f"{k} {v}" for k, v in sorted(kept.items())) + ")"
                      if kept else "0")
            pb.append([r.method, r.dtype, str(r.frames), *(str(c[p]) for p in REFINE_PATHS), kept_s,
                       " / ".join("—" if not np.isfinite(pm[p]) else f"{pm[p]:.1f}" for p in REFINE_PATHS)])
        out += "\n\nRefiner paths per frame:\n\n" + markdown_table(ph, pb, align="ll" + "r" * (len(ph) - 2))
    r0 = rep.rows[0] if rep.rows else None
    frames = (f"{r0.frames} frames (indices {r0.frame_index[0]}–{r0.frame_index[-1]}) after {r0.warmup} untimed"
              if r0 and r0.frames else "no frames")
    out += (f"\n\nTrace {rep.trace}: {frames}; {rep.device} ({rep.cpu}), {rep.threads} torch thread(s), "
            f"OMP_NUM_THREADS={rep.blas_threads}, load average {rep.load_average[0]:.1f} → {rep.load_average[1]:.1f}. "
            f"Stages: input gate = IQ sanity; FFT = torch spectrum; network = the rest of the front end (network "
            f"pass, zero-Doppler FFT, read-out; Doppler: WLS); refine = the spectral refinement (tracked prior); "
            f"back end = one step (pose graph or EKF). Total = per-frame sum; IQ reading not included.")
    return out
