"""Realism report: the same statistics on real recordings and on freshly simulated test traces.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_realism.py [--out benchmarks/RESULTS_realism.md]
        [--traces 3] [--duration 10] [--work DIR]

Real side (``../shared/realdata``): OpenRadar raw frames (``doppler_example_1.npy``: 2 TX × 4 RX, radar at
rest, one mover; ``simple_frame_1.npy``: one RX) for the spectrum statistics, the RIO IWR6843AOP bag (through
:class:`unrio.datasets.rosbag.RosbagTrace`) for the point-cloud statistics. Simulated side: ``--traces``
test-split traces each of ``indoor-forward`` and ``indoor-lateral`` (``simulate_trace``, per-trace randomised
physics, 2 s static start), read back through the trace reader; static frames (first 2 s) for CNR / floor,
moving frames for CFAR points, outliers and the CFAR/RANSAC velocity error. Every statistic is computed by
:mod:`realism_stats` (one implementation for both sides). Figures: ``docs/realism-*.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import realism_stats as rs  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NOTES_MARKER = "<!-- notes: kept by bench_realism.py -->"


def real_stats() -> dict:
    """The real-data side (also what tests/sim/test_realism.py pins against realism.md)."""
    out: dict = {}
    iq = rs.openradar_frame(rs.REALDATA / "OpenRadar" / "doppler_example_1.npy")
    iq1 = rs.openradar_frame(rs.REALDATA / "OpenRadar" / "simple_frame_1.npy")
    p_raw, p_proc = rs.range_doppler_map(iq, False), rs.range_doppler_map(iq, True)
    out["cnr_db"], out["cnr_p90_db"] = rs.static_cnr_db(p_raw)
    out["peak_median_db"] = rs.peak_to_median_db(p_raw)
    out["floor_slope_db"] = (rs.floor_slope_db(p_proc), rs.floor_slope_db(rs.range_doppler_map(iq1, True)))
    out["cnr_db_simple_frame"] = rs.static_cnr_db(rs.range_doppler_map(iq1, False))[0]
    out["channel_phase_deg"], out["channel_amp_db"] = rs.channel_error(iq.reshape(128, 2, 4, 128),
                                                                       rs.OPENRADAR_CONFIG)
    clouds, _ = rs.rio_bag_points()
    v = rs.ransac_velocities(clouds)
    out["points"] = rs.point_stats(clouds, v)
    out["n_scans"] = len(clouds)
    out["_clouds"], out["_v"] = clouds, v
    out["_maps"] = (p_proc, iq)
    return out


def simulate(work: Path, n_traces: int, duration_s: float) -> list[Path]:
    from unrio.sim.suites import simulate_trace, trace_name

    paths = []
    for suite in ("indoor-forward", "indoor-lateral"):
        for i in range(n_traces):
            p = work / suite / "test" / trace_name(suite, "test", i)
            if not (p / "_sim" / "complete.json").is_file():
                p = simulate_trace(work, suite, split="test", index=i, seed=0, duration_s=duration_s,
                                   radar_rate_divider=2, force=True)
            paths.append(p)
    return paths


def sim_stats(paths: list[Path]) -> dict:
    from unrio.datasets.registry import open_trace
    from unrio.radar.cfar import CfarConfig, PointCloudExtractor
    from unrio.velocity.measurement import VelocityMeasurement
    from unrio.velocity.pointcloud import CfarVelocityEstimator

    cnr, slope, chans, kept, clouds, v_true, est_v, est_t = [], [], [], [], [], [], [], []
    n_aliased = 0
    per_trace = []
    maps = None
    for path in paths:
        tr = open_trace(path)
        meta = json.loads((path / "_sim" / "sim.json").read_text())
        rc = tr.radar
        v_r = np.fromfile(path / "_sim" / "v_radar", dtype="<f8").reshape(-1, 3)
        ts = tr.radar_t_s
        ext = PointCloudExtractor(rc)
        ext_ng = PointCloudExtractor(rc, CfarConfig(peak_grouping=False))
        est = CfarVelocityEstimator(rc)
        n0 = len(clouds)
        for i, t in enumerate(ts):
            iq = tr.iq(i)
            speed = float(np.linalg.norm(v_r[i]))
            if t < meta["stationary_s"] - 0.1:
                p_raw, p_proc = rs.range_doppler_map(iq, False), rs.range_doppler_map(iq, True)
                cnr.append(rs.static_cnr_db(p_raw)[0])
                slope.append(rs.floor_slope_db(p_proc))
                continue
            if speed < 0.1 or speed >= rc.max_velocity_mps:  # moving, not aliased (TDM/AoA break down above)
                n_aliased += speed >= rc.max_velocity_mps
                continue
            clouds.append(ext(float(t), iq))
            v_true.append(v_r[i])
            ext_ng(float(t), iq)
            kept.append(ext_ng.last.n_detections / ext_ng.last.n_bins)
            chans.append(rs.channel_error(iq, rc))
            m = est(float(t), iq)
            est_v.append(np.asarray(m.v_radar) if isinstance(m, VelocityMeasurement) else None)
            est_t.append(v_r[i])
            if maps is None and meta["suite"] == "indoor-forward" and 0.5 < speed < 1.1:
                maps = (rs.range_doppler_map(iq, True), iq, rc, float(t), v_r[i])
        st = rs.point_stats(clouds[n0:], v_true[n0:], rc.max_velocity_mps)
        per_trace.append({"trace": path.name, "layout": meta["scene_layout"], "frames": st.n_frames,
                          "speed": float(np.mean(np.linalg.norm(v_true[n0:], axis=1))) if st.n_frames else 0.0,
                          "points": st.points_per_frame, "outliers": st.outlier_share,
                          "ghosts": meta.get("mean_frame_ghosts", 0.0),
                          "through_wall": meta.get("mean_frame_through_wall", 0.0),
                          "noise": meta["physics"]["noise_std_counts"]})
    verr, n_v = rs.velocity_errors(est_v, est_t)
    v_max = tr.radar.max_velocity_mps  # one preset (iq1m-indoor) for both suites
    ch = np.median(np.array(chans), axis=0)
    return {"cnr_db": float(np.median(cnr)), "cnr_p90_db": float(np.percentile(cnr, 90)),
            "floor_slope_db": float(np.median(slope)), "channel_phase_deg": float(ch[0]),
            "channel_amp_db": float(ch[1]), "kept_share": float(np.mean(kept)),
            "points": rs.point_stats(clouds, v_true, v_max), "velocity_rms": verr, "n_velocity": n_v,
            "n_velocity_frames": len(est_t), "n_aliased": int(n_aliased), "per_trace": per_trace, "_clouds": clouds, "_v": v_true,
            "_maps": maps}


def sidebands() -> dict[float, float]:
    """Worst Doppler sideband (> 3 bins from the target Doppler, target range bin ± 3) re peak, dB, of one
    moving point target at 5 m after Hann windows (iq1m-indoor)."""
    from unrio.radar.config import preset
    from unrio.radar.spectrum import SpectrumConfig, range_doppler
    from unrio.sim.radar import beat_signal, chirp_times

    cfg = preset("iq1m-indoor")
    out = {}
    for v in (0.5, 1.5, 3.0):
        tc = chirp_times(cfg, -0.5 * cfg.chirp_loops * cfg.chirp_period_s)
        iq = beat_signal(cfg, (5.0 + v * tc)[..., None], np.array([[1.0, 0.0, 0.0]]), np.array([1000.0]))
        spec = SpectrumConfig(dc_removal=False, range_window=True, doppler_window=True)
        p = (np.abs(range_doppler(iq, cfg, spec)) ** 2).sum(axis=(1, 2))
        d, k = np.unravel_index(int(np.argmax(p)), p.shape)
        n = p.shape[0]
        dd = np.abs(((np.arange(n) - d + n // 2) % n) - n // 2)
        out[v] = float(10 * np.log10(p[:, k - 3:k + 4][dd > 3].max() / p.max()))
    return out


def figures(real: dict, sim: dict, docs: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from unrio.radar.spectrum import doppler_bins_mps

    names = []
    # range–Doppler maps, dB re each map's median floor, one colour scale
    p_real, _ = real["_maps"]
    p_sim, iq_sim, rc, t_sim, v_sim = sim["_maps"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for a, p, title, dr, dv in (
            (ax[0], p_real, "real: OpenRadar doppler_example_1 (at rest, one mover)",
             rs.OPENRADAR_CONFIG.range_resolution_m, rs.OPENRADAR_CONFIG.velocity_resolution_mps),
            (ax[1], p_sim, f"sim: indoor-forward test, |v| = {np.linalg.norm(v_sim):.2f} m/s",
             rc.range_resolution_m, rc.velocity_resolution_mps)):
        db = 10 * np.log10(p / np.median(rs.noise_floor(p)))
        n_d, n_r = p.shape
        im = a.imshow(db, aspect="auto", origin="lower", vmin=-5, vmax=45, cmap="viridis",
                      extent=(0, n_r * dr, -n_d / 2 * dv, n_d / 2 * dv))
        a.set_xlabel("range (m)")
        a.set_ylabel("radial velocity (m/s)")
        a.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, label="dB re median noise floor")
    fig.savefig(docs / "realism-rd-maps.png", dpi=110)
    plt.close(fig)
    names.append("realism-rd-maps.png")
    # azimuth spectra of the moving frame: mean over range of the angle-FFT power (8-element rows)
    fig, ax = plt.subplots(figsize=(6.5, 3.6), constrained_layout=True)
    _, iq_real = real["_maps"]
    for label, x, grid in (("real (8-element ULA)", np.asarray(iq_real).reshape(128, 8, 128), None),
                           ("sim (lower 8-element row)", iq_sim, rc)):
        if grid is not None:
            row, col, _, n_cols = rc.antenna.grid_indices
            va = np.zeros((x.shape[0], n_cols, x.shape[-1]), np.complex64)
            lower = row == row.max()
            va[:, col[lower]] = x[:, lower]
            x = va
        xx = x - x.mean(axis=0, keepdims=True)
        X = np.fft.fft(np.fft.fft(xx, axis=-1), axis=0)  # (doppler, channel, range)
        A = np.fft.fftshift(np.fft.fft(X, n=64, axis=1), axes=1)
        spec = (np.abs(A) ** 2).sum(axis=(0, 2))
        s = 2 * (np.arange(64) - 32) / 64
        ax.plot(np.degrees(np.arcsin(np.clip(s, -1, 1))), 10 * np.log10(spec / spec.max()), label=label)
    ax.set_xlabel("azimuth (°, bins uniform in sine)")
    ax.set_ylabel("power (dB re max)")
    ax.set_ylim(-40, 1)
    ax.legend(fontsize=8)
    ax.set_title("angle spectrum, moving returns (DC removed), summed over range and Doppler", fontsize=9)
    fig.savefig(docs / "realism-angle-spectra.png", dpi=110)
    plt.close(fig)
    names.append("realism-angle-spectra.png")
    # point-cloud histograms: |azimuth|, range, Doppler residual
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
    for label, clouds, vs in (("real (RIO bag)", real["_clouds"], real["_v"]),
                              ("sim (CFAR on IQ)", sim["_clouds"], sim["_v"])):
        az, rr, res = [], [], []
        for pts, v in zip(clouds, vs, strict=True):
            if v is None or len(pts.doppler) == 0:
                continue
            r = np.linalg.norm(pts.xyz, axis=1)
            u = pts.xyz / r[:, None]
            a_deg = np.degrees(np.arctan2(u[:, 1], u[:, 0]))
            g = (np.abs(a_deg) <= 60) & (np.abs(np.degrees(np.arcsin(np.clip(u[:, 2], -1, 1)))) <= 30)
            az.append(np.abs(a_deg[g]))
            rr.append(r[g])
            res.append(pts.doppler[g] + u[g] @ np.asarray(v))
        kw = {"histtype": "step", "density": True, "label": label}
        ax[0].hist(np.concatenate(az), bins=np.arange(0, 62, 3), **kw)
        ax[1].hist(np.concatenate(rr), bins=np.arange(0, 20, 0.5), **kw)
        ax[2].hist(np.clip(np.concatenate(res), -1, 1), bins=np.linspace(-1, 1, 81), log=True, **kw)
    ax[0].set_xlabel("|azimuth| (°)")
    ax[1].set_xlabel("range (m)")
    ax[2].set_xlabel("Doppler − static-world Doppler (m/s)")
    ax[2].axvline(-0.15, color="k", lw=0.5)
    ax[2].axvline(0.15, color="k", lw=0.5)
    ax[0].legend(fontsize=8)
    fig.savefig(docs / "realism-points.png", dpi=110)
    plt.close(fig)
    names.append("realism-points.png")
    _ = doppler_bins_mps
    return names


def pc_rpe(work: Path, n: int, duration_s: float) -> list[dict]:
    """The point-cloud baseline (``pc``: CFAR + RANSAC/LSQ + pose graph) on ``n`` regenerated test traces each
    of indoor-forward / indoor-lateral / indoor-mixed (a check next to the paper's real 0.34–1.91 m, not a
    tuning target): RPE over 10 m (m; 2-D mode for planar traces, 3-D for the others) and the velocity RMSE."""
    from unrio.cli.run import cli_overrides
    from unrio.eval.runs import run_and_evaluate
    from unrio.runner.config import load_run_config
    from unrio.sim.suites import simulate_trace, trace_name

    cfgs = {m: load_run_config(None, cli_overrides(methods=["pc"], mode=m, seed=0, threads=1)) for m in ("2d", "3d")}
    rows = []
    for suite in ("indoor-forward", "indoor-lateral", "indoor-mixed"):
        for i in range(n):
            p = work / suite / "test" / trace_name(suite, "test", i)
            if not (p / "_sim" / "complete.json").is_file():
                p = simulate_trace(work, suite, split="test", index=i, seed=0, duration_s=duration_s, force=True)
            mode = "2d" if json.loads((p / "_sim" / "sim.json").read_text())["planar"] else "3d"
            ev = run_and_evaluate(p, cfgs[mode], progress=False)
            m = ev.metrics["pc"]
            d2 = m.get(mode) or {}
            rows.append({"trace": f"{p.name} ({mode})", "status": ev.status("pc"),
                         "rpe_m": d2.get("rpe_rmse_m", float("nan")),
                         "ape_m": d2.get("ape_rmse_m", float("nan")), "length_m": m.get("distance_m") or 0.0,
                         "vel_rmse": float((m.get("velocity") or {}).get("rmse_norm", float("nan")))})
            print(rows[-1], flush=True)
    return rows


def _fmt(x: float, nd: int = 1) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


def report(real: dict, sim: dict, sb: dict, figs: list[str], args, elapsed_s: float) -> str:
    rp, sp_ = real["points"], sim["points"]

    def inside(x, lo, hi):
        return "✓" if np.isfinite(x) and lo <= x <= hi else "✗"

    rows = [
        ("static-scene CNR, median over range (dB)", _fmt(real["cnr_db"]), _fmt(sim["cnr_db"]), "30–36",
         inside(sim["cnr_db"], 30, 36)),
        ("static-scene CNR, p90 (dB)", _fmt(real["cnr_p90_db"]), _fmt(sim["cnr_p90_db"]), "—", ""),
        ("noise floor, far − near (dB)", f"{real['floor_slope_db'][0]:.1f} … {real['floor_slope_db'][1]:.1f}",
         _fmt(sim["floor_slope_db"]), "1–3", inside(sim["floor_slope_db"], 1, 3)),
        ("Doppler sidebands, moving point target 0.5 / 1.5 / 3 m/s (dB re peak)", "—",
         " / ".join(f"{sb[v]:.1f}" for v in sorted(sb)), "≤ −45", inside(-max(sb.values()), 45, 1e9)),
        ("channel error: phase (°)", _fmt(real["channel_phase_deg"]), _fmt(sim["channel_phase_deg"]),
         "±25 % of real", inside(sim["channel_phase_deg"], 0.75 * real["channel_phase_deg"],
                                 1.25 * real["channel_phase_deg"])),
        ("channel error: amplitude (dB)", _fmt(real["channel_amp_db"], 2), _fmt(sim["channel_amp_db"], 2),
         "±25 % of real", inside(sim["channel_amp_db"], 0.75 * real["channel_amp_db"],
                                 1.25 * real["channel_amp_db"])),
        ("CFAR points per frame (grouping on)", f"{rp.points_per_frame:.1f} (bag; paper ~100)",
         _fmt(sp_.points_per_frame), "40–120", inside(sp_.points_per_frame, 40, 120)),
        ("range–Doppler bins kept, CASO 10 dB, no grouping (%)", "1.8 (paper)", _fmt(100 * sim["kept_share"], 2),
         "1–4", inside(100 * sim["kept_share"], 1, 4)),
        ("static-world outlier share, no movers (%)", _fmt(100 * rp.outlier_share, 2),
         _fmt(100 * sp_.outlier_share, 2), "2–8", inside(100 * sp_.outlier_share, 2, 8)),
        ("outlier share beyond 5 m ÷ below 2 m", _fmt(rp.far_near_ratio, 2), _fmt(sp_.far_near_ratio, 2), "≥ 2",
         inside(sp_.far_near_ratio, 2, 1e9)),
        ("median |azimuth| of points (°)", _fmt(rp.az_median_deg), _fmt(sp_.az_median_deg), "±25 % of real",
         inside(sp_.az_median_deg, 0.75 * rp.az_median_deg, 1.25 * rp.az_median_deg)),
        ("share of points within ±30°", _fmt(rp.az_share[1], 2), _fmt(sp_.az_share[1], 2), "±25 % of real",
         inside(sp_.az_share[1], 0.75 * rp.az_share[1], 1.25 * rp.az_share[1])),
        ("CFAR/RANSAC velocity RMS error x / y / z (m/s), moving non-aliased", "REVE: 0.027 / 0.058 / 0.083",
         " / ".join(f"{e:.3f}" for e in sim["velocity_rms"]), "0.02–0.08 per axis",
         inside(float(np.min(sim["velocity_rms"])), 0.02, 0.08) if np.all(sim["velocity_rms"] <= 0.08) else "✗"),
    ]
    lines = [
        "## Simulator realism (`benchmarks/bench_realism.py`)",
        "",
        f"Command: `OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_realism.py --traces {args.traces} "
        f"--duration {args.duration:g}` ({elapsed_s / 60:.1f} min on the shared 2-core machine). Every number in "
        "both columns is computed by `benchmarks/realism_stats.py` (one implementation, definitions in its "
        "docstring and in `../shared/notes/realism.md`). Real: OpenRadar `doppler_example_1.npy` (spectrum "
        "statistics; floor slope also on `simple_frame_1.npy`), the RIO IWR6843AOP bag "
        f"({real['n_scans']} scans, {rp.n_frames} moving, static Doppler from the RANSAC/LSQ fit) for points. "
        f"Simulated: {args.traces} fresh `indoor-forward` + {args.traces} `indoor-lateral` test traces "
        f"({args.duration:g} s, every 2nd frame, per-trace randomised physics), static frames of the 2 s start for "
        f"CNR / floor, {sp_.n_frames} moving frames below v_max for points, channel error and velocity (static Doppler "
        f"from the true radar velocity; {sim['n_aliased']} frames above v_max left out), {sim['n_velocity']} of "
        f"{sim['n_velocity_frames']} with a CFAR/RANSAC estimate.",
        "",
        "| statistic | real | sim | target | met |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} | {d} | {e} |" for a, b, c, d, e in rows]
    lines += [
        "",
        f"Outlier share by range (< 2 / 2–4 / 4–6 / 6–9 / > 9 m, %): real "
        f"{' / '.join(_fmt(100 * x) for x in rp.outlier_by_range)}; sim "
        f"{' / '.join(_fmt(100 * x) for x in sp_.outlier_by_range)}. By |azimuth| (0–15 / 15–30 / 30–45 / 45–60°): "
        f"real {' / '.join(_fmt(100 * x) for x in rp.outlier_by_az)}; sim "
        f"{' / '.join(_fmt(100 * x) for x in sp_.outlier_by_az)}. Share within ±15 / 30 / 45°: real "
        f"{' / '.join(_fmt(x, 2) for x in rp.az_share)}; sim {' / '.join(_fmt(x, 2) for x in sp_.az_share)}. "
        f"Raw range–Doppler peak / median, real: {real['peak_median_db']:.1f} dB.",
        "",
        "Per simulated trace (moving frames):",
        "",
        "| trace | layout | frames | mean speed (m/s) | points/frame | outliers (%) | ghost paths / through-wall "
        "returns per frame | noise σ (counts) |",
        "|---|---|---:|---:|---:|---:|---|---:|",
    ]
    lines += [f"| {t['trace']} | {t['layout']} | {t['frames']} | {t['speed']:.2f} | {t['points']:.1f} | "
              f"{100 * t['outliers']:.2f} | {t['ghosts']:.0f} / {t['through_wall']:.0f} | {t['noise']:.1f} |"
              for t in sim["per_trace"]]
    lines += ["", "Figures: " + ", ".join(f"`docs/{f}`" for f in figs) + "."]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="write the Markdown section here (default: print)")
    ap.add_argument("--traces", type=int, default=3, help="test traces per suite (indoor-forward, indoor-lateral)")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--work", type=Path, default=None, help="keep the simulated traces here (default: temp)")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs")
    ap.add_argument("--rpe", type=int, default=0, metavar="N",
                    help="only the PC-baseline RPE check on N test traces per indoor suite (24 s each)")
    args = ap.parse_args()
    t0 = time.time()
    if args.rpe:
        with tempfile.TemporaryDirectory() as tmp:
            rows = pc_rpe(args.work or Path(tmp), args.rpe, 24.0)
        ok = [r for r in rows if r["status"] == "ok" and np.isfinite(r["rpe_m"])]
        print("| trace | path (m) | PC RPE(10 m) (m) | APE (m) | velocity RMSE norm (m/s) | status |\n|---|---:|---:|---:|---:|---|")
        for r in rows:
            print(f"| {r['trace']} | {r['length_m']:.1f} | {r['rpe_m']:.3f} | {r['ape_m']:.3f} | "
                  f"{r['vel_rmse']:.3f} | {r['status']} |")
        if ok:
            print(f"median RPE(10 m) {np.median([r['rpe_m'] for r in ok]):.3f} m over {len(ok)} traces "
                  f"({time.time() - t0:.0f} s)")
        return
    real = real_stats()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        sim = sim_stats(simulate(work, args.traces, args.duration))
    sb = sidebands()
    figs = figures(real, sim, args.docs)
    text = report(real, sim, sb, figs, args, time.time() - t0)
    print(text)
    print(f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, load average {os.getloadavg()[0]:.1f}")
    if args.out:  # hand-written notes below the marker survive a rerun
        old = args.out.read_text() if args.out.is_file() else ""
        keep = old[old.index(NOTES_MARKER):] if NOTES_MARKER in old else ""
        args.out.write_text(text + ("\n" + keep if keep else ""))


if __name__ == "__main__":
    main()
