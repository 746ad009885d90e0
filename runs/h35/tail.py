"""runs/h35/tail.py PREFIX...: the outdoor-fast val frames' RMSE and its tail (issue #12's aliased-RMSE target):
RMSE x / y / z over all answered frames, without the frames off by more than 1 m/s (and how many they are), without the
single worst frame, and the ≤2σ coverage of the tail frames."""
import glob
import sys

import numpy as np

for pre in sys.argv[1:]:
    E, S = [], []
    for f in sorted(glob.glob(f"{pre}/outdoor-fast*/unrio-velocity/latest/measurements.npz")):
        z = np.load(f)
        ok = z["valid"].astype(bool) & np.all(np.isfinite(z["v_radar"]), 1)
        E.append(z["v_radar"][ok] - z["v_gt"][ok])
        S.append(np.sqrt(np.einsum("nii->ni", z["cov"][ok])))
    e, s = np.concatenate(E), np.concatenate(S)
    r = lambda a: " / ".join(f"{x:.3f}" for x in np.sqrt((a ** 2).mean(0)))  # noqa: E731
    big = np.any(np.abs(e) > 1.0, 1)
    worst = np.argmax(np.abs(e).max(1))
    keep = np.ones(len(e), bool)
    keep[worst] = False
    cov2 = np.mean(np.all(np.abs(e[big]) <= 2 * s[big], 1)) if big.any() else float("nan")
    print(f"{pre}: {len(e)} frames, RMSE {r(e)}; without the {big.sum()} frames off by > 1 m/s {r(e[~big])}; "
          f"without the worst one ({np.abs(e[worst]).max():.2f} m/s at σ {s[worst].max():.2f}) {r(e[keep])}; "
          f"tail frames within 2σ on every axis {cov2:.2f}")
