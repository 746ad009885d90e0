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
(``unrio.velocity.network.REFINE_COV_SCALE``): per suite, and pooled over all traces of the run per radar preset
and over all (:func:`pooled_scale_fit`, the refit: the ``all`` line of the four IQ1M suites' val run is the
``"default"`` entry). Note: the plain ``unrio-velocity`` etc. here are the RAW
read-outs (``predict``), whatever the methods table's default read-out is. ``--kept-prior keep`` evaluates the
refined read-outs as before H15 (a frame the refiner kept in a picked interval carries the network head's Σ; the
shipped ``inflate`` adds ``unrio.velocity.network.KEPT_PRIOR_SIGMA_MPS``; ``reject`` leaves it unanswered, said in
the ``answered`` column and the "kept prior … (of them unanswered: N)" line).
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
#: the shipped read-out of UNRIO-velocity (the methods table's default: ``unrio-velocity`` in ``unrio run``) and
#: its raw network head (``unrio-velocity@raw`` there; plain ``unrio-velocity`` in this script)
SHIPPED, RAW, BASELINE = "unrio-velocity:refined", "unrio-velocity", "cfar-ransac"
#: refiner answers that are the refined read-out's own (every other ``reasons`` entry is a gate reason: the prior kept)
_OWN_ANSWERS = ("refined", "at_rest")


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


#: ``--pitch-calib`` / ``--no-pitch-calib``: the pitch calibration on / off on every radar preset; None: as the
#: runner's front end (:func:`unrio.velocity.network.pitch_calib_default` of the trace's preset)
PITCH_OVERRIDE: bool | None = None


def pitch_on(radar_preset: str) -> bool:
    """Whether the refined read-outs of a ``radar_preset`` trace are corrected by its pitch fit here."""
    from unrio.velocity import network

    return network.pitch_calib_default(radar_preset) if PITCH_OVERRIDE is None else PITCH_OVERRIDE


def kept_tag(radar_preset: str) -> str:
    """Raw-file tag of the refined read-outs' kept-prior policy (:data:`unrio.velocity.network.KEPT_PRIOR`): ``""`` for
    ``keep`` (the files made before the policy existed), else ``__kept-<policy>`` (and the inflation σ), so a kept
    result is never reused under another policy; ``__pitch`` where the pitch calibration is on (:func:`pitch_on`),
    ``__pitch-rows`` with :data:`unrio.velocity.network.PITCH_CALIB_ROWS` on too."""
    from unrio.velocity import network

    pitch = ("__pitch" + ("-rows" if network.PITCH_CALIB_ROWS else "")) if pitch_on(radar_preset) else ""
    if network.KEPT_PRIOR == "keep":
        return pitch
    if network.KEPT_PRIOR == "inflate":
        return "__kept-inflate" + "-".join(f"{s:g}" for s in network.KEPT_PRIOR_SIGMA_MPS) + pitch
    return f"__kept-{network.KEPT_PRIOR}" + pitch


def run_trace(path: Path, weights_dir: Path | None, batch: int = 16, stride: int = 1, methods=METHODS,
              raw_dir: Path | None = None, track: bool = True, imu_track: bool | None = None) -> dict:
    """Run ``methods`` on one trace; per-(trace, method) results are kept in ``raw_dir`` and reused.
    ``imu_track``: the refined read-outs' tracked prior is the IMU-propagated one (:mod:`unrio.velocity.imu_track`,
    fed the trace's IMU between the evaluated frames) on traces with an IMU; its raw files carry ``__imu``. None:
    as the runner's front end (:data:`unrio.velocity.network.IMU_TRACK`), so the default is the shipped read-out.
    A refined frame the read-out turned into a Rejection (``KEPT_PRIOR = "reject"``) stays unanswered (NaN) with its
    reason in ``reasons`` (``refine_kept:<gate reason>``), counted in ``kept_prior`` and ``kept_rejected``."""
    from unrio.datasets.registry import open_trace
    from unrio.datasets.sync import imu_between
    from unrio.runner.frontends import default_imu_preset
    from unrio.velocity import network
    from unrio.velocity.imu_track import ImuTrack
    from unrio.velocity.measurement import Rejection, VelocityMeasurement
    from unrio.velocity.network import IMU_TRACK
    from unrio.velocity.pitch_calib import PitchCalibration
    from unrio.velocity.refine import PriorTrack

    if imu_track is None:
        imu_track = IMU_TRACK

    tr = open_trace(path)
    gt = tr.ground_truth()
    frames = [(int(f), k) for k, f in enumerate(gt.frame_index) if tr.valid[f]][::stride]
    v_gt = np.stack([gt.v_radar[k] for _, k in frames])
    res = {"trace": str(path), "radar": tr.radar.name, "n": len(frames), "v_gt": v_gt.tolist(),
           "t_s": [float(tr.radar_t_s[f]) for f, _ in frames], "methods": {}}
    todo = []
    tag = ("__imu" if imu_track and track else "") + kept_tag(tr.radar.name)

    def raw_name(name: str) -> str:
        return f"{path.name}__{name.replace(':', '_')}__s{stride}{tag if name.endswith(':refined') else ''}.json"

    imu_all = None
    if imu_track and track:
        try:
            imu_all = tr.imu()
        except Exception as exc:  # noqa: BLE001 - no IMU: the last-answer track, said
            print(f"  {path.name}: no IMU ({exc}): the last-answer track")
        if imu_all is not None and len(imu_all) < 2:
            imu_all = None
    for name in methods:
        f = raw_dir / raw_name(name) if raw_dir else None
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
        kept = rejected = 0
        reasons = [""] * len(frames)
        priors = [""] * len(frames)
        pt = PriorTrack() if track else None  # the tracked prior, one per trace (as a run's front end)
        pc = None
        if imu_all is not None:
            pt = ImuTrack(tr.T_body_radar, default_imu_preset(tr))
            # the runner's front end corrects the answers by the trace's pitch fit when network.PITCH_CALIB is on
            pc = PitchCalibration(tr.T_body_radar, default_imu_preset(tr)) if pitch_on(tr.radar.name) else None
        t_prev = None
        for j, (f, _) in enumerate(frames):
            t0 = time.perf_counter()
            out = est.infer(tr.iq(f)[None])
            t1 = time.perf_counter()
            t_f = float(tr.radar_t_s[f])
            imu = None
            if imu_all is not None:  # the IMU since the last evaluated frame (the first: its last 0.25 s)
                imu = imu_between(imu_all, t_f - 0.25 if t_prev is None else t_prev, t_f)[0]
                t_prev = t_f
                # fed before the measurement, as the runner's front end does: a frame the WLS refuses keeps its
                # interval (H11 finding 2)
                pt.feed(t_f, str(path), imu)
                if pc is not None:
                    pc.feed(t_f, str(path), imu)
            rs = pc.row_offset_scale(str(path)) if pc is not None and network.PITCH_CALIB_ROWS else 1.0
            m = est.measurement(t_f, out, 0, "refined", pt, str(path), row_offset_scale=rs)
            if pc is not None and isinstance(m, VelocityMeasurement):
                m = pc.correct(str(path), m)
            t_ref += time.perf_counter() - t1
            t_net += t1 - t0
            if isinstance(m, VelocityMeasurement):
                v[j], cov[j] = m.v_radar, m.cov
                reasons[j] = str(m.info.get("refine"))
                priors[j] = str(m.info.get("refine_prior")) + ("+picked" if m.info.get("refine_picked") else "")
                kept += reasons[j] not in ("refined", "at_rest")
            elif isinstance(m, Rejection) and m.reason.startswith("refine_kept:"):  # kept, then refused: unanswered
                reasons[j] = m.reason
                kept += 1
                rejected += 1
        res["methods"][name] = {"v": v.tolist(), "cov": cov.tolist(), "seconds": t_net + t_ref,
                                "ms_network": 1e3 * t_net / len(frames), "ms_refine": 1e3 * t_ref / len(frames),
                                "kept_prior": kept, "kept_rejected": rejected,
                                "refine_counts": est.refine_counts(), "reasons": reasons,
                                "priors": priors, "track_counts": dict(pt.counts) if pt is not None else None,
                                "pitch_counts": dict(pc.counts) if pc is not None else None,
                                "track": None if pt is None else ("imu" if imu_all is not None else "last"),
                                "constant_sigma": None,
                                "weights": str(est.weights),
                                # the scale these answers' Σ carry: the refit reads it from the record, not the table
                                "cov_scale": est.refiner("default").settings.cov_scale}
        if raw_dir is not None:
            (raw_dir / raw_name(name)).write_text(json.dumps(res["methods"][name]))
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


def _pooled(rows: list[dict], name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Method ``name``'s per-frame ``v (N, 3)``, ``cov (N, 3, 3)`` and the truth ``v_gt (N, 3)``, pooled over the
    trace results ``rows`` (each of :func:`run_trace`)."""
    return (np.concatenate([np.asarray(r["methods"][name]["v"]) for r in rows]),
            np.concatenate([np.asarray(r["methods"][name]["cov"]) for r in rows]),
            np.concatenate([np.asarray(r["v_gt"]) for r in rows]))


def _groups(results: list[dict]):
    """``(group, its trace results)`` for every :data:`GROUPS` row with results (a trace belongs to a suite by its
    ``/<suite>/test/`` or ``/<suite>/val/`` folder)."""
    for group, suites in GROUPS.items():
        rows = [r for r in results if any(f"/{s}/test/" in r["trace"] or f"/{s}/val/" in r["trace"]
                                          for s in suites)]
        if rows:
            yield group, rows


def summarise(results: list[dict]) -> dict:
    from unrio.model.training import velocity_metrics

    table = {}
    for group, rows in _groups(results):
        g = {"n_traces": len(rows), "n_frames": int(sum(r["n"] for r in rows)),
             "speed_rms": float(np.sqrt(np.mean(np.concatenate([np.sum(np.square(r["v_gt"]), 1) for r in rows])))),
             "methods": {}}
        for name in METHODS + REFINED:
            have = [r for r in rows if name in r["methods"]]
            if not have:
                continue
            v, cov, gt = _pooled(have, name)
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
                m["kept_rejected"] = int(sum(r["methods"][name].get("kept_rejected", 0) for r in have))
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


#: speed bins of :func:`speed_bins`, in multiples of the trace radar's unambiguous velocity v_max (the issue's aliased
#: target is "frames aliased up to 3 × v_max"; the outdoor-fast suite rides up to 4.5 × v_max)
SPEED_BINS = ((0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, float("inf")))


def speed_bins(results: list[dict]) -> dict:
    """Per suite group with aliased frames: per speed bin (|v_gt| / v_max, :data:`SPEED_BINS`) and method, the frames,
    the share answered and the per-axis RMSE of the answered ones. Also ``≤ 3 v_max``: every frame below 3 v_max."""
    from unrio.radar.config import preset

    out = {}
    for group, rows in _groups(results):
        x = np.concatenate([np.linalg.norm(r["v_gt"], axis=1) / preset(r["radar"]).max_velocity_mps for r in rows])
        if not (x >= 1.0).any():
            continue
        bins = {f"{lo:g}–{hi:g}" if np.isfinite(hi) else f"≥ {lo:g}": (x >= lo) & (x < hi) for lo, hi in SPEED_BINS}
        bins["< 3 (all below)"] = x < 3.0
        g = {}
        for name in METHODS + REFINED:
            have = [r for r in rows if name in r["methods"]]
            if len(have) != len(rows):
                continue
            v, _, gt = _pooled(have, name)
            for b, m in bins.items():
                if not m.any():
                    continue
                ok = m & np.isfinite(v).all(1)
                e = v[ok] - gt[ok]
                g.setdefault(b, {"n_frames": int(m.sum()), "methods": {}})["methods"][name] = {
                    "answered": float(ok.sum() / m.sum()),
                    "rmse_mps": np.sqrt(np.mean(e ** 2, axis=0)).tolist() if ok.any() else [float("nan")] * 3}
        out[group] = g
    return out


def speed_markdown(bins: dict) -> str:
    lines = ["| suite | speed / v_max | frames | method | RMSE x / y / z | answered |", "|---|---|---|---|---|---|"]
    for group, g in bins.items():
        for b, row in g.items():
            for name, m in row["methods"].items():
                r = " / ".join(f"{v:.3f}" for v in m["rmse_mps"])
                lines.append(f"| {group} | {b} | {row['n_frames']} | {name} | {r} | {m['answered']:.0%} |")
    return "\n".join(lines)


#: refined method → (branch, prior read-out) of its ``REFINE_COV_SCALE`` entry
_SCALE_KEY = {"unrio-velocity:refined": ("velocity", "default"), "unrio-doppler:refined": ("doppler", "default"),
              "unrio-doppler-unc:refined": ("doppler-unc", "default")}


def pooled_scale_fit(results: list[dict]) -> dict[str, dict[str, dict]]:
    """The covariance-scale refit ``REFINE_COV_SCALE`` is set from, per refined method and radar preset (and ``all``:
    every trace of the run): factor = median(e²/σ²) / median(χ²₁) over x, y of the frames answered ``refined``,
    pooled over the traces (not averaged per suite); ``scale`` = the run's scale × factor, ``scale_used`` the run's
    scale: each trace record's ``cov_scale`` (the refiner's :attr:`RefineSettings.cov_scale` when the answers were
    made, possibly a cached run in OUT/raw), or for a record without one (made before the field) the current table's,
    looked up as the refiner does, with ``scale_from_table`` True (then the fit is only right if the table did not
    change since: rerun with ``--fresh``). Run ``--split val`` over the four IQ1M suites: ``all`` is the
    ``"default"`` entry; a preset whose own pooled factor differs gets its own entry."""
    from unrio.velocity.network import refine_cov_scale

    out: dict[str, dict[str, dict]] = {}
    for name in REFINED:
        have = [r for r in results if name in r["methods"]]
        if not have:
            continue
        z2: dict[str, list[np.ndarray]] = {}
        used: dict[str, set[float]] = {}
        from_table: dict[str, bool] = {}
        for r in have:
            v, cov, gt = _pooled([r], name)
            why = np.asarray(r["methods"][name]["reasons"])
            ok = (why == "refined") & np.isfinite(v).all(1)
            sig = np.sqrt(np.clip(np.diagonal(cov[ok], axis1=1, axis2=2), 1e-12, None))
            z = (((v[ok, :2] - gt[ok, :2]) / sig[:, :2]) ** 2).ravel()
            scale = r["methods"][name].get("cov_scale")
            for k in (r["radar"], "all"):
                z2.setdefault(k, []).append(z)
                from_table[k] = from_table.get(k, False) or scale is None
                used.setdefault(k, set()).add(float(refine_cov_scale(*_SCALE_KEY[name], r["radar"]) if scale is None
                                                    else scale))
        out[name] = {}
        for k, zs in z2.items():
            z = np.concatenate(zs)
            f = float(np.median(z) / 0.4549) if z.size else float("nan")
            out[name][k] = {"factor": f, "n": int(z.size), "scale_used": sorted(used[k]),
                            "scale": [round(u * f, 2) for u in sorted(used[k])], "scale_from_table": from_table[k]}
    return out


def markdown(table: dict, split: str = "test") -> str:
    def f(x, p=3):
        return "–" if x is None else f"{x:.{p}f}"

    lines = [f"| suite (held-out {split}) | frames | method | RMSE x / y / z | bias x / y / z | ≤1σ x / y / z | "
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
                cfar: bool = True, refined: bool = True) -> dict:
    """Per radar preset × motion kind: every shipped checkpoint on ``n_frames`` frames of the training stream's
    TEST split (scene seeds and the held-out layout family never trained on; ``unrio.sim.stream``), and
    CFAR/RANSAC on the same frames (their I/Q simulated again, deterministic) unless ``cfar`` is False.

    The network rows are the RAW read-outs (on the cached spectra). With ``refined`` (and ``cfar``: it needs the
    same re-simulated I/Q) the shipped read-out of UNRIO-velocity is added as ``unrio-velocity:refined``:
    :meth:`NetworkVelocityEstimator.infer` + the ``refined`` measurement on each frame, without a tracked prior
    (a stream scene's frames are independent poses and motions, not a trace), with the refiner's answer shares
    (``refined_share``, ``at_rest_share``, ``kept_prior``)."""
    import torch

    from unrio.cli.train import load_stream_config
    from unrio.model.checkpoint import load_checkpoint
    from unrio.model.data import SpectrumDataset, collate, stream_pool
    from unrio.model.training import velocity_metrics
    from unrio.model.training.calibration import predict_velocity
    from unrio.velocity.network import NetworkVelocityEstimator, default_weights, weight_file_name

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
                net = NetworkVelocityEstimator("velocity", w, preset(e.meta["radar_preset"])) if refined else None
                v = np.full((e.n, 3), np.nan)
                v_r, sig_r = np.full((e.n, 3), np.nan), np.full((e.n, 3), np.nan)
                why = np.full(e.n, "", dtype=object)
                for i, k in enumerate(e.labels["frame_index"]):
                    iq = st.sample(int(k) // fps, int(k) % fps)["_iq"]
                    res = est(0.0, iq)
                    if isinstance(res, VelocityMeasurement):
                        v[i] = res.v_radar
                    if net is not None:
                        res = net.measurement(0.0, net.infer(iq[None]), 0, "refined")
                        if isinstance(res, VelocityMeasurement):
                            v_r[i], sig_r[i] = res.v_radar, np.sqrt(np.diag(res.cov))
                            why[i] = str(res.info.get("refine"))
                ok = np.isfinite(v).all(1)
                ok_r = np.isfinite(v_r).all(1)
                e_c = v - e.labels["v_radar"]
                e_r = v_r - e.labels["v_radar"]
                for g, m in groups.items():
                    row_key = f"{e.meta['radar_preset']}: {g}"
                    if row_key in out and (m & ok).sum() >= 3:
                        out[row_key]["methods"]["cfar-ransac"] = {"answered": float(ok[m].mean()),
                                                              **velocity_metrics(e_c[m & ok])}
                    if net is not None and row_key in out and (m & ok_r).sum() >= 3:
                        w_m = why[m & ok_r]
                        out[row_key]["methods"]["unrio-velocity:refined"] = {
                            "answered": float(ok_r[m].mean()), **velocity_metrics(e_r[m & ok_r], sig_r[m & ok_r]),
                            "refined_share": float(np.mean(w_m == "refined")),
                            "at_rest_share": float(np.mean(w_m == "at_rest")),
                            "kept_prior": int(np.sum(~np.isin(w_m, _OWN_ANSWERS)))}
    return out


def _axis_limit(err: np.ndarray, sig: np.ndarray, reasons: np.ndarray) -> float:
    """Half-height of one error panel: what the shipped read-out needs where it refined (the 99th percentile of
    its errors on every frame it answered itself, refined or at rest, and the 95th percentile of its 2σ on the
    refined frames), with a 30 % margin, at least 0.03 m/s. The raw head, the at-rest σ (0.04 m/s) and
    kept-prior frames may exceed it: they are clipped to the edge (and counted in the panel)."""
    own = np.isin(reasons, _OWN_ANSWERS) & np.isfinite(err)
    e = np.abs(err[own])
    s = sig[(reasons == "refined") & np.isfinite(sig)]
    need = max(np.percentile(e, 99) if e.size else 0.0, 2 * np.percentile(s, 95) if s.size else 0.0)
    return float(max(1.3 * need, 0.03))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges ``[i, j]`` of the True runs of ``mask``."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    return [(int(i), int(j) - 1) for i, j in zip(edges[::2], edges[1::2], strict=True)]


def _weights_id(path: str) -> str:
    """File name and the first 10 hex digits of its SHA-256 (which weights a figure was made with)."""
    import hashlib

    p = Path(path)
    if not p.is_file():
        return p.name or "?"
    return f"{p.name}, sha256 {hashlib.sha256(p.read_bytes()).hexdigest()[:10]}"


def lateral_error_figure(r: dict, path: Path, tag: str = "") -> Path:
    """Per-axis velocity error over time of one trace result of :func:`run_trace`: the shipped read-out
    (:data:`SHIPPED`) with its ±1σ / ±2σ band, the raw network head and CFAR/RANSAC, the truth velocity in a top
    panel, the frames the shipped read-out answered "at rest" shaded and those where the refiner kept the prior
    marked with their gate reason. Each error panel's y-range is the one the shipped read-out needs
    (:func:`_axis_limit`); curves beyond it are clipped to the edge and counted in the panel. 130 dpi; returns
    ``path``. Raises ``ValueError`` naming the trace and field when the shipped read-out is missing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if SHIPPED not in r["methods"]:
        raise ValueError(f"{r['trace']}: field 'methods': the lateral figure needs {SHIPPED!r} (run with "
                         f"--methods {RAW} {SHIPPED} {BASELINE}), found {sorted(r['methods'])}")
    gt = np.asarray(r["v_gt"], float)
    n = len(gt)
    if "t_s" in r:
        t = np.asarray(r["t_s"], float) - float(r["t_s"][0])
        xlabel = "time since the trace's first evaluated frame (s)"
    else:  # results kept from before run_trace stored the frame times
        t, xlabel = np.arange(n, dtype=float), "evaluated frame"
    m = r["methods"][SHIPPED]
    v_s = np.asarray(m["v"], float)
    sig_s = np.sqrt(np.clip(np.diagonal(np.asarray(m["cov"], float), axis1=1, axis2=2), 0, None))
    reasons = np.asarray([str(x) for x in (m.get("reasons") or ["refined"] * n)])
    own = np.isin(reasons, _OWN_ANSWERS)
    kept = sorted(set(reasons[~own]))
    styles = [("X", "C3"), ("D", "C4"), ("s", "C5"), ("P", "C8"), ("v", "C9"), ("*", "C6")]
    kept_style = {k: styles[i % len(styles)] for i, k in enumerate(kept)}
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    rest_spans = [(t[i] - dt / 2, t[j] + dt / 2) for i, j in _runs(reasons == "at_rest")]
    others = [(RAW, f"{RAW}@raw (network head)", "C1"), (BASELINE, "CFAR/RANSAC", "C2")]

    fig, axes = plt.subplots(4, 1, figsize=(10, 10.5), sharex=True, gridspec_kw={"height_ratios": [1.1, 1, 1, 1]})
    top = axes[0]
    for i, (a, c) in enumerate(zip("xyz", ("tab:purple", "tab:brown", "tab:olive"), strict=True)):
        top.plot(t, gt[:, i], color=c, lw=1.1, label=f"truth v_{a}")
    top.plot(t, np.linalg.norm(gt, axis=1), color="k", lw=1.8, ls="--", label="truth speed |v|")
    lo, hi = min(0.0, float(np.nanmin(gt))), max(0.0, float(np.nanmax(np.linalg.norm(gt, axis=1))))
    top.set_ylim(lo - 0.1 * (hi - lo + 1e-3), hi + 0.55 * (hi - lo + 1e-3))  # room for the legend above
    for reason in kept:
        mk, c = kept_style[reason]
        sel = reasons == reason
        top.plot(t[sel], np.full(sel.sum(), lo), mk, color=c, ms=6, ls="none")
    counts = ", ".join(f"{k} {int(np.sum(reasons == k))}" for k in kept) or "none"
    top.set_title(f"truth; the shipped read-out's answer per frame: refined {int(np.sum(reasons == 'refined'))}, "
                  f"at rest {int(np.sum(reasons == 'at_rest'))}, prior kept ({counts}) of {n} frames", fontsize=7.5,
                  loc="left", pad=3)
    top.set_ylabel("truth (m/s, radar frame)")
    top.grid(alpha=0.3)
    top.legend(fontsize=7.5, ncol=4, loc="upper left")
    fig.suptitle(f"{Path(r['trace']).name}: velocity error over time{tag}\nweights: "
                 f"{_weights_id(m.get('weights', ''))}", fontsize=10)

    for i, a in enumerate("xyz"):
        ax = axes[i + 1]
        e_s = v_s[:, i] - gt[:, i]
        lim = _axis_limit(e_s, sig_s[:, i], reasons)
        for t0, t1 in rest_spans:
            ax.axvspan(t0, t1, color="0.85", alpha=0.6, lw=0, zorder=0)
        s = np.clip(sig_s[:, i], 0, 3 * lim)  # kept-prior / at-rest σ can exceed the panel: draw what it shows
        ax.fill_between(t, -2 * s, 2 * s, color="C0", alpha=0.13, lw=0)
        ax.fill_between(t, -s, s, color="C0", alpha=0.28, lw=0)
        notes = []
        for name, label, c in others:
            if name not in r["methods"]:
                continue
            e = np.asarray(r["methods"][name]["v"], float)[:, i] - gt[:, i]
            ok = np.isfinite(e)
            out = ok & (np.abs(e) > lim)
            ax.plot(t, np.clip(e, -lim, lim), color=c, lw=1.0, alpha=0.85)
            if out.any():
                ax.plot(t[out], np.sign(e[out]) * lim, "^" if c == "C1" else "v", color=c, ms=3.5, ls="none")
            notes.append(f"{label.split(' (')[0]}: RMSE {np.sqrt(np.mean(e[ok] ** 2)):.3f}"
                         + (f", {out.sum()} of {ok.sum()} frames beyond ±{lim:.2f} (clipped)" if out.any() else "")
                         + ("" if ok.all() else f", {n - ok.sum()} unanswered"))
        ok = np.isfinite(e_s)
        out_s = ok & (np.abs(e_s) > lim)
        ax.plot(t, np.clip(e_s, -lim, lim), color="C0", lw=1.4)
        cov1 = np.mean(np.abs(e_s[ok]) < sig_s[ok, i]) if ok.any() else float("nan")
        notes.insert(0, f"shipped: RMSE {np.sqrt(np.mean(e_s[ok] ** 2)):.3f}, ≤1σ {cov1:.2f}"
                     + (f", {out_s.sum()} frames clipped" if out_s.any() else ""))
        for reason in kept:
            mk, c = kept_style[reason]
            sel = reasons == reason
            ax.plot(t[sel], np.clip(e_s[sel], -lim, lim), mk, color=c, ms=5.5, ls="none")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylim(-1.1 * lim, 1.1 * lim)
        ax.set_ylabel(f"error v_{a} (m/s)")
        ax.grid(alpha=0.3)
        ax.set_title("  ·  ".join(notes), fontsize=7.5, loc="left", pad=3)
    axes[-1].set_xlabel(xlabel)
    handles = [Line2D([], [], color="C0", lw=1.4, label="shipped: unrio-velocity (refined)"),
               Patch(color="C0", alpha=0.28, lw=0, label="shipped ±1σ"),
               Patch(color="C0", alpha=0.13, lw=0, label="shipped ±2σ"),
               Line2D([], [], color="C1", lw=1, label=f"{RAW}@raw (network head)"),
               Line2D([], [], color="C2", lw=1, label="CFAR/RANSAC"),
               Line2D([], [], color="0.4", marker="^", ls="none", ms=4, label="clipped at the panel edge"),
               Patch(color="0.85", alpha=0.6, lw=0, label="shipped answered 'at rest' (v = 0, σ 0.04)")]
    handles += [Line2D([], [], color=kept_style[k][1], marker=kept_style[k][0], ls="none", ms=5.5,
                       label=f"prior kept: {k}") for k in kept]
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.018), ncol=4, fontsize=7.5,
               frameon=False)
    fig.text(0.5, 0.004, "error = estimate − truth (radar frame); band: the shipped read-out's own σ around zero; "
             "each error panel's range is what the shipped read-out needs, curves beyond it are clipped",
             fontsize=7, ha="center")
    fig.tight_layout(rect=(0, 0.075, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def figures(results: list[dict], out: Path, tag: str = "") -> list[Path]:
    """Reliability diagram (observed vs nominal per-axis coverage, IQ1M held-out suites pooled; raw read-outs
    dashed, refined = shipped read-outs solid) and :func:`lateral_error_figure` of the first held-out
    indoor-lateral test trace (``lateral_error_heldout<tag>.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import norm

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    levels = np.linspace(0.05, 0.99, 30)
    fig, ax = plt.subplots(figsize=(5, 5))
    for k, name in enumerate(("unrio-velocity", "unrio-doppler", "unrio-doppler-unc", "grt")):
        for variant, ls in ((name, "--"), (f"{name}:refined", "-")):
            rows = [r for r in results if variant in r["methods"] and r["radar"].startswith("iq1m")]
            if not rows:
                continue
            v, cov, gt = _pooled(rows, variant)
            ok = np.isfinite(v).all(1)
            z = np.abs(v[ok] - gt[ok]) / np.sqrt(np.clip(np.diagonal(cov[ok], axis1=1, axis2=2), 1e-12, None))
            label = f"{variant.split(':')[0]} (refined, shipped)" if variant != name else \
                (f"{name}@raw" if name != "grt" else name)
            ax.plot(levels, [np.mean(z < norm.ppf(0.5 + p / 2)) for p in levels], ls, color=f"C{k}", label=label)
    ax.plot([0, 1], [0, 1], "k:", lw=1)
    ax.set_xlabel("nominal coverage (Gaussian, per axis)")
    ax.set_ylabel("observed share of errors inside")
    iq1m = [r for r in results if r["radar"].startswith("iq1m")]
    suites = sorted({Path(r["trace"]).parent.parent.name for r in iq1m})
    ax.set_title(f"reliability, held-out IQ1M traces{tag} ({len(iq1m)} pooled)\n{', '.join(suites)}", fontsize=8.5)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(out / f"model-reliability{tag.replace(' ', '-')}.png")
    fig.savefig(paths[-1], dpi=130)
    plt.close(fig)
    lat = sorted((r for r in results if "/indoor-lateral/test/" in r["trace"] and SHIPPED in r["methods"]),
                 key=lambda r: r["trace"])
    if lat:
        paths.append(lateral_error_figure(lat[0], out / f"lateral_error_heldout{tag.replace(' ', '-')}.png", tag))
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
    ap.add_argument("--imu-track", action=argparse.BooleanOptionalAction, default=None,
                    help="refined read-outs with (or, --no-imu-track, without: the last-answer track, as before) the "
                    "IMU-propagated tracked prior (unrio.velocity.imu_track) on traces with an IMU; default: as the "
                    "runner's front end (unrio.velocity.network.IMU_TRACK, on); raw files carry '__imu'")
    ap.add_argument("--kept-prior", choices=("keep", "inflate", "reject"), default=None,
                    help="refined read-outs: what a frame the refiner kept in a picked interval emits "
                    "(unrio.velocity.network.KEPT_PRIOR; default: the shipped policy); raw files carry '__kept-…' "
                    "unless keep")
    ap.add_argument("--pitch-calib", action=argparse.BooleanOptionalAction, default=None,
                    help="refined read-outs with (or without) the per-trace pitch calibration against the IMU "
                    "(unrio.velocity.pitch_calib; default: as the runner's front end, network.PITCH_CALIB); raw files "
                    "carry '__pitch' when on")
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
    if args.kept_prior is not None:
        from unrio.velocity import network

        network.KEPT_PRIOR = args.kept_prior
    if args.pitch_calib is not None:
        global PITCH_OVERRIDE
        PITCH_OVERRIDE = args.pitch_calib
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
                                 track=not args.no_track, imu_track=args.imu_track))
        print(f"{p.name}: {results[-1]['n']} frames, {time.perf_counter() - t0:.0f} s", flush=True)
    table = summarise(results)
    if args.figures is not None:
        for f in figures(results, args.figures, f" {args.tag}" if args.tag else ""):
            print(f"wrote {f}")
    args.out.mkdir(parents=True, exist_ok=True)
    by_speed = speed_bins(results)
    (args.out / "eval_velocity.json").write_text(json.dumps({"table": table, "by_speed": by_speed,
                                                             "traces": [r["trace"] for r in results]}, indent=1))
    print(markdown(table, args.split))
    if by_speed:
        print("\nby speed (|v| / v_max of the trace's radar; aliased suites):\n" + speed_markdown(by_speed))
    for group, g in table.items():
        for name, m in g["methods"].items():
            if "ms_refine" in m:
                print(f"{group} {name}: refine {m['ms_refine']:.1f} ms/frame, network pass {m['ms_network']:.1f} "
                      f"ms/frame (ratio {m['ms_refine'] / m['ms_network']:.2f}), refined {m['refined_share']:.0%}, "
                      f"at rest {m['at_rest_share']:.0%}, kept prior {m['kept_prior']} (of them unanswered: "
                      f"{m['kept_rejected']}), scale fit "
                      f"median(e²/σ²)/0.455 (x, y, refined frames) {m['scale_fit']:.2f}")
    for name, per in pooled_scale_fit(results).items():
        for k, p in per.items():
            print(f"pooled scale fit {name} [{k}]: factor {p['factor']:.3f} over {p['n']} (x, y of refined frames), "
                  f"scale {p['scale_used']} → {p['scale']}" + (
                      " (scale used read from the current table: results in OUT/raw made before the records kept "
                      "it; rerun with --fresh)" if p["scale_from_table"] else ""))


if __name__ == "__main__":
    main()
