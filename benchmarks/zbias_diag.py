"""The forward v_z bias of the refined read-out: cause per trace, and the online pitch calibration replayed (issue #12, H14).

    .venv/bin/python benchmarks/eval_velocity.py --data data/heldout --split val --stride 2 \\
        --suites indoor-forward indoor-lateral indoor-dynamic outdoor-fast \\
        --methods unrio-velocity:refined unrio-velocity --out runs/h14/val-all --fresh
    .venv/bin/python benchmarks/zbias_diag.py runs/h14/val-all [--method unrio-velocity:refined] [--json OUT]

Reads ``eval_velocity``'s per-(trace, method) records (``OUT/raw``; the traces are re-opened for the truth and the
IMU). Per trace, over the moving frames the refiner answered ``refined`` (|v| ≥ 0.2 m/s):

* ``b``: the row phase offset the simulator drew for the trace (the monopulse sine offset of its fixed per-channel
  phase errors, ``refine_diag.row_offset``: recoverable from the trace's seed and ``_sim/sim.json``);
* the measured ``v_z`` bias of the refined answers and of the raw network head (``unrio-velocity``: is the bias the
  prior's?), and the measured pitch ``p`` (LS slope of ``v_z − v_z,true`` on ``v_x`` through 0);
* the prediction ``b·v̄_x`` (the pitch ``δv_z ≈ b·v_x·⟨1/u_x⟩`` up to the fusion's share, ``refine._offset_covariance``)
  and, pooled over traces, the correlation of ``p`` with ``b`` and its fitted gain;
* the IMU reference of :class:`unrio.velocity.pitch_calib.PitchCalibration` against the truth (its ``v_z`` RMSE), and
  the calibration's final ``p̂`` against the measured ``p``.

Then the calibration replayed causally over the records (a frame is corrected with the fit of the frames before it;
the IMU between the evaluated frames fed as ``eval_velocity`` feeds the IMU track) and the per-suite RMSE / bias /
≤1σ / ≤2σ before → after. The calibration sits downstream of the refiner (it never changes the refiner's input or
the IMU track's), so the replay is what the front end with it would answer.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

SUITES = ("indoor-forward", "indoor-lateral", "indoor-dynamic", "outdoor-fast")
MOVING_MPS = 0.2


def _row_offset():
    """``row_offset(meta)`` of benchmarks/refine_diag.py (one definition of the simulated trace's ``b``)."""
    spec = importlib.util.spec_from_file_location("refine_diag", Path(__file__).with_name("refine_diag.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.row_offset


def load_records(run: Path, method: str) -> list[dict]:
    """Per trace of ``run/eval_velocity.json``: its path and the raw records of ``method`` and the raw head."""
    table = json.loads((run / "eval_velocity.json").read_text())
    out = []
    for tr in table["traces"]:
        name = Path(tr).name
        rec = {}
        for m in (method, method.split(":")[0]):
            # refined records of the IMU-track run (``__imu``) first, as eval_velocity's default
            hits = sorted((run / "raw").glob(f"{name}__{m.replace(':', '_')}__s*.json"),
                          key=lambda h: not h.name.endswith("__imu.json"))
            if hits:
                rec[m] = json.loads(hits[0].read_text())
                rec["stride"] = int(hits[0].name.split("__s")[1].split("_")[0].split(".")[0])
        if method in rec:
            out.append({"trace": tr, **rec})
    return out


def replay(trace, frames, rec: dict, settings=None) -> tuple[np.ndarray, np.ndarray, dict]:
    """The calibration over one trace's answers: corrected ``v (N, 3)``, ``cov (N, 3, 3)`` and a summary."""
    from unrio.datasets.sync import imu_between
    from unrio.runner.frontends import default_imu_preset
    from unrio.velocity.pitch_calib import PitchCalibration

    imu_all = trace.imu()
    cal = PitchCalibration(trace.T_body_radar, default_imu_preset(trace), settings)
    v = np.asarray(rec["v"], float)
    cov = np.asarray(rec["cov"], float)
    vo, co = v.copy(), cov.copy()
    key = "trace"
    t_prev = None
    zref = np.full(len(frames), np.nan)
    for j, (f, _) in enumerate(frames):
        t = float(trace.radar_t_s[f])
        cal.feed(t, key, imu_between(imu_all, t - 0.25 if t_prev is None else t_prev, t)[0])
        t_prev = t
        if not np.isfinite(v[j]).all():
            continue
        vo[j], co[j] = cal.apply(t, key, v[j], cov[j], rec["reasons"][j])
        zref[j] = np.nan if cal.z_ref is None else cal.z_ref
    p, sp = cal.pitch()
    return vo, co, {"p_hat": p, "p_sigma": sp, "active": cal.active, "counts": dict(cal.counts), "z_ref": zref}


def metrics(e: np.ndarray, sig: np.ndarray) -> dict:
    return {"rmse": np.sqrt(np.mean(e ** 2, 0)), "bias": e.mean(0), "c1": np.mean(np.abs(e) <= sig, 0),
            "c2": np.mean(np.abs(e) <= 2 * sig, 0), "n": len(e)}


def fmt(a, p=3) -> str:
    return " / ".join(f"{x:.{p}f}" for x in a)


def main() -> None:
    from unrio.datasets.registry import open_trace

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="eval_velocity --out folders")
    ap.add_argument("--method", default="unrio-velocity:refined")
    ap.add_argument("--json", type=Path, help="write the per-trace rows and the tables here")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="PitchCalibSettings fields for the replay (default: the module's)")
    args = ap.parse_args()
    from dataclasses import fields

    from unrio.velocity.pitch_calib import PitchCalibSettings

    kinds = {f.name: f.type for f in fields(PitchCalibSettings)}
    over = {}
    for item in args.set:
        k, _, val = item.partition("=")
        if k not in kinds:
            raise SystemExit(f"--set: field '{k}': expected one of {sorted(kinds)}")
        over[k] = int(val) if kinds[k] in (int, "int") else float(val)
    settings = PitchCalibSettings(**over)
    row_offset = _row_offset()
    rows, pooled = [], {}
    for run in args.runs:
        for rec in load_records(run, args.method):
            path = Path(rec["trace"])
            tr = open_trace(path)
            gt = tr.ground_truth()
            frames = [(int(f), k) for k, f in enumerate(gt.frame_index) if tr.valid[f]][::rec["stride"]]
            v_gt = np.stack([gt.v_radar[k] for _, k in frames])
            meta = json.loads((path / "_sim" / "sim.json").read_text())
            r = rec[args.method]
            v, cov = np.asarray(r["v"], float), np.asarray(r["cov"], float)
            why = np.asarray(r["reasons"])
            vo, co, cal = replay(tr, frames, r, settings)
            mov = (np.linalg.norm(v_gt, axis=1) >= MOVING_MPS) & (why == "refined") & np.isfinite(v).all(1)
            b = row_offset(meta)
            e = v - v_gt
            raw = rec.get(args.method.split(":")[0])
            e_raw = (np.asarray(raw["v"], float) - v_gt) if raw else np.full_like(e, np.nan)
            vx = v_gt[mov, 0]
            p_meas = float(vx @ e[mov, 2] / (vx @ vx)) if mov.sum() >= 3 else float("nan")
            zr = cal["z_ref"]
            okz = np.isfinite(zr) & (np.linalg.norm(v_gt, axis=1) >= MOVING_MPS)
            suite = meta["suite"]
            row = {"trace": path.name, "suite": suite, "split": meta["split"], "b": b, "n": int(mov.sum()),
                   "vx_mean": float(vx.mean()) if mov.any() else float("nan"),
                   "vy_mean_abs": float(np.abs(v_gt[mov, 1]).mean()) if mov.any() else float("nan"),
                   "bias_z": float(e[mov, 2].mean()) if mov.any() else float("nan"),
                   "bias_z_raw": float(np.nanmean(e_raw[mov, 2])) if mov.any() else float("nan"),
                   "p_meas": p_meas, "pred": b * (float(vx.mean()) if mov.any() else float("nan")),
                   "zref_rmse": float(np.sqrt(np.mean((zr[okz] - v_gt[okz, 2]) ** 2))) if okz.any() else float("nan"),
                   "p_hat": cal["p_hat"], "p_sigma": cal["p_sigma"], "active": cal["active"],
                   "counts": cal["counts"],
                   "bias_z_after": float((vo - v_gt)[mov, 2].mean()) if mov.any() else float("nan")}
            rows.append(row)
            ok = np.isfinite(v).all(1)
            for tag, vv, cc in (("before", v, cov), ("after", vo, co)):
                sig = np.sqrt(np.clip(np.diagonal(cc[ok], axis1=1, axis2=2), 1e-12, None))
                pooled.setdefault((meta["split"], suite, tag), []).append((vv[ok] - v_gt[ok], sig))
    print("| trace | b | frames | v̄_x | b·v̄_x | bias z refined | bias z raw head | p measured | p̂ (IMU) ± σ | "
          "z_ref RMSE | bias z after |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['trace']} | {r['b']:+.4f} | {r['n']} | {r['vx_mean']:.2f} | {r['pred']:+.4f} | "
              f"{r['bias_z']:+.4f} | {r['bias_z_raw']:+.4f} | {r['p_meas']:+.4f} | "
              f"{r['p_hat']:+.4f} ± {r['p_sigma']:.4f}{'' if r['active'] else ' (off)'} | {r['zref_rmse']:.4f} | "
              f"{r['bias_z_after']:+.4f} |")
    fwd = [r for r in rows if r["n"] >= 10 and r["vx_mean"] > 0.3 and np.isfinite(r["p_meas"])]
    if len(fwd) >= 3:
        bb, pp = np.array([r["b"] for r in fwd]), np.array([r["p_meas"] for r in fwd])
        ph = np.array([r["p_hat"] for r in fwd])
        print(f"\ntraces with v̄_x > 0.3 m/s ({len(fwd)}): corr(b, p measured) = {np.corrcoef(bb, pp)[0, 1]:+.3f}, "
              f"gain p/b = {float(bb @ pp / (bb @ bb)):+.3f}; corr(p̂, p measured) = {np.corrcoef(ph, pp)[0, 1]:+.3f}, "
              f"RMS(p̂ − p) = {float(np.sqrt(np.mean((ph - pp) ** 2))):.4f} vs RMS(p) = {float(np.sqrt(np.mean(pp ** 2))):.4f}")
    print("\n| split | suite | frames | RMSE x / y / z before → after | bias x / y / z before → after | "
          "≤1σ z before → after | ≤2σ z before → after |")
    print("|---|---|---|---|---|---|---|")
    tables = {}
    for split in sorted({k[0] for k in pooled}):
        for suite in SUITES:
            if (split, suite, "before") not in pooled:
                continue
            mm = {}
            for tag in ("before", "after"):
                e = np.concatenate([a for a, _ in pooled[(split, suite, tag)]])
                s = np.concatenate([b for _, b in pooled[(split, suite, tag)]])
                mm[tag] = metrics(e, s)
            a, z = mm["before"], mm["after"]
            print(f"| {split} | {suite} | {a['n']} | {fmt(a['rmse'])} → {fmt(z['rmse'])} | {fmt(a['bias'])} → "
                  f"{fmt(z['bias'])} | {a['c1'][2]:.2f} → {z['c1'][2]:.2f} | {a['c2'][2]:.2f} → {z['c2'][2]:.2f} |")
            tables[f"{split}/{suite}"] = {t: {k: np.asarray(x).tolist() for k, x in m.items()} for t, m in mm.items()}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rows": rows, "tables": tables}, indent=1, default=float))


if __name__ == "__main__":
    main()
