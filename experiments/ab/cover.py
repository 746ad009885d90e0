"""experiments/ab/cover.py PREFIX SET…: per-frame accuracy of the UNRIO-velocity answers the pose graph received, pooled
by suite over the run folders PREFIX + SET (e.g. runs/h32/b-h, runs/h32/b-v2 → prefix runs/h32/b-, sets h v2): RMSE,
bias (mean error), ≤1σ / ≤2σ coverage per axis, from each run's measurements.npz, through the project's own
``unrio.eval.metrics.evaluate_velocity`` (frames the front end marked invalid are left out)."""
import glob
import re
import sys
from collections import defaultdict

import numpy as np

from unrio.eval.metrics import evaluate_velocity


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    pre, sets = sys.argv[1], sys.argv[2:]
    groups = defaultdict(list)
    for s in sets:
        for f in sorted(glob.glob(f"{pre}{s}/*/unrio-velocity/latest/measurements.npz")):
            suite = re.sub(r"-(val|test)-\d+$", "", f.split("/")[-4])  # val and test traces alike
            z = np.load(f)
            v = np.where(z["valid"].astype(bool)[:, None], z["v_radar"], np.nan)
            for g in (suite, "all-outdoor" if suite.startswith("outdoor") else "all-indoor"):
                groups[g].append((v, z["v_gt"], z["cov"]))
    f3 = lambda x: " / ".join(f"{u:.3f}" for u in x)  # noqa: E731
    for g, rows in sorted(groups.items()):
        v, gt, cov = (np.concatenate(a) for a in zip(*rows, strict=True))
        m = evaluate_velocity(v, gt, cov)
        ok = np.isfinite(v).all(1) & np.isfinite(gt).all(1)
        print(f"{g:16s} n={m.n_valid:6d} rmse {f3(m.rmse)} bias {f3((v - gt)[ok].mean(0))} "
              f"1s {f3(m.coverage_1s)} 2s {f3(m.coverage_2s)}")


if __name__ == "__main__":
    main()
