"""Choose among training checkpoints by the SHIPPED read-out on held-out trace suites (issue #12).

Training selects on its own held-out metric (the raw head's RMSE on 256 stream frames), but what unrio ships is the
refined read-out (``unrio-velocity:refined``: the network prior refined against the dense spectrum, fused with it and
gated by its covariance), and the two do not move together: the 2026-12-20 second campaign improved the stream metric
and made the refined read-out worse on the suites' val split (benchmarks/RESULTS_model.md). This tool evaluates each
candidate the way it would ship — an fp16 copy under the shipped file name, beside the other shipped files — with
``benchmarks/eval_velocity.py`` on the **val** split (scene seeds disjoint from training and from test), and ranks it
against the shipped files measured in the same run.

Score (declared before any candidate is seen): per suite group the horizontal RMSE ``√(rmse_x² + rmse_y²)``, divided by
the shipped files' value on the same group; the score is the geometric mean of those ratios over the groups, so each
suite counts once whatever its speed (outdoor-fast's metres per second do not drown the indoor centimetres). Below 1 is
better than shipped. ``select.json`` records every candidate's table and the choice.

    python benchmarks/select_checkpoint.py runs-train/1220c/s2-velocity/checkpoints/*.safetensors \\
        --role unrio-velocity-iq1m.safetensors --method unrio-velocity:refined --out runs/select-1220c
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SUITES = ("indoor-forward", "indoor-lateral", "indoor-dynamic", "outdoor-fast")


def _digest(path: Path) -> str:
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()[:12]


def weights_dir(ckpt: Path | None, role: str, shipped: Path, out: Path) -> Path:
    """``out`` holding the shipped files, with ``role`` replaced by an fp16 copy of ``ckpt`` (None: shipped as is)."""
    from unrio.model.checkpoint import load_checkpoint, save_checkpoint

    out.mkdir(parents=True, exist_ok=True)
    if not (shipped / role).is_file():
        raise FileNotFoundError(f"select_checkpoint: --role {role}: no such file in {shipped}")
    for f in shipped.glob("*.safetensors"):
        if ckpt is None or f.name != role:
            shutil.copyfile(f, out / f.name)
    if ckpt is not None:
        model, meta = load_checkpoint(ckpt)
        save_checkpoint(model, out / role, meta, half=True)
    return out


def horizontal(m: dict) -> float:
    return math.hypot(m["rmse_x_mps"], m["rmse_y_mps"])


def score(table: dict, base: dict, method: str) -> tuple[float, dict[str, float]]:
    """Geometric mean over the groups both tables have of horizontal RMSE / the baseline's (module docstring)."""
    ratios = {}
    for group, g in table.items():
        b = base.get(group, {}).get("methods", {}).get(method)
        m = g.get("methods", {}).get(method)
        if b is None or m is None:
            continue
        ratios[group] = horizontal(m) / max(horizontal(b), 1e-6)
    if not ratios:
        raise ValueError(f"select_checkpoint: no suite group has method {method!r} in both tables")
    return math.exp(sum(math.log(max(r, 1e-9)) for r in ratios.values()) / len(ratios)), ratios


def evaluate(wdir: Path, out: Path, args) -> dict:
    """Run eval_velocity on ``wdir`` (results kept in ``out``; reused when ``out/eval_velocity.json`` exists)."""
    js = out / "eval_velocity.json"
    if not js.is_file():
        cmd = [sys.executable, str(HERE / "eval_velocity.py"), "--data", str(args.data), "--split", args.split,
               "--stride", str(args.stride), "--suites", *args.suites, "--methods", args.method,
               "--weights-dir", str(wdir), "--out", str(out), "--fresh"] + (["--no-imu-track"] if args.no_imu_track else [])
        log = out.with_suffix(".log")
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(log, "w") as f:
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT).returncode
        if rc != 0 or not js.is_file():
            raise RuntimeError(f"select_checkpoint: eval_velocity failed (rc {rc}) on {wdir}; see {log}")
    return json.loads(js.read_text())["table"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", nargs="+", type=Path)
    ap.add_argument("--role", required=True, help="shipped file the candidates replace, e.g. "
                    "unrio-velocity-iq1m.safetensors")
    ap.add_argument("--method", default="unrio-velocity:refined", help="eval_velocity method scored")
    ap.add_argument("--shipped", type=Path, default=ROOT / "src" / "unrio" / "weights")
    ap.add_argument("--data", type=Path, default=Path("data/heldout"))
    ap.add_argument("--split", default="val", help="never test: the choice would be tuned on it")
    ap.add_argument("--suites", nargs="*", default=list(SUITES))
    ap.add_argument("--stride", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("runs/select"))
    ap.add_argument("--no-imu-track", action="store_true", help="refined read-outs with the last-answer track "
                    "(default: eval_velocity's, the shipped IMU-propagated track)")
    args = ap.parse_args()
    if args.split == "test":
        raise SystemExit("select_checkpoint: --split test would select on the test split; use val")
    for c in args.checkpoints:
        if not c.is_file():
            raise SystemExit(f"select_checkpoint: checkpoint {c}: no such file")
    args.out.mkdir(parents=True, exist_ok=True)
    base_key = f"shipped-{_digest(args.shipped / args.role)}"
    base = evaluate(weights_dir(None, args.role, args.shipped, args.out / base_key / "weights"),
                    args.out / base_key / "eval", args)
    rows = [{"name": "shipped", "path": str(args.shipped / args.role), "score": 1.0,
             "ratios": dict.fromkeys(base, 1.0), "table": base}]
    for c in args.checkpoints:
        key = f"{c.stem}-{_digest(c)}"
        wdir = args.out / key / "weights"
        table = evaluate(wdir if (wdir / args.role).is_file() else weights_dir(c, args.role, args.shipped, wdir),
                         args.out / key / "eval", args)
        s, ratios = score(table, base, args.method)
        name = f"{c.parent.name}/{c.stem}" if c.stem in ("model", "best", "last") else c.stem
        rows.append({"name": name, "path": str(c), "score": s, "ratios": ratios, "table": table})
        print(f"{c}: score {s:.3f}", flush=True)
    groups = list(base)
    print("\n| candidate | score | " + " | ".join(f"{g} x / y" for g in groups) + " |")
    print("|---|---|" + "---|" * len(groups))
    for r in rows:
        cells = []
        for g in groups:
            m = r["table"].get(g, {}).get("methods", {}).get(args.method)
            cells.append(f"{m['rmse_x_mps']:.3f} / {m['rmse_y_mps']:.3f}" if m else "–")
        print(f"| {r['name']} | {r['score']:.3f} | " + " | ".join(cells) + " |")
    best = min(rows, key=lambda r: r["score"])
    print(f"\nchoice: {best['name']} (score {best['score']:.3f}; < 1 beats the shipped file on {args.split})")
    (args.out / "select.json").write_text(json.dumps({"method": args.method, "role": args.role, "split": args.split,
                                                      "suites": args.suites, "stride": args.stride,
                                                      "choice": best["path"], "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
