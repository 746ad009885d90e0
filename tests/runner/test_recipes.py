"""The seam's two Protocols, and the three recipes of ARCHITECTURE.md ("where to add a new front end / back
end / dataset"), each exercised with a toy one written in a few lines."""

from __future__ import annotations

import numpy as np
import pytest

from unrio.constants import GRAVITY_MPS2
from unrio.datasets.trace import Trace, TraceMeta
from unrio.eval.runs import run_and_evaluate
from unrio.odometry.backend import BACKENDS, Backend, make_backend
from unrio.odometry.ekf_rio import EkfRio, EkfRioConfig
from unrio.odometry.imu import imu_params
from unrio.odometry.smoother import Odometry, PoseGraphConfig
from unrio.odometry.state import BackendCounters, State
from unrio.radar.config import preset
from unrio.runner.config import RunConfig
from unrio.runner.frontends import FRONTENDS
from unrio.runner.methods import METHODS, Method
from unrio.types import GroundTruth, ImuSamples
from unrio.velocity.groundtruth import GroundTruthFrontEnd
from unrio.velocity.measurement import ConstantCovariance, FrontEnd, VelocityMeasurement
from unrio.velocity.pointcloud import CfarFrontEnd


# ---- the two Protocols -------------------------------------------------------------------------------
def test_front_ends_implement_the_protocol():
    gt = GroundTruthFrontEnd()
    for fe in (gt, CfarFrontEnd(preset("iq1m-indoor")), CfarFrontEnd(None), ConstantCovariance(gt, np.eye(3), "c")):
        assert isinstance(fe, FrontEnd), type(fe).__name__
    assert not isinstance(object(), FrontEnd)


def test_network_front_end_implements_the_protocol():
    from unrio.velocity.network import NetworkFrontEnd, NetworkVelocityEstimator, random_checkpoint

    radar = preset("iq1m-indoor")
    est = NetworkVelocityEstimator("doppler", random_checkpoint("doppler", radar), radar)
    for readout in est.readouts():
        assert isinstance(NetworkFrontEnd(est, readout), FrontEnd)


@pytest.mark.parametrize("kind", ["pgo", "ekf"])
def test_back_ends_implement_the_protocol_with_one_constructor_shape(kind):
    cls, cfg_cls = BACKENDS[kind]
    be = make_backend(kind, cfg_cls(mode="2d"), np.eye(4), imu_params("mti3"))
    assert isinstance(be, cls) and isinstance(be, Backend)
    assert be.counters == BackendCounters()
    direct = cls(cfg_cls(mode="3d"), np.eye(4), imu_params("gx5"))  # (config, T_body_radar, imu_params)
    assert isinstance(direct, Backend)
    assert not isinstance(object(), Backend)
    assert {Odometry: PoseGraphConfig, EkfRio: EkfRioConfig}[cls] is cfg_cls


# ---- recipe 1: a new front end ---------------------------------------------------------------------------
class ZeroVelocity:
    """A toy front end: the radar is always at rest, σ = 0.1 m/s."""

    name = "zero"

    def __call__(self, frame):
        return VelocityMeasurement(frame.t_s, np.zeros(3), 0.01 * np.eye(3), self.name)

    def describe(self):
        return {"name": self.name}


def test_recipe_new_front_end(tiny, monkeypatch):
    monkeypatch.setitem(FRONTENDS, "zero", lambda trace, cfg: ZeroVelocity())
    monkeypatch.setitem(METHODS, "zero-v", Method("zero-v", "Zero velocity", "#000000", "zero"))
    ev = run_and_evaluate(tiny, RunConfig(methods=["zero-v"]), None, progress=False)
    log = ev.run.methods["zero-v"].measurements
    assert ev.status("zero-v") == "ok" and log.valid.all() and np.all(log.v_radar == 0)


# ---- recipe 2: a new back end ----------------------------------------------------------------------------
class DeadReckoning:
    """A toy back end: integrates the radar velocity (radar = body, no rotation), ignores the IMU."""

    def __init__(self, config=None, T_body_radar=None, imu_params=None):
        self.p, self.t, self.n = np.zeros(3), None, 0

    @property
    def counters(self) -> BackendCounters:
        return BackendCounters(n_steps=self.n)

    def step(self, imu, measurement, t_s):
        if self.t is not None and measurement is not None:
            self.p = self.p + measurement.v_radar * (t_s - self.t)
        self.t, self.n = t_s, self.n + 1
        z = np.zeros(3)
        return State(t_s, self.p.copy(), np.eye(3), z, z, z)


def test_recipe_new_back_end(tiny, monkeypatch):
    monkeypatch.setitem(BACKENDS, "dr", (DeadReckoning, PoseGraphConfig))
    monkeypatch.setitem(METHODS, "gt-dr", Method("gt-dr", "GT dead reckoning", "#000000", "gt", "dr"))
    ev = run_and_evaluate(tiny, RunConfig(methods=["gt-dr"]), None, progress=False)
    mr = ev.run.methods["gt-dr"]
    assert isinstance(DeadReckoning(), Backend)
    assert ev.status("gt-dr") == "ok" and mr.counters.n_steps == len(tiny.radar_t_s)
    # 4 s of straight ground-truth velocity + 5 cm/s noise, integrated in the radar frame (the toy ignores
    # rotation): it covers the true displacement
    gt = ev.run.groundtruth.p
    assert np.linalg.norm(mr.trajectory_body.p[-1]) == pytest.approx(np.linalg.norm(gt[-1] - gt[0]), abs=0.1)


# ---- recipe 3: a new dataset -----------------------------------------------------------------------------
class StillTrace(Trace):
    """A toy dataset: 5 s of a rig at rest (IMU at 200 Hz reads gravity, radar at 20 Hz, ground truth)."""

    def __init__(self, path):
        self.path, self.radar, self.T_body_radar = path, None, np.eye(4)
        self.meta = TraceMeta(kind="still", name="still")
        self._t = np.arange(1, 101) * 0.05

    @property
    def radar_t_s(self):
        return self._t

    def imu(self):
        t = np.arange(0, 1001) * 0.005
        return ImuSamples(t, np.tile([0.0, 0.0, GRAVITY_MPS2], (len(t), 1)), np.zeros((len(t), 3)))

    def ground_truth(self):
        n = len(self._t)
        z = np.zeros((n, 3))
        return GroundTruth(self._t, np.arange(n), z, np.tile(np.eye(3), (n, 1, 1)), z, z)


def test_recipe_new_dataset(tmp_path):
    ev = run_and_evaluate(StillTrace(tmp_path), RunConfig(methods=["gt-velocity"]), tmp_path / "runs",
                          progress=False)
    assert ev.status("gt-velocity") == "ok", ev.error("gt-velocity")
    assert ev.metrics["gt-velocity"]["2d"]["ape_rmse_m"] < 0.2
    assert (ev.run_dirs["gt-velocity"] / "trajectory.tum").is_file()
