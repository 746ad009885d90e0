"""Simulator throughput: radar frames per second against the sensor's own frame rate, and peak memory.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_sim.py [--frames 40] [--threads 1]

For each case a trace world (scene + trajectory) is built exactly as ``simulate_trace`` would, then
(1) the radar forward model alone (``RadarSimulator.frame``: culling, occlusion ray casts, GEMM synthesis,
noise, int16 IIQQ encoding) and (2) the whole per-frame writer step (+ LiDAR depth / Doppler labels, pose,
streaming to disk) are timed over frames while the rig moves. Ratio = achieved fps / sensor frame rate
(20 Hz IQ1M, 10 Hz ColoRadar); > 1 means faster than real time. Peak memory: tracemalloc peak of the timed
loop (numpy buffers included) and the process max RSS.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
import tracemalloc

import numpy as np


def bench_case(suite: str, index: int, n_frames: int) -> dict:
    from unrio.datasets.roverd.channels import ChannelSpec, SensorWriter
    from unrio.radar.config import preset
    from unrio.sim.lidar import label_images
    from unrio.sim.radar import RadarSimulator, radar_pose
    from unrio.sim.suites import build_trace_world

    cfg, scene, traj, info = build_trace_world(suite, split="train", index=index, duration_s=30.0)
    rc = preset(cfg.radar_preset)
    T = cfg.T_body_radar()
    sim = RadarSimulator(rc, cfg.radar_sim, scene, traj, T, seed=0)
    t0 = traj.stationary_s + 1.0
    ts = t0 + rc.frame_period_s * np.arange(n_frames)
    rng = np.random.default_rng(0)
    sim.frame(float(ts[0]), rng)  # warm-up
    counts = []
    c0 = time.process_time()
    w0 = time.perf_counter()
    for t in ts:
        _, fi = sim.frame(float(t), rng)
        counts.append(fi["n_scatterers"])
    radar_s = time.perf_counter() - w0
    radar_cpu = time.process_time() - c0
    tracemalloc.start()
    for t in ts[:10]:
        sim.frame(float(t), rng)
    _, peak_radar = tracemalloc.get_traced_memory()
    tracemalloc.stop()

    pose = radar_pose(traj, T, ts)
    C, Tx, R, S = rc.iq_shape
    with tempfile.TemporaryDirectory() as tmp:
        w0 = time.perf_counter()
        c0 = time.process_time()
        with SensorWriter(f"{tmp}/radar", {"iq": ChannelSpec(type="i2", shape=(C, Tx, R, 2 * S)),
                                           "ts": ChannelSpec(type="f8")}) as wr, \
             SensorWriter(f"{tmp}/_sim", {"depth": ChannelSpec(type="f4", shape=(8, 32)),
                                          "doppler": ChannelSpec(type="f4", shape=(8, 32))}) as ws:
            for j, t in enumerate(ts):
                iq, _ = sim.frame(float(t), rng)
                d, v, _ = label_images(scene, float(t), pose.p[j], pose.R[j], pose.v[j], 8, 32, rc.max_range_m)
                wr.write(iq=iq, ts=t)
                ws.write(depth=d, doppler=v)
        full_s = time.perf_counter() - w0
        full_cpu = time.process_time() - c0
        tracemalloc.start()
        for j, t in enumerate(ts[:10]):
            sim.frame(float(t), rng)
            label_images(scene, float(t), pose.p[j], pose.R[j], pose.v[j], 8, 32, rc.max_range_m)
        _, peak_full = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    fps_r = n_frames / radar_s
    fps_f = n_frames / full_s
    cpu_r = n_frames / radar_cpu
    cpu_f = n_frames / full_cpu
    return {"suite": suite, "preset": rc.name, "layout": scene.layout, "kind": info["trajectory_kind"],
            "scene_scatterers": scene.scatterers.n, "frame_scatterers": float(np.mean(counts)),
            "fps_radar": fps_r, "fps_full": fps_f, "sensor_hz": rc.frame_rate_hz, "cpu_radar": cpu_r,
            "cpu_full": cpu_f, "cpu_ratio_full": cpu_f / rc.frame_rate_hz,
            "ratio_radar": fps_r / rc.frame_rate_hz, "ratio_full": fps_f / rc.frame_rate_hz,
            "peak_mb": max(peak_radar, peak_full) / 2**20,
            "speed_mps": float(np.median(np.linalg.norm(pose.v, axis=1)))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--threads", type=int, default=None, help="informational: set OMP_NUM_THREADS yourself")
    ap.add_argument("--indoor-only", action="store_true", help="only the three indoor-forward cases")
    args = ap.parse_args()
    cases = [("indoor-forward", 0), ("indoor-forward", 1), ("indoor-forward", 2), ("indoor-dynamic", 1),
             ("outdoor-fast", 0), ("coloradar-handheld", 0)]
    if args.indoor_only:
        cases = cases[:3]
    rows = [bench_case(s, i, args.frames) for s, i in cases]
    print(f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}, {args.frames} frames per case")
    print("fps = frames per second of wall time (shared machine) / per second of this process's CPU time; "
          "× = full-writer fps over the sensor frame rate")
    print("| suite (layout, motion) | preset | scene / frame scatterers | radar model fps wall / CPU | "
          "full writer fps wall / CPU | × sensor (wall / CPU) | peak traced MB |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['suite']} ({r['layout']}, {r['kind']}, {r['speed_mps']:.1f} m/s) | {r['preset']} | "
              f"{r['scene_scatterers']} / {r['frame_scatterers']:.0f} | {r['fps_radar']:.1f} / {r['cpu_radar']:.1f} | "
              f"{r['fps_full']:.1f} / {r['cpu_full']:.1f} | {r['ratio_full']:.2f}× / {r['cpu_ratio_full']:.2f}× | "
              f"{r['peak_mb']:.0f} |")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"process max RSS: {rss:.0f} MB")


if __name__ == "__main__":
    main()
