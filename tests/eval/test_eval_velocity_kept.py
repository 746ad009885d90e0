"""benchmarks/eval_velocity.py under the refined read-outs' kept-prior policy (``unrio.velocity.network.KEPT_PRIOR``,
H15): a result kept in OUT/raw is reused only under the policy (and inflation σ) it was made with."""

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
import eval_velocity as ev  # noqa: E402

import unrio.velocity.network as network  # noqa: E402

os.environ.setdefault("OMP_NUM_THREADS", "1")


def test_a_raw_result_is_not_reused_under_another_kept_prior_policy(tmp_path, monkeypatch):
    from unrio.sim.suites import simulate_trace

    path = simulate_trace(tmp_path / "sim", "indoor-forward", split="test", index=0, duration_s=1.0)
    raw = tmp_path / "raw"
    raw.mkdir()
    names = []
    for policy, sigma in (("keep", (0.0, 0.0, 0.0)), ("inflate", (0.45, 0.15, 0.0)), ("inflate", (0.3, 0.3, 0.0)),
                          ("reject", (0.0, 0.0, 0.0))):
        monkeypatch.setattr(network, "KEPT_PRIOR", policy)
        monkeypatch.setattr(network, "KEPT_PRIOR_SIGMA_MPS", sigma)
        before = set(raw.glob("*.json"))
        res = ev.run_trace(path, None, stride=5, methods=[ev.SHIPPED], raw_dir=raw)
        new = set(raw.glob("*.json")) - before
        assert len(new) == 1, f"{policy} {sigma}: expected its own raw file, found {sorted(p.name for p in new)}"
        names.append(next(iter(new)).name)
        assert res["methods"][ev.SHIPPED]["kept_rejected"] <= res["methods"][ev.SHIPPED]["kept_prior"]
    assert "__kept-" not in names[0]          # keep: the name of the files made before the policy existed
    assert len(set(names)) == 4
