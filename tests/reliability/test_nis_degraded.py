"""Issue 15, the NIS-based degraded criterion: both back ends keep running statistics of the velocity
innovations' NIS (count, mean, share above the χ²₃ 99 % bound) in ``BackendCounters`` and ``metrics.json``;
a method whose front end claims a far-too-small covariance is ``degraded`` with a reason naming the NIS, a
healthy one is not."""

from __future__ import annotations

import json

import numpy as np
import pytest

from unrio.eval.runs import run_and_evaluate
from unrio.odometry.state import NIS_BOUND_99, NisStats
from unrio.runner.config import RunConfig

TIGHT = [[1e-8, 0.0, 0.0], [0.0, 1e-8, 0.0], [0.0, 0.0, 1e-8]]  # σ = 0.1 mm/s: 500× below the true 0.05 m/s


def metrics(out, method):
    return json.loads(next(out.glob(f"*/{method}/*/metrics.json")).read_text())


@pytest.fixture(scope="module")
def evaluated(tiny_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("nis")
    cfg = RunConfig.model_validate({"mode": "2d", "methods": [
        "gt-velocity", "pc",
        {"name": "gt-velocity@tight", "base": "gt-velocity", "cov_override": TIGHT},
        {"name": "ekf-rio@tight", "base": "ekf-rio", "cov_override": TIGHT}]})
    return run_and_evaluate(tiny_path, cfg, out, progress=False), out


def test_nis_stats_running():
    s = NisStats()
    for v in (1.0, 2.0, 30.0, float("nan")):
        s.add(v)
    assert s.n == 3 and s.mean == pytest.approx(11.0) and s.share_above == pytest.approx(1 / 3) and s.max == 30.0
    assert NisStats().mean is None and NIS_BOUND_99 == pytest.approx(11.345, abs=1e-3)


def test_healthy_runs_are_not_degraded_and_report_nis(evaluated):
    ev, out = evaluated
    for name in ("gt-velocity", "pc"):
        met = metrics(out, name)
        c = met["backend_counters"]
        assert met["status"] == "ok", (name, met["error"])
        assert c["n_nis"] >= 20 and c["nis_share_above_99"] < 0.5
    c = metrics(out, "gt-velocity")["backend_counters"]
    assert 1.5 < c["nis_mean"] < 6.0  # gt + N(0, 0.05²) with Σ = 0.05²: consistent (E = 3)


@pytest.mark.parametrize("name", ["gt-velocity@tight", "ekf-rio@tight"])
def test_overconfident_front_end_is_degraded_naming_nis(evaluated, name):
    ev, out = evaluated
    met = metrics(out, name)
    c = met["backend_counters"]
    assert met["status"] == "degraded" and ev.status(name) == "degraded"
    assert "NIS" in met["error"] and "covariance is too small" in met["error"]
    assert c["nis_mean"] > 1e3 and np.isfinite(c["nis_max"])
    if name.startswith("gt-velocity"):  # the smoother takes every update: all of them far above the bound
        assert c["nis_share_above_99"] > 0.95
    else:  # the filter's χ² gate refuses most; the static start and the gate overrides are the accepted ones
        assert c["n_nis"] < c["n_steps"] and met["backend_counters"]["rejections"]["gate_override"] >= 1
