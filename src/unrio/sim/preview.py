"""Pictures of a simulated trace: top-down scene/scatterers/trajectory and one frame's range–Doppler map, with
the frame's multipath ghosts (apparent positions) and through-wall returns marked in both panels."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from unrio.radar.config import RadarConfig, preset
from unrio.radar.iq import decode_iiqq
from unrio.radar.spectrum import SpectrumConfig, doppler_bins_mps, range_bins_m, range_doppler_power
from unrio.sim.radar import RadarSimConfig, RadarSimulator, SimPhysics, radar_pose
from unrio.sim.suites import build_trace_world, trace_physics
from unrio.sim.trajectory import Trajectory
from unrio.sim.world import Scene


def preview_png(out_png: str | Path, scene: Scene, traj: Trajectory, radar: RadarConfig, T_body_radar: np.ndarray,
                *, t_frame: float | None = None, sim: RadarSimConfig | None = None, seed: int = 0,
                iq_int16: np.ndarray | None = None, title: str = "", physics: SimPhysics | None = None) -> Path:
    """Save a two-panel PNG: (left) top-down view of primitives, scatterers (colour = RCS dB), the radar
    path, the antenna lobe at ``t_frame`` and walkers' paths; (right) the range–Doppler power (dB, DC
    removal and Hann windows on) of the frame at ``t_frame`` (``iq_int16`` if given, else synthesised), with ±|v_radar|
    (wrapped into [−v_max, v_max)) marking where static returns must lie. Multipath ghosts (x, at their
    apparent range along the direction of the last leg, Doppler from the path-length rate) and through-wall
    returns (o) of that frame are marked in both panels (the strongest 25 of each)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon, Rectangle


    t_frame = float(t_frame if t_frame is not None else min(traj.duration_s, traj.stationary_s + 0.5 *
                                                             (traj.duration_s - traj.stationary_s)))
    sim = sim or RadarSimConfig()
    rs = RadarSimulator(radar, sim, scene, traj, T_body_radar, seed=seed, physics=physics)
    sel = rs.select(t_frame)
    if iq_int16 is None:
        iq_int16, _ = rs.frame(t_frame, np.random.default_rng(seed))
    tt = np.linspace(0.0, traj.duration_s, 600)
    path = radar_pose(traj, T_body_radar, tt).p
    pose = radar_pose(traj, T_body_radar, np.array([t_frame]))

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(14, 6), gridspec_kw={"width_ratios": [1.4, 1]})
    P = scene.prims
    for c, h, y, tag in zip(P.box_c, P.box_h, P.box_yaw, P.box_tag, strict=True):
        if c[2] - h[2] > 2.0:  # skip ceiling-only things
            continue
        cz, sz = np.cos(y), np.sin(y)
        corners = np.array([[-h[0], -h[1]], [h[0], -h[1]], [h[0], h[1]], [-h[0], h[1]]])
        xy = corners @ np.array([[cz, sz], [-sz, cz]]) + c[:2]
        ax.add_patch(Polygon(xy, closed=True, fc="0.75" if tag in ("wall", "facade") else "tan", ec="0.3", lw=0.5))
    for xy, r in zip(P.cyl_xy, P.cyl_r, strict=True):
        ax.add_patch(Circle(xy, r, fc="slategray", ec="0.2", lw=0.5))
    sc = scene.scatterers
    near = np.linalg.norm(sc.pos[:, :2] - pose.p[0, :2], axis=1) < 1.3 * radar.max_range_m
    m = near & (sc.pos[:, 2] > 0.05) & (sc.pos[:, 2] < 2.5)
    im = ax.scatter(sc.pos[m, 0], sc.pos[m, 1], s=2, c=10 * np.log10(sc.rcs_m2[m]), cmap="viridis", vmin=-40, vmax=10,
                    lw=0, label="scatterers")
    vis = sel["pos"]
    ax.scatter(vis[:, 0], vis[:, 1], s=6, facecolors="none", edgecolors="red", lw=0.4,
               label=f"used in frame ({vis.shape[0]})")
    for ped in scene.pedestrians:
        seg = ped.center[:2][None] + np.array([-1, 1])[:, None] * ped.half_length_m * ped.direction[:2][None]
        ax.plot(seg[:, 0], seg[:, 1], "m-", lw=2, alpha=0.6)
        g, _ = ped.ground(np.array([t_frame]))
        ax.add_patch(Circle(g[0, :2], ped.radius_m, fc="magenta", ec="k", lw=0.5))
    for car in scene.cars:
        c = car.p0 + t_frame * car.velocity
        ax.add_patch(Rectangle((c[0] - car.half[0], c[1] - car.half[1]), 2 * car.half[0], 2 * car.half[1],
                               fc="orange", ec="k", lw=0.5))
    # the frame's multipath ghosts (apparent positions) and through-wall returns
    L = radar.chirp_loops
    r_mid = sel["ranges"][L // 2, 0]
    app = pose.p[0] + r_mid[:, None] * (sel["dirs"] @ pose.R[0].T)
    span_s = (L - 1) * radar.chirp_period_s
    rate = (sel["ranges"][-1, 0] - sel["ranges"][0, 0]) / span_s
    marks = {}
    for key, sym, col, lab in (("ghost", "x", "deepskyblue", "multipath ghost"), ("through_wall", "o", "lime",
                                                                                   "through-wall return")):
        idx = np.nonzero(sel[key])[0]
        idx = idx[np.argsort(-sel["amps"][idx])][:25]
        marks[key] = (idx, sym, col)
        if idx.size:
            ax.scatter(app[idx, 0], app[idx, 1], s=22, marker=sym, c="none" if sym == "o" else col,
                       edgecolors=col if sym == "o" else None, lw=1.0, label=f"{lab} ({int(sel[key].sum())})")
    ax.plot(path[:, 0], path[:, 1], "b-", lw=1.2, label="radar path")
    ax.plot(path[0, 0], path[0, 1], "bo", ms=4)
    # antenna lobe (±60° az) at the frame
    yaw = np.arctan2(pose.R[0, 1, 0], pose.R[0, 0, 0])
    lobe = np.deg2rad(np.linspace(-60, 60, 25)) + yaw
    rr = radar.max_range_m
    wedge = np.vstack([pose.p[0, :2], pose.p[0, :2] + rr * np.stack([np.cos(lobe), np.sin(lobe)], axis=-1)])
    ax.add_patch(Polygon(wedge, closed=True, fc="red", alpha=0.07, ec="red", lw=0.6))
    ax.set_aspect("equal")
    lo = np.minimum(path[:, :2].min(0), pose.p[0, :2] - rr) - 1
    hi = np.maximum(path[:, :2].max(0), pose.p[0, :2] + rr) + 1
    span = hi - lo
    if span[0] > 80:  # long streets: zoom on the frame
        lo[0], hi[0] = pose.p[0, 0] - 30, pose.p[0, 0] + 30
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7)
    fig.colorbar(im, ax=ax, fraction=0.03, label="RCS (dBsm)")
    ax.set_title(title or f"{scene.kind}/{scene.layout}, {traj.kind} — t = {t_frame:.2f} s", fontsize=10)

    iq = decode_iiqq(iq_int16, radar.iq_shape)
    rd = range_doppler_power(iq, radar, SpectrumConfig(range_window=True, doppler_window=True))
    db = 10 * np.log10(rd + 1e-3)
    dop = doppler_bins_mps(radar)
    rng_m = range_bins_m(radar)
    vmax = radar.max_velocity_mps
    ax2.imshow(db.T, origin="lower", aspect="auto", cmap="inferno", vmin=np.percentile(db, 30), vmax=db.max(),
               extent=(dop[0], dop[-1] + radar.velocity_resolution_mps, 0, rng_m[-1] + radar.range_resolution_m))
    speed = float(np.linalg.norm(pose.v[0]))
    for s in (-speed, speed):
        w = (s + vmax) % (2 * vmax) - vmax
        ax2.axvline(w, color="cyan", lw=0.8, ls="--")
    for idx, sym, col in marks.values():
        if idx.size:
            w = (rate[idx] + vmax) % (2 * vmax) - vmax
            ax2.scatter(w, r_mid[idx], s=26, marker=sym, c="none" if sym == "o" else col,
                        edgecolors=col if sym == "o" else None, lw=0.9)
    ax2.set_xlabel("radial velocity (m/s)")
    ax2.set_ylabel("range (m)")
    ax2.set_title(f"range–Doppler (dB), |v| = {speed:.2f} m/s, v_max = {vmax:.2f} m/s (dashed: ±|v| wrapped;\n"
                  f"x: multipath ghosts, o: through-wall returns)", fontsize=9)
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def preview_trace(out_png: str | Path, suite, *, split: str = "train", index: int = 0, seed: int = 0,
                  duration_s: float | None = None, t_frame: float | None = None) -> Path:
    """Preview the trace that :func:`unrio.sim.suites.simulate_trace` would write with these arguments."""
    cfg, scene, traj, info = build_trace_world(suite, split=split, index=index, seed=seed, duration_s=duration_s)
    title = (f"{cfg.name} {split}#{index}: {scene.kind}/{scene.layout}, {info['trajectory_kind']}"
             f"{', dynamic' if info['dynamic'] else ''}")
    return preview_png(out_png, scene, traj, preset(cfg.radar_preset), cfg.T_body_radar(), t_frame=t_frame,
                       sim=cfg.radar_sim, seed=seed, title=title,
                       physics=trace_physics(cfg, split=split, index=index, seed=seed))
