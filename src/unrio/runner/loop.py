"""The runner loop: one pass over a trace's frames drives every configured method.

Per radar frame (from :class:`unrio.datasets.sync.Synchronizer`) the IQ is read once, each *distinct* front
end runs once (``pc`` and ``ekf-rio`` share the CFAR/RANSAC measurement; read-outs of one network branch share
its pass), and each method steps its own back end. A method whose back end throws or diverges is stopped
and recorded as failed with the error; the others go on. Nothing is evaluated or written here: the result
(:class:`TraceRun`) holds trajectories, measurements, counters and timings; :mod:`unrio.runner.rundir`
writes it and :mod:`unrio.eval` scores it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import tempfile
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm.auto import tqdm

from unrio.datasets.registry import open_trace
from unrio.datasets.sync import Synchronizer
from unrio.datasets.trace import Finding, Trace
from unrio.odometry.backend import Backend, make_backend
from unrio.odometry.calibration import TimeShiftedTrace
from unrio.odometry.imu import imu_params
from unrio.odometry.state import BackendCounters, EstimatedTrajectory, State
from unrio.runner.config import Mode, RunConfig
from unrio.runner.frontends import EstimatorCache, build_frontends, default_imu_preset
from unrio.runner.methods import Method
from unrio.velocity.measurement import Frame, FrontEnd, Measurement, Rejection, VelocityMeasurement

log = logging.getLogger(__name__)


#: rows a :class:`Rows` table keeps on the heap before it moves them to its temporary file
ROWS_IN_MEMORY = 1024


def _load_malloc_trim():
    """glibc's ``malloc_trim`` (None where the C library has none: musl, macOS, Windows)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        fn = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    fn.argtypes, fn.restype = [ctypes.c_size_t], ctypes.c_int
    return fn


_MALLOC_TRIM = _load_malloc_trim()


def trim_heap() -> bool:
    """Return the C heap's free pages to the OS (``malloc_trim(0)``); False where unavailable.

    A network pass frees and re-allocates tensors of a few MB every frame; glibc keeps the freed chunks
    (its mmap threshold adapts upwards, so later large blocks come from the fragmented main heap), and the
    resident set grows by ~8.6 KB a frame on ``unrio-velocity`` although nothing is live. Trimming every
    ``runner.trim_heap_every`` frames (~2 ms a call) keeps it flat (RESULTS_reliability.md)."""
    if _MALLOC_TRIM is None:
        return False
    _MALLOC_TRIM(0)
    return True


class Rows:
    """A float64 table ``(n, width)`` appended row by row in constant heap memory: up to ``chunk`` rows sit in
    an in-memory buffer; a full buffer is appended to an unlinked temporary file (the OS page cache holds it,
    reclaimable, not the process heap), so the per-frame tables of a pass of any length do not grow the
    heap. :attr:`array` is the whole table (the buffer itself while nothing was spilled, else a read-only
    memory map of the file: the end-of-pass evaluation reads the rows from disk); :attr:`last` the newest row."""

    def __init__(self, width: int, chunk: int | None = None):
        self.width = int(width)
        self._chunk = max(int(ROWS_IN_MEMORY if chunk is None else chunk), 1)
        self._buf = np.full((min(256, self._chunk), self.width), np.nan)
        self._k = 0  # rows in the buffer
        self.n = 0  # rows in all
        self._file = None  # tempfile.TemporaryFile once spilled
        self._last = np.full(self.width, np.nan)

    def append(self, row) -> None:
        if self._k == len(self._buf):
            if len(self._buf) < self._chunk:
                grown = np.full((min(2 * len(self._buf), self._chunk), self.width), np.nan)
                grown[: self._k] = self._buf[: self._k]
                self._buf = grown
            else:
                self._spill()
        self._buf[self._k] = row
        self._last[:] = self._buf[self._k]
        self._k += 1
        self.n += 1

    def _spill(self) -> None:
        if self._k == 0:
            return
        if self._file is None:
            self._file = tempfile.TemporaryFile(prefix="unrio-rows-")
        self._file.seek(0, 2)
        self._file.write(self._buf[: self._k].tobytes())
        self._file.flush()
        self._k = 0

    def __len__(self) -> int:
        return self.n

    @property
    def spilled(self) -> bool:
        """True once rows went to the temporary file."""
        return self._file is not None

    @property
    def last(self) -> np.ndarray:
        """The newest row (a copy, NaN while empty)."""
        return self._last.copy()

    @property
    def array(self) -> np.ndarray:
        if self._file is None:
            return self._buf[: self._k]
        self._spill()
        return np.memmap(self._file, dtype=np.float64, mode="r", shape=(self.n, self.width))

    @property
    def column(self) -> np.ndarray:
        """A one-column table as ``(n,)``."""
        return self.array[:, 0]


class MeasurementRows:
    """What a method was fed, frame by frame, in a :class:`Rows` table (``valid, v (3), cov (9), reason code``)
    with a table of the distinct reasons (:class:`MeasurementLog` at the end). Past ``MAX_REASONS`` distinct
    reasons, new ones are stored by their key (``input:noise_floor_high``, ``error``…): bounded memory."""

    MAX_REASONS = 512

    def __init__(self, chunk: int | None = None):
        self.rows = Rows(14, chunk)
        self._codes: dict[str, int] = {"": 0, "none": 1}
        self._reasons: list[str] = ["", "none"]

    def _code(self, reason: str) -> int:
        code = self._codes.get(reason)
        if code is None:
            if len(self._reasons) >= self.MAX_REASONS:  # full: store the key (a handful of them) instead
                reason = _reason_key(reason)
                code = self._codes.get(reason)
                if code is not None:
                    return code
            code = self._codes[reason] = len(self._reasons)
            self._reasons.append(reason)
        return code

    def append(self, m: Measurement | None) -> None:
        if isinstance(m, VelocityMeasurement):
            self.rows.append(np.concatenate([[1.0], np.ravel(m.v_radar), np.ravel(m.cov), [0.0]]))
        else:
            row = np.zeros(14)
            row[13] = self._code(m.reason[:120]) if isinstance(m, Rejection) else 1
            self.rows.append(row)

    def __len__(self) -> int:
        return len(self.rows)

    def rejection_reasons(self) -> list[str]:
        a = self.rows.array
        codes = a[a[:, 0] <= 0, 13].astype(int)
        return [self._reasons[c] for c in codes if c != 1]

    def log(self, t_s: np.ndarray) -> MeasurementLog:
        n, k = len(t_s), min(len(self), len(t_s))
        a = np.asarray(self.rows.array[:k])
        ok = np.zeros(n, bool)
        ok[:k] = a[:, 0] > 0
        v, c = np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan)
        v[:k][ok[:k]] = a[ok[:k], 1:4]
        c[:k][ok[:k]] = a[ok[:k], 4:13].reshape(-1, 3, 3)
        table = np.array(self._reasons, dtype=object)
        reason = np.array([""] * n, dtype=object)
        reason[:k] = table[a[:, 13].astype(int)]
        return MeasurementLog(np.asarray(t_s, float), v, c, ok, reason.astype(str))


@runtime_checkable
class RunSink(Protocol):
    """Receives a pass's results as they are made (:class:`unrio.runner.rundir.RunStream` appends them to the
    run directories): every body state a method keeps and every measurement it was fed."""

    def state(self, method: str, state: State) -> None: ...

    def measurement(self, method: str, m: Measurement) -> None: ...


@dataclass
class MeasurementLog:
    """What a back end was fed, per frame: ``t_s (N,)``, ``v_radar (N, 3)`` m/s radar frame, ``cov (N, 3, 3)``
    (m/s)², ``valid (N,)``, ``reason (N,)`` (why a frame had no measurement; '' while the method was stopped)."""

    t_s: np.ndarray
    v_radar: np.ndarray
    cov: np.ndarray
    valid: np.ndarray
    reason: np.ndarray

    @classmethod
    def of(cls, t_s: np.ndarray, meas: list[Measurement | None]) -> MeasurementLog:
        n = len(t_s)
        v, c = np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan)
        ok = np.zeros(n, bool)
        reason = np.array([""] * n, dtype=object)
        for i, m in enumerate(meas[:n]):
            if isinstance(m, VelocityMeasurement):
                v[i], c[i], ok[i] = m.v_radar, m.cov, True
            elif isinstance(m, Rejection):
                reason[i] = m.reason[:120]
            else:
                reason[i] = "none"
        return cls(np.asarray(t_s, float), v, c, ok, reason.astype(str))


@dataclass
class MethodRun:
    """One method on one trace. Trajectories are radar poses (``trajectory``; body states × ``T_body_radar``,
    world = the estimator's gravity-aligned start frame) and body poses (``trajectory_body``)."""

    method: Method
    status: Literal["ok", "degraded", "failed", "interrupted"]
    error: str | None
    trajectory: EstimatedTrajectory | None
    trajectory_body: EstimatedTrajectory | None
    measurements: MeasurementLog
    counters: BackendCounters | None
    frontend_config: dict | None
    backend_config: dict
    timings: dict
    failed_at_s: float | None = None
    traceback: str | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when the method produced a trajectory worth scoring (``ok`` or ``degraded``)."""
        return self.status in ("ok", "degraded")

    def summary(self, trace_name: str) -> dict:
        """Status and counts (the evaluation-free part of ``metrics.json``)."""
        ms = self.measurements
        out = {"status": self.status, "error": self.error, "trace": trace_name, "method": self.method.name,
               "n_frames": int(len(ms.t_s)), "n_states": 0 if self.trajectory is None else len(self.trajectory.t_s),
               "n_measurements": int(ms.valid.sum()),
               "rejections": dict(Counter(_summary_key(str(r)) for r, o in zip(ms.reason, ms.valid, strict=True)
                                          if not o))}
        if self.failed_at_s is not None:
            out["failed_at_s"] = self.failed_at_s
        out["warnings"] = list(self.warnings)
        out["backend_counters"] = None if self.counters is None else self.counters.to_dict()
        return out


@dataclass
class TraceRun:
    """Every method on one trace: ``t_s (N,)`` frame times, ``v_gt (N, 3)`` ground-truth radar velocity (NaN
    where unknown), ``groundtruth`` radar poses (dataset world), ``methods`` by name."""

    trace: Trace
    name: str
    config: RunConfig
    t_s: np.ndarray
    v_gt: np.ndarray
    groundtruth: EstimatedTrajectory | None
    methods: dict[str, MethodRun]
    wall_s: float
    created_utc: str
    findings: list[Finding] = field(default_factory=list)
    interrupted: bool = False
    n_frames_total: int = 0


@dataclass
class _MethodState:
    """Run state of one method during the pass."""

    method: Method
    frontend: FrontEnd | None = None
    backend: Backend | None = None
    backend_cfg: dict = field(default_factory=dict)
    failed: str | None = None
    failed_at: float | None = None
    traceback: str | None = None
    interrupted: str | None = None
    #: kept states, one row each: t_s, p_world_body (3), R_world_body (9, row-major), v_world (3)
    states: Rows = field(default_factory=lambda: Rows(16))
    meas: MeasurementRows = field(default_factory=MeasurementRows)
    backend_s: Rows = field(default_factory=lambda: Rows(1))

    def fail(self, why: str, t_s: float | None = None, tb: str | None = None) -> None:
        self.failed, self.failed_at, self.traceback = why, t_s, tb


@dataclass
class _FrontEndState:
    """Run state of one distinct front-end instance: per-frame outputs, costs and error counts."""

    fe: FrontEnd
    last: Measurement | None = None
    first_error: str = ""
    cost_s: Rows = field(default_factory=lambda: Rows(1))
    errors: Counter[str] = field(default_factory=Counter)


def trace_name(trace: Trace) -> str:
    return str(trace.meta.name or Path(trace.path).name)


def _backend_for(m: Method, trace: Trace, cfg: RunConfig) -> tuple[Backend, dict]:
    """The method's back end for this trace: the configured ``pgo``/``ekf`` settings with the trace's IMU
    preset, or a registered back end with its own defaults."""
    params = imu_params(cfg.backends.imu_preset or default_imu_preset(trace))
    builtin = {"pgo": cfg.backends.pgo, "ekf": cfg.backends.ekf}
    own = builtin[m.backend].model_copy(update={"imu_preset": params.name}) if m.backend in builtin else None
    be = make_backend(m.backend, own, trace.T_body_radar, params)
    return be, {"kind": m.backend, m.backend: None if own is None else own.model_dump(mode="json"),
                "imu": params.model_dump(mode="json")}


def _stats_ms(xs) -> dict:
    if not len(xs):
        return {"n": 0, "mean_ms": None, "median_ms": None, "p99_ms": None, "total_s": 0.0}
    a = np.asarray(xs) * 1e3
    return {"n": int(a.size), "mean_ms": float(a.mean()), "median_ms": float(np.median(a)),
            "p99_ms": float(np.percentile(a, 99)), "total_s": float(a.sum() / 1e3)}


#: roll/pitch rate RMS (rad/s) and tilt of the smoothed specific force (rad) beyond which the IMU shows
#: non-planar motion (a cart or robot on a floor stays well below both)
NONPLANAR_GYRO_RMS_RADPS = np.radians(5.0)
NONPLANAR_TILT_RAD = np.radians(20.0)


def trace_planarity(trace: Trace) -> tuple[bool | None, str]:
    """``(planar, why)``: the trace's ``planar`` mark (simulator metadata) if it has one, else what its IMU
    shows (roll/pitch rate RMS, tilt of the 2-s mean specific force against the first); ``None`` if unknown."""
    extra = trace.meta.extra or {}
    for src in (extra.get("sim") or {}, extra):
        if isinstance(src, dict) and "planar" in src:
            return bool(src["planar"]), f"the trace is marked planar: {str(bool(src['planar'])).lower()}"
    try:
        imu = trace.imu()
    except Exception:  # noqa: BLE001 - no IMU: validate() reports it
        return None, "no IMU to tell"
    if len(imu) < 10 or not np.isfinite(imu.gyro).all():
        return None, "no IMU to tell"
    rms = float(np.sqrt(np.mean(imu.gyro[:, :2] ** 2)))
    t, a = imu.t_s, imu.acc
    edges = np.arange(t[0], t[-1], 2.0)
    means = np.array([a[(t >= e) & (t < e + 2.0)].mean(0) for e in edges if ((t >= e) & (t < e + 2.0)).sum() > 3])
    tilt = 0.0
    if len(means) > 1:
        u = means / np.linalg.norm(means, axis=1, keepdims=True)
        tilt = float(np.arccos(np.clip(u @ u[0], -1, 1)).max())
    if rms > NONPLANAR_GYRO_RMS_RADPS or tilt > NONPLANAR_TILT_RAD:
        return False, (f"its IMU shows non-planar motion (roll/pitch rate RMS {np.degrees(rms):.1f}°/s, tilt "
                       f"{np.degrees(tilt):.0f}°)")
    return True, "its IMU shows planar motion"


def resolve_mode(trace: Trace, cfg: RunConfig) -> tuple[RunConfig, list[Finding]]:
    """``cfg`` with a concrete mode for ``trace`` (``auto``: 3-D on a non-planar trace, else 2-D), and a
    warning when a planar (2-D) back end was asked for on a trace that is not planar."""
    planar, why = trace_planarity(trace)
    if cfg.mode == "auto":
        mode: Mode = "3d" if planar is False else "2d"
        notes = [Finding("info", "mode", f"{trace.path}: mode auto → 3d because {why}")] if planar is False else []
        return cfg.with_mode(mode), notes
    if cfg.mode == "2d" and planar is False:
        return cfg, [Finding("warn", "mode", f"{trace.path}: planar (2-D) back ends requested but {why}: the "
                             f"estimate will hold z, roll and pitch and may diverge", "use --mode 3d (or auto)")]
    return cfg, []


def trace_findings(trace: Trace) -> list[Finding]:
    """:meth:`Trace.validate`, never raising (a validator that crashes is itself an error finding)."""
    try:
        return list(trace.validate())
    except Exception as exc:  # noqa: BLE001 - reported, not raised
        return [Finding("error", "trace", f"{trace.path}: could not be checked: {type(exc).__name__}: {exc}")]


def run_trace(trace: Trace | str | Path, config: RunConfig, *, progress: bool = True,
              estimators: EstimatorCache | None = None, sink: RunSink | None = None) -> TraceRun:
    """Run ``config.methods`` on ``trace`` in one pass over its frames.

    ``trace``: a :class:`~unrio.datasets.trace.Trace` or a path (opened with ``open_trace``). ``estimators``:
    a cache of network estimators to reuse across traces of the same radar. ``sink``: receives every state
    and measurement as the pass goes (the run directory streams them to disk). A failing method never raises
    here; it is returned with ``status='failed'`` and the reason. The trace is checked first
    (:meth:`Trace.validate`): an ``error`` finding fails every method with it; the findings are returned in
    :attr:`TraceRun.findings`. Ctrl-C (``KeyboardInterrupt``) ends the pass: what was done is returned with
    ``status='interrupted'`` and :attr:`TraceRun.interrupted` set.
    """
    if not isinstance(trace, Trace):
        trace = open_trace(trace)
    findings = trace_findings(trace)
    cfg, notes = resolve_mode(trace, config)
    findings += notes
    unusable = [f for f in findings if f.severity == "error"]
    if config.runner.time_offset_s:
        trace = TimeShiftedTrace(trace, config.runner.time_offset_s)
    methods = cfg.resolved_methods()
    if cfg.frontends.network.num_threads and any(m.frontend.startswith("net:") for m in methods):
        from unrio.velocity.network import set_torch_threads  # torch boundary (only when a network runs)

        set_torch_threads(cfg.frontends.network.num_threads)
    name = trace_name(trace)
    ms: dict[str, _MethodState] = {}
    if unusable:
        why = "trace unusable: " + "; ".join(f"{f.field}: {f.message}" for f in unusable)
        for m in methods:
            ms[m.name] = _MethodState(m)
            ms[m.name].fail(why)
        fes: dict[str, FrontEnd] = {}
    else:
        fes, fe_err = build_frontends(methods, trace, cfg, estimators)
        for m in methods:
            st = ms[m.name] = _MethodState(m, fes.get(m.name))
            if m.name in fe_err:
                st.fail(f"front end {m.frontend} unavailable: {fe_err[m.name]}")
                continue
            try:
                st.backend, st.backend_cfg = _backend_for(m, trace, cfg)
            except Exception as exc:  # noqa: BLE001 - recorded, the other methods go on
                st.fail(f"{type(exc).__name__}: {exc}", tb=traceback.format_exc())
    distinct: dict[int, _FrontEndState] = {}
    for st in ms.values():
        if st.frontend is not None:
            distinct.setdefault(id(st.frontend), _FrontEndState(st.frontend))

    t_rows = Rows(1)
    gt_rows = Rows(15)  # v_radar (3), p_world_radar (3), R_world_radar (9); NaN where unknown
    io_s = Rows(1)
    interrupted = False
    n_total = 0
    wall0 = time.perf_counter()
    if not unusable:
        sync = Synchronizer(trace, skip_invalid=cfg.runner.skip_invalid)
        n_total = len(sync) if cfg.runner.max_frames is None else min(len(sync), cfg.runner.max_frames)
        needs_iq = bool(trace.has_iq) and any(m.frontend != "gt" for m in methods)
        bar = tqdm(total=n_total, desc=name, unit="frame", disable=not progress, leave=True, dynamic_ncols=True)
        try:
            for k, b in enumerate(sync):
                if k >= n_total:
                    break
                alive = [st for st in ms.values() if not st.failed]
                if not alive:
                    break
                frame = Frame(trace, b)
                t_rows.append(b.t_s)
                gt_rows.append(np.full(15, np.nan) if b.gt is None else np.concatenate([
                    np.ravel(b.gt["v_radar"]), np.ravel(b.gt["p_world_radar"]), np.ravel(b.gt["R_world_radar"])]))
                if needs_iq and any(st.method.frontend != "gt" for st in alive):
                    frame.iq()  # read + decode once, timed as I/O, before any front end's clock starts
                live_fe = {id(st.frontend) for st in alive}
                for key, fs in distinct.items():
                    if key not in live_fe:
                        continue
                    try:
                        # once per frame, shared with a constant-covariance arm over it (H11 finding 1: every answer
                        # was fused twice into the IMU track otherwise)
                        o, cost = frame.timed_call_once(fs.fe)
                    except Exception as exc:  # noqa: BLE001 - one bad frame is a rejection, counted
                        o, cost = Rejection(b.t_s, f"error:{type(exc).__name__}: {exc}", fs.fe.name), 0.0
                        fs.errors[type(exc).__name__] += 1
                        fs.first_error = fs.first_error or o.reason
                    if not (isinstance(o, Rejection) or (isinstance(o, VelocityMeasurement) and o.is_valid())):
                        o = Rejection(b.t_s, f"invalid_measurement:{type(o).__name__}", fs.fe.name)
                    if isinstance(o, VelocityMeasurement) and o.info:  # keep per-frame memory flat
                        o = VelocityMeasurement(o.t_s, o.v_radar, o.cov, o.source)
                    fs.last = o
                    fs.cost_s.append(cost)
                io_s.append(frame.io_s)
                for st in alive:
                    _step(st, distinct[id(st.frontend)].last, b, k, cfg, sink, trace)
                bar.update(1)
                if cfg.runner.trim_heap_every and k % cfg.runner.trim_heap_every == cfg.runner.trim_heap_every - 1:
                    trim_heap()
                if k % 20 == 0:
                    bad = [n for n, s in ms.items() if s.failed]
                    bar.set_postfix_str(f"{len(ms) - len(bad)}/{len(ms)} methods ok"
                                        + (f" (failed: {', '.join(bad)})" if bad else ""), refresh=False)
        except KeyboardInterrupt:
            interrupted = True
            for st in ms.values():
                if not st.failed:
                    st.interrupted = (f"interrupted (Ctrl-C) after {len(t_rows)} of {n_total} frames; the "
                                      f"results up to there are kept")
        finally:
            bar.close()
        if sync.n_imu_gaps:
            findings.append(Finding("warn", trace.imu_source, f"{trace.path}: {sync.n_imu_gaps} radar frame(s) "
                                    f"had their IMU interpolated across a dropout (gap > "
                                    f"{sync.imu_gap_threshold_s:g} s); the estimate there is unreliable"))
    wall_s = time.perf_counter() - wall0
    for fs in distinct.values():
        n_err = sum(fs.errors.values())
        if n_err and n_err >= 0.5 * max(len(fs.cost_s), 1):
            for st in ms.values():
                if st.frontend is fs.fe and not st.failed:
                    st.fail(f"front end {fs.fe.name} raised on {n_err} of {len(fs.cost_s)} frames; first: "
                            f"{fs.first_error[6:]}")

    t_arr = np.array(t_rows.column, dtype=float)
    v_gt = np.array(gt_rows.array[:, :3])
    gt_traj = _gt_trajectory(t_arr, np.asarray(gt_rows.array))
    runs = {}
    for st in ms.values():
        fs = distinct.get(id(st.frontend)) if st.frontend is not None else None
        runs[st.method.name] = _finish(st, fs, ms, trace, t_arr, io_s.column, wall_s, n_total, cfg, findings)
    return TraceRun(trace, name, cfg, t_arr, v_gt, gt_traj, runs, wall_s,
                    datetime.now(UTC).strftime("%Y%m%d-%H%M%S"), findings, interrupted, n_total)


def _step(st: _MethodState, m: Measurement, b, k: int, cfg: RunConfig, sink: RunSink | None = None,
          trace: Trace | None = None) -> None:
    """Feed one frame's measurement to one method's back end and keep the state if it is new and sane."""
    st.meas.append(m)
    if sink is not None:
        sink.measurement(st.method.name, m)
    t0 = time.perf_counter()
    try:
        state = st.backend.step(b.imu, m if isinstance(m, VelocityMeasurement) else None, b.t_s)
    except Exception as exc:  # noqa: BLE001 - recorded as failed, the others go on
        st.fail(f"{type(exc).__name__}: {exc}", b.t_s, traceback.format_exc())
        return
    st.backend_s.append(time.perf_counter() - t0)
    if state is None or not np.isfinite(state.t_s):
        return  # not initialised yet
    if len(st.states) and state.t_s <= st.states.last[0]:
        return  # the back end refused this step and returned its last state
    p = np.asarray(state.p_world_body, float)
    v = np.asarray(state.v_world, float)
    if not (np.isfinite(p).all() and np.isfinite(state.R_world_body).all() and np.isfinite(v).all()):
        st.fail(f"diverged: non-finite state at t={b.t_s:.3f} s", b.t_s)
        return
    if np.linalg.norm(p) > cfg.runner.divergence_m:
        st.fail(f"diverged: |p| = {np.linalg.norm(p):.3g} m > {cfg.runner.divergence_m:g} m at t={b.t_s:.3f} s", b.t_s)
        return
    speed = float(np.linalg.norm(v))
    if speed > cfg.runner.max_speed_mps:
        st.fail(f"diverged: speed {speed:.3g} m/s > runner.max_speed_mps = {cfg.runner.max_speed_mps:g} at "
                f"t={b.t_s:.3f} s", b.t_s)
        return
    if len(st.states):
        prev = st.states.last
        acc = float(np.linalg.norm(v - prev[13:16]) / max(state.t_s - prev[0], 1e-3))
        if acc > cfg.runner.max_accel_mps2:
            st.fail(f"diverged: acceleration {acc:.3g} m/s² > runner.max_accel_mps2 = {cfg.runner.max_accel_mps2:g}"
                    f" at t={b.t_s:.3f} s", b.t_s)
            return
    st.states.append(np.concatenate([[state.t_s], p, np.ravel(state.R_world_body), v]))
    if sink is not None:
        sink.state(st.method.name, state)


def _gt_trajectory(t_s: np.ndarray, gt: np.ndarray) -> EstimatedTrajectory | None:
    """Ground-truth radar poses from the rows ``(N, 15)`` (v, p, R) where p and R are finite."""
    idx = np.flatnonzero(np.isfinite(gt[:, 3:15]).all(axis=1)) if len(gt) else np.zeros(0, int)
    if not idx.size:
        return None
    q = Rotation.from_matrix(gt[idx, 6:15].reshape(-1, 3, 3)).as_quat()
    return EstimatedTrajectory(t_s[idx], gt[idx, 3:6].copy(), np.roll(q, 1, axis=1), "radar")


def _no_states_reason(st: _MethodState, n_total: int, t_s: np.ndarray, findings: list[Finding]) -> str:
    """Why a method ended with fewer than 2 states, in the user's terms."""
    units = [f.message for f in findings if f.severity != "info" and ("unit" in f.message or "/ts" in f.field)]
    hint = f" ({units[0]})" if units else ""
    if n_total == 0:
        return ("no radar frame could be matched with IMU samples (all frames invalid, or radar and IMU "
                f"timestamps do not overlap){hint}")
    c = st.backend.counters if st.backend is not None else None
    if c is not None and c.n_init_frames >= c.n_steps:
        return (f"the back end never initialised in {n_total} frames (it needs a static start with IMU "
                f"samples between frames){hint}")
    return f"the back end produced fewer than 2 states in {n_total} frames{hint}"


def _summary_key(reason: str) -> str:
    """The ``rejections`` key of ``metrics.json``: input-gate reasons without their per-frame detail
    (``input:noise_floor_high: frame 12: …`` → ``input:noise_floor_high``), other reasons whole."""
    return _reason_key(reason) if reason.startswith("input:") else reason


def _reason_key(reason: str) -> str:
    """``input:clipped`` stays whole; ``error:ValueError: …`` and other reasons keep their first word."""
    parts = reason.split(":")
    return ":".join(parts[:2]) if parts[0] == "input" else parts[0]


def _quality(st: _MethodState, n_total: int, t_s: np.ndarray, cfg: RunConfig) -> list[str]:
    """Reasons a finished method is ``degraded``: radar measurements mostly rejected, frequent back-end
    recoveries, most measurements refused by the back end's gate, velocity innovations inconsistent with
    their covariance (NIS mean or share above the χ²₃ 99 % bound beyond ``runner.max_nis_*``)."""
    out: list[str] = []
    r = cfg.runner
    n = len(st.meas)
    if n and st.method.frontend != "gt":
        rej = Counter(_reason_key(r) for r in st.meas.rejection_reasons())
        n_rej = sum(rej.values())
        if n_rej > r.max_rejected_fraction * n:
            top = ", ".join(f"{k} {v}" for k, v in rej.most_common(3))
            out.append(f"radar measurements rejected on {n_rej} of {n} frames ({top}); the estimate is mostly "
                       f"IMU dead reckoning")
    c = st.backend.counters if st.backend is not None else None
    dur_min = (float(t_s[-1] - t_s[0]) / 60.0) if len(t_s) > 1 else 0.0
    if c is not None and dur_min > 0 and c.n_recovered / dur_min > r.max_recoveries_per_min and c.n_recovered > 1:
        out.append(f"the back end recovered from numerical failure {c.n_recovered} times "
                   f"({c.n_recovered / dur_min:.1f}/min > runner.max_recoveries_per_min = "
                   f"{r.max_recoveries_per_min:g})")
    if c is not None:
        fed = c.n_measurements + c.n_rejected
        if fed >= 10 and c.n_rejected > r.max_gated_fraction * fed:
            out.append(f"the back end refused {c.n_rejected} of {fed} measurements (innovation gate / guards: "
                       f"{dict(c.rejections)})")
        if c.n_nis >= r.min_nis_updates and c.nis_mean is not None and c.nis_share_above_99 is not None:
            high_share = c.nis_share_above_99 > r.max_nis_share_above
            high_mean = r.max_nis_mean is not None and c.nis_mean > r.max_nis_mean
            if high_share or high_mean:
                why = (f"{100 * c.nis_share_above_99:.0f} % of {c.n_nis} updates above the χ²₃ 99 % bound "
                       f"(runner.max_nis_share_above = {r.max_nis_share_above:g}; consistent: 1 %), mean NIS "
                       f"{c.nis_mean:.3g}" + (f" (runner.max_nis_mean = {r.max_nis_mean:g})" if high_mean else "")
                       + " (consistent: 3)")
                out.append(f"velocity innovations inconsistent with their covariance (NIS): {why}: the front "
                           f"end's covariance is too small or its velocities are biased")
    return out


def _finish(st: _MethodState, fs: _FrontEndState | None, ms: dict[str, _MethodState], trace: Trace,
            t_s: np.ndarray, io_s: np.ndarray, wall_s: float, n_total: int, cfg: RunConfig,
            findings: list[Finding]) -> MethodRun:
    traj = traj_body = None
    if len(st.states):
        a = np.asarray(st.states.array)  # a plain view (of the temporary file's map after a long pass)
        q = Rotation.from_matrix(a[:, 4:13].reshape(-1, 3, 3)).as_quat()
        traj_body = EstimatedTrajectory(a[:, 0].copy(), a[:, 1:4].copy(), np.roll(q, 1, axis=1).reshape(-1, 4))
        traj = traj_body.transformed(np.asarray(trace.T_body_radar, float))
        traj.frame = "radar"
    warnings = [str(f) for f in findings if f.severity == "warn"]
    status, error = ("failed", st.failed) if st.failed else ("ok", None)
    if status == "ok" and st.interrupted:
        status, error = "interrupted", st.interrupted
    elif status == "ok" and (traj is None or len(traj.t_s) < 2):
        status, error = "failed", _no_states_reason(st, len(t_s), t_s, findings)
    elif status == "ok" and (q := _quality(st, n_total, t_s, cfg)):
        status, error = "degraded", "; ".join(q)
    fe_t = fs.cost_s.column if fs is not None else np.zeros(0)
    be_t = st.backend_s.column
    n_both = min(len(fe_t), len(be_t))
    shared = [o.method.name for o in ms.values() if o is not st and o.frontend is not None and o.frontend is st.frontend]
    timings = {
        "frontend": {"name": st.frontend.name if st.frontend is not None else st.method.frontend, **_stats_ms(fe_t)},
        "backend": {"name": st.method.backend, **_stats_ms(be_t)},
        "io": _stats_ms(io_s),
        "total_per_frame": _stats_ms(np.asarray(fe_t[:n_both]) + np.asarray(be_t[:n_both])),
        "frame_period_ms": None if trace.radar is None else 1e3 * trace.radar.frame_period_s,
        "pass_wall_s": wall_s, "n_frames": len(t_s), "frontend_shared_with": shared,
        "frontend_errors": dict(fs.errors) if fs is not None else {},
    }
    return MethodRun(st.method, status, error, traj, traj_body, st.meas.log(t_s),
                     None if st.backend is None else st.backend.counters,
                     None if st.frontend is None else st.frontend.describe(), st.backend_cfg, timings,
                     st.failed_at, st.traceback, warnings)


@dataclass
class FrontEndRun:
    """Front ends only over a trace: ``t_s (N,)``, ``v_gt (N, 3)``, one :class:`MeasurementLog` per method
    whose front end could be built (``errors``: why the others could not)."""

    name: str
    t_s: np.ndarray
    v_gt: np.ndarray
    logs: dict[str, MeasurementLog]
    errors: dict[str, str]


def run_frontends(trace: Trace | str | Path, config: RunConfig, *, progress: bool = True,
                  estimators: EstimatorCache | None = None) -> FrontEndRun:
    """Run only the front ends of ``config.methods`` over ``trace`` (no back ends; e.g. to fit constants).
    A frame on which a front end raises is a ``Rejection('error:…')`` row."""
    if not isinstance(trace, Trace):
        trace = open_trace(trace)
    methods = config.resolved_methods()
    fes, errs = build_frontends(methods, trace, config, estimators)
    sync = Synchronizer(trace, skip_invalid=config.runner.skip_invalid)
    n = len(sync) if config.runner.max_frames is None else min(len(sync), config.runner.max_frames)
    name = trace_name(trace)
    rows: dict[str, list[Measurement | None]] = {m: [] for m in fes}
    t_rows: list[float] = []
    v_gt: list[np.ndarray] = []
    for k, b in enumerate(tqdm(sync, total=n, desc=f"front ends {name}", unit="frame", disable=not progress)):
        if k >= n:
            break
        frame = Frame(trace, b)
        t_rows.append(b.t_s)
        v_gt.append(np.asarray(b.gt["v_radar"], float) if b.gt is not None else np.full(3, np.nan))
        done: dict[int, Measurement] = {}
        for m, fe in fes.items():
            if id(fe) not in done:
                try:
                    done[id(fe)] = frame.timed_call_once(fe)[0]  # once per frame, shared with an @const arm
                except Exception as exc:  # noqa: BLE001 - a bad frame is a missing row
                    done[id(fe)] = Rejection(b.t_s, f"error:{type(exc).__name__}: {exc}", fe.name)
                o = done[id(fe)]
                if isinstance(o, VelocityMeasurement) and not o.is_valid():
                    done[id(fe)] = Rejection(b.t_s, "invalid_measurement", fe.name)
            rows[m].append(done[id(fe)])
    t_arr = np.asarray(t_rows, float)
    logs = {m: MeasurementLog.of(t_arr, r) for m, r in rows.items()}
    return FrontEndRun(name, t_arr, np.asarray(v_gt, float).reshape(-1, 3), logs, errs)
