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

from unrio.timing import time_calls_ms

MINS: dict[int, float] = {}
MARKER = "<!-- accuracy -->"


def median_ms(fn, n: int, warmup: int = 3) -> float:
    """Median wall time (ms); the minimum (closest to an unloaded machine) is appended to MINS in call order."""
    ts = time_calls_ms(fn, n, warmup)
    MINS[len(MINS)] = float(ts.min())
    return float(np.median(ts))




def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--sim-accuracy", type=Path, default=None, metavar="DIR",
                    help="instead of timing: simulate (into DIR, if missing) 10 s val traces of the indoor/fast "
                         "suites and print the front end's velocity error per trace")
    args = ap.parse_args()
    if args.sim_accuracy is not None:
        sim_accuracy(args.sim_accuracy)
        return

    from unrio.odometry.ekf_rio import EkfRio, EkfRioConfig
    from unrio.odometry.imu import imu_params
    from unrio.radar.cfar import CfarConfig, PointCloudExtractor, cfar_2d
    from unrio.radar.config import preset
    from unrio.radar.spectrum import range_doppler
    from unrio.radar.synth import point_targets_iq, static_scene_targets
    from unrio.sim.imu import imu_preset, simulate_imu
    from unrio.sim.trajectory import make_trajectory
    from unrio.velocity.measurement import VelocityMeasurement
    from unrio.velocity.pointcloud import PointCloudVelocityEstimator

    cfg = preset("iq1m-indoor")
    iq = point_targets_iq(cfg, static_scene_targets(60, 0, [1.0, 0.0, 0.0]), noise_std=0.05, seed=0)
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
    ekf = EkfRio(EkfRioConfig(mode="3d"), np.eye(4), imu_params("mti3"))
    ekf.initialize(0.0)
    t0 = time.perf_counter()
    ekf._propagate(imu)
    t_imu = (time.perf_counter() - t0) / len(imu) * 1e6
    m = VelocityMeasurement(ekf.t_s, np.array([1.0, 0.0, 0.0]), np.eye(3) * 1e-2)
    t_upd = median_ms(lambda: ekf.update(m, np.zeros(3)), 200) * 1e3
    ekf2 = EkfRio(EkfRioConfig(mode="2d"), np.eye(4), imu_params("mti3"))
    ekf2.initialize(0.0)
    t0 = time.perf_counter()
    ekf2._propagate(imu)
    t_imu_2d = (time.perf_counter() - t0) / len(imu) * 1e6

    mins = list(MINS.values())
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
        "| stage | median ms / frame | min ms | × range_doppler (median) |",
        "|---|---:|---:|---:|",
    ]
    lines += [f"| {name} | {ms:.2f} | {mn:.2f} | {ratio:.2f} |"
              for (name, ms, ratio), mn in zip(rows, mins, strict=False)]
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
        f"{'met' if t_full < 10 else 'NOT met'} at the median ({t_full:.2f} ms), "
        f"{'met' if mins[5] < 10 else 'NOT met'} at the minimum ({mins[5]:.2f} ms; the machine is shared).",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        # keep the hand-written accuracy section below the marker (figures from the tests, not timed here)
        old = args.out.read_text() if args.out.is_file() else ""
        tail = old[old.index(MARKER):] if MARKER in old else ""
        args.out.write_text(text + ("\n" + tail if tail else ""))


SIM_TRACES = ("indoor-forward:0", "indoor-forward:1", "indoor-lateral:0", "indoor-lateral:1", "indoor-mixed:0",
              "indoor-dynamic:0", "outdoor-fast:0")


def sim_accuracy(root: Path) -> None:
    """Velocity error of the classical front end on simulated validation traces (how the defaults were tuned)."""
    import json

    from unrio.datasets.registry import open_trace
    from unrio.datasets.roverd.writer import is_complete
    from unrio.odometry.ekf_rio import EkfRio, EkfRioConfig
    from unrio.odometry.imu import imu_params
    from unrio.sim.suites import load_suite, simulate_trace, trace_name
    from unrio.velocity.measurement import VelocityMeasurement
    from unrio.velocity.pointcloud import CfarVelocityEstimator

    print("| trace | moving frames | mean speed | points/frame | bins kept % | RMSE x/y/z (m/s) | norm | bias x/y/z "
          "| rejected | reasons |")
    print("|---|---:|---:|---:|---:|---|---:|---|---:|---|")
    ekf_rows = []
    for spec in SIM_TRACES:
        suite, idx = spec.split(":")
        cfg = load_suite(suite)
        path = root / suite / "val" / trace_name(suite, "val", int(idx))
        if not is_complete(path):
            path = simulate_trace(root, cfg, split="val", index=int(idx), seed=0, duration_s=10.0,
                                  radar_rate_divider=2, force=True)
        tr = open_trace(path)
        gt = tr.ground_truth()
        est = CfarVelocityEstimator(tr.radar)
        meta = json.loads((path / "_sim" / "sim.json").read_text())
        mode = "2d" if meta["planar"] else "3d"
        ekf = EkfRio(EkfRioConfig(mode=mode), tr.T_body_radar, imu_params(meta["imu_preset"]))
        imu = tr.imu()
        states, t_prev = [], -np.inf
        errs, npts, share, speeds, rej = [], [], [], [], 0
        for i in range(tr.n_frames):
            t = float(tr.radar_t_s[i])
            m = est(t, tr.iq(i))
            states.append(ekf.step(imu.slice(t_prev, t), m if isinstance(m, VelocityMeasurement) else None, t))
            t_prev = t
            npts.append(est.extractor.last.n_points)
            share.append(est.extractor.last.share_kept)
            v = gt.v_radar[np.searchsorted(gt.frame_index, i)]
            if np.linalg.norm(v) < 0.05:
                continue
            speeds.append(np.linalg.norm(v))
            if isinstance(m, VelocityMeasurement):
                errs.append(m.v_radar - v)
            else:
                rej += 1
        e = np.array(errs).reshape(-1, 3)
        rmse = np.sqrt((e**2).mean(0))
        print(f"| {path.name} | {len(speeds)} | {np.mean(speeds):.2f} | {np.mean(npts):.1f} | "
              f"{100 * np.mean(share):.2f} | {' / '.join(f'{x:.3f}' for x in rmse)} | "
              f"{np.sqrt((e**2).sum(1).mean()):.3f} | {' / '.join(f'{x:.3f}' for x in e.mean(0))} | {rej} | "
              f"{dict(est.rejections)} |")
        T = tr.T_body_radar
        p_est = np.array([s.p_world_body + s.R_world_body @ T[:3, 3] for s in states])[gt.frame_index]
        p_gt = gt.p_world_radar
        mu_e, mu_g = p_est.mean(0), p_gt.mean(0)
        U, _, Vt = np.linalg.svd((p_gt - mu_g).T @ (p_est - mu_e))
        Ra = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
        err = (p_est - mu_e) @ Ra.T + mu_g - p_gt
        length = float(np.linalg.norm(np.diff(p_gt, axis=0), axis=1).sum())
        ekf_rows.append(f"| {path.name} | {mode} | {length:.1f} | {np.sqrt((err**2).sum(1).mean()):.3f} | "
                        f"{np.linalg.norm(err[-1]):.3f} | {ekf.n_gated}/{len(ekf.nis)} | {np.mean(ekf.nis):.2f} |")
    print("\nCFAR → RANSAC → EKF-RIO (radar poses vs ground truth, rigid alignment):\n")
    print("| trace | mode | path (m) | APE (m) | end error (m) | gated | mean NIS |")
    print("|---|---|---:|---:|---:|---:|---:|")
    print("\n".join(ekf_rows))


if __name__ == "__main__":
    main()
