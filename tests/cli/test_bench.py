"""``unrio bench`` over a trace's frames: the stage table, the refiner's paths, N frames respected, bad input."""

from __future__ import annotations

import json
import os

import pytest
from typer.testing import CliRunner

from unrio.cli.app import app, main

os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    from unrio.sim.suites import simulate_trace

    return simulate_trace(tmp_path_factory.mktemp("sim"), "indoor-forward", split="test", index=0, duration_s=3.0)


def _bench(args):
    return CliRunner().invoke(app, ["bench", "--weights", "random", "--random-model", "tiny", "--no-progress",
                                    *map(str, args)])


def test_bench_over_trace_frames(trace, tmp_path):
    res = _bench(["--trace", trace, "-m", "unrio-velocity", "-m", "pc", "--n", "12", "--warmup", "3",
                  "--out", tmp_path / "b"])
    assert res.exit_code == 0, res.output
    text = res.output
    for stage in ("input gate", "FFT", "network", "refine", "back end", "CFAR/RANSAC", "**Total**", "p95 ms"):
        assert stage in text
    assert "Refiner paths per frame" in text and "12 frames (indices 3–14) after 3 untimed" in text
    rep = json.loads((tmp_path / "b.json").read_text())
    rows = {r["method"]: r for r in rep["rows"]}
    assert set(rows) == {"unrio-velocity", "pc"}
    uv, pc = rows["unrio-velocity"], rows["pc"]
    assert uv["frames"] == pc["frames"] == 12 and uv["frame_index"] == list(range(3, 15))
    assert all(len(v) == 12 for v in uv["stages"].values())
    assert set(uv["stages"]) == {"input gate", "FFT", "network", "refine", "back end"}
    assert set(pc["stages"]) == {"input gate", "CFAR/RANSAC", "back end"} and not pc["refine_path"]
    # every timed frame took one refiner path; the at-rest ones are the frames the refiner answered at rest
    assert sum(uv["refine_paths"].values()) == 12
    assert uv["refine_paths"]["at rest"] == uv["refine_reason"].count("at_rest") >= 1   # the static start
    st = uv["stats"]["total"]
    assert st["median_ms"] <= st["p95_ms"] and st["mean_ms"] > 0


def _fails(args, capsys) -> str:
    """What ``unrio bench ARGS`` prints on bad input (exit code 2: one clear line, no traceback)."""
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--weights", "random", "--random-model", "tiny", "--no-progress", *map(str, args)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "Traceback" not in err
    return err


def test_bench_bad_input(trace, tmp_path, capsys):
    err = _fails(["--trace", tmp_path / "no-such-trace", "-m", "pc"], capsys)
    assert "no-such-trace" in err and "'trace'" in err
    err = _fails(["--trace", trace, "-m", "pc", "--n", "500", "--warmup", "10"], capsys)
    assert "'frames'" in err and "510" in err and trace.name in err
    assert "no-such-method" in _fails(["--trace", trace, "-m", "no-such-method", "--n", "2"], capsys)
    assert "--synthetic" in _fails(["--trace", trace, "--synthetic"], capsys)


def test_bench_synthetic_frame_table():
    res = _bench(["--synthetic", "--branch", "velocity", "--dtype", "fp32", "--n", "2", "--threads", "1"])
    assert res.exit_code == 0, res.output
    assert "iq1m-indoor" in res.output and "Refine" in res.output and "PGO" in res.output
