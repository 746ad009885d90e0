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


def eval_args(args) -> dict:
    """What an evaluation's numbers depend on besides the weights (a kept result is reused only when they match)."""
    return {"data": str(args.data), "split": args.split, "stride": args.stride, "suites": list(args.suites),
            "method": args.method, "imu_track": not args.no_imu_track}


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def evaluate(wdir: Path, out: Path, args) -> tuple[dict, str]:
    """Run eval_velocity on ``wdir``; returns its table and the code revision it was made with. Results are kept in
    ``out`` with the arguments (``args.json``) and reused only when those match (and not ``--fresh``); the revision
    is reported, not matched (the final choice should be re-run on one revision: ``--fresh``)."""
    js, aj = out / "eval_velocity.json", out / "args.json"
    want = eval_args(args)
    kept = json.loads(aj.read_text()) if aj.is_file() else None
    if args.fresh or not js.is_file() or kept is None or kept.get("args") != want:
        cmd = [sys.executable, str(HERE / "eval_velocity.py"), "--data", str(args.data), "--split", args.split,
               "--stride", str(args.stride), "--suites", *args.suites, "--methods", args.method,
               "--weights-dir", str(wdir), "--out", str(out), "--fresh"] + (["--no-imu-track"] if args.no_imu_track else [])
        log = out.with_suffix(".log")
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(log, "w") as f:
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT).returncode
        if rc != 0 or not js.is_file():
            raise RuntimeError(f"select_checkpoint: eval_velocity failed (rc {rc}) on {wdir}; see {log}")
        kept = {"args": want, "revision": git_revision()}
        aj.write_text(json.dumps(kept))
    return json.loads(js.read_text())["table"], kept["revision"]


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
    ap.add_argument("--fresh", action="store_true", help="re-evaluate everything (kept results ignored)")
    ap.add_argument("--no-imu-track", action="store_true", help="refined read-outs with the last-answer track "
                    "(default: eval_velocity's, the shipped IMU-propagated track)")
    args = ap.parse_args()
    if args.split == "test":
        raise SystemExit("select_checkpoint: --split test would select on the test split; use val")
    branch = args.method.split(":")[0].removeprefix("unrio-").split("-")[0]   # velocity | doppler | grt
    if branch not in args.role:
        raise SystemExit(f"select_checkpoint: --method {args.method} does not read --role {args.role} (every "
                         f"candidate would score 1)")
    for c in args.checkpoints:
        if not c.is_file():
            raise SystemExit(f"select_checkpoint: checkpoint {c}: no such file")
    args.out.mkdir(parents=True, exist_ok=True)
    base_key = f"shipped-{_digest(args.shipped / args.role)}"
    base, rev = evaluate(weights_dir(None, args.role, args.shipped, args.out / base_key / "weights"),
                         args.out / base_key / "eval", args)
    rows = [{"name": "shipped", "path": str(args.shipped / args.role), "score": 1.0,
             "ratios": dict.fromkeys(base, 1.0), "table": base, "revision": rev}]
    for c in args.checkpoints:
        key = f"{c.stem}-{_digest(c)}"
        wdir = args.out / key / "weights"
        table, rev = evaluate(wdir if (wdir / args.role).is_file() else weights_dir(c, args.role, args.shipped, wdir),
                              args.out / key / "eval", args)
        s, ratios = score(table, base, args.method)
        name = f"{c.parent.name}/{c.stem}" if c.stem in ("model", "best", "last") else c.stem
        rows.append({"name": name, "path": str(c), "score": s, "ratios": ratios, "table": table, "revision": rev})
        print(f"{c}: score {s:.3f}", flush=True)
    groups = list(base)
    print("\n| candidate | score | " + " | ".join(f"{g} x / y" for g in groups) + " | code |")
    print("|---|---|" + "---|" * (len(groups) + 1))
    for r in rows:
        cells = []
        for g in groups:
            m = r["table"].get(g, {}).get("methods", {}).get(args.method)
            cells.append(f"{m['rmse_x_mps']:.3f} / {m['rmse_y_mps']:.3f}" if m else "–")
        print(f"| {r['name']} | {r['score']:.3f} | " + " | ".join(cells) + f" | {r['revision']} |")
    if len({r["revision"] for r in rows}) > 1:
        print("\nwarning: the rows were evaluated with different code revisions; rerun with --fresh to compare "
              "them on one")
    best = min(rows, key=lambda r: r["score"])
    print(f"\nchoice: {best['name']} (score {best['score']:.3f}; < 1 beats the shipped file on {args.split})")
    (args.out / "select.json").write_text(json.dumps({"method": args.method, "role": args.role, "split": args.split,
                                                      "suites": args.suites, "stride": args.stride,
                                                      "choice": best["path"], "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
