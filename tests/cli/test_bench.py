"""``unrio bench`` over a trace's frames: the stage table, the refiner's paths, N frames respected, bad input."""

from __future__ import annotations

import json
import os

import numpy as np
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


def _strict_json(text: str):
    """``json.loads`` that refuses NaN / Infinity (not JSON: other readers fail on them)."""
    def refuse(c):
        raise AssertionError(f"not strict JSON: {c}")
    return json.loads(text, parse_constant=refuse)


def test_bench_over_trace_frames(trace, tmp_path):
    res = _bench(["--trace", trace, "-m", "unrio-velocity", "-m", "pc", "-m", "gt-velocity", "--n", "12",
                  "--warmup", "3", "--out", tmp_path / "b"])
    assert res.exit_code == 0, res.output
    text = res.output
    for stage in ("input gate", "FFT", "network", "refine", "back end", "CFAR/RANSAC", "front end", "**Total**",
                  "p95 ms"):
        assert stage in text
    assert "Refiner paths per frame" in text and "12 frames (indices 3–14) after 3 untimed" in text
    rep = _strict_json((tmp_path / "b.json").read_text())
    rows = {r["method"]: r for r in rep["rows"]}
    assert set(rows) == {"unrio-velocity", "pc", "gt-velocity"}
    uv, pc, gt = rows["unrio-velocity"], rows["pc"], rows["gt-velocity"]
    assert uv["frames"] == pc["frames"] == gt["frames"] == 12 and uv["frame_index"] == list(range(3, 15))
    assert all(len(v) == 12 for v in uv["stages"].values())
    assert set(uv["stages"]) == {"input gate", "FFT", "network", "refine", "back end"}
    assert set(pc["stages"]) == {"input gate", "CFAR/RANSAC", "back end"} and not pc["refine_path"]
    assert set(gt["stages"]) == {"input gate", "front end", "back end"}      # no CFAR/RANSAC in its pipeline
    assert uv["dtype"] == "fp32" and pc["dtype"] == gt["dtype"] == "—"      # no network: no dtype
    # every timed frame took one refiner path; the at-rest ones are the frames the refiner answered at rest
    assert sum(uv["refine_paths"].values()) == 12
    assert set(uv["refine_paths"]) == {"at rest", "prior accepted", "starts agreed", "searched"}
    assert uv["refine_paths"]["at rest"] == uv["refine_reason"].count("at_rest") >= 1   # the static start
    # a path no frame took has no median (null, not NaN)
    assert all(m is None or m >= 0 for m in uv["refine_ms_by_path"].values())
    assert all(m is None for m in pc["refine_ms_by_path"].values())
    # the per-frame total is the sum of its stages (none counted twice or left out: none negative)
    for r in (uv, pc, gt):
        per_frame = np.sum([np.asarray(v) for v in r["stages"].values()], axis=0)
        assert all(min(v) >= 0 for v in r["stages"].values())
        st = r["stats"]["total"]
        np.testing.assert_allclose([st["mean_ms"], st["median_ms"], st["p95_ms"]],
                                   [per_frame.mean(), np.median(per_frame), np.percentile(per_frame, 95)], rtol=1e-9)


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
    err = _fails(["--trace", trace, "-m", "pc", "--n", "2", "--warmup", "0", "--threads", "-1"], capsys)
    assert "--threads" in err and "-1" in err


def test_bench_synthetic_frame_table():
    res = _bench(["--synthetic", "--branch", "velocity", "--dtype", "fp32", "--n", "2", "--threads", "1"])
    assert res.exit_code == 0, res.output
    assert "iq1m-indoor" in res.output and "Refine" in res.output and "PGO" in res.output


def _bench_model(monkeypatch, capsys, args) -> tuple[int, str, str]:
    """``benchmarks/bench_model.py ARGS``: (exit code, stdout, stderr)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    import bench_model

    monkeypatch.setattr(sys, "argv", ["bench_model.py", *map(str, args)])
    code = 0
    try:
        bench_model.main()
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_bench_model_refine_bad_counts_are_one_clear_error(trace, monkeypatch, capsys):
    for args, field in ((["--frames", "0"], "--frames"), (["--skip", "-1"], "--skip")):
        code, _, err = _bench_model(monkeypatch, capsys, ["--refine", trace, "--branch", "velocity", *args])
        assert code == 2 and field in err and "Traceback" not in err


def test_bench_model_refine_against_an_older_refine_py(trace, tmp_path, monkeypatch, capsys):
    """--against a refine.py whose RefineSettings lacks fields of this checkout's (an older one): only the fields it
    has are passed, the fields left out are named, and the answers compare (bit-identical at the defaults)."""
    from pathlib import Path

    src = (Path(__file__).resolve().parents[2] / "src/unrio/velocity/refine.py").read_text()
    field = "    support_power: float = 1.0\n"
    assert src.count(field) == 1 and "st.support_power" in src
    older = tmp_path / "refine_older.py"
    older.write_text(src.replace(field, "").replace("st.support_power", "1.0")    # refine.py before that field
                     .replace("self.support_power", "1.0"))
    code, out, _ = _bench_model(monkeypatch, capsys, ["--refine", trace, "--branch", "velocity", "--frames", "3",
                                                      "--skip", "0", "--repeat", "1", "--against", older])
    assert code == 0
    assert "answers bit-identical: True" in out and "support_power" in out


def test_refine_path_names_the_way_the_refiner_went():
    """A frame whose picked interval's starts agreed is not reported as a prior the refiner accepted."""
    from types import SimpleNamespace

    from unrio.eval.runtime import _refine_path

    assert _refine_path(SimpleNamespace(reason="at_rest"), searched=True) == "at rest"
    res = SimpleNamespace(reason="refined")
    assert _refine_path(res, searched=True, starts_agreed=False) == "searched"
    assert _refine_path(res, searched=False, starts_agreed=True) == "starts agreed"
    assert _refine_path(res, searched=False) == "prior accepted"
