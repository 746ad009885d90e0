"""Back-end timing: per-frame update time of the fixed-lag pose graph at 20 Hz with a 3 s window.

Prints, for 2-D and 3-D mode and both velocity-factor implementations (exact Python ``CustomFactor`` vs the
C++ world-frame ``PriorFactorVector``): median / p99 per-frame ``Odometry.step`` time, the ratio to the 50 ms
frame period, the share of step time spent inside Python factor callbacks, and RPE@10 m (σ = 0.05 m/s GT +
noise measurements, simulated MTi-3 IMU). Also a micro-benchmark of one ``linearize`` of each factor.
``--failure-modes`` adds a 300 s run of CHOLESKY/QR × gauge anchor on/off (recoveries counted).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_backend.py [--duration 60] [--failure-modes]
"""

from __future__ import annotations

import argparse
import logging
import os
import time

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from unrio.odometry import factors as F
from unrio.odometry.smoother import Odometry, PoseGraphConfig
from unrio.sim.imu import IMU_PRESETS, simulate_imu
from unrio.sim.trajectory import make_trajectory
from unrio.velocity.measurement import VelocityMeasurement

FRAME_S = 0.05
T_BR = np.eye(4)
T_BR[:3, 3] = [0.10, -0.02, 0.05]

_cb = {"s": 0.0, "n": 0}
_orig_custom = gtsam.CustomFactor


def _timed_custom(model, keys, fn):
    def wrapped(this, values, H):
        a = time.perf_counter()
        r = fn(this, values, H)
        _cb["s"] += time.perf_counter() - a
        _cb["n"] += 1
        return r

    return _orig_custom(model, keys, wrapped)


def simulate(duration_s: float, seed: int = 1):
    traj = make_trajectory("mixed", duration_s=duration_s + 2.0, seed=seed, scene=None, planar=True)
    imu, truth = simulate_imu(traj, rate_hz=100, noise=IMU_PRESETS["mti3"], seed=seed)
    t = 2.0 + FRAME_S * np.arange(int(duration_s / FRAME_S))
    R, v, w = traj.rotation(t), traj.velocity(t), traj.angular_velocity(t)
    vr = (np.einsum("nji,nj->ni", R, v) + np.cross(w, T_BR[:3, 3])) @ T_BR[:3, :3]
    k0 = np.searchsorted(truth["t_true"], 2.0)
    return dict(t=t, p=traj.position(t), R=R, v=v, vr=vr, imu=imu, ba=truth["acc_bias"][k0],
                bg=truth["gyro_bias"][k0])


def rpe10(p_gt, R_gt, p, R, delta=10.0):
    d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p_gt, axis=0), axis=1))]
    i, errs = 0, []
    while (j := int(np.searchsorted(d, d[i] + delta))) < len(d):
        rel_gt, rel = R_gt[i].T @ (p_gt[j] - p_gt[i]), R[i].T @ (p[j] - p[i])
        errs.append(np.linalg.norm((R_gt[i].T @ R_gt[j]).T @ (rel - rel_gt)))
        i = j
    return float(np.sqrt(np.mean(np.square(errs)))) if errs else float("nan")


def run(sim, cfg: PoseGraphConfig, seed: int = 0):
    rng = np.random.default_rng(seed)
    odo = Odometry(cfg, T_BR)
    odo.initialize(sim["t"][0], sim["R"][0], sim["v"][0], sim["p"][0], sim["ba"], sim["bg"], gyro_bias_sigma=1e-4)
    edges = np.searchsorted(sim["imu"].t_s, sim["t"], side="right")
    imu = sim["imu"]
    eye = np.eye(3) * 0.05**2
    dt, P, Rs = [], [sim["p"][0]], [sim["R"][0]]
    _cb["s"], _cb["n"] = 0.0, 0
    for k in range(1, len(sim["t"])):
        a, b = edges[k - 1], edges[k]
        samples = type(imu)(imu.t_s[a:b], imu.acc[a:b], imu.gyro[a:b])
        m = VelocityMeasurement(sim["t"][k], sim["vr"][k] + rng.normal(0, 0.05, 3), eye)
        t0 = time.perf_counter()
        st = odo.step(samples, m, sim["t"][k])
        dt.append(time.perf_counter() - t0)
        P.append(st.p_world_body)
        Rs.append(st.R_world_body)
    dt = np.array(dt) * 1e3
    return dict(median=float(np.median(dt)), p99=float(np.percentile(dt, 99)), total=float(dt.sum()),
                cb_ms=_cb["s"] * 1e3, cb_calls=_cb["n"], n=len(dt), rpe=rpe10(sim["p"], sim["R"], np.array(P),
                                                                                 np.array(Rs)),
                recovered=odo.n_recovered, keys=odo.n_window_keys)


def micro(n: int = 3000):
    """µs per linearize: exact CustomFactor (3 keys) vs C++ PriorFactorVector, and a PriorFactorPose3."""
    vals = gtsam.Values()
    vals.insert(X(0), gtsam.Pose3(gtsam.Rot3.Ypr(0.3, 0.1, -0.2), np.array([1.0, 2.0, 0.0])))
    vals.insert(V(0), np.array([1.0, 0.2, 0.0]))
    vals.insert(B(0), gtsam.imuBias.ConstantBias())
    cov = np.eye(3) * 0.0025
    fs = {"CustomFactor (exact, 3 keys)": F.radar_velocity_factor(X(0), V(0), B(0), np.ones(3), cov, np.zeros(3), T_BR,
                                                                   2.5),
          "PriorFactorVector (world, C++)": F.world_velocity_prior(V(0), np.ones(3), cov, np.zeros(3), np.zeros(3),
                                                                    np.eye(3), T_BR, 2.5),
          "PriorFactorPose3 (C++)": gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.Unit.Create(6))}
    out = {}
    for name, f in fs.items():
        f.linearize(vals)
        a = time.perf_counter()
        for _ in range(n):
            f.linearize(vals)
        out[name] = (time.perf_counter() - a) / n * 1e6
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--failure-modes", action="store_true")
    args = ap.parse_args()
    gtsam.CustomFactor = _timed_custom  # count time inside the Python callbacks (bench only)
    logging.getLogger("unrio.odometry.smoother").setLevel(logging.ERROR)  # recoveries are counted instead
    print(f"load average {os.getloadavg()}, cores {os.cpu_count()}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")
    sim = simulate(args.duration)
    print(f"trace: mixed, {args.duration:.0f} s at 20 Hz ({len(sim['t'])} frames), window 3 s\n")
    print("| mode | velocity factor | median ms | p99 ms | median/50 ms | p99/50 ms | Python callbacks "
          "(% of step time, calls/frame) | RPE@10 m |")
    print("|---|---|---|---|---|---|---|---|")
    for mode in ("2d", "3d"):
        for vf in ("exact", "world"):
            r = run(sim, PoseGraphConfig(mode=mode, velocity_factor=vf))
            share = 100 * r["cb_ms"] / r["total"]
            print(f"| {mode} | {vf} | {r['median']:.2f} | {r['p99']:.2f} | {r['median'] / 50:.3f} | "
                  f"{r['p99'] / 50:.3f} | {share:.1f} % ({r['cb_calls'] / r['n']:.1f}) | {r['rpe']:.3f} |")
    print("\nlinearize micro-benchmark (µs per call):")
    for k, v in micro().items():
        print(f"  {k:34s} {v:7.1f}")
    if args.failure_modes:
        long = simulate(300.0)
        print("\n300 s, 2-D, exact factor: factorisation × gauge anchor")
        print("| factorization | anchor | recoveries | RPE@10 m | median ms |")
        print("|---|---|---|---|---|")
        for fac in ("CHOLESKY", "QR"):
            for anc in (None, 0.1):
                r = run(long, PoseGraphConfig(mode="2d", factorization=fac, anchor_rot_sigma_rad=anc))
                print(f"| {fac} | {'off' if anc is None else 'on'} | {r['recovered']} | {r['rpe']:.3f} | "
                      f"{r['median']:.2f} |")


if __name__ == "__main__":
    main()
