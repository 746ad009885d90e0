"""experiments/ab/cover.py PREFIX SET… [--scale-grid]: per-frame accuracy of the UNRIO-velocity answers the pose graph
received, pooled by suite over the run folders PREFIX + SET (e.g. runs/h32/b-h, runs/h32/b-v2 → prefix runs/h32/b-, sets
h v2): RMSE, bias (mean error), ≤1σ / ≤2σ coverage per axis, from each run's measurements.npz, through the project's own
``unrio.eval.metrics.evaluate_velocity`` (frames the front end marked invalid are left out).

``--scale-grid``: instead, per suite and axis, the quantiles 0.68 / 0.95 of |e| / σ and the range of factors f on the
emitted σ (0.30 … 2.00, step 0.01) that put BOTH ≤1σ in 0.60–0.76 and ≤2σ in 0.90–0.98 (the issue's bands), "none" when
no factor does: how ``unrio.velocity.network.EMITTED_SIGMA_AXIS_SCALE`` was fitted (H35z; relative to the factors the
runs already carry)."""
import glob
import re
import sys
from collections import defaultdict

import numpy as np

from unrio.eval.metrics import evaluate_velocity


def groups(pre: str, sets: list[str]) -> dict[str, list]:
    """(v with invalid frames NaN, v_gt, cov) per run, grouped by suite and by all-indoor / all-outdoor"""
    out = defaultdict(list)
    for s in sets:
        for f in sorted(glob.glob(f"{pre}{s}/*/unrio-velocity/latest/measurements.npz")):
            suite = re.sub(r"-(val|test)-\d+$", "", f.split("/")[-4])  # val and test traces alike
            z = np.load(f)
            v = np.where(z["valid"].astype(bool)[:, None], z["v_radar"], np.nan)
            for g in (suite, "all-outdoor" if suite.startswith("outdoor") else "all-indoor"):
                out[g].append((v, z["v_gt"], z["cov"]))
    return out


def scale_band(r: np.ndarray) -> tuple[float, float] | None:
    """the factors f (0.30 … 2.00) on σ with ≤1σ in 0.60–0.76 and ≤2σ in 0.90–0.98 for normalised errors r = |e| / σ"""
    ok = [f for f in np.round(np.arange(0.30, 2.001, 0.01), 2)
          if 0.60 <= np.mean(r <= f) <= 0.76 and 0.90 <= np.mean(r <= 2 * f) <= 0.98]
    return (float(ok[0]), float(ok[-1])) if ok else None


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if len(args) < 2:
        sys.exit(__doc__)
    grid = "--scale-grid" in sys.argv
    f3 = lambda x: " / ".join(f"{u:.3f}" for u in x)  # noqa: E731
    for g, rows in sorted(groups(args[0], args[1:]).items()):
        v, gt, cov = (np.concatenate(a) for a in zip(*rows, strict=True))
        ok = np.isfinite(v).all(1) & np.isfinite(gt).all(1)
        if grid:
            r = np.abs(v - gt)[ok] / np.sqrt(np.einsum("nii->ni", cov[ok]))
            cells = []
            for ax in range(3):
                q68, q95 = np.quantile(r[:, ax], [0.68, 0.95])
                b = scale_band(r[:, ax])
                cells.append(f"{'xyz'[ax]}: q68 {q68:.2f} q95 {q95:.2f} " + (f"f {b[0]:.2f}-{b[1]:.2f}" if b else "none"))
            print(f"{g:16s} n={int(ok.sum()):6d} " + " | ".join(cells))
            continue
        m = evaluate_velocity(v, gt, cov)
        print(f"{g:16s} n={m.n_valid:6d} rmse {f3(m.rmse)} bias {f3((v - gt)[ok].mean(0))} "
              f"1s {f3(m.coverage_1s)} 2s {f3(m.coverage_2s)}")


if __name__ == "__main__":
    main()
