"""The training loop's held-out stream metric split by speed (issue #12): raw velocity head of checkpoints on the
stream's val frames (the same cached 256 frames ``unrio train --stream … --val-frames 256`` evaluates), as median and
p90 of |error|, RMSE below and at/above 1 v_max, and the share of frames with an error above 1 m/s.

    .venv/bin/python benchmarks/stream_val_by_speed.py src/unrio/weights/unrio-velocity-iq1m.safetensors \\
        runs-train/1220e/s2-velocity/last.safetensors [--stream configs/train/stream.yaml] [--frames 256]

Why: the loop's RMSE over those frames is decided by its ~60 aliased frames (≥ 1 v_max, up to 3.5); continued runs that
learned the typical frame better looked worse by it (benchmarks/RESULTS_model.md, "fourth session")."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def by_speed(checkpoint: Path, stream: str, frames: int, cache: str) -> dict:
    import torch

    from unrio.cli.train import load_stream_config
    from unrio.model.data import SpectrumDataset, stream_pool
    from unrio.model.training.calibration import predict_velocity
    from unrio.model.training.loop import _val_loader, build_model
    from unrio.model.training.recipes import TrainConfig

    cfg = TrainConfig(stage=2, branch="velocity")
    model, _ = build_model(cfg, checkpoint)
    model.eval()
    val_cfg = load_stream_config(stream).for_split("val").model_copy(update={"ood_fraction": 0.0})
    entries = stream_pool(val_cfg, model.cfg, frames, cache, progress=False)
    errs, speed = [], []
    with torch.no_grad():
        for b in _val_loader(SpectrumDataset(entries, None, seed=cfg.seed)):
            v = predict_velocity(model, b, "velocity")["velocity"][0]
            errs.append((v - b["v_radar"].double()).numpy())
            speed.append((torch.linalg.norm(b["v_radar"], dim=1) / b["v_max_mps"]).numpy())
    e, s = np.concatenate(errs), np.concatenate(speed)
    a = np.abs(e)
    slow, fast = s < 1, s >= 1
    return {"n": len(e), "n_fast": int(fast.sum()), "median": np.median(a, 0), "p90": np.percentile(a, 90, 0),
            "rmse_slow": np.sqrt((e[slow] ** 2).mean(0)), "rmse_fast": np.sqrt((e[fast] ** 2).mean(0)),
            "gross": float((a.max(1) > 1).mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", type=Path, nargs="+")
    ap.add_argument("--stream", default="configs/train/stream.yaml")
    ap.add_argument("--frames", type=int, default=256)
    ap.add_argument("--cache", default="cache/spectra")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    for c in args.checkpoints:
        if not c.is_file():
            raise SystemExit(f"{c}: no such checkpoint")
    print("| checkpoint | median \\|e\\| x / y / z | p90 | RMSE < 1 v_max | RMSE ≥ 1 v_max (frames) | error > 1 m/s |")
    print("|---|---|---|---|---|---:|")
    for c in args.checkpoints:
        r = by_speed(c, args.stream, args.frames, args.cache)
        f = lambda v: " / ".join(f"{x:.3f}" for x in v)  # noqa: E731
        print(f"| {c} | {f(r['median'])} | {f(r['p90'])} | {f(r['rmse_slow'])} | {f(r['rmse_fast'])} ({r['n_fast']}) | "
              f"{100 * r['gross']:.1f} % |", flush=True)


if __name__ == "__main__":
    main()
