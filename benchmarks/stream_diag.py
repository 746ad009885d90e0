"""Per-frame diagnosis of the shipped (refined) read-out of UNRIO-velocity on the training stream's TEST split
(issue #12): which frame attributes predict a large refined error, and what the refiner saw on those frames.

    .venv/bin/python benchmarks/stream_diag.py collect --frames 3000 --cache runs/h2/cache --preset iq1m-indoor \
        [--split test] [--limit 800] --out runs/h4/before --keep-iq runs/h4/iq
    PYTHONPATH=<other tree>/src .venv/bin/python benchmarks/stream_diag.py rerun --from runs/h4/before \
        --keep-iq runs/h4/iq --out runs/h4/after [--set max_snr_db=25 …]
    .venv/bin/python benchmarks/stream_diag.py table --out runs/h4/before [--threshold 0.1]
    .venv/bin/python benchmarks/stream_diag.py compare runs/h4/before runs/h4/after [...]

``collect`` walks the first ``--frames`` frames of the stream's test split (``--split test``: the frames of
``benchmarks/eval_velocity.py --stream-test N``: same stream config, ``ood_fraction`` 0, the same cached pool
for the labels), keeps those of ``--preset``, re-simulates each frame's I/Q (deterministic), runs the network
pass and the refiner exactly as the ``refined`` measurement does (no tracked prior), and writes one JSON line per
frame (``frames.jsonl``): truth, raw network v/σ, refined v/σ and the refiner's reason, cell count, inlier share,
azimuth spread, Mahalanobis², the zero-Doppler energy ratio of the at-rest test, the scene's motion kind, yaw
rate, layout, and the pedestrians (count, in view, range, radial speed). It also scores the truth and the answer
as starts (the refiner's own inlier support, :meth:`SpectralRefiner._support`): a frame whose answer carries more
support than the truth lost to another hypothesis (a mover, a ridge), not to the search. ``--keep-iq`` stores
the I/Q so that ``rerun`` (under another refine.py, e.g. ``PYTHONPATH=<tree>/src``) answers the same frames
without simulating them again (``--set``: RefineSettings overrides). ``table`` prints failure rate and RMSE by
attribute. Cost on one thread (2026-12-20, loaded 2-core machine): the 1,748 indoor frames of the 3,000-frame pool
in 223 s (I/Q kept: 1.1 MB a frame), their rerun in ~90 s; the refined RMSE of those frames reproduces the
``--stream-test 3000`` table's indoor rows (unaliased 0.115 / 0.103 / 0.209 m/s).

Helpers come from the library and ``benchmarks/eval_velocity.py`` (imported, not copied).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eval_velocity import _OWN_ANSWERS  # noqa: E402  (the refiner's own answers: refined / at_rest)


def _stream(frames: int, cache: Path, stream_yaml: str, split: str = "test"):
    """The test-split stream config, model config, pool entries and the :class:`SimStream` of
    :func:`eval_velocity.stream_test` (same config: ``for_split('test')``, ``ood_fraction`` 0)."""
    from unrio.cli.train import load_stream_config
    from unrio.model.checkpoint import load_checkpoint
    from unrio.model.data import stream_pool
    from unrio.sim.stream import stream_for_model
    from unrio.velocity.network import default_weights

    sc = load_stream_config(stream_yaml).for_split(split).model_copy(update={"ood_fraction": 0.0})
    first = next(iter(sc.presets))
    w = default_weights("velocity", first)
    model, _ = load_checkpoint(w)
    entries = stream_pool(sc, model.cfg, frames, cache, progress=False)
    st = stream_for_model(sc, model.cfg.spectrum_config, model.cfg.geometry, 16)
    return sc, w, entries, st


def _pedestrians(sc_entry: dict, traj, t_mid: float, radar) -> dict:
    """Pedestrians of the scene seen from the radar at ``t_mid``: count, in view (ahead, |azimuth| ≤ 60°, within
    the radar's range), nearest in-view range, and the largest in-view |radial velocity| of the walker's torso
    relative to what a static point there would show (m/s: the Doppler offset a mover's cells carry)."""
    from unrio.sim.radar import radar_pose

    peds = sc_entry["scene"].pedestrians
    out = {"n_ped": len(peds), "n_ped_view": 0, "ped_range_m": float("nan"), "ped_radial_mps": 0.0,
           "ped_speed_mps": 0.0}
    if not peds:
        return out
    pose = radar_pose(traj, np.eye(4), np.array([t_mid]))
    p, R = pose.p[0], pose.R[0]
    for ped in peds:
        g, v = ped.ground(np.array([t_mid]))
        c = g[0] + np.array([0.0, 0.0, 0.65 * ped.height_m])        # torso centre
        rel = R.T @ (c - p)
        rng_m = float(np.linalg.norm(rel))
        u = rel / max(rng_m, 1e-9)
        if u[0] > 0.5 and rng_m < radar.max_range_m:              # ahead, within ±60° azimuth
            out["n_ped_view"] += 1
            out["ped_range_m"] = float(np.nanmin([out["ped_range_m"], rng_m]))
            out["ped_radial_mps"] = max(out["ped_radial_mps"], abs(float((R.T @ v[0]) @ u)))
            out["ped_speed_mps"] = max(out["ped_speed_mps"], float(np.linalg.norm(v[0])))
    return out


def _diagnose(net, ref, out: dict, v_gt: np.ndarray) -> dict:
    """The refined read-out of one network pass ``out`` (as ``measurement(..., 'refined')`` without a track) and
    the refiner's view of it: its reason and statistics, the at-rest ratio, and the inlier support of the truth
    and of the answer as starts."""
    v0, c0 = net.readout(out, "default")
    v0, c0 = v0[0], c0[0]
    cube, dc = out["cube"][0], out["dc"][0]
    r = ref.refine(cube, v0, c0, dc)
    x = ref.virtual_array(cube)
    rec = {"v_raw": v0.tolist(), "sig_raw": np.sqrt(np.diag(c0)).tolist(), "v_ref": r.v.tolist(),
           "sig_ref": np.sqrt(np.clip(np.diag(r.cov), 0, None)).tolist(), "reason": r.reason, "ok": bool(r.ok),
           "n_cells": int(r.n_cells), "m2": float(r.mahalanobis2), "inlier_frac": float(r.inlier_fraction),
           "az_spread": float(r.azimuth_spread), "dc_ratio": float(ref.dc_ratio(dc, x))}
    st = ref.settings
    starts = np.stack([v_gt, r.v, v0])
    sup = ref._support(ref.cells_many(x, starts, st.min_half_window + 1, {}), starts)
    rec["support_truth"], rec["support_answer"], rec["support_raw"] = (float(s[0]) for s in sup)
    # the truth's own cells: how many, and the share within tolerance (what a correct answer would have had)
    u, d, _ = ref.cells(x, v_gt, c0, st.min_half_window + 1)
    rec["n_cells_truth"] = int(len(d))
    inl = ref._inliers(u, d, v_gt) if hasattr(ref, "_inliers") else np.abs(d + u @ v_gt) < st.inlier_mps
    rec["inlier_frac_truth"] = float(inl.mean()) if len(d) else float("nan")
    return rec


def collect(args) -> None:
    import torch

    from unrio.radar.config import preset
    from unrio.velocity.network import NetworkVelocityEstimator

    torch.set_num_threads(1)
    sc, w, entries, st = _stream(args.frames, args.cache, args.stream, args.split)
    fps = sc.frames_per_scene
    args.out.mkdir(parents=True, exist_ok=True)
    if args.keep_iq is not None:
        args.keep_iq.mkdir(parents=True, exist_ok=True)
    f_out = (args.out / "frames.jsonl").open("w")
    n_done, t0 = 0, time.perf_counter()
    for e in entries:
        name = e.meta["radar_preset"]
        if args.preset and name != args.preset:
            continue
        radar = preset(name)
        net = NetworkVelocityEstimator("velocity", w, radar)
        ref = net.refiner("default")
        for i, k in enumerate(e.labels["frame_index"]):
            if args.limit and n_done >= args.limit:
                break
            j, f = int(k) // fps, int(k) % fps
            s = st.sample(j, f)
            iq = s["_iq"]
            v_gt = np.asarray(e.labels["v_radar"][i], dtype=np.float64)
            scn = st.scene(j)
            fr = scn["frames"][f]
            rec = {"k": int(k), "preset": name, "motion": fr["motion"], "layout": str(scn["layout"]),
                   "kind": scn["kind"], "v_gt": v_gt.tolist(), "speed": float(np.linalg.norm(v_gt)),
                   "speed_vmax": float(np.linalg.norm(v_gt) / radar.max_velocity_mps),
                   "yaw_rate": float(fr["yaw_rate"]),
                   **_pedestrians(scn, scn["sim"].traj, 0.5 * scn["sim"].active_time_s, radar)}
            rec.update(_diagnose(net, ref, net.infer(iq[None]), v_gt))
            if args.keep_iq is not None:
                np.save(args.keep_iq / f"{int(k)}.npy", iq.astype(np.complex64))
            f_out.write(json.dumps(rec) + "\n")
            f_out.flush()
            n_done += 1
            if n_done % 50 == 0:
                print(f"{n_done} frames, {time.perf_counter() - t0:.0f} s", flush=True)
    f_out.close()
    print(f"wrote {args.out / 'frames.jsonl'}: {n_done} frames, {time.perf_counter() - t0:.0f} s")


def rerun(args) -> None:
    """The frames of an earlier ``collect`` (their stored I/Q) under the refine.py this interpreter imports."""
    import torch

    import unrio
    from unrio.radar.config import preset
    from unrio.velocity.network import NetworkVelocityEstimator, default_weights
    from unrio.velocity.refine import SpectralRefiner

    torch.set_num_threads(1)
    print(f"unrio from {unrio.__file__}; settings {args.set or 'default'}")
    src = [json.loads(s) for s in (args.from_ / "frames.jsonl").read_text().splitlines() if s.strip()]
    iq_dir = args.keep_iq or (args.from_.parent / "iq")
    args.out.mkdir(parents=True, exist_ok=True)
    nets: dict = {}
    t0 = time.perf_counter()
    with (args.out / "frames.jsonl").open("w") as f_out:
        for n, old in enumerate(src[: args.limit or None]):
            if old["preset"] not in nets:
                radar = preset(old["preset"])
                net = NetworkVelocityEstimator("velocity", default_weights("velocity", old["preset"]), radar)
                ref = net.refiner("default")
                if args.set:  # settings overrides, e.g. max_snr_db=25 (float unless they parse as int/bool)
                    kv = dict(_parse_setting(x) for x in args.set)
                    ref = SpectralRefiner(radar, ref.cube_shape, dataclasses.replace(ref.settings, **kv),
                                          tdm_compensated=net.frontend.spec.tdm_compensation)
                    net._refiners["default"] = ref
                nets[old["preset"]] = (net, ref)
            net, ref = nets[old["preset"]]
            iq = np.load(iq_dir / f"{old['k']}.npy")
            rec = {k: old[k] for k in old if k not in ("v_raw", "sig_raw", "v_ref", "sig_ref", "reason", "ok",
                                                        "n_cells", "m2", "inlier_frac", "az_spread", "dc_ratio",
                                                        "support_truth", "support_answer", "support_raw",
                                                        "n_cells_truth", "inlier_frac_truth")}
            rec.update(_diagnose(net, ref, net.infer(iq[None]), np.asarray(old["v_gt"])))
            f_out.write(json.dumps(rec) + "\n")
            if (n + 1) % 100 == 0:
                print(f"{n + 1} frames, {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"wrote {args.out / 'frames.jsonl'}")


def _parse_setting(text: str) -> tuple[str, object]:
    """``key=value`` of ``rerun --set`` (value: bool, int or float)."""
    if "=" not in text:
        raise ValueError(f"--set: expected key=value, found {text!r}")
    k, v = text.split("=", 1)
    if v in ("True", "False"):
        return k, v == "True"
    try:
        return k, int(v)
    except ValueError:
        return k, float(v)


# ---- tables ------------------------------------------------------------------------------------------------
def load(path: Path) -> dict[str, np.ndarray]:
    rows = [json.loads(s) for s in (path / "frames.jsonl").read_text().splitlines() if s.strip()]
    if not rows:
        raise ValueError(f"{path / 'frames.jsonl'}: no frames")
    keys = rows[0].keys()
    return {k: np.asarray([r[k] for r in rows]) for k in keys}


def _rmse(e: np.ndarray) -> str:
    return " / ".join(f"{np.sqrt(np.mean(e[:, a] ** 2)):.3f}" for a in range(3)) if len(e) else "–"


def _cov(e: np.ndarray, s: np.ndarray, k: float) -> str:
    return " / ".join(f"{np.mean(np.abs(e[:, a]) <= k * s[:, a]):.2f}" for a in range(3)) if len(e) else "–"


def _cuts(mask: np.ndarray, x: np.ndarray, edges: tuple[float, ...], labels: tuple[str, ...]
          ) -> list[tuple[str, np.ndarray]]:
    """``(label, mask & bin)`` per bin of ``x`` cut at ``edges``: ``x < e₀``, ``e₀ ≤ x < e₁``, …, ``x ≥ e_last``
    (NaN in none)."""
    lo = (-np.inf, *edges)
    hi = (*edges, None)
    return [(lab, mask & (x >= a) & (x < b) if b is not None else mask & (x >= a))
            for lab, a, b in zip(labels, lo, hi, strict=True)]


def table(d: dict[str, np.ndarray], threshold: float, title: str = "") -> str:
    """Failure rate (refined error > ``threshold`` on any axis), refined and raw RMSE and the refined 2σ
    coverage, per attribute bin; unaliased frames only (speed < v_max), as the issue's headline rows."""
    e_r = d["v_ref"] - d["v_gt"]
    e_0 = d["v_raw"] - d["v_gt"]
    fail = np.abs(e_r).max(1) > threshold
    fail0 = np.abs(e_0).max(1) > threshold
    un = d["speed_vmax"] < 1.0
    yaw = np.abs(d["yaw_rate"])
    sig0x = d["sig_raw"][:, 0]
    bins: list[tuple[str, np.ndarray]] = [("all unaliased", un)]
    bins += [(f"motion {m}", un & (d["motion"] == m)) for m in sorted(set(d["motion"]))]
    bins += [(f"reason {r}", un & (d["reason"] == r)) for r in sorted(set(d["reason"]))]
    bins += [("prior kept (any gate reason)", un & ~np.isin(d["reason"], _OWN_ANSWERS))]
    bins += [("pedestrians: none in scene", un & (d["n_ped"] == 0)),
             ("pedestrians: in scene, none in view", un & (d["n_ped"] > 0) & (d["n_ped_view"] == 0)),
             ("pedestrians: ≥1 in view", un & (d["n_ped_view"] > 0)),
             ("pedestrians: ≥2 in view", un & (d["n_ped_view"] >= 2))]
    bins += [("|yaw rate| = 0", un & (yaw == 0)), ("|yaw rate| 0–0.5 rad/s", un & (yaw > 0) & (yaw < 0.5)),
             ("|yaw rate| ≥ 0.5 rad/s", un & (yaw >= 0.5))]
    sp = d["speed"]
    bins += _cuts(un, sp, (0.1, 0.3, 0.6), ("speed < 0.1 m/s", "speed 0.1–0.3", "speed 0.3–0.6", "speed ≥ 0.6"))
    vz = np.abs(d["v_gt"][:, 2])
    bins += _cuts(un, vz, (0.1, 0.3), ("|v_z| < 0.1", "|v_z| 0.1–0.3", "|v_z| ≥ 0.3"))
    fr = d["inlier_frac"]
    bins += _cuts(un, fr, (0.5, 0.7), ("inlier share < 0.5", "inlier share 0.5–0.7", "inlier share ≥ 0.7"))
    spd = d["az_spread"]
    bins += _cuts(un, spd, (0.25, 0.35), ("azimuth spread < 0.25", "azimuth spread 0.25–0.35",
                                          "azimuth spread ≥ 0.35"))
    nc = d["n_cells"]
    bins += _cuts(un, nc, (60, 150), ("n_cells < 60", "n_cells 60–150", "n_cells ≥ 150"))
    m2 = d["m2"]
    bins += _cuts(un, m2, (2, 8), ("Mahalanobis² < 2", "Mahalanobis² 2–8", "Mahalanobis² ≥ 8"))
    bins += _cuts(un, sig0x, (0.05, 0.1), ("network σ_x < 0.05", "network σ_x 0.05–0.1", "network σ_x ≥ 0.1"))
    lost = d["support_answer"] > d["support_truth"]
    bins += [("answer out-supports the truth", un & lost & (d["reason"] == "refined")),
             ("truth out-supports the answer", un & ~lost & (d["reason"] == "refined"))]
    lines = [f"### {title}" if title else "", f"failure = refined error > {threshold} m/s on any axis; unaliased "
             f"frames (speed < v_max): {int(un.sum())}", "",
             "| frames | n | fail rate refined | fail rate raw | RMSE refined x / y / z | RMSE raw x / y / z | "
             "refined ≤2σ x / y / z |", "|---|---|---|---|---|---|---|"]
    for name, m in bins:
        if m.sum() == 0:
            continue
        lines.append(f"| {name} | {int(m.sum())} | {fail[m].mean():.2f} | {fail0[m].mean():.2f} | {_rmse(e_r[m])} | "
                     f"{_rmse(e_0[m])} | {_cov(e_r[m], d['sig_ref'][m], 2)} |")
    return "\n".join(lines)


def compare(runs: list[Path], threshold: float) -> str:
    """Headline rows of several runs of the same frames side by side (e.g. a ``rerun`` before → after): refined
    x / y / z RMSE and failure rate of the unaliased frames, moving (motion not ``static``) with and without a walker
    in view, at rest, and of the aliased frames (speed ≥ v_max); the x MSE share of moving frames with a walker."""
    ds = [load(p) for p in runs]
    k0 = ds[0]["k"]
    for p, d in zip(runs, ds, strict=True):
        if len(d["k"]) != len(k0) or (d["k"] != k0).any():
            raise ValueError(f"{p / 'frames.jsonl'}: field 'k': not the frames of {runs[0] / 'frames.jsonl'}")
    d = ds[0]
    un = d["speed_vmax"] < 1.0
    mv = d["motion"] != "static"
    walk = d["n_ped_view"] > 0
    rows = [("unaliased", un), ("unaliased, moving, walker in view", un & mv & walk),
            ("unaliased, moving, no walker in view", un & mv & ~walk), ("unaliased, at rest", un & ~mv),
            ("aliased (speed ≥ v_max)", ~un)]
    lines = ["| frames | n | " + " | ".join(f"{p} x / y / z (fail)" for p in runs) + " |",
             "|---|---|" + "---|" * len(runs)]
    for name, m in rows:
        if m.sum() == 0:
            continue
        cells = []
        for e in (x["v_ref"] - x["v_gt"] for x in ds):
            cells.append(f"{_rmse(e[m])} ({np.mean(np.abs(e[m]).max(1) > threshold):.2f})")
        lines.append(f"| {name} | {int(m.sum())} | " + " | ".join(cells) + " |")
    shares = []
    for x in ds:
        e2 = (x["v_ref"][:, 0] - x["v_gt"][:, 0]) ** 2
        shares.append(f"{e2[un & mv & walk].sum() / max(e2[un].sum(), 1e-30):.2f}")
    lines.append(f"\nx MSE share of unaliased moving frames with a walker in view: {' → '.join(shares)}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("--frames", type=int, default=3000, help="pool size of eval_velocity --stream-test (cache key)")
    c.add_argument("--cache", type=Path, default=Path("runs/h2/cache"))
    c.add_argument("--stream", default="configs/train/stream.yaml")
    c.add_argument("--preset", default="iq1m-indoor")
    c.add_argument("--split", default="test", help="stream split (val: to choose settings; test: to report)")
    c.add_argument("--limit", type=int, default=0, help="at most this many frames of the preset (0: all)")
    c.add_argument("--keep-iq", type=Path, default=None)
    c.add_argument("--out", type=Path, required=True)
    r = sub.add_parser("rerun")
    r.add_argument("--from", dest="from_", type=Path, required=True)
    r.add_argument("--keep-iq", type=Path, default=None)
    r.add_argument("--limit", type=int, default=0)
    r.add_argument("--set", nargs="*", default=[], help="RefineSettings overrides key=value")
    r.add_argument("--out", type=Path, required=True)
    t = sub.add_parser("table")
    t.add_argument("--out", type=Path, required=True)
    t.add_argument("--threshold", type=float, default=0.1)
    c2 = sub.add_parser("compare", help="headline rows of several runs of the same frames")
    c2.add_argument("runs", type=Path, nargs="+")
    c2.add_argument("--threshold", type=float, default=0.1)
    args = ap.parse_args()
    if args.cmd == "collect":
        collect(args)
    elif args.cmd == "rerun":
        rerun(args)
    elif args.cmd == "compare":
        print(compare(args.runs, args.threshold))
    else:
        print(table(load(args.out), args.threshold, str(args.out)))


if __name__ == "__main__":
    main()
