"""benchmarks/eval_velocity.py figures on a tiny synthetic result: the held-out lateral error-over-time figure
and the reliability diagram are written as real PNGs, the error panels' range is set by the shipped (refined)
read-out and not by the raw head's or a kept-prior frame's huge σ, and a result without the shipped read-out
is refused with the trace and field named."""

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
import eval_velocity as ev  # noqa: E402


def _result(n: int = 60) -> dict:
    """One lateral trace: 1 s at rest, then ≈ 0.8 m/s sideways; the shipped read-out is off by ~5 mm/s with σ 5 mm/s
    and keeps the prior (σ 30 m/s, the raw head's at-rest σ) on five frames; the raw head is off by ~0.1 m/s."""
    rng = np.random.default_rng(0)
    t = np.arange(n) * 0.1
    gt = np.zeros((n, 3))
    gt[10:, 1] = 0.8 + 0.05 * np.sin(t[10:])
    reasons = ["at_rest"] * 10 + ["refined"] * (n - 10)
    reasons[30:35] = ["weak_support"] * 5
    sig = np.full((n, 3), 0.005)
    sig[:10] = 0.04
    sig[30:35] = 30.0
    v_ship = gt + rng.normal(0, 0.005, (n, 3))
    v_raw = gt + rng.normal(0, 0.1, (n, 3))
    v_cfar = gt + rng.normal(0, 0.004, (n, 3))
    v_cfar[5] = np.nan

    def cov(s):
        return (s[:, :, None] ** 2 * np.eye(3)).tolist()

    return {"trace": "data/heldout/indoor-lateral/test/indoor-lateral-test-000", "radar": "iq1m-indoor", "n": n,
            "v_gt": gt.tolist(), "t_s": (100.0 + t).tolist(),
            "methods": {ev.SHIPPED: {"v": v_ship.tolist(), "cov": cov(sig), "reasons": reasons,
                                     "weights": "/nonexistent/unrio-velocity-iq1m.safetensors"},
                        ev.RAW: {"v": v_raw.tolist(), "cov": cov(np.full((n, 3), 30.0))},
                        ev.BASELINE: {"v": v_cfar.tolist(), "cov": cov(np.full((n, 3), np.nan))}}}


def test_figures_write_the_lateral_error_figure_and_the_reliability_diagram(tmp_path):
    import matplotlib.image as mpimg

    paths = ev.figures([_result()], tmp_path / "fig")
    assert [p.name for p in paths] == ["model-reliability.png", "lateral_error_heldout.png"]
    for p in paths:
        assert p.stat().st_size > 20_000
        img = mpimg.imread(p)
        assert img[..., :3].std() > 0.05  # not a blank canvas
    lateral = mpimg.imread(paths[1])
    assert lateral.shape[1] >= 1200  # 10 in at ≥ 120 dpi


def test_error_panel_range_follows_the_shipped_read_out():
    r = _result()
    m = r["methods"][ev.SHIPPED]
    gt = np.asarray(r["v_gt"])
    reasons = np.asarray(m["reasons"])
    e = np.asarray(m["v"])[:, 1] - gt[:, 1]
    sig = np.sqrt(np.asarray(m["cov"])[:, 1, 1])
    lim = ev._axis_limit(e, sig, reasons)
    raw = np.abs(np.asarray(r["methods"][ev.RAW]["v"])[:, 1] - gt[:, 1])
    assert np.all(np.abs(e[reasons == "refined"]) <= lim)  # the shipped error is never clipped here
    assert lim <= 0.05  # neither the kept-prior σ (30 m/s) nor the at-rest σ sets the range
    assert np.mean(raw > lim) > 0.3  # the raw head is clipped (and counted) instead


def test_lateral_figure_needs_the_shipped_read_out(tmp_path):
    r = _result()
    del r["methods"][ev.SHIPPED]
    with pytest.raises(ValueError, match="indoor-lateral-test-000.*'methods'"):
        ev.lateral_error_figure(r, tmp_path / "x.png")
    assert ev.figures([r], tmp_path)[-1].name == "model-reliability.png"  # no lateral figure without it
