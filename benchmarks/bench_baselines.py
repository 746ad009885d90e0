"""Classical baselines: per-frame CFAR + AoA + RANSAC time and EKF-RIO time, against the front-end FFT.

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_baselines.py [--frames 50] [--out benchmarks/RESULTS_baselines.md]

Scene: ``iq1m-indoor`` frame of 60 static point scatterers (1–9 m, ±60° azimuth, ±20° elevation) seen at 1 m/s
forward (``unrio.radar.synth.point_targets_iq``). The baseline is the front end's numpy reference
``unrio.radar.spectrum.range_doppler`` (DC removal, Hann windows, TDM compensation), timed in the same run.
EKF-RIO: 15-state, 3-D mode, 100 Hz IMU (``unrio.sim``), one radar update per 20 Hz frame.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np


def median_ms(fn, n: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e3)


def scene(n: int, seed: int, v_radar) -> list[dict]:
    rng = np.random.default_rng(seed)
    rr = rng.uniform(1.0, 9.0, n)
    az = np.radians(rng.uniform(-60, 60, n))
    el = np.radians(rng.uniform(-20, 20, n))
    u = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    vel = -(u @ np.asarray(v_radar, float))
    amp = rng.uniform(0.3, 1.5, n) * 3.0 / rr
    return [dict(range_m=float(a), velocity_mps=float(b), azimuth_rad=float(c), elevation_rad=float(d),
                 amplitude=float(e)) for a, b, c, d, e in zip(rr, vel, az, el, amp, strict=True)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()

    from unrio.odometry.ekf_rio import EkfRio
    from unrio.odometry.imu import imu_params
    from unrio.radar.cfar import CfarConfig, PointCloudExtractor, cfar_2d
    from unrio.radar.config import preset
    from unrio.radar.spectrum import range_doppler
    from unrio.radar.synth import point_targets_iq
    from unrio.sim.imu import imu_preset, simulate_imu
    from unrio.sim.trajectory import make_trajectory
    from unrio.velocity.measurement import VelocityMeasurement
    from unrio.velocity.pointcloud import PointCloudVelocityEstimator

    cfg = preset("iq1m-indoor")
    iq = point_targets_iq(cfg, scene(60, 0, [1.0, 0.0, 0.0]), noise_std=0.05, seed=0)
    n = args.frames
    ex = PointCloudExtractor(cfg)
    ex_ref = PointCloudExtractor(cfg, CfarConfig(fft_backend="reference"))
    t_fft_ref = median_ms(lambda: range_doppler(iq, cfg, ex.spec), n)
    t_fft_fast = median_ms(lambda: ex.range_doppler(iq), n)
    rd = ex.range_doppler(iq)
    power = (rd.real**2 + rd.imag**2).sum(axis=(1, 2), dtype=np.float64)
    t_cfar = median_ms(lambda: cfar_2d(power, ex.cfg), n)
    t_det_aoa = median_ms(lambda: ex.from_range_doppler(0.0, rd, power), n)
    pts = ex(0.0, iq)
    vel = PointCloudVelocityEstimator()
    t_ransac = median_ms(lambda: vel.estimate(pts), n)
    t_full = median_ms(lambda: vel.estimate(ex(0.0, iq)), n)
    t_full_ref = median_ms(lambda: vel.estimate(ex_ref(0.0, iq)), n)

    # EKF-RIO
    traj = make_trajectory("forward", duration_s=20.0, seed=1)
    imu, _ = simulate_imu(traj, rate_hz=100.0, noise=imu_preset("mti3"), seed=1)
    ekf = EkfRio(imu_params("mti3"), np.eye(4), mode="3d")
    ekf.initialize(0.0)
    t0 = time.perf_counter()
    ekf._propagate(imu)
    t_imu = (time.perf_counter() - t0) / len(imu) * 1e6
    m = VelocityMeasurement(ekf.t_s, np.array([1.0, 0.0, 0.0]), np.eye(3) * 1e-2)
    t_upd = median_ms(lambda: ekf.update(m, np.zeros(3)), 200) * 1e3
    ekf2 = EkfRio(imu_params("mti3"), np.eye(4), mode="2d")
    ekf2.initialize(0.0)
    t0 = time.perf_counter()
    ekf2._propagate(imu)
    t_imu_2d = (time.perf_counter() - t0) / len(imu) * 1e6

    rows = [
        ("range_doppler (numpy reference, baseline)", t_fft_ref, 1.0),
        ("range–Doppler, scipy.fft complex64 (CFAR's path)", t_fft_fast, t_fft_fast / t_fft_ref),
        ("2-D CFAR (CASO) + zero-Doppler/edge masks + peak grouping", t_cfar, t_cfar / t_fft_ref),
        ("CFAR + AoA (detections → points)", t_det_aoa, t_det_aoa / t_fft_ref),
        ("RANSAC + LSQ velocity", t_ransac, t_ransac / t_fft_ref),
        ("whole classical front end (IQ → velocity), scipy path", t_full, t_full / t_fft_ref),
        ("whole classical front end, reference FFT path", t_full_ref, t_full_ref / t_fft_ref),
    ]
    lines = [
        "# Classical baselines — timings",
        "",
        f"Command: `OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_baselines.py --frames {n}`  ",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}; shared 2-core CPU (other jobs running: figures are medians of {n} runs).  ",
        f"Frame: iq1m-indoor {cfg.iq_shape}, 60 scatterers at 1 m/s → {len(pts.doppler)} points "
        f"({100 * ex.last.share_kept:.2f} % of {ex.last.n_bins} range–Doppler bins).",
        "",
        "| stage | ms / frame | × range_doppler |",
        "|---|---:|---:|",
    ]
    lines += [f"| {name} | {ms:.2f} | {ratio:.2f} |" for name, ms, ratio in rows]
    lines += [
        "",
        "| EKF-RIO | µs |",
        "|---|---:|",
        f"| propagation per IMU sample (3-D, 15 states) | {t_imu:.1f} |",
        f"| propagation per IMU sample (2-D hold) | {t_imu_2d:.1f} |",
        f"| radar update (χ² gate, Joseph form) | {t_upd:.1f} |",
        f"| per 20 Hz radar frame (5 IMU samples + 1 update, 3-D) | {5 * t_imu + t_upd:.1f} |",
        "",
        f"Target (issue 5): whole classical front end < 10 ms per iq1m-indoor frame → "
        f"{'met' if t_full < 10 else 'NOT met'} ({t_full:.2f} ms).",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
