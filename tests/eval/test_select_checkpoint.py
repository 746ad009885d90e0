"""benchmarks/select_checkpoint.py: the score that picks a checkpoint by the shipped read-out on val, and the
candidate weights folder it evaluates (the candidate under the shipped name, fp16, the other shipped files beside)."""

import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
import select_checkpoint as sc  # noqa: E402

M = "unrio-velocity:refined"


def _table(**groups):
    return {g: {"methods": {M: {"rmse_x_mps": x, "rmse_y_mps": y}}} for g, (x, y) in groups.items()}


def test_score_is_the_geometric_mean_of_per_group_horizontal_rmse_ratios():
    base = _table(forward=(0.03, 0.04), fast=(3.0, 4.0))
    # forward halves, fast doubles: each suite counts once, so the score is exactly 1 (metres per second of the fast
    # suite do not outweigh the indoor centimetres)
    s, r = sc.score(_table(forward=(0.015, 0.02), fast=(6.0, 8.0)), base, M)
    assert r == pytest.approx({"forward": 0.5, "fast": 2.0}) and s == pytest.approx(1.0)
    s, _ = sc.score(_table(forward=(0.015, 0.02), fast=(3.0, 4.0)), base, M)
    assert s == pytest.approx(math.sqrt(0.5))
    with pytest.raises(ValueError, match="no suite group"):
        sc.score(_table(other=(1.0, 1.0)), base, M)


def test_candidate_folder_holds_the_candidate_under_the_shipped_name(tmp_path):
    from safetensors.torch import load_file

    from unrio.model.checkpoint import load_checkpoint, save_checkpoint

    shipped = ROOT / "src" / "unrio" / "weights"
    role = "unrio-velocity-iq1m.safetensors"
    model, meta = load_checkpoint(shipped / role)
    for p in model.parameters():   # a "candidate": the shipped model nudged, saved in fp32 as training saves it
        p.data.add_(0.01)
    save_checkpoint(model, tmp_path / "cand.safetensors", meta)
    w = sc.weights_dir(tmp_path / "cand.safetensors", role, shipped, tmp_path / "w")
    assert sorted(p.name for p in w.glob("*.safetensors")) == sorted(p.name for p in shipped.glob("*.safetensors"))
    new, old = load_file(str(w / role)), load_file(str(shipped / role))
    k = next(iter(new))
    assert str(new[k].dtype) == "torch.float16" and not (new[k] == old[k]).all()
    assert (w / "unrio-doppler-iq1m.safetensors").read_bytes() == (shipped / "unrio-doppler-iq1m.safetensors").read_bytes()
    with pytest.raises(FileNotFoundError, match="--role nope"):
        sc.weights_dir(None, "nope", shipped, tmp_path / "w2")


def test_a_kept_result_is_reused_only_for_the_same_evaluation_arguments(tmp_path, monkeypatch):
    import argparse
    import json

    args = argparse.Namespace(data=Path("data/heldout"), split="val", stride=2, suites=["indoor-forward"],
                              method=M, no_imu_track=False, fresh=False)
    out = tmp_path / "eval"
    out.mkdir()
    (out / "eval_velocity.json").write_text(json.dumps({"table": {"kept": {}}}))
    (out / "args.json").write_text(json.dumps({"args": sc.eval_args(args), "revision": "abc"}))
    runs = []

    def fake_run(cmd, **kw):   # what eval_velocity would write, without running it
        runs.append(cmd)
        (out / "eval_velocity.json").write_text(json.dumps({"table": {"fresh": {}}}))
        return argparse.Namespace(returncode=0)

    monkeypatch.setattr(sc.subprocess, "run", fake_run)
    monkeypatch.setattr(sc, "git_revision", lambda: "def")
    assert sc.evaluate(tmp_path / "w", out, args) == ({"kept": {}}, "abc") and not runs
    args.stride, args.no_imu_track = 1, True     # another evaluation: the kept numbers must not be returned
    assert sc.evaluate(tmp_path / "w", out, args) == ({"fresh": {}}, "def")
    assert "--no-imu-track" in runs[0] and runs[0][runs[0].index("--stride") + 1] == "1"
    assert json.loads((out / "args.json").read_text())["args"]["stride"] == 1
