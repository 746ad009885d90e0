"""benchmarks/eval_velocity.py ``run_trace`` on a 1 s simulated trace: the refined read-out's record (kept in
OUT/raw and reused by later runs) carries the covariance scale its answers were made with, the number the
pooled scale refit multiplies its factor into."""

import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
import eval_velocity as ev  # noqa: E402

os.environ.setdefault("OMP_NUM_THREADS", "1")


def test_refined_record_keeps_the_cov_scale_it_was_made_with(tmp_path):
    from unrio.sim.suites import simulate_trace
    from unrio.velocity.network import refine_cov_scale

    path = simulate_trace(tmp_path / "sim", "indoor-forward", split="test", index=0, duration_s=1.0)
    raw = tmp_path / "raw"
    raw.mkdir()
    res = ev.run_trace(path, None, stride=5, methods=[ev.SHIPPED], raw_dir=raw)
    want = refine_cov_scale("velocity", "default", res["radar"])
    assert res["methods"][ev.SHIPPED]["cov_scale"] == want
    kept = json.loads(next(raw.glob("*.json")).read_text())
    assert kept["cov_scale"] == want                           # what a later run reads back from OUT/raw
    fit = ev.pooled_scale_fit([res])[ev.SHIPPED][res["radar"]]
    assert fit["scale_used"] == [want] and not fit["scale_from_table"]
