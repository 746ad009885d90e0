"""Learning curves of stream-training runs: held-out RMSE per axis and 1σ coverage against frames seen and
CPU-hours, from each run's ``log.jsonl`` (one record per held-out evaluation). Both axes are cumulative over
the chain of runs the shipped files come from: a run's frames are offset by the frames its init checkpoint had
recorded (``compute.total − compute.run`` in the run's ``last.safetensors``), and ``cpu_hours`` is logged cumulative.
Runs that continue one another (``runs-train/s2-velocity runs-train/1220b/s2-velocity``) join into one curve.

    .venv/bin/python experiments/plot_learning_curve.py runs-train/stream-s2-velocity runs-train/stream-s2-doppler \\
        --out benchmarks/figures/learning_curve.png

Doppler-branch runs plot the WLS velocity of the Doppler image (``wls_doppler_*`` if present, else
``wls_depth_*``, else ``wls_uniform_*``). Prints the last record of every run (the curve's end point).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _prefix(val: dict) -> str:
    for p in ("", "wls_doppler_", "wls_depth_", "wls_uniform_"):
        if f"{p}rmse_x_mps" in val:
            return p
    return ""


def recorded_before(run: Path) -> int:
    """Frames the run's init checkpoint had seen (0 when its metadata has no compute record)."""
    from unrio.model.checkpoint import read_metadata

    f = run / "last.safetensors"
    if not f.is_file():
        return 0
    comp = read_metadata(f).get("compute") or {}
    tot, this = comp.get("total") or {}, comp.get("run") or {}
    return int((tot.get("frames_seen") or 0) - (this.get("frames_seen") or 0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("learning_curve.png"))
    args = ap.parse_args()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex="col")
    for run in args.runs:
        recs = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines() if line.strip()]
        recs = [r for r in recs if r.get("val")]
        if not recs:
            print(f"{run}: no held-out evaluation yet")
            continue
        p = _prefix(recs[-1]["val"])
        before = recorded_before(run)
        name = run.name if run.parent.name in ("runs-train", "") else f"{run.parent.name}/{run.name}"
        frames = [before + r.get("frames_seen", 0) for r in recs]
        cpu = [r.get("cpu_hours", 0.0) for r in recs]
        for col, x in enumerate((frames, cpu)):
            for a, style in zip("xyz", ("-", "--", ":"), strict=True):
                axes[0, col].plot(x, [r["val"].get(f"{p}rmse_{a}_mps") for r in recs], style, label=f"{name} {a}")
                if f"{p}cov1_{a}" in recs[-1]["val"]:
                    axes[1, col].plot(x, [r["val"].get(f"{p}cov1_{a}") for r in recs], style, label=f"{name} {a}")
        last = recs[-1]
        print(f"{run}: step {last['step']}, frames {last.get('frames_seen')} (cumulative {frames[-1]}), CPU-h {last.get('cpu_hours', 0):.2f}: "
              + ", ".join(f"{k}={last['val'][k]:.3f}" for k in sorted(last["val"])
                          if k.startswith((f"{p}rmse_", f"{p}bias_", f"{p}cov1_", f"{p}cov2_", f"{p}nll"))))
    axes[0, 0].set_ylabel("held-out RMSE (m/s)")
    axes[1, 0].set_ylabel("held-out 1σ coverage")
    axes[1, 0].set_xlabel("frames seen (cumulative, recorded)")
    axes[1, 1].set_xlabel("CPU-hours (cumulative, recorded)")
    for ax in axes[1]:
        ax.axhspan(0.60, 0.76, color="0.9")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    axes[0, 1].legend(fontsize=7)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
