"""End to end on a tiny simulated trace (4 s): every method runs in one pass and writes a valid, self-describing run directory;
a method that throws is recorded as failed; ``unrio evaluate`` turns the run directories into tables."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

DURATION_S = 4.0


def _have(mod: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(mod) is not None


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 4 s simulated indoor trace (2 s static start, then forward motion), opened as a Trace."""
    from unrio.datasets.registry import open_trace
    from unrio.sim.suites import simulate_trace

    p = simulate_trace(tmp_path_factory.mktemp("sim"), "indoor-forward", split="test", index=0,
                       duration_s=DURATION_S)
    return open_trace(p)


CLASSICAL = ["gt-velocity", "pc", "ekf-rio"]


def _methods():
    ms = list(CLASSICAL)
    if _have("unrio.velocity.network"):
        ms += ["unrio-velocity", "unrio-doppler", "unrio-doppler-unc", "grt"]
    return ms


@pytest.fixture(scope="module")
def runs(tiny, tmp_path_factory):
    from unrio.pipeline import PipelineConfig, run_methods

    out = tmp_path_factory.mktemp("runs")
    cfg = PipelineConfig(weights="random", num_threads=1)
    res = run_methods(tiny, _methods(), out, mode="2d", progress=False, config=cfg)
    return out, res


def test_every_method_writes_a_valid_run_directory(runs, tiny):
    from unrio.odometry.state import EstimatedTrajectory

    out, res = runs
    assert set(res) == set(_methods())
    for name, r in res.items():
        d = r.run_dir
        assert d is not None and d.is_dir(), name
        assert (d.parent / "latest").resolve() == d.resolve()
        for f in ("config.json", "metrics.json", "timings.json", "measurements.npz"):
            assert (d / f).is_file(), (name, f)
        cfg = json.loads((d / "config.json").read_text())
        assert cfg["method"]["name"] == name and cfg["pipeline"]["mode"] == "2d"
        assert cfg["trace"]["T_body_radar"] == tiny.T_body_radar.tolist()
        met = json.loads((d / "metrics.json").read_text())
        assert met["status"] == r.status
        z = np.load(d / "measurements.npz")
        assert z["v_radar"].shape == (len(tiny.radar_t_s), 3) and z["cov"].shape[1:] == (3, 3)
        tim = json.loads((d / "timings.json").read_text())
        assert tim["n_frames"] == len(tiny.radar_t_s)
        if r.ok:
            est = EstimatedTrajectory.from_tum(d / "trajectory.tum")
            gt = EstimatedTrajectory.from_tum(d / "groundtruth.tum")
            assert len(est.t_s) > 0.8 * len(tiny.radar_t_s) and len(gt.t_s) == len(tiny.radar_t_s)
            assert met["2d"]["n_matched"] > 0.8 * len(tiny.radar_t_s)
            assert np.isfinite(met["2d"]["ape_rmse_m"])
            assert tim["backend"]["n"] > 0
    # the upper bound really is good: ground-truth velocity + 5 cm/s noise
    g = res["gt-velocity"]
    assert g.ok, g.error
    assert g.metrics["2d"]["ape_rmse_m"] < 0.3
    assert g.metrics["velocity"]["rmse_norm"] == pytest.approx(0.05 * np.sqrt(3), rel=0.3)
    # pc and ekf-rio share one CFAR pass
    assert res["pc"].timings["frontend_shared_with"] == ["ekf-rio"]
    assert res["pc"].timings["frontend"]["n"] == len(tiny.radar_t_s)


def test_failing_method_is_recorded_not_raised(tiny, tmp_path):
    from unrio.pipeline import GroundTruthFrontEnd, MethodSpec, make_backend, run_methods

    class Raises(GroundTruthFrontEnd):
        def __call__(self, ctx):
            raise RuntimeError("front end exploded")

    class Diverges:
        def __init__(self, inner):
            self.inner, self.k = inner, 0

        def step(self, imu, m, t_s):
            self.k += 1
            if self.k > 30:
                raise FloatingPointError("EKF diverged")
            return self.inner.step(imu, m, t_s)

    def diverging(trace, cfg):
        be, c = make_backend("ekf", trace, cfg)
        return Diverges(be), c

    specs = ["gt-velocity", MethodSpec("ekf-rio@bad", "gt", "diverging"), MethodSpec("gt-velocity@bad", "boom")]
    res = run_methods(tiny, specs, tmp_path, progress=False, frontends={"boom": Raises()},
                      backends={"diverging": diverging})
    assert res["gt-velocity"].ok
    for name, what in (("ekf-rio@bad", "EKF diverged"), ("gt-velocity@bad", "front end exploded")):
        r = res[name]
        assert r.status == "failed" and what in r.error, (name, r.error)
        met = json.loads((r.run_dir / "metrics.json").read_text())
        assert met["status"] == "failed" and met["error"] == r.error
    from unrio.eval.report import evaluate_runs

    ev = evaluate_runs([tmp_path])
    cells = ev.table.rows[0].cells
    assert cells["ekf-rio@bad"].failed and cells["gt-velocity@bad"].failed and not cells["gt-velocity"].failed
    assert "fail" in ev.table.to_markdown()


def test_evaluate_builds_table_with_failures(runs, tiny, tmp_path):
    from unrio.eval.report import evaluate_runs, write_report

    out, res = runs
    ev = evaluate_runs([out], tmp_path / "eval", mode="2d")
    assert [r.trace for r in ev.table.rows] == [tiny.meta.name]
    cells = ev.table.rows[0].cells
    assert set(cells) == set(res)
    for m, r in res.items():
        assert cells[m].failed == (not r.ok)
    md = (tmp_path / "eval" / "results.md").read_text()
    assert f"| {tiny.meta.name} |" in md and "GT velocity" in md
    assert (tmp_path / "eval" / "trajectories.png").stat().st_size > 5000
    rep = write_report(ev, tmp_path / "eval" / "report.md")
    assert "trajectories.png" in rep.read_text()


def test_ablation_arms_share_one_pass(tiny, tmp_path):
    from unrio.eval.ablation import ARMS, ablation_markdown, run_ablation
    from unrio.pipeline import PipelineConfig

    if not _have("unrio.velocity.network"):
        pytest.skip("needs unrio.velocity.network")
    ab = run_ablation([tiny], [tiny], tmp_path, config=PipelineConfig(weights="random"), progress=False)
    for b in ("velocity", "doppler", "doppler-uniform"):
        assert np.all(np.linalg.eigvalsh(np.asarray(ab.constants.emp[b])) > 0)
        assert np.all(np.linalg.eigvalsh(np.asarray(ab.constants.net[b])) > 0)
    arms = {a for arm in ARMS for a in (arm[1], arm[3])}
    assert arms <= set(ab.rpe[tiny.meta.name])
    # the tiny path is shorter than one 10 m RPE segment: no arm can be compared, none is counted
    assert all(r["n"] <= 1 and r["wins"] + r["losses"] <= 1 for r in ab.rows)
    runs = {p.parent.parent.name for p in (tmp_path / "runs").rglob("metrics.json")}
    assert {"unrio-velocity@sigma-net", "unrio-doppler@uniform", "unrio-doppler@uniform-emp"} <= runs
    # the uniform-weight arm carries the constant (DᵀD)⁻¹ as its covariance
    z = np.load(next((tmp_path / "runs").rglob("unrio-doppler@uniform/*/measurements.npz")))
    c = z["cov"][z["valid"]]
    assert len(c) and np.allclose(c, c[0])
    assert "Covariance, velocity branch" in ablation_markdown({"tiny": ab.rows})


def test_cli_evaluate_prints_table_and_writes_report(runs, tiny, tmp_path):
    from typer.testing import CliRunner

    from unrio.cli.app import app

    out, _ = runs
    r = CliRunner().invoke(app, ["evaluate", str(out), "--out", str(tmp_path / "ev"), "--no-figures"])
    assert r.exit_code == 0, r.output
    assert f"| {tiny.meta.name} |" in r.output and "RPE wins" in r.output
    assert (tmp_path / "ev" / "report.md").is_file() and (tmp_path / "ev" / "results.csv").is_file()


@pytest.mark.parametrize("method", ["unrio-velocity", "unrio-doppler", "grt"])
def test_shipped_weights_load_and_run(tiny, tmp_path, method):
    """With the shipped weights (when present) each network method runs; quality is not asserted here."""
    from unrio.errors import ModelError
    from unrio.pipeline import METHODS, PipelineConfig, run_methods

    branch = METHODS[method].frontend.split(":", 1)[1]
    try:
        from unrio.velocity.network import default_weights

        default_weights(branch, tiny.radar.name)
    except (ImportError, ModelError) as exc:
        pytest.skip(f"no shipped weights yet: {exc}")
    res = run_methods(tiny, [method], tmp_path, progress=False, config=PipelineConfig(max_frames=50))
    r = res[method]
    assert r.ok, r.error
    assert r.metrics["n_measurements"] > 0
