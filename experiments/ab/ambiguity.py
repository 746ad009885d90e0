"""experiments/ab/ambiguity.py LOG.json… : the H30 table from rlog.py logs (each next to the run folder it logged, as
``OUT/<trace>.json`` beside ``OUT/<trace>/unrio-velocity/<run>/measurements.npz``): per refined frame, the best supported
start or search candidate more than 0.1 m/s from the answer (in v_x or v_y) at support ratio r to the best, and by r:
frames, the share more than 0.1 m/s off, and the error's variance along that offset d in units of |d|²."""
import glob
import json
import sys
from pathlib import Path

import numpy as np

BINS = [(0.0, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, 0.85), (0.85, 1.0), (1.0, 9.0)]


def rows(log: str):
    p = Path(log)
    z = np.load(sorted(glob.glob(str(p.with_suffix("")) + "/unrio-velocity/*/measurements.npz"))[-1])
    for r in json.loads(p.read_text()):
        if r["reason"] != "refined" or not r["sup"]:
            continue
        gt = z["v_gt"][int(np.argmin(np.abs(z["t_s"] - r["t"])))]
        v = np.array(r["v"])
        sups = np.array([a for a, _ in r["sup"]])
        vs = np.array([c for _, c in r["sup"]])
        e = (v - gt)[:2]
        far = np.abs(vs - v)[:, :2].max(1) > 0.1
        if not far.any() or sups.max() <= 0:
            yield None, np.abs(e).max(), 0.0
            continue
        k = int(np.argmax(np.where(far, sups, -np.inf)))
        d = (vs[k] - v)[:2]
        yield sups[k] / sups.max(), np.abs(e).max(), float(-(e @ d) / (d @ d))


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    R = [x for log in sys.argv[1:] for x in rows(log)]
    none = [g for r, g, _ in R if r is None]
    print(f"refined frames {len(R)}; no alternative {len(none)}, > 0.1 m/s off {np.mean(np.array(none) > 0.1):.3f}")
    A = np.array([(r, g, t) for r, g, t in R if r is not None])
    for lo, hi in BINS:
        m = (A[:, 0] >= lo) & (A[:, 0] < hi)
        if m.any():
            print(f"r [{lo:.2f}, {hi:.2f}): {m.sum():5d} frames, > 0.1 m/s off {np.mean(A[m, 1] > 0.1):.3f}, "
                  f"variance along d / |d|² {np.mean(np.clip(A[m, 2], -2, 3) ** 2):.2f}, r³ {np.mean(A[m, 0] ** 3):.2f}")


if __name__ == "__main__":
    main()
