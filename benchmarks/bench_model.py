"""Per-frame inference time of the learned front ends (batch 1, fp32 and bf16), front end included.

    .venv/bin/python benchmarks/bench_model.py [--repeat 30] [--threads 1] [--radar iq1m-indoor]

Times ``NetworkVelocityEstimator(...)(t, iq)`` end to end (IQ → TorchSpectrum cube → network →
velocity + covariance, WLS for the Doppler branches) and its parts, and the CFAR/RANSAC baseline on the
same frame in the same run; prints the median (and 90th percentile) ms per frame and the share of the
radar's frame period. Uses the shipped weights (or random weights of the cpu preset with --random).
"""

from __future__ import annotations

import argparse
import os
import statistics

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
    args = ap.parse_args()
    import torch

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


if __name__ == "__main__":
    main()
