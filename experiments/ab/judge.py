"""experiments/ab/judge.py BASE CAND [--pc PCROOT]: per-trace APE/RPE ratios, pooled geo-mean APE, summed RPE, NIS>25,
at-rest frames answered moving, and the cue's firings (at rest in CAND, not in BASE) by |v_gt|."""
import json
import math
import sys
from pathlib import Path

import numpy as np

M = "unrio-velocity"


def load(root, trace, method=M):
    d = Path(root) / trace / method / "latest"
    if not (d / "metrics.json").is_file():
        return None
    met = json.loads((d / "metrics.json").read_text())
    z = np.load(d / "measurements.npz")
    return met, {k: z[k] for k in z.files}


def nis(z):
    ok = z["valid"].astype(bool)
    e = (z["v_radar"] - z["v_gt"])[ok]
    c = z["cov"][ok].reshape(-1, 3, 3)
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(c), e)


def refine_log(root, trace):
    """the run's per-frame refiner log: [t, imu_still, reason] rows (experiments/ab/run.py)"""
    return json.loads((Path(root) / f"{trace}.cue.json").read_text())


def at_rest(log, z):
    """frames the refiner answered at rest (from its log), aligned to measurements.npz by time"""
    rest = {round(t, 4) for t, _s, r in log if r == "at_rest"}
    return np.array([round(float(t), 4) in rest for t in z["t_s"]])


def main():
    base, cand = sys.argv[1], sys.argv[2]
    pc = sys.argv[sys.argv.index("--pc") + 1] if "--pc" in sys.argv else base
    traces = sorted(p.name for p in Path(cand).iterdir() if (p / "done").exists() and (Path(base) / p.name / "done").exists())
    la, lb, ra, rb, worst = [], [], 0.0, 0.0, []
    nb = nc = nn = 0
    rest_b = rest_c = rest_n = 0
    fire = {0.01: 0, 0.05: 0}
    nfire = 0
    ncue = 0
    pcw_b = pcw_c = npc = 0
    for t in traces:
        b, c = load(base, t), load(cand, t)
        if b is None or c is None:
            print(f"{t}: missing in {'base' if b is None else 'cand'}")
            continue
        mb, zb = b
        mc, zc = c
        md = mb.get("eval_mode", "2d")  # the run's own evaluation mode (auto → 3d on rides that are not planar)
        ab, ac = mb[md]["ape_rmse_m"], mc[md]["ape_rmse_m"]
        pb, pcand = [float("nan") if x is None else x for x in (mb[md]["rpe_rmse_m"], mc[md]["rpe_rmse_m"])]
        la.append(math.log(ab))
        lb.append(math.log(ac))
        if pb == pb and pcand == pcand:
            ra += pb
            rb += pcand
        worst.append((ac / ab, t, "APE"))
        if pb == pb and pcand == pcand and pb > 0:
            worst.append((pcand / pb, t, "RPE"))
        p = load(pc, t, "pc")
        if p is not None and pb == pb:
            pr = p[0][md]["rpe_rmse_m"]
            pr = float("nan") if pr is None else pr
            if pr == pr:
                npc += 1
                pcw_b += pb <= pr
                pcw_c += pcand <= pr
        kb, kc = nis(zb), nis(zc)
        nb += int((kb > 25).sum())
        nc += int((kc > 25).sum())
        nn += len(kc)
        sp = np.linalg.norm(zc["v_gt"], axis=1)
        log_c = refine_log(cand, t)
        atb, atc = at_rest(refine_log(base, t), zb), at_rest(log_c, zc)
        still = sp < 0.01
        rest_n += int(still.sum())
        rest_b += int((still & ~atb).sum())
        rest_c += int((still & ~atc).sum())
        ncue += sum(1 for _t, st, _r in log_c if st)
        f = atc & ~atb
        nfire += int(f.sum())
        for th in fire:
            hit = f & (sp > th)
            fire[th] += int(hit.sum())
            if th == 0.05 and hit.any():
                print(f"  cue on moving frame: {t} t={zc['t_s'][hit]} |v_gt|={sp[hit]}")
        print(f"{t:28s} APE {ab:.4f} -> {ac:.4f} ({ac/ab:.3f}x)  RPE {pb:.3f} -> {pcand:.3f}")
    n = len(la)
    ga, gb = math.exp(sum(la) / n), math.exp(sum(lb) / n)
    print(f"\n{n} traces: geo APE {ga:.4f} -> {gb:.4f} ({gb/ga:.3f}x); summed RPE {ra:.3f} -> {rb:.3f} "
          f"({rb/ra if ra else float('nan'):.4f}x); RPE<=PC {pcw_b} -> {pcw_c} of {npc}")
    print(f"NIS>25: {nb} -> {nc} of {nn} ({100*nb/nn:.2f} -> {100*nc/nn:.2f} %); at-rest (|v|<0.01) answered "
          f"moving {rest_b} -> {rest_c} of {rest_n}; newly at rest {nfire}, on |v_gt|>0.01: {fire[0.01]}, >0.05: "
          f"{fire[0.05]}; frames with imu_still {ncue}")
    worst.sort(reverse=True)
    print("worst ratios:", ", ".join(f"{t} {k} {r:.4f}" for r, t, k in worst[:5]))
    print("best ratios:", ", ".join(f"{t} {k} {r:.4f}" for r, t, k in worst[-5:]))


if __name__ == "__main__":
    main()
