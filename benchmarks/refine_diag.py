"""Per-frame diagnosis of the spectral refiner on one simulated trace, against its ground truth (issue #12).

    .venv/bin/python benchmarks/refine_diag.py data/heldout/indoor-forward/val/indoor-forward-val-000 [--stride 2]

Per moving frame: the true velocity, the network prior and its σ_z, the shipped refined read-out (tracked
prior, as ``eval_velocity``) with its reason and σ_z, the unfused WLS ``v_z`` (no fusion, no σ_z floor, no gate),
and the cells at the TRUE velocity (windows ±h_min): how many, how many within ``inlier_mps`` of the static-world
relation, how many within their own tolerance of the residual model (``inlier_mps·σ_i/σ_d``,
:meth:`SpectralRefiner.cell_scale`, with the val σ_uy = 0.01, σ_uz = 0.13; off in the shipped settings), the
median residual, and the same with the monopulse elevation ignored
(``u_z = 0``), which separates the Doppler of a cell from its elevation. With ``--offset`` the simulated trace's row phase offset (the monopulse
sine offset its channel phase errors make, from ``unrio.sim``) is printed: the unfused ``v_z`` bias follows
``b·v_x·⟨1/u_x⟩`` (benchmarks/RESULTS_refine.md, 2026-12-20).
"""
from __future__ import annotations

import argparse
import os
from dataclasses import replace

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


def med(a: np.ndarray) -> float:
    return float(np.median(a)) if len(a) else float("nan")


def row_offset(meta: dict) -> float:
    """Monopulse sine offset of a simulated trace: phase of the lower row's shared-column channel gains against
    the elevated row's, over π (awr1843boost layout: TX2 × RX1..4 against TX1 × RX3,4 and TX3 × RX1,2)."""
    from unrio.radar.config import preset
    from unrio.sim.radar import RadarSimulator
    from unrio.sim.suites import _h, build_trace_world, trace_physics

    suite, split, index, seed = meta["suite"], meta["split"], int(meta["index"]), int(meta["seed"])
    cfg, scene, _, _ = build_trace_world(suite, split=split, index=index, seed=seed, duration_s=2.0)
    sim = RadarSimulator(preset(cfg.radar_preset), cfg.radar_sim, scene, None, cfg.T_body_radar(),
                         seed=_h("trace", seed, cfg.name, split, index),
                         physics=trace_physics(cfg, split=split, index=index, seed=seed))
    g = sim.channel_gain
    return float(np.angle((g[0, 2] + g[0, 3] + g[2, 0] + g[2, 1]) * np.conj(g[1].sum())) / np.pi)


def main() -> None:
    import json
    from pathlib import Path

    from unrio.datasets.registry import open_trace
    from unrio.velocity.network import NetworkVelocityEstimator
    from unrio.velocity.refine import PriorTrack, SpectralRefiner

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trace")
    ap.add_argument("--stride", type=int, default=2)
    ap.add_argument("--offset", action="store_true", help="print the simulated trace's row phase offset")
    args = ap.parse_args()
    tr = open_trace(args.trace)
    gt = tr.ground_truth()
    est = NetworkVelocityEstimator("velocity", radar_cfg=tr.radar)
    ref = est.refiner("default")
    st = ref.settings
    raw = SpectralRefiner(tr.radar, est.frontend.out_shape,
                          replace(st, fuse_prior=False, z_sigma_floor_mps=0.0, gate_chi2=1e12))
    # the residual model with the σ measured on val (off in the shipped settings): its inlier count at the truth
    model = SpectralRefiner(tr.radar, est.frontend.out_shape, replace(st, azimuth_sigma_sine=0.01,
                                                                      elevation_sigma_sine=0.13))
    if args.offset:
        meta = json.loads((Path(args.trace) / "_sim" / "sim.json").read_text())
        print(f"row phase offset of the simulated trace: monopulse sine b = {row_offset(meta):+.4f}")
    track = PriorTrack()
    rows = []
    print("frame |v_true| v_true | prior σz | refined reason v σz | unfused v_z | cells inl inl(model) med_r | u_z=0: inl med_r")
    for j, (f, k) in enumerate([(int(f), k) for k, f in enumerate(gt.frame_index) if tr.valid[f]][::args.stride]):
        t, vt = float(tr.radar_t_s[f]), gt.v_radar[k]
        out = est.infer(tr.iq(f)[None])
        v0, c0 = (a[0] for a in est.readout(out, "default"))
        r = ref.refine(out["cube"][0], v0, c0, out["dc"][0], track=track.prior(t, args.trace))
        if r.ok:
            track.accept(t, r.v, r.cov, args.trace)
        if np.linalg.norm(vt) < 0.2:
            continue
        rn = raw.refine(out["cube"][0], v0, c0, out["dc"][0])
        u, d, _ = ref.cells(ref.virtual_array(out["cube"][0]), vt, c0, st.min_half_window, {})
        res = d + u @ vt
        u0 = np.stack([np.sqrt(1.0 - u[:, 1] ** 2), u[:, 1], np.zeros(len(u))], -1)
        res0 = d + u0 @ vt
        print(f"{j:4d} {np.linalg.norm(vt):5.2f} {np.array2string(vt, precision=2)} | {np.array2string(v0, precision=2)} "
              f"{np.sqrt(c0[2, 2]):.3f} | {r.reason[:12]:12s} {np.array2string(r.v, precision=3)} {np.sqrt(r.cov[2, 2]):.3f} | "
              f"{rn.v[2]:+.3f} | {len(d):4d} {int(np.sum(np.abs(res) < st.inlier_mps)):4d} "
              f"{int(np.sum(model._inliers(u, d, vt))):4d} {med(res):+.3f} | "
              f"{int(np.sum(np.abs(res0) < st.inlier_mps)):4d} {med(res0):+.3f}")
        if r.reason == "refined":
            rows.append(np.r_[vt, r.v, rn.v, v0])
    if rows:
        A = np.array(rows)
        for name, s in (("refined (fused)", slice(3, 6)), ("unfused WLS", slice(6, 9)), ("network prior", slice(9, 12))):
            e = A[:, s] - A[:, :3]
            print(f"{name:16s} over {len(A)} refined frames: RMSE x/y/z {np.array2string(np.sqrt((e ** 2).mean(0)), precision=4)}"
                  f"  bias {np.array2string(e.mean(0), precision=4)}")


if __name__ == "__main__":
    main()
