"""Velocity accuracy and calibration of the learned front ends vs the CFAR/RANSAC baseline on HELD-OUT
simulated scenes (the test split of every suite: scene seeds disjoint from every training split by
construction, see ``unrio.sim.suites.scene_seed`` and ``unrio.sim.stream``).

    .venv/bin/python benchmarks/eval_velocity.py --data data/sim --out runs/eval_velocity [--weights-dir DIR] \
        [--generate 2 --duration 10 --divider 4] [--split val] [--methods unrio-velocity unrio-velocity:refined …]

For every test trace (``<data>/<suite>/test/*``; ``--generate N`` first simulates the missing ones, traces
0…N−1 of the test split) and method it runs the estimator on every frame with ground truth and reports, per
axis, RMSE and bias (mean error, m/s) over the frames the method answered, the share answered, and for the
methods with a covariance: the share of errors within 1σ / 2σ and the mean Gaussian NLL of the per-frame σ
against a constant per-axis σ fitted on training data (stored in the checkpoint after stage 3)
(:func:`unrio.model.training.velocity_metrics`). Prints markdown tables and writes ``<out>/eval_velocity.json``.
``<method>:refined`` evaluates that network method's spectrally refined read-out (:mod:`unrio.velocity.refine`)
on the same pass, with the refinement's and the network pass's ms/frame, the refiner's answers (refined / at
rest / prior kept) and the robust covariance-scale fit that ``--split val`` is for
(``unrio.velocity.network.REFINE_COV_SCALE``). Note: the plain ``unrio-velocity`` etc. here are the RAW
read-outs (``predict``), whatever the methods table's default read-out is.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

GROUPS = {  # table row → suites
    "forward (indoor)": ["indoor-forward"],
    "lateral (indoor)": ["indoor-lateral"],
    "fast, aliased (outdoor)": ["outdoor-fast"],
    "forward (outdoor)": ["outdoor-forward"],
    "dynamic (indoor)": ["indoor-dynamic"],
    "coloradar handheld": ["coloradar-handheld"],
    "coloradar longboard": ["coloradar-longboard"],
}
METHODS = ("unrio-velocity", "unrio-doppler", "unrio-doppler-unc", "grt", "cfar-ransac")
#: refined read-outs (unrio.velocity.refine) evaluated side by side with the raw read-out of the same pass
REFINED = tuple(f"{m}:refined" for m in METHODS[:3])


def nll(err: np.ndarray, sigma: np.ndarray) -> float:
    return float(np.mean(0.5 * (err / sigma) ** 2 + np.log(sigma) + 0.5 * math.log(2 * math.pi)))


def make_estimators(radar, weights_dir: Path | None, methods=METHODS):
    from unrio.velocity.network import NetworkVelocityEstimator, default_weights, weight_file_name
    from unrio.velocity.pointcloud import CfarVelocityEstimator

    out = {}
    for branch in ("velocity", "doppler", "doppler-unc", "grt"):
        if (f"unrio-{branch}" if branch != "grt" else "grt") not in methods:
            continue
        try:
            w = default_weights(branch, radar.name) if weights_dir is None else \
                Path(weights_dir) / str(weight_file_name(branch, radar.name))
            out[f"unrio-{branch}" if branch != "grt" else "grt"] = NetworkVelocityEstimator(branch, w, radar)
        except Exception as exc:  # no weights for this radar/branch: skip the method, say so
            print(f"  skip {branch} on {radar.name}: {exc}")
    if "cfar-ransac" in methods:
        out["cfar-ransac"] = CfarVelocityEstimator(radar)
    return out


def run_trace(path: Path, weights_dir: Path | None, batch: int = 16, stride: int = 1, methods=METHODS,
              raw_dir: Path | None = None, track: bool = True) -> dict:
    """Run ``methods`` on one trace; per-(trace, method) results are kept in ``raw_dir`` and reused."""
    from unrio.datasets.registry import open_trace
    from unrio.velocity.measurement import VelocityMeasurement
    from unrio.velocity.refine import PriorTrack

    tr = open_trace(path)
    gt = tr.ground_truth()
    frames = [(int(f), k) for k, f in enumerate(gt.frame_index) if tr.valid[f]][::stride]
    v_gt = np.stack([gt.v_radar[k] for _, k in frames])
    res = {"trace": str(path), "radar": tr.radar.name, "n": len(frames), "v_gt": v_gt.tolist(), "methods": {}}
    todo = []
    for name in methods:
        f = raw_dir / f"{path.name}__{name.replace(':', '_')}__s{stride}.json" if raw_dir else None
        if f is not None and f.is_file():
            res["methods"][name] = json.loads(f.read_text())
        else:
            todo.append(name)
    base = sorted({n.split(":")[0] for n in todo})
    ests = make_estimators(tr.radar, weights_dir, base) if todo else {}
    for name in [n for n in todo if n.endswith(":refined") and n.split(":")[0] in ests]:
        est = ests[name.split(":")[0]]
        v = np.full((len(frames), 3), np.nan)
        cov = np.full((len(frames), 3, 3), np.nan)
        t_net = t_ref = 0.0
        kept = 0
        reasons = [""] * len(frames)
        priors = [""] * len(frames)
        pt = PriorTrack() if track else None  # the tracked prior, one per trace (as a run's front end)
        for j, (f, _) in enumerate(frames):
            t0 = time.perf_counter()
            out = est.infer(tr.iq(f)[None])
            t1 = time.perf_counter()
            m = est.measurement(float(tr.radar_t_s[f]), out, 0, "refined", pt, str(path))
            t_ref += time.perf_counter() - t1
            t_net += t1 - t0
            if isinstance(m, VelocityMeasurement):
                v[j], cov[j] = m.v_radar, m.cov
                reasons[j] = str(m.info.get("refine"))
                priors[j] = str(m.info.get("refine_prior"))
                kept += reasons[j] not in ("refined", "at_rest")
        res["methods"][name] = {"v": v.tolist(), "cov": cov.tolist(), "seconds": t_net + t_ref,
                                "ms_network": 1e3 * t_net / len(frames), "ms_refine": 1e3 * t_ref / len(frames),
                                "kept_prior": kept, "refine_counts": est.refine_counts(), "reasons": reasons,
                                "priors": priors, "track_counts": dict(pt.counts) if pt is not None else None,
                                "constant_sigma": None,
                                "weights": str(est.weights)}
        if raw_dir is not None:
            (raw_dir / f"{path.name}__{name.replace(':', '_')}__s{stride}.json").write_text(
                json.dumps(res["methods"][name]))
    for name, est in ((n, e) for n, e in ests.items() if n in todo):
        v = np.full((len(frames), 3), np.nan)
        cov = np.full((len(frames), 3, 3), np.nan)
        t0 = time.perf_counter()
        if name == "cfar-ransac":
            for j, (f, _) in enumerate(frames):
                m = est(float(tr.radar_t_s[f]), tr.iq(f))
                if isinstance(m, VelocityMeasurement):
                    v[j], cov[j] = m.v_radar, m.cov
        else:
            for s in range(0, len(frames), batch):
                idx = frames[s:s + batch]
                iq = np.stack([tr.iq(f) for f, _ in idx])
                try:
                    p = est.predict(iq)
                    v[s:s + len(idx)], cov[s:s + len(idx)] = p["v_radar"], p["cov"]
                except Exception:  # a batch WLS failure: fall back to per-frame (rejections stay NaN)
                    for j, (f, _) in enumerate(idx):
                        m = est(float(tr.radar_t_s[f]), tr.iq(f))
                        if isinstance(m, VelocityMeasurement):
                            v[s + j], cov[s + j] = m.v_radar, m.cov
        const = None
        if hasattr(est, "meta"):
            cal = (est.meta.get("calibration") or {}).get("constant_sigma_mps") or {}
            key = {"unrio-velocity": "velocity", "unrio-doppler": "depth", "unrio-doppler-unc": "doppler"}.get(name)
            const = cal.get(key)
        res["methods"][name] = {"v": v.tolist(), "cov": cov.tolist(), "seconds": time.perf_counter() - t0,
                                "constant_sigma": const, "weights": str(getattr(est, "weights", ""))}
        if raw_dir is not None:
            (raw_dir / f"{path.name}__{name}__s{stride}.json").write_text(json.dumps(res["methods"][name]))
    return res


def summarise(results: list[dict]) -> dict:
    from unrio.model.training import velocity_metrics

    table = {}
    for group, suites in GROUPS.items():
        rows = [r for r in results if any(f"/{s}/test/" in r["trace"] or f"/{s}/val/" in r["trace"]
                                          for s in suites)]
        if not rows:
            continue
        g = {"n_traces": len(rows), "n_frames": int(sum(r["n"] for r in rows)),
             "speed_rms": float(np.sqrt(np.mean(np.concatenate([np.sum(np.square(r["v_gt"]), 1) for r in rows])))),
             "methods": {}}
        for name in METHODS + REFINED:
            have = [r for r in rows if name in r["methods"]]
            if not have:
                continue
            v = np.concatenate([np.asarray(r["methods"][name]["v"]) for r in have])
            cov = np.concatenate([np.asarray(r["methods"][name]["cov"]) for r in have])
            gt = np.concatenate([np.asarray(r["v_gt"]) for r in have])
            ok = np.isfinite(v).all(1)
            e = v[ok] - gt[ok]
            m = {"answered": float(ok.mean())}
            if ok.any():
                sig = None
                if name != "cfar-ransac":
                    sig = np.sqrt(np.clip(np.diagonal(cov[ok], axis1=1, axis2=2), 1e-12, None))
                m.update(velocity_metrics(e, sig))
                const = have[0]["methods"][name]["constant_sigma"]
                if sig is not None and const is not None:
                    m["nll_constant"] = nll(e, np.asarray(const)[None, :])
            if name in REFINED:
                ms = [(r["methods"][name]["ms_network"], r["methods"][name]["ms_refine"]) for r in have]
                m["ms_network"], m["ms_refine"] = (float(np.mean(x)) for x in zip(*ms, strict=True))
                m["kept_prior"] = int(sum(r["methods"][name]["kept_prior"] for r in have))
                # covariance scale fit over the refined frames (x, y): median(e²/σ²) / median(χ²₁) — robust,
                # so the core is calibrated; gross failures stay uncovered and show in the ≤2σ column
                why = np.concatenate([np.asarray(r["methods"][name]["reasons"]) for r in have])[ok]
                z2 = (e[why == "refined", :2] / sig[why == "refined", :2]) ** 2
                m["scale_fit"] = float(np.median(z2) / 0.4549) if z2.size else float("nan")
                m["refined_share"] = float(np.mean(why == "refined"))
                m["at_rest_share"] = float(np.mean(why == "at_rest"))
            g["methods"][name] = m
        table[group] = g
    return table


def markdown(table: dict) -> str:
    def f(x, p=3):
        return "–" if x is None else f"{x:.{p}f}"

    lines = ["| suite (held-out test) | frames | method | RMSE x / y / z | bias x / y / z | ≤1σ x / y / z | "
             "≤2σ x / y / z | NLL | NLL const σ | answered |", "|---|---|---|---|---|---|---|---|---|---|"]
    for group, g in table.items():
        for name, m in g["methods"].items():
            def axes(key, p=3, m=m):
                return " / ".join(f(m.get(key.format(a)), p) for a in "xyz")
            lines.append(f"| {group} | {g['n_frames']} | {name} | {axes('rmse_{}_mps')} | {axes('bias_{}_mps')} | "
                         f"{axes('cov1_{}', 2)} | {axes('cov2_{}', 2)} | {f(m.get('nll'), 2)} | "
                         f"{f(m.get('nll_constant'), 2)} | {m['answered'] * 100:.0f}% |")
    return "\n".join(lines)


def generate_missing(data: Path, suites: list[str], n: int, duration_s: float, divider: int,
                     split: str = "test") -> None:
    """Simulate ``split`` traces 0…n−1 of each suite that are not in ``data`` yet (held-out scene seeds)."""
    from unrio.sim.suites import simulate_trace, trace_name

    for s in suites:
        for i in range(n):
            if (data / s / split / trace_name(s, split, i) / "_sim" / "sim.json").is_file():
                continue
            t0 = time.perf_counter()
            simulate_trace(data, s, split=split, index=i, seed=0, duration_s=duration_s, radar_rate_divider=divider)
            print(f"simulated {trace_name(s, split, i)} ({duration_s:.0f} s, every {divider}. frame): "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)


def stream_test(n_frames: int, weights_dir: Path | None, cache: Path, stream_yaml: str | None,
                cfar: bool = True) -> dict:
    """Per radar preset × motion kind: every shipped checkpoint on ``n_frames`` frames of the training stream's
    TEST split (scene seeds and the held-out layout family never trained on; ``unrio.sim.stream``), and
    CFAR/RANSAC on the same frames (their I/Q simulated again, deterministic) unless ``cfar`` is False."""
    import torch

    from unrio.cli.train import load_stream_config
    from unrio.model.checkpoint import load_checkpoint
    from unrio.model.data import SpectrumDataset, collate, stream_pool
    from unrio.model.training import velocity_metrics
    from unrio.model.training.calibration import predict_velocity
    from unrio.velocity.network import default_weights, weight_file_name

    sc = load_stream_config(stream_yaml).for_split("test").model_copy(update={"ood_fraction": 0.0})
    first = next(iter(sc.presets))
    out: dict = {}
    for branch, key, name in (("velocity", "velocity", "unrio-velocity"), ("doppler", "depth", "unrio-doppler"),
                              ("doppler", "doppler", "unrio-doppler-unc"), ("grt", "velocity", "grt")):
        w = default_weights(branch, first) if weights_dir is None else Path(weights_dir) / str(
            weight_file_name(branch, first))
        model, meta = load_checkpoint(w)
        scale = (meta.get("calibration") or {}).get("wls_scale") or {}
        entries = stream_pool(sc, model.cfg, n_frames, cache, progress=False)
        # motion kind of every frame (the stream's own draw, replayed)
        from unrio.sim.stream import stream_for_model

        st = stream_for_model(sc, model.cfg.spectrum_config, model.cfg.geometry, 16)
        fps = sc.frames_per_scene
        for e in entries:
            ds = SpectrumDataset([e])
            errs, sigs = [], []
            with torch.no_grad():
                for b in torch.utils.data.DataLoader(ds, batch_size=32, collate_fn=collate):
                    v, sig, _ = predict_velocity(model, b, branch, scale)[key]
                    errs.append((v - b["v_radar"].double()).numpy())
                    sigs.append(sig.numpy() if sig is not None and name != "grt" else None)
            err = np.concatenate(errs)
            sig = None if sigs[0] is None else np.concatenate(sigs)
            motions = np.array([st.scene(int(k) // fps)["frames"][int(k) % fps]["motion"]
                                for k in e.labels["frame_index"]])
            speed_x = np.linalg.norm(e.labels["v_radar"], axis=1) / e.geometry.v_max_mps
            groups = {"all": np.ones(len(err), bool), "unaliased (speed < v_max)": speed_x < 1.0,
                      "aliased (speed ≥ v_max)": speed_x >= 1.0,
                      **{f"motion {m}": motions == m for m in sorted(set(motions))}}
            for g, m in groups.items():
                if m.sum() < 3:
                    continue
                row = out.setdefault(f"{e.meta['radar_preset']}: {g}", {"n_frames": int(m.sum()), "methods": {}})
                row["methods"][name] = {"answered": 1.0, **velocity_metrics(err[m], None if sig is None else sig[m])}
            if branch == "velocity" and cfar:  # the classical baseline on the same frames (I/Q re-simulated)
                from unrio.radar.config import preset
                from unrio.velocity.measurement import VelocityMeasurement
                from unrio.velocity.pointcloud import CfarVelocityEstimator

                est = CfarVelocityEstimator(preset(e.meta["radar_preset"]))
                v = np.full((e.n, 3), np.nan)
                for i, k in enumerate(e.labels["frame_index"]):
                    res = est(0.0, st.sample(int(k) // fps, int(k) % fps)["_iq"])
                    if isinstance(res, VelocityMeasurement):
                        v[i] = res.v_radar
                ok = np.isfinite(v).all(1)
                e_c = v - e.labels["v_radar"]
                for g, m in groups.items():
                    row_key = f"{e.meta['radar_preset']}: {g}"
                    if row_key in out and (m & ok).sum() >= 3:
                        out[row_key]["methods"]["cfar-ransac"] = {"answered": float(ok[m].mean()),
                                                              **velocity_metrics(e_c[m & ok])}
    return out


def figures(results: list[dict], out: Path, tag: str = "") -> list[Path]:
    """Reliability diagram (observed vs nominal per-axis coverage, IQ1M held-out suites pooled) and the per-axis
    velocity error over time of the first held-out indoor-lateral trace."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import norm

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    levels = np.linspace(0.05, 0.99, 30)
    fig, ax = plt.subplots(figsize=(5, 5))
    for name in ("unrio-velocity", "unrio-doppler", "unrio-doppler-unc", "grt"):
        rows = [r for r in results if name in r["methods"] and r["radar"].startswith("iq1m")]
        if not rows:
            continue
        v = np.concatenate([np.asarray(r["methods"][name]["v"]) for r in rows])
        cov = np.concatenate([np.asarray(r["methods"][name]["cov"]) for r in rows])
        gt = np.concatenate([np.asarray(r["v_gt"]) for r in rows])
        ok = np.isfinite(v).all(1)
        z = np.abs(v[ok] - gt[ok]) / np.sqrt(np.clip(np.diagonal(cov[ok], axis1=1, axis2=2), 1e-12, None))
        ax.plot(levels, [np.mean(z < norm.ppf(0.5 + p / 2)) for p in levels], label=name)
    ax.plot([0, 1], [0, 1], "k:", lw=1)
    ax.set_xlabel("nominal coverage (Gaussian, per axis)")
    ax.set_ylabel("observed share of errors inside")
    ax.set_title(f"reliability, held-out IQ1M suites{tag}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(out / f"model-reliability{tag.replace(' ', '-')}.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    lat = sorted((r for r in results if "/indoor-lateral/test/" in r["trace"]), key=lambda r: r["trace"])
    if lat:
        r = lat[0]
        gt = np.asarray(r["v_gt"])
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        for name, m in r["methods"].items():
            e = np.asarray(m["v"]) - gt
            for i in range(3):
                axes[i].plot(e[:, i], label=name, lw=1)
                if name == "unrio-velocity":
                    sig = np.sqrt(np.clip(np.asarray(m["cov"])[:, i, i], 0, None))
                    axes[i].fill_between(np.arange(len(e)), -2 * sig, 2 * sig, color="C0", alpha=0.15, lw=0)
        for i, a in enumerate("xyz"):
            axes[i].set_ylabel(f"error {a} (m/s)")
            axes[i].grid(alpha=0.3)
        axes[0].set_title(f"{Path(r['trace']).name}: velocity error (band: UNRIO-velocity ±2σ){tag}")
        axes[-1].set_xlabel("frame")
        axes[0].legend(fontsize=7, ncol=3)
        fig.tight_layout()
        paths.append(out / f"model-lateral-error{tag.replace(' ', '-')}.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path("data/sim"))
    ap.add_argument("--out", type=Path, default=Path("runs/eval_velocity"))
    ap.add_argument("--weights-dir", type=Path, default=None)
    ap.add_argument("--suites", nargs="*", default=None, help="subset of suites (default: all with a test split)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--stride", type=int, default=1, help="evaluate every k-th frame")
    ap.add_argument("--methods", nargs="*", default=list(METHODS), help=f"subset of {METHODS + REFINED}")
    ap.add_argument("--split", default="test", help="split folder to evaluate (val: fit the refined read-outs' "
                    "covariance scale, printed as 'scale fit')")
    ap.add_argument("--no-track", action="store_true", help="refined read-outs without the tracked prior "
                    "(per-frame, as before the tracking)")
    ap.add_argument("--fresh", action="store_true", help="ignore per-(trace, method) results kept in OUT/raw")
    ap.add_argument("--generate", type=int, default=0, help="first simulate test traces 0…N−1 of each suite if missing")
    ap.add_argument("--duration", type=float, default=10.0, help="with --generate: trace length (s)")
    ap.add_argument("--divider", type=int, default=4, help="with --generate: keep every k-th radar frame")
    ap.add_argument("--stream-test", type=int, default=0, help="instead: N frames of the training stream's test split "
                    "(IQ1M family), per preset, speed regime and motion kind")
    ap.add_argument("--stream", default=None, help="with --stream-test: stream YAML (default configs/train/stream.yaml)")
    ap.add_argument("--cache", type=Path, default=Path("cache/spectra"))
    ap.add_argument("--figures", type=Path, default=None, help="also write the reliability diagram and the "
                    "lateral-trace error figure (PNG) into this folder")
    ap.add_argument("--tag", default="", help="with --figures: suffix of the figure names/titles")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    if args.stream_test:
        table = stream_test(args.stream_test, args.weights_dir, args.cache, args.stream or "configs/train/stream.yaml")
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "eval_stream_test.json").write_text(json.dumps(table, indent=1))
        print(markdown(table))
        return
    suites = args.suites or [s for ss in GROUPS.values() for s in ss]
    if args.generate:
        generate_missing(args.data, suites, args.generate, args.duration, args.divider, args.split)
    traces = sorted(p for s in suites for p in (args.data / s / args.split).glob(f"{s}-{args.split}-*")
                    if (p / "_sim" / "sim.json").is_file())
    raw = args.out / "raw"
    if args.fresh and raw.is_dir():
        for f in raw.glob("*.json"):
            f.unlink()
    raw.mkdir(parents=True, exist_ok=True)
    results = []
    for p in traces:
        t0 = time.perf_counter()
        results.append(run_trace(p, args.weights_dir, stride=args.stride, methods=args.methods, raw_dir=raw,
                                 track=not args.no_track))
        print(f"{p.name}: {results[-1]['n']} frames, {time.perf_counter() - t0:.0f} s", flush=True)
    table = summarise(results)
    if args.figures is not None:
        for f in figures(results, args.figures, f" {args.tag}" if args.tag else ""):
            print(f"wrote {f}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "eval_velocity.json").write_text(json.dumps({"table": table, "traces": [r["trace"] for r in results]},
                                                            indent=1))
    print(markdown(table))
    for group, g in table.items():
        for name, m in g["methods"].items():
            if "ms_refine" in m:
                print(f"{group} {name}: refine {m['ms_refine']:.1f} ms/frame, network pass {m['ms_network']:.1f} "
                      f"ms/frame (ratio {m['ms_refine'] / m['ms_network']:.2f}), refined {m['refined_share']:.0%}, "
                      f"at rest {m['at_rest_share']:.0%}, kept prior {m['kept_prior']}, scale fit "
                      f"median(e²/σ²)/0.455 (x, y, refined frames) {m['scale_fit']:.2f}")


if __name__ == "__main__":
    main()
