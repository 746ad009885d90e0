"""End to end on a tiny trace: every method runs in one pass and writes a valid, self-describing run directory;
a method that throws is recorded as failed; ``unrio evaluate`` turns the run directories into tables."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

from unrio.datasets.trace import GroundTruth, Trace, TraceMeta  # noqa: E402
from unrio.radar.config import preset  # noqa: E402

DURATION_S = 5.0


class TinyTrace(Trace):
    """A few seconds of a forward trajectory with point-target IQ (``unrio.radar.synth``) and a simulated IMU.

    Independent of the scene simulator so the plumbing test stays small and fast."""

    def __init__(self, duration_s: float = DURATION_S, seed: int = 0):
        from unrio.sim.imu import imu_preset, simulate_imu
        from unrio.sim.trajectory import make_trajectory

        self.path = __import__("pathlib").Path(f"tiny-{seed}")
        self.radar = preset("iq1m-indoor")
        self.meta = TraceMeta("sim", f"tiny-{seed}", {"sim": {"suite": "tiny", "imu_preset": "mti3"}})
        self.T_body_radar = np.eye(4)
        self.T_body_radar[:3, 3] = [0.1, 0.0, 0.05]
        self.traj = make_trajectory("forward", duration_s=duration_s, seed=seed, stationary_s=2.0)
        self._imu, _ = simulate_imu(self.traj, noise=imu_preset("mti3"), seed=seed)
        self._t = np.arange(0.05, duration_s - 0.05, self.radar.frame_period_s)
        rng = np.random.default_rng(seed)
        p0 = self.traj.position(np.array([0.0, duration_s]))
        c = p0.mean(0)
        self.points = np.column_stack([c[0] + rng.uniform(-7, 7, 14), c[1] + rng.uniform(-7, 7, 14),
                                       rng.uniform(-0.3, 0.6, 14)])
        R_wb = self.traj.rotation(self._t)
        p_wb = self.traj.position(self._t)
        self.R_wr = R_wb @ self.T_body_radar[:3, :3]
        self.p_wr = p_wb + np.einsum("nij,j->ni", R_wb, self.T_body_radar[:3, 3])
        v_w = self.traj.velocity(self._t)
        w_b = self.traj.angular_velocity(self._t)
        v_wr = v_w + np.einsum("nij,nj->ni", R_wb, np.cross(w_b, self.T_body_radar[:3, 3]))
        self.v_r = np.einsum("nji,nj->ni", self.R_wr, v_wr)
        self.w_r = w_b @ self.T_body_radar[:3, :3]

    @property
    def radar_t_s(self):
        return self._t

    def imu(self):
        return self._imu

    def ground_truth(self):
        n = len(self._t)
        return GroundTruth(self._t, np.arange(n), self.p_wr, self.R_wr, self.v_r, self.w_r)

    def iq(self, i):
        from unrio.radar.synth import point_targets_iq

        d = (self.points - self.p_wr[i]) @ self.R_wr[i]
        r = np.linalg.norm(d, axis=1)
        u = d / r[:, None]
        ok = (r > 0.5) & (r < 10) & (u[:, 0] > 0.3)
        tg = [{"range_m": float(r[k]), "velocity_mps": float(-self.v_r[i] @ u[k]),
               "azimuth_rad": float(np.arctan2(u[k, 1], u[k, 0])), "elevation_rad": float(np.arcsin(u[k, 2])),
               "amplitude": 1.0} for k in np.flatnonzero(ok)]
        return point_targets_iq(self.radar, tg, noise_std=0.05, seed=i)


def _have(mod: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(mod) is not None


@pytest.fixture(scope="module")
def tiny():
    return TinyTrace()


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


def test_evaluate_builds_table_with_failures(runs, tmp_path):
    from unrio.eval.report import evaluate_runs, write_report

    out, res = runs
    ev = evaluate_runs([out], tmp_path / "eval", mode="2d")
    assert [r.trace for r in ev.table.rows] == ["tiny-0"]
    cells = ev.table.rows[0].cells
    assert set(cells) == set(res)
    for m, r in res.items():
        assert cells[m].failed == (not r.ok)
    md = (tmp_path / "eval" / "results.md").read_text()
    assert "| tiny-0 |" in md and "GT velocity" in md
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
    assert arms <= set(ab.rpe["tiny-0"])
    # the tiny path is shorter than one 10 m RPE segment: no arm can be compared, none is counted
    assert all(r["n"] <= 1 and r["wins"] + r["losses"] <= 1 for r in ab.rows)
    runs = {p.parent.parent.name for p in (tmp_path / "runs").rglob("metrics.json")}
    assert {"unrio-velocity@sigma-net", "unrio-doppler@uniform", "unrio-doppler@uniform-emp"} <= runs
    # the uniform-weight arm carries the constant (DᵀD)⁻¹ as its covariance
    z = np.load(next((tmp_path / "runs").rglob("unrio-doppler@uniform/*/measurements.npz")))
    c = z["cov"][z["valid"]]
    assert len(c) and np.allclose(c, c[0])
    assert "Covariance, velocity branch" in ablation_markdown({"tiny": ab.rows})
