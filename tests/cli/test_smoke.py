"""CLI smoke matrix: every command end to end on a tiny simulated trace with random tiny weights.

Each call is sized to take seconds (``--max-frames``, ``--n``, tiny model presets); the assertions check what a
user would look at: the exit code, the printed table or numbers, and the files written.
"""

from __future__ import annotations

import json
import os

import pytest
from typer.testing import CliRunner

from unrio.cli.app import app

os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    from unrio.sim.suites import simulate_trace

    return simulate_trace(tmp_path_factory.mktemp("sim"), "indoor-forward", split="test", index=0, duration_s=3.0)


def _ok(args):
    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, f"unrio {' '.join(map(str, args))}\n{res.output}\n{res.exception!r}"
    return res.output


@pytest.fixture(scope="module")
def run_dir(trace, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    text = _ok(["run", trace, "--config", "smoke", "-m", "pc", "-m", "gt-velocity", "-m", "unrio-velocity",
                "--max-frames", "40", "--out", out, "--no-progress"])
    return out, text


def test_run(run_dir, trace):
    out, text = run_dir
    assert "GT velocity" in text and "APE" in text
    for m in ("pc", "gt-velocity", "unrio-velocity"):
        cfg = json.loads((out / trace.name / m / "latest" / "config.json").read_text())
        assert cfg["run"]["runner"]["max_frames"] == 40 and cfg["run"]["frontends"]["network"]["weights"] == "random"


def test_config_prints_the_resolved_tree():
    text = _ok(["config", "--config", "smoke", "--mode", "3d"])
    assert "mode: 3d" in text and "max_frames: 60" in text and "weights: random" in text
    res = CliRunner().invoke(app, ["config", "--config", "no-such-preset"])
    assert res.exit_code != 0


def test_evaluate(run_dir, tmp_path, trace):
    out, _ = run_dir
    text = _ok(["evaluate", out, "--out", tmp_path / "ev", "--no-figures"])
    assert f"| {trace.name} |" in text and (tmp_path / "ev" / "report.md").is_file()


def test_ablate(trace, tmp_path):
    text = _ok(["ablate", "--test", trace, "--train", trace, "--weights", "random", "--max-frames", "40",
                "--out", tmp_path, "--no-progress"])
    assert "Covariance, velocity branch" in text and (tmp_path / "ablation.json").is_file()


def test_bench(trace):
    text = _ok(["bench", "--trace", trace, "--weights", "random", "--random-model", "tiny", "--branch", "velocity",
                "--dtype", "fp32", "--n", "2", "--warmup", "1", "--threads", "1", "--no-progress"])
    assert "unrio-velocity" in text and "back end" in text and "2 frames" in text


def test_demo(tmp_path):
    text = _ok(["demo", "--out", tmp_path, "--duration", "2.5", "--traces", "1", "--workers", "1", "-m", "pc",
                "-m", "gt-velocity", "--max-frames", "30", "--no-progress"])
    assert "report:" in text and (tmp_path / "report.md").is_file()


def test_train(trace, tmp_path):
    _ok(["train", "--stage", "1", "--branch", "velocity", "--data", trace, "--preset", "tiny", "--epochs", "1",
         "--max-steps", "2", "--out", tmp_path / "train", "--cache", tmp_path / "cache", "--threads", "1"])
    assert (tmp_path / "train" / "model.safetensors").is_file()
