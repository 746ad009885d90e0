"""Per-frame runtime of the UNRIO pipeline stages (paper Table IV): FFT front end, network, spectral refinement,
pose graph.

Batch 1, one radar frame at a time, as the online system runs. The FFT front end is the estimator's torch
spectrum (:class:`unrio.radar.spectrum_torch.TorchSpectrum`, fp32); "network" is the transformer forward pass plus
the branch's read-out (velocity head, or Doppler image → WLS), in fp32 and under bf16 autocast; the pose
graph is one :meth:`unrio.odometry.smoother.Odometry.step` with a full 3 s window (2-D mode, velocity factor
every frame). Medians over ``n`` timed repetitions after ``warmup`` untimed ones. The FFT and network cost does
not depend on the frame content, so a synthetic point-target frame (:mod:`unrio.radar.synth`) is used. The
refinement (``refined`` read-out, :mod:`unrio.velocity.refine`; what the UNRIO methods use) does depend on it: it
is timed on a synthetic static world seen by a moving radar (200 scatterers, 0.6·v_max forward + 0.3·v_max
lateral) with the network's own prior, so the row is indicative; held-out traces measure 6–15 ms
(``benchmarks/RESULTS_refine.md``).
"""

from __future__ import annotations

import platform
import statistics
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from tqdm.auto import tqdm

from unrio.constants import GRAVITY_MPS2
from unrio.errors import ModelError
from unrio.eval.tables import markdown_table
from unrio.odometry.smoother import Odometry, PoseGraphConfig
from unrio.radar.config import RadarConfig, preset
from unrio.radar.synth import example_targets, point_targets_iq, static_scene_targets
from unrio.timing import time_calls_ms
from unrio.types import ImuSamples
from unrio.velocity.measurement import VelocityMeasurement
from unrio.velocity.network import (
    NetworkVelocityEstimator,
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
class RuntimeReport:
    rows: list[StageTimes] = field(default_factory=list)
    threads: int = 1
    device: str = "cpu"
    cpu: str = ""

    def to_dict(self) -> dict:
        return {"rows": [r.to_dict() for r in self.rows], "threads": self.threads, "device": self.device,
                "cpu": self.cpu}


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
