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


def test_overconfident_front_end_is_degraded_naming_nis(evaluated):
    ev, out = evaluated
    met = metrics(out, "gt-velocity@tight")
    c = met["backend_counters"]
    assert met["status"] == "degraded" and ev.status("gt-velocity@tight") == "degraded"
    assert "(NIS)" in met["error"] and "100 % of" in met["error"] and "covariance is too small" in met["error"]
    assert c["nis_share_above_99"] > 0.95 and c["nis_mean"] > 1e3 and np.isfinite(c["nis_max"])


def test_overconfident_front_end_on_the_filter_is_gated_and_degraded(evaluated):
    """The EKF's χ² gate refuses most updates of an overconfident front end; the accepted ones (the static
    start, the gate overrides) carry a huge mean NIS, and the refusals count against the method."""
    ev, out = evaluated
    met = metrics(out, "ekf-rio@tight")
    c = met["backend_counters"]
    assert met["status"] == "degraded" and "refused" in met["error"]
    assert c["n_rejected"] >= c["n_gated"] > 0.5 * (c["n_measurements"] + c["n_rejected"])
    assert c["nis_mean"] > 1e3 and c["rejections"]["gate_override"] >= 1


def test_mean_criterion_is_off_by_default_and_can_be_set(evaluated, tiny_path, tmp_path):
    assert RunConfig().runner.max_nis_mean is None
    cfg = RunConfig.model_validate({"mode": "2d", "methods": ["pc"], "runner": {"max_nis_mean": 2.0}})
    ev = run_and_evaluate(tiny_path, cfg, None, progress=False)
    c = ev.run.methods["pc"].counters
    assert c.nis_mean > 2.0 and ev.status("pc") == "degraded" and "runner.max_nis_mean = 2" in ev.error("pc")
