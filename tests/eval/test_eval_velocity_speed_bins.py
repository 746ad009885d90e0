"""benchmarks/eval_velocity.py ``speed_bins``: frames are binned by |v| / v_max of their trace's radar, every frame of
a group lands in exactly one bin, a bin's RMSE is the RMSE of its own frames, and unanswered frames count against
the share answered (not silently dropped)."""

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
import eval_velocity as ev  # noqa: E402


def _result(v_gt, v):
    return {"trace": "/d/outdoor-fast/test/outdoor-fast-test-000", "radar": "iq1m-outdoor", "n": len(v_gt),
            "v_gt": v_gt.tolist(), "methods": {ev.SHIPPED: {"v": v.tolist(), "cov": np.zeros((len(v), 3, 3)).tolist()}}}


def test_frames_fall_in_their_aliasing_bin():
    from unrio.radar.config import preset

    vmax = preset("iq1m-outdoor").max_velocity_mps
    speeds = np.array([0.5, 1.5, 1.5, 2.5, 3.5, 4.2]) * vmax
    v_gt = np.stack([speeds, np.zeros(6), np.zeros(6)], 1)
    err = np.array([0.01, 0.1, 0.3, 0.2, 2.0, np.nan])
    v = v_gt.copy()
    v[:, 0] += np.nan_to_num(err)
    v[5] = np.nan                                                  # the fastest frame unanswered
    bins = ev.speed_bins([_result(v_gt, v)])["fast, aliased (outdoor)"]
    assert {b: r["n_frames"] for b, r in bins.items()} == {"0–1": 1, "1–2": 2, "2–3": 1, "≥ 3": 2,
                                                          "< 3 (all below)": 4}
    m = {b: r["methods"][ev.SHIPPED] for b, r in bins.items()}
    assert np.isclose(m["1–2"]["rmse_mps"][0], np.sqrt((0.1 ** 2 + 0.3 ** 2) / 2))
    assert np.isclose(m["< 3 (all below)"]["rmse_mps"][0], np.sqrt((0.01 ** 2 + 0.1 ** 2 + 0.3 ** 2 + 0.2 ** 2) / 4))
    assert m["≥ 3"]["answered"] == 0.5 and np.isclose(m["≥ 3"]["rmse_mps"][0], 2.0)
    assert "≥ 3" in ev.speed_markdown({"g": bins})


def test_groups_without_aliased_frames_get_no_table():
    v_gt = np.array([[0.3, 0.0, 0.0], [0.5, 0.1, 0.0]])
    assert ev.speed_bins([_result(v_gt, v_gt)]) == {}
