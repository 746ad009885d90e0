"""experiments/ab/pool.py BASE CAND PC SET… [--outdoor]: one verdict over several trace sets run into folders named
PREFIX + SET (e.g. runs/ab/off-h, runs/ab/off-v2 → prefix runs/ab/off-, sets h v2): pooled geometric-mean APE, summed APE,
summed RPE(10 m), RPE ≤ PC (PC runs under PC + SET) and frames at NIS > 25 of UNRIO velocity. Indoor traces by default,
``--outdoor`` the outdoor ones (the decision rules judge them apart). judge.py gives the per-trace lines of one set."""
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import judge  # noqa: E402  (the per-set judge: its run loader and NIS)


def load(root, trace, method="unrio-velocity"):
    """(APE, RPE or nan, frames at NIS > 25, frames) of one run, None when it is missing"""
    got = judge.load(root, trace, method)
    if got is None:
        return None
    met, z = got
    md = met.get("eval_mode", "2d")
    r = met[md]["rpe_rmse_m"]
    k = judge.nis(z)
    return met[md]["ape_rmse_m"], float("nan") if r is None else r, int((k > 25).sum()), len(k)


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if len(args) < 4:
        sys.exit(__doc__)
    bp, cp, pp, sets = args[0], args[1], args[2], args[3:]
    outdoor = "--outdoor" in sys.argv
    la, lb, ra, rb, wa, wb, npc, na, nb, n = [], [], 0.0, 0.0, 0, 0, 0, 0, 0, 0
    sa = sb = 0.0
    for s in sets:
        for p in sorted(Path(cp + s).iterdir()):
            if not (p / "done").exists() or p.name.startswith("outdoor") != outdoor:
                continue
            a, b, pc = load(bp + s, p.name), load(cp + s, p.name), load(pp + s, p.name, "pc")
            if a is None or b is None:
                print(f"{s}/{p.name}: missing in {'base' if a is None else 'cand'}")
                continue
            la.append(math.log(a[0]))
            lb.append(math.log(b[0]))
            sa, sb = sa + a[0], sb + b[0]
            na, nb, n = na + a[2], nb + b[2], n + b[3]
            if a[1] == a[1] and b[1] == b[1]:
                ra, rb = ra + a[1], rb + b[1]
                if pc is not None and pc[1] == pc[1]:
                    npc, wa, wb = npc + 1, wa + (a[1] <= pc[1]), wb + (b[1] <= pc[1])
    if not la:
        sys.exit("no trace run in both arms")
    ga, gb = math.exp(sum(la) / len(la)), math.exp(sum(lb) / len(lb))
    print(f"{len(la)} traces: geo APE {ga:.4f} -> {gb:.4f} ({gb / ga:.4f}x); summed APE {sa:.3f} -> {sb:.3f} ({sb / sa:.4f}x); "
          f"summed RPE {ra:.3f} -> {rb:.3f} "
          f"({rb / ra if ra else float('nan'):.4f}x); RPE<=PC {wa} -> {wb} of {npc}; NIS>25 {na} -> {nb} of {n}")


if __name__ == "__main__":
    main()
