"""runs/h34/arm_cmp.py ARM: val2/val3 indoor-lateral and indoor-forward — UNRIO velocity and PC in runs/h34/ARM-v2|v3
(e.g. oracle, rotz) against the shipped real-trace runs (runs/h32/b-*, runs/h32/pc-*): per trace APE / RPE(10 m),
sums, RPE <= PC and <= 0.5x PC."""
import math
import sys

sys.path.insert(0, "experiments/ab")
import pool  # noqa: E402

arm = sys.argv[1]
f = lambda x: "   -   " if x is None else f"{x[0]:.4f}/{x[1]:.3f}"  # noqa: E731
for suite in ("indoor-lateral", "indoor-forward", "indoor-dynamic"):
    acc = {k: [0.0, 0.0] for k in ("u", "au", "p", "ap")}
    wins = {"real": [0, 0, 0], arm: [0, 0, 0]}
    for s in ("v2", "v3"):
        for i in range(8 if suite == "indoor-dynamic" else 4):
            n = f"{suite}-val-{i:03d}"
            r = {"u": pool.load(f"runs/h32/b-{s}", n), "p": pool.load(f"runs/h32/pc-{s}", n, "pc"),
                 "au": pool.load(f"runs/h34/{arm}-{s}", n), "ap": pool.load(f"runs/h34/{arm}-{s}", n, "pc")}
            print(s, n, "UNRIO", f(r["u"]), f"-> {arm}", f(r["au"]), "| PC", f(r["p"]), f"-> {arm}", f(r["ap"]))
            if any(v is None for v in r.values()):
                continue
            for k, v in r.items():
                acc[k][0] += v[0]
                acc[k][1] += 0.0 if math.isnan(v[1]) else v[1]
            for lab, u, p in (("real", r["u"], r["p"]), (arm, r["au"], r["ap"])):
                if not (math.isnan(u[1]) or math.isnan(p[1])):
                    wins[lab][0] += 1
                    wins[lab][1] += u[1] <= p[1]
                    wins[lab][2] += u[1] <= 0.5 * p[1]
    if acc["p"][1] > 0 and acc["ap"][1] > 0:
        print(f"{suite}: summed APE / RPE  UNRIO {acc['u'][0]:.3f} / {acc['u'][1]:.3f} -> {arm} {acc['au'][0]:.3f} / "
              f"{acc['au'][1]:.3f};  PC {acc['p'][0]:.3f} / {acc['p'][1]:.3f} -> {arm} {acc['ap'][0]:.3f} / "
              f"{acc['ap'][1]:.3f};  RPE UNRIO/PC {acc['u'][1] / acc['p'][1]:.3f} -> {acc['au'][1] / acc['ap'][1]:.3f}")
    for lab, w in wins.items():
        print(f"  {lab}: RPE <= PC {w[1]} of {w[0]}, <= 0.5x PC {w[2]} of {w[0]}")
