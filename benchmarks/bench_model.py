"""Per-frame inference time of the learned front ends (batch 1, fp32 and bf16), front end included.

    .venv/bin/python benchmarks/bench_model.py [--repeat 30] [--threads 1] [--radar iq1m-indoor]
    .venv/bin/python benchmarks/bench_model.py --feed [--batches 12] [--workers 0 1 2] [--preset cpu]

    .venv/bin/python benchmarks/bench_model.py --refine TRACE [--branch doppler] [--frames 100] [--skip 60]
                                               [--profile 20] [--against OTHER/refine.py]

``--refine``: the spectral refiner of a refined read-out (issue #12), replayed on a trace's frames. The front end
runs on frames 0 … skip + frames − 1 as in ``unrio run`` (tracked prior included); the refiner's inputs of the last
``frames`` are kept and replayed (min of ``--repeat`` runs per frame), with the path each frame took (at rest,
prior accepted, searched — the grid search runs when no start's own cells are clearly consistent; "prior accepted
(starts agreed)": the two starts of an interval the IMU track picked agreed, ``RefineSettings.start_agree_mps``). ``--profile N``:
cProfile's top N (internal time) over the replays. ``--against FILE``: another ``refine.py`` (e.g. a patch in a
private tree) replayed on the same inputs, alternating with this checkout's frame by frame in the same process:
the time ratio and whether the answers are bit-identical.

``--feed``: what feeds the optimiser faster on this machine — frames simulated on the fly by the training
stream (:class:`unrio.sim.stream.SimStream`, DataLoader with 0/1/2 worker processes) or frames read from a
pre-generated pool of the same stream (:func:`unrio.model.data.stream_pool`, float16 memmap + augmentation).
It prints frames/s of each source alone, the optimiser's own rate (stage-2 velocity steps on one batch held
in memory), and the end-to-end steps/s of a training loop fed by each (measured in the same run).

Times ``NetworkVelocityEstimator(...)(t, iq)`` end to end (IQ → TorchSpectrum cube → network →
velocity + covariance, WLS for the Doppler branches) and its parts, and the CFAR/RANSAC baseline on the
same frame in the same run; prints the median (and 90th percentile) ms per frame and the share of the
radar's frame period. Uses the shipped weights (or random weights of the cpu preset with --random).
"""

from __future__ import annotations

import argparse
import os
import statistics

import numpy as np

from unrio.timing import time_calls_ms


def timeit(fn, repeat: int, warmup: int = 3) -> tuple[float, float]:
    ts = sorted(time_calls_ms(fn, repeat, warmup))
    return statistics.median(ts), ts[int(0.9 * (len(ts) - 1))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--radar", default="iq1m-indoor")
    ap.add_argument("--random", action="store_true", help="random cpu-preset weights instead of the shipped ones")
    ap.add_argument("--feed", action="store_true", help="stream vs pre-generated pool feed rates (see above)")
    ap.add_argument("--batches", type=int, default=12, help="--feed: batches per measurement")
    ap.add_argument("--batch", type=int, default=16, help="--feed: frames per batch")
    ap.add_argument("--workers", type=int, nargs="*", default=[0, 1, 2], help="--feed: DataLoader worker counts")
    ap.add_argument("--preset", default="cpu", help="--feed: model preset")
    ap.add_argument("--refine", metavar="TRACE", help="replay the refiner of --branch's refined read-out (see above)")
    ap.add_argument("--branch", default="doppler", help="--refine: network branch")
    ap.add_argument("--frames", type=int, default=100, help="--refine: frames replayed")
    ap.add_argument("--skip", type=int, default=60, help="--refine: frames run before (the track, the static start)")
    ap.add_argument("--profile", type=int, default=0, help="--refine: print cProfile's top N")
    ap.add_argument("--against", help="--refine: another refine.py to replay on the same inputs")
    args = ap.parse_args()
    import torch

    if args.refine:
        if args.frames < 1 or args.skip < 0:
            ap.error(f"--refine: --frames expected ≥ 1, found {args.frames}; --skip expected ≥ 0, found {args.skip}")
        torch.set_num_threads(args.threads)
        refine_replay(args)
        return

    if args.feed:
        torch.set_num_threads(args.threads)
        feed(args)
        return

    torch.set_num_threads(args.threads)
    from unrio.radar.config import preset
    from unrio.radar.synth import example_targets, point_targets_iq
    from unrio.velocity.network import NetworkVelocityEstimator
    from unrio.velocity.pointcloud import CfarVelocityEstimator

    radar = preset(args.radar)
    iq = point_targets_iq(radar, example_targets(radar), noise_std=1.0)
    period_ms = radar.frame_period_s * 1e3
    weights = {}
    if args.random:
        import tempfile

        from unrio.model.checkpoint import save_checkpoint
        from unrio.model.config import load_model_config
        from unrio.model.network import UnrioNet

        tmp = tempfile.mkdtemp()
        for branch, over in (("velocity", {}), ("doppler", {}),
                             ("grt", {"encoding": "grt", "uncertainty": False, "doppler_uncertainty": False})):
            m = UnrioNet(load_model_config("cpu", **over))
            meta = {"branch": branch, "stage": 3 if branch != "grt" else 2,
                    "radar_presets": {radar.name: {"radar": radar.model_dump(mode="json")}}}
            weights[branch] = save_checkpoint(m, f"{tmp}/{branch}.safetensors", meta)
        weights["doppler-unc"] = weights["doppler"]
    load = os.getloadavg()[0]
    print(f"radar {radar.name}, frame period {period_ms:.0f} ms, torch threads {args.threads}, "
          f"load average {load:.1f} on {os.cpu_count()} CPUs, median (p90) of {args.repeat} runs")
    cfar = CfarVelocityEstimator(radar)
    base, base90 = timeit(lambda: cfar(0.0, iq), args.repeat)
    rows = [("cfar-ransac (baseline)", "fp32", base, base90)]
    for branch in ("velocity", "doppler", "doppler-unc", "grt"):
        for dtype in ("fp32", "bf16"):
            est = NetworkVelocityEstimator(branch, weights.get(branch), radar, dtype=dtype)
            med, p90 = timeit(lambda est=est: est(0.0, iq), args.repeat)
            rows.append((est.name, dtype, med, p90))
    est = NetworkVelocityEstimator("velocity", weights.get("velocity"), radar)
    fe, fe90 = timeit(lambda: est.spectrum(iq[None]), args.repeat)
    rows.append(("  front end only (TorchSpectrum)", "fp32", fe, fe90))
    print(f"| method | dtype | ms / frame | p90 ms | share of {period_ms:.0f} ms | × CFAR/RANSAC |")
    print("|---|---|---|---|---|---|")
    for name, dtype, med, p90 in rows:
        print(f"| {name} | {dtype} | {med:.1f} | {p90:.1f} | {100 * med / period_ms:.0f}% | {med / base:.2f} |")


def _track_kw(refiner, r: dict) -> dict:
    """The recorded frame's ``refine`` keywords (the tracked prior and whatever else the front end passed:
    ``track_source``, ``row_offset_scale``, ``imu_still``, …), only those the replaying refiner takes — an older
    refine.py (``--against``) gets the track as a last-answer one and none of the later keywords."""
    import inspect

    params = inspect.signature(refiner.refine).parameters
    return {k: v for k, v in r["kw"].items() if k in params}


def _record_refine(args) -> tuple[object, list[dict]]:
    """Run the refined read-out of ``args.branch`` over the trace; the refiner and the inputs of the timed frames."""
    from unrio.datasets.registry import open_trace
    from unrio.datasets.sync import Synchronizer
    from unrio.errors import ConfigError
    from unrio.velocity.measurement import Frame
    from unrio.velocity.network import NetworkFrontEnd, NetworkVelocityEstimator

    tr = open_trace(args.refine)
    sync = Synchronizer(tr, skip_invalid=True)
    if len(sync) < args.skip + args.frames:
        raise ConfigError(f"{args.refine}: field 'frames': expected ≥ {args.skip + args.frames} radar frames "
                          f"(--skip {args.skip} + --frames {args.frames}), found {len(sync)}")
    est = NetworkVelocityEstimator(args.branch, None, tr.radar)
    fe = NetworkFrontEnd(est, "refined")
    ref = est.refiner("default")
    run, rec = ref.refine, []

    def keep(cube, v0, cov0, dc=None, **kw):
        r = run(cube, v0, cov0, dc, **kw)
        if len(rec) < args.frames and k >= args.skip:
            track = kw.get("track")
            kw["track"] = None if track is None else tuple(np.array(a) for a in track)
            rec.append({"args": (np.array(cube), np.array(v0), np.array(cov0), np.array(dc)), "index": k, "kw": kw})
        return r

    ref.refine = keep
    for k, b in enumerate(sync):
        if k >= args.skip + args.frames:
            break
        fe(Frame(tr, b))
    del ref.refine
    return ref, rec


def refine_replay(args) -> None:
    import cProfile
    import dataclasses
    import importlib.util
    import io
    import pstats
    import sys
    import time
    from collections import Counter

    from unrio.eval.runtime import _refine_path

    ref, rec = _record_refine(args)
    other = None
    if args.against:
        spec = importlib.util.spec_from_file_location("refine_against", args.against)
        mod = importlib.util.module_from_spec(spec)
        sys.modules["refine_against"] = mod
        spec.loader.exec_module(mod)
        # only the settings the other RefineSettings has (an older refine.py lacks the newer fields)
        theirs = {f.name for f in dataclasses.fields(mod.RefineSettings)}
        ours = {f.name: getattr(ref.settings, f.name) for f in dataclasses.fields(ref.settings)}
        left = sorted(set(ours) - theirs)
        if left:
            print(f"against {args.against}: its RefineSettings lacks {', '.join(left)} (left out)")
        other = mod.SpectralRefiner(ref.radar, ref.cube_shape,
                                    mod.RefineSettings(**{k: v for k, v in ours.items() if k in theirs}))
    ts = np.full((2, len(rec)), np.inf)
    paths, same, dv, dcov = [], True, 0.0, 0.0
    for rep in range(args.repeat):
        for i, r in enumerate(rec):
            out = [None, None]
            for which in ((0, 1) if (i + rep) % 2 else (1, 0)) if other is not None else (0,):
                obj = (ref, other)[which]
                searched = []
                if which == 0 and rep == 0:
                    obj.search = lambda *a, _s=searched, _f=type(obj).search.__get__(obj): (_s.append(1), _f(*a))[1]
                    agreed = obj.prior_counts["starts_agreed"]
                t0 = time.perf_counter()
                out[which] = obj.refine(*r["args"], **_track_kw(obj, r))
                ts[which, i] = min(ts[which, i], time.perf_counter() - t0)
                if which == 0 and rep == 0:
                    del obj.search
                    # a prior accepted because the picked interval's two starts agreed (RefineSettings.start_agree_mps)
                    # is listed on its own
                    paths.append(_refine_path(out[0], bool(searched))
                                 + (" (starts agreed)" if obj.prior_counts["starts_agreed"] > agreed else ""))
            if other is not None:
                a, b = out
                same &= bool(np.array_equal(a.v, b.v) and np.array_equal(a.cov, b.cov) and a.reason == b.reason)
                dv, dcov = max(dv, float(np.abs(a.v - b.v).max())), max(dcov, float(np.abs(a.cov - b.cov).max()))
    t = 1e3 * ts[0]
    load = os.getloadavg()[0]
    print(f"{args.refine}: {args.branch} refined read-out, {len(rec)} frames after {args.skip}, min of {args.repeat} "
          f"replays per frame, torch threads {args.threads}, load average {load:.1f} on {os.cpu_count()} CPUs")
    print("| path | frames | refine median ms | mean ms | p95 ms |")
    print("|---|---:|---:|---:|---:|")
    for p, n in [*Counter(paths).most_common(), ("all", len(paths))]:
        m = np.array([q == p or p == "all" for q in paths])
        print(f"| {p} | {n} | {np.median(t[m]):.2f} | {t[m].mean():.2f} | {np.percentile(t[m], 95):.2f} |")
    if other is not None:
        print(f"\nagainst {args.against}: sum of refine times {ts[1].sum() / ts[0].sum():.3f} × this checkout's "
              f"(median frame {np.median(ts[1]) * 1e3:.2f} vs {np.median(t):.2f} ms); answers bit-identical: {same} "
              f"(max |Δv| {dv:.3g} m/s, max |Δcov| {dcov:.3g})")
    if args.profile:
        pr = cProfile.Profile()
        pr.enable()
        for r in rec:
            ref.refine(*r["args"], **_track_kw(ref, r))
        pr.disable()
        buf = io.StringIO()
        pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(args.profile)
        print(buf.getvalue())


def feed(args) -> None:
    import tempfile
    import time

    import torch

    from unrio.model.augment import Augment
    from unrio.model.config import load_model_config
    from unrio.model.data import SpectrumDataset, collate, stream_pool
    from unrio.model.network import UnrioNet
    from unrio.model.training.recipes import load_train_config, objective, set_trainable
    from unrio.sim.stream import StreamConfig, stream_for_model

    mc = load_model_config(args.preset)
    sc = StreamConfig()
    nb, B = args.batches, args.batch
    aug = Augment()
    print(f"model preset {args.preset}, batch {B}, {nb} batches per measurement, torch threads {args.threads}, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; stream presets {dict(sc.presets)}")
    tmp = tempfile.mkdtemp()
    t = time.perf_counter()
    pool = stream_pool(sc, mc, nb * B, tmp, batch=B, progress=False)
    gen_s = time.perf_counter() - t
    ds = SpectrumDataset(pool, aug)
    rows = [("pool generation (one process, once)", nb * B / gen_s)]

    def rate(loader) -> tuple[float, list]:
        t0, batches = time.perf_counter(), []
        for b in loader:
            batches.append(b)
            if len(batches) == nb:
                break
        return nb * B / (time.perf_counter() - t0), batches

    src = {}
    for w in args.workers:
        kw = {"num_workers": w, **({"prefetch_factor": 2} if w else {})}
        st = stream_for_model(sc, mc.spectrum_config, mc.geometry, B, start=1000, augment=aug)
        fps, _ = rate(torch.utils.data.DataLoader(st, batch_size=None, **kw))
        rows.append((f"stream, on the fly, {w} worker(s)", fps))
        src[f"stream w={w}"] = lambda kw=kw: torch.utils.data.DataLoader(
            stream_for_model(sc, mc.spectrum_config, mc.geometry, B, start=2000, augment=aug), batch_size=None, **kw)
    fps, _ = rate(torch.utils.data.DataLoader(ds, batch_size=B, shuffle=True, collate_fn=collate))
    rows.append(("pool (float16 memmap + augmentation), 0 workers", fps))
    src["pool w=0"] = lambda: torch.utils.data.DataLoader(ds, batch_size=B, shuffle=True, collate_fn=collate)

    cfg = load_train_config(2, "velocity", preset=args.preset, direction_weight=1.0)
    model = UnrioNet(mc)
    params = set_trainable(model, 2, "velocity")
    opt = torch.optim.AdamW(params, lr=1e-4)
    loss_fn = objective(cfg, mc)

    def step(b) -> None:
        loss, _ = loss_fn(model(b, heads=("velocity",)), b)
        opt.zero_grad()
        loss.backward()
        opt.step()

    one = next(iter(src["pool w=0"]()))
    t0 = time.perf_counter()
    for _ in range(nb):
        step(one)
    opt_rate = nb / (time.perf_counter() - t0)
    print("| source | frames / s | × optimiser demand |")
    print("|---|---|---|")
    for name, f in rows:
        print(f"| {name} | {f:.1f} | {f / (opt_rate * B):.2f} |")
    print(f"\noptimiser alone: {opt_rate:.2f} steps/s = {opt_rate * B:.1f} frames/s demanded")
    print("| training loop fed by | steps / s | × optimiser alone |")
    print("|---|---|---|")
    for name, make in src.items():
        t0, n = time.perf_counter(), 0
        for b in make():
            step(b)
            n += 1
            if n == nb:
                break
        r = n / (time.perf_counter() - t0)
        print(f"| {name} | {r:.2f} | {r / opt_rate:.2f} |")


if __name__ == "__main__":
    main()
