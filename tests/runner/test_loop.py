"""End to end on a tiny simulated trace (4 s): every method runs in one pass and writes a valid, self-describing
run directory; a method that throws is recorded as failed; ``unrio evaluate`` turns the run directories into
tables; the ablation arms share one pass."""

from __future__ import annotations

import json

import numpy as np
import pytest

from unrio.eval.runs import run_and_evaluate
from unrio.odometry.backend import BACKENDS
from unrio.odometry.ekf_rio import EkfRio
from unrio.odometry.state import EstimatedTrajectory
from unrio.runner.config import MethodOverride, RunConfig, RunnerSettings
from unrio.runner.frontends import FRONTENDS
from unrio.runner.methods import METHODS, Method
from unrio.velocity.groundtruth import GroundTruthFrontEnd

ALL = list(METHODS)


@pytest.fixture(scope="module")
def runs(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    cfg = RunConfig.model_validate({"methods": ["all"], "frontends": {"network": {"weights": "random",
                                                                                   "num_threads": 1}}})
    return out, run_and_evaluate(tiny, cfg, out, progress=False)


def test_every_method_writes_a_valid_run_directory(runs, tiny):
    out, ev = runs
    assert list(ev.metrics) == ALL
    for name in ALL:
        d = ev.run_dirs[name]
        assert d.is_dir(), name
        assert (d.parent / "latest").resolve() == d.resolve()
        for f in ("config.json", "metrics.json", "timings.json", "measurements.npz"):
            assert (d / f).is_file(), (name, f)
        cfg = json.loads((d / "config.json").read_text())
        assert cfg["method"]["name"] == name and cfg["run"]["mode"] == "2d"
        assert cfg["trace"]["T_body_radar"] == tiny.T_body_radar.tolist()
        met = json.loads((d / "metrics.json").read_text())
        assert met["status"] == ev.status(name)
        z = np.load(d / "measurements.npz")
        assert z["v_radar"].shape == (len(tiny.radar_t_s), 3) and z["cov"].shape[1:] == (3, 3)
        tim = json.loads((d / "timings.json").read_text())
        assert tim["n_frames"] == len(tiny.radar_t_s)
        if ev.status(name) == "ok":
            est = EstimatedTrajectory.from_tum(d / "trajectory.tum")
            gt = EstimatedTrajectory.from_tum(d / "groundtruth.tum")
            assert len(est.t_s) > 0.8 * len(tiny.radar_t_s) and len(gt.t_s) == len(tiny.radar_t_s)
            assert met["2d"]["n_matched"] > 0.8 * len(tiny.radar_t_s)
            assert np.isfinite(met["2d"]["ape_rmse_m"])
            assert tim["backend"]["n"] > 0
    # the upper bound really is good: ground-truth velocity + 5 cm/s noise
    g = ev.metrics["gt-velocity"]
    assert ev.status("gt-velocity") == "ok", ev.error("gt-velocity")
    assert g["2d"]["ape_rmse_m"] < 0.3
    assert g["velocity"]["rmse_norm"] == pytest.approx(0.05 * np.sqrt(3), rel=0.3)
    # pc and ekf-rio share one CFAR pass
    pc = ev.run.methods["pc"]
    assert pc.timings["frontend_shared_with"] == ["ekf-rio"]
    assert pc.timings["frontend"]["n"] == len(tiny.radar_t_s)
    # read-outs of one network branch share its pass: both report it, and it ran once per frame
    d, dunc = ev.run.methods["unrio-doppler"], ev.run.methods["unrio-doppler-unc"]
    assert d.timings["frontend"]["median_ms"] > 0.5 * dunc.timings["frontend"]["median_ms"] > 0


def test_failing_method_is_recorded_not_raised(tiny, tmp_path, monkeypatch):
    class Raises(GroundTruthFrontEnd):
        def __call__(self, frame):
            raise RuntimeError("front end exploded")

    class Diverges(EkfRio):
        def step(self, imu, m, t_s):
            if self.n_steps >= 30:
                raise FloatingPointError("EKF diverged")
            return super().step(imu, m, t_s)

    monkeypatch.setitem(FRONTENDS, "boom", lambda trace, cfg: Raises())
    monkeypatch.setitem(BACKENDS, "diverging", (Diverges, BACKENDS["ekf"][1]))
    monkeypatch.setitem(METHODS, "ekf-rio@bad", Method("ekf-rio@bad", "bad", "#000000", "gt", "diverging"))
    monkeypatch.setitem(METHODS, "gt-velocity@bad", Method("gt-velocity@bad", "bad", "#000000", "boom"))
    cfg = RunConfig(methods=["gt-velocity", "ekf-rio@bad", "gt-velocity@bad"])
    ev = run_and_evaluate(tiny, cfg, tmp_path, progress=False)
    assert ev.status("gt-velocity") == "ok"
    for name, what in (("ekf-rio@bad", "EKF diverged"), ("gt-velocity@bad", "front end exploded")):
        assert ev.status(name) == "failed" and what in ev.error(name), (name, ev.error(name))
        met = json.loads((ev.run_dirs[name] / "metrics.json").read_text())
        assert met["status"] == "failed" and met["error"] == ev.error(name)
    from unrio.eval.report import evaluate_runs

    table = evaluate_runs([tmp_path]).table
    cells = table.rows[0].cells
    assert cells["ekf-rio@bad"].failed and cells["gt-velocity@bad"].failed and not cells["gt-velocity"].failed
    assert "fail" in table.to_markdown()


def test_evaluate_builds_table_with_failures(runs, tiny, tmp_path):
    from unrio.eval.report import evaluate_runs, write_report

    out, res = runs
    ev = evaluate_runs([out], tmp_path / "eval", mode="2d")
    res = res.metrics
    assert [r.trace for r in ev.table.rows] == [tiny.meta.name]
    cells = ev.table.rows[0].cells
    assert set(cells) == set(res)
    for m in res:
        assert cells[m].failed == (runs[1].status(m) != "ok")
    md = (tmp_path / "eval" / "results.md").read_text()
    assert f"| {tiny.meta.name} |" in md and "GT velocity" in md
    assert (tmp_path / "eval" / "trajectories.png").stat().st_size > 5000
    rep = write_report(ev, tmp_path / "eval" / "report.md")
    assert "trajectories.png" in rep.read_text()


def test_ablation_arms_share_one_pass(tiny, tmp_path):
    from unrio.eval.ablation import ARMS, ablation_markdown, run_ablation

    cfg = RunConfig.model_validate({"frontends": {"network": {"weights": "random", "num_threads": 1}}})
    ab = run_ablation([tiny], [tiny], tmp_path, config=cfg, progress=False)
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
    from unrio.velocity.network import default_weights

    branch = METHODS[method].frontend.split(":", 1)[1]
    try:
        default_weights(branch, tiny.radar.name)
    except ModelError as exc:
        pytest.skip(f"no shipped weights for {branch} on {tiny.radar.name}: {exc}")
    ev = run_and_evaluate(tiny, RunConfig(methods=[method], runner=RunnerSettings(max_frames=50)), None,
                          progress=False)
    assert ev.status(method) == "ok", ev.error(method)
    assert ev.run.methods[method].measurements.valid.sum() > 0


def test_derived_methods_resolve_from_the_table():
    cfg = RunConfig(methods=["pc", MethodOverride(name="pc@const", base="pc", cov_override=np.eye(3).tolist())])
    pc, const = cfg.resolved_methods()
    assert const.frontend == pc.frontend and const.backend == pc.backend
    assert const.cov_override == ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    assert const.frontend_id != pc.frontend_id and const.label == "PC (const)"


def test_read_outs_of_one_branch_share_one_network_pass(tiny, monkeypatch):
    from unrio.velocity.network import NetworkVelocityEstimator

    calls = []
    infer = NetworkVelocityEstimator.infer
    monkeypatch.setattr(NetworkVelocityEstimator, "infer", lambda self, iq: calls.append(1) or infer(self, iq))
    cfg = RunConfig.model_validate({"methods": ["unrio-doppler", "unrio-doppler-unc", MethodOverride(
        name="unrio-doppler@uniform", base="unrio-doppler", readout="uniform").model_dump()],
        "frontends": {"network": {"weights": "random", "num_threads": 1}}, "runner": {"max_frames": 30}})
    ev = run_and_evaluate(tiny, cfg, None, progress=False)
    assert len(calls) == 30  # one pass per frame for three methods
    logs = {m: r.measurements for m, r in ev.run.methods.items()}
    assert all(lg.valid.sum() > 0 for lg in logs.values())
    assert not np.allclose(logs["unrio-doppler"].cov[logs["unrio-doppler"].valid],
                           logs["unrio-doppler@uniform"].cov[logs["unrio-doppler@uniform"].valid])
