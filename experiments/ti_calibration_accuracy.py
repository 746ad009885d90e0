"""Radar–IMU calibration accuracy on simulated traces with injected errors (issue 14).

For each trace: radar ego-velocity from the CFAR/RANSAC front end (``pc``) on every frame, then the IMU is
shifted in time by ``δ`` (t_imu' = t_imu + δ) and rotated by a few degrees (acc' = R_e·acc, gyro' = R_e·gyro,
so the true extrinsic becomes R_e·R_body_radar); :func:`unrio.odometry.calibration.calibrate` starts from the
trace's nominal extrinsic. Prints the offset error (ms) and the rotation error (deg) per case.

    python experiments/ti_calibration_accuracy.py [--source pc|gt] [--noise σ] TRACE_DIR [TRACE_DIR ...]

``--source gt --noise σ``: the ground-truth radar velocity plus N(0, σ²) per axis instead of the front end
(isolates the calibration from front-end bias).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from unrio.datasets.registry import open_trace
from unrio.odometry.calibration import calibrate, measure_velocities
from unrio.types import ImuSamples

CASES = [(0.040, (2.0, -3.0, 2.5)), (-0.025, (-1.5, 2.0, -3.0)), (0.060, (0.0, 0.0, 4.0))]


def main(paths: list[str], source: str = "pc", noise: float = 0.0, window_s: float = 5.0) -> None:
    rows = []
    for k, p in enumerate(paths):
        tr = open_trace(p)
        t, v, s = measure_velocities(tr, source)
        if source == "gt":
            v = v + np.random.default_rng(k).normal(0.0, noise, v.shape)
            s = np.full(t.shape, max(noise, 0.02))
        T = np.asarray(tr.T_body_radar)
        imu = tr.imu()
        for d_true, rpy in CASES:
            R_e = Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()
            imu2 = ImuSamples(imu.t_s + d_true, imu.acc @ R_e.T, imu.gyro @ R_e.T)
            t0 = time.perf_counter()
            res = calibrate(t, v, imu2, R_body_radar0=T[:3, :3], p_body_radar0=T[:3, 3],
                            sigma_v_mps=np.where(np.isfinite(s), np.maximum(s, 0.02), np.nan), source=source,
                            window_s=window_s)
            dt = time.perf_counter() - t0
            e_off = (res.time_offset_s - d_true) * 1e3
            e_rot = res.rotation_error_deg(R_e @ T[:3, :3])
            rows.append((e_off, e_rot))
            print(f"{tr.meta.name:<26} δ={d_true * 1e3:+5.0f} ms rpy_err={rpy}  offset err {e_off:+6.2f} ms "
                  f"(σ {res.time_offset_sigma_s * 1e3:.2f})  rotation err {e_rot:.3f}° (σ {res.rotation_sigma_deg:.2f}) "
                  f"lever {np.round(res.p_body_radar - R_e @ T[:3, 3], 3).tolist()}  {dt:.1f} s", flush=True)
    a = np.array(rows)
    print(f"\n{len(rows)} cases: |offset err| median {np.median(np.abs(a[:, 0])):.2f} ms, max {np.abs(a[:, 0]).max():.2f} ms"
          f" (≤ 3 ms in {np.mean(np.abs(a[:, 0]) <= 3) * 100:.0f} %); rotation err median {np.median(a[:, 1]):.3f}°, "
          f"max {a[:, 1].max():.3f}° (≤ 0.5° in {np.mean(a[:, 1] <= 0.5) * 100:.0f} %)")


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("traces", nargs="+")
    ap.add_argument("--source", default="pc", choices=("pc", "gt"))
    ap.add_argument("--noise", type=float, default=0.03)
    ap.add_argument("--window", type=float, default=5.0)
    a = ap.parse_args()
    main(a.traces, a.source, a.noise, a.window)
