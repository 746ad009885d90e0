"""Radar–IMU calibration on simulated motion with an injected time offset and extrinsic error.

The fixture uses the simulator's trajectory and IMU models directly (``build_trace_world`` → trajectory,
``simulate_imu``, ``radar_pose`` for the true radar velocity at 20 Hz frame centres) instead of rendering IQ,
so a 30 s handheld trace costs a second; ``experiments/ti_calibration_accuracy.py`` runs the same injection on
full ``simulate_trace`` traces with the CFAR/RANSAC front end.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from unrio.datasets.dca1000 import read_calibration
from unrio.datasets.rosbag import read_calib_yaml
from unrio.errors import EstimationError
from unrio.odometry.calibration import TimeShiftedTrace, calibrate, static_start_s, write_calibration_yaml
from unrio.sim.imu import imu_preset, simulate_imu
from unrio.sim.radar import radar_pose
from unrio.sim.suites import build_trace_world, load_suite
from unrio.types import ImuSamples

D_TRUE = 0.037
R_ERR = Rotation.from_euler("xyz", [2.0, -3.0, 2.5], degrees=True).as_matrix()


@pytest.fixture(scope="module")
def motion():
    cfg = load_suite("indoor-mixed").model_copy(update={"name": "ti-cal-test", "trajectory_kinds": ("handheld",)})
    _, _, traj, _ = build_trace_world(cfg, split="test", index=0, duration_s=30.0)
    imu, _ = simulate_imu(traj, rate_hz=100.0, noise=imu_preset("mti3"), seed=1, t_end=30.0, jitter_s=2e-4)
    T = cfg.T_body_radar()
    t = (np.arange(600) + 0.5) / 20.0
    pose = radar_pose(traj, T, t)
    v = np.einsum("nji,nj->ni", pose.R, pose.v)
    # inject: IMU clock runs D_TRUE ahead; the IMU is mounted R_ERR off what the nominal extrinsic says
    imu_bad = ImuSamples(imu.t_s + D_TRUE, imu.acc @ R_ERR.T, imu.gyro @ R_ERR.T)
    return t, v, imu_bad, T


def test_noise_free_recovers_offset_rotation_and_lever_arm(motion):
    t, v, imu, T = motion
    res = calibrate(t, v, imu, R_body_radar0=T[:3, :3], p_body_radar0=T[:3, 3], sigma_v_mps=0.02)
    assert abs(res.time_offset_s - D_TRUE) < 1e-3
    assert res.rotation_error_deg(R_ERR @ T[:3, :3]) < 0.5
    assert np.degrees(Rotation.from_matrix(R_ERR).magnitude()) > 4.0  # the prior was off by more than 4°
    assert res.lever_arm_estimated
    np.testing.assert_allclose(res.p_body_radar, R_ERR @ T[:3, 3], atol=0.02)


def test_noisy_velocities_offset_within_3ms_and_sigma_consistent(motion):
    t, v, imu, T = motion
    vn = v + np.random.default_rng(0).normal(0.0, 0.02, v.shape)
    res = calibrate(t, vn, imu, R_body_radar0=T[:3, :3], p_body_radar0=T[:3, 3], sigma_v_mps=0.02)
    assert abs(res.time_offset_s - D_TRUE) < 3e-3
    err = res.rotation_error_deg(R_ERR @ T[:3, :3])
    assert err < 1.5 and err < 3.0 * res.rotation_sigma_deg + 0.3
    assert res.residual_rms_mps < 0.1
    # the cost curve has its minimum at the estimate
    grid, cost = res.cost_curve
    assert abs(grid[np.argmin(cost)] - res.time_offset_s) <= 0.005


def test_negated_doppler_fits_far_worse(motion):
    t, v, imu, T = motion
    good = calibrate(t, v, imu, R_body_radar0=T[:3, :3], p_body_radar0=T[:3, 3], sigma_v_mps=0.02)
    bad = calibrate(t, -v, imu, R_body_radar0=T[:3, :3], p_body_radar0=T[:3, 3], sigma_v_mps=0.02)
    assert bad.residual_rms_mps > 3 * good.residual_rms_mps


def test_too_few_frames_is_an_estimation_error(motion):
    t, v, imu, T = motion
    with pytest.raises(EstimationError, match="expected ≥ 20 radar velocities"):
        calibrate(t[:10], v[:10], imu)


def test_static_start_detected(motion):
    _, _, imu, _ = motion
    assert 1.5 < static_start_s(imu) < 2.5  # the simulator's 2 s at rest


class _Meta:
    def __init__(self, kind, extra=None):
        self.kind, self.extra, self.name = kind, extra or {}, "x"


class _FakeTrace:
    def __init__(self, kind, extra=None):
        self.meta = _Meta(kind, extra)


def test_yaml_round_trips_through_both_readers(motion, tmp_path):
    t, v, imu, T = motion
    res = calibrate(t, v, imu, R_body_radar0=T[:3, :3], p_body_radar0=T[:3, 3], sigma_v_mps=0.02)
    p = write_calibration_yaml(tmp_path / "cal.yaml", res, _FakeTrace("dca1000"))
    back = read_calibration(p)
    np.testing.assert_allclose(back["T_body_radar"], res.T_body_radar, atol=1e-9)
    assert back["time_offset_s"] == pytest.approx(res.time_offset_s)
    # ROS bags: l/q in the RIO/REVE radar frame; the bag reader applies R_z(+90°) and gets ours back
    pb = write_calibration_yaml(tmp_path / "bag.yaml", res, _FakeTrace("rosbag", {"imu_topic": "/imu",
                                "radar_topic": "/scan", "trigger_topic": "/trig"}))
    d = yaml.safe_load(pb.read_text())
    assert d["topic_radar_trigger"] == "/trig" and "T_body_radar" not in d
    Rz90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(read_calib_yaml(pb)["T_body_radar"][:3, :3] @ Rz90, res.R_body_radar, atol=1e-9)
    np.testing.assert_allclose(read_calibration(pb)["T_body_radar"][:3, :3], res.R_body_radar, atol=1e-9)


def test_time_shifted_trace(tmp_path):
    from unrio.datasets.trace import Trace, TraceMeta

    class Tiny(Trace):
        def __init__(self):
            self.path, self.radar, self.T_body_radar = tmp_path, None, np.eye(4)
            self.meta = TraceMeta("x", "tiny")

        @property
        def radar_t_s(self):
            return np.array([1.0, 2.0])

        def imu(self):
            return ImuSamples(np.array([0.0, 1.0]), np.zeros((2, 3)), np.zeros((2, 3)))

    s = TimeShiftedTrace(Tiny(), 0.05)
    assert isinstance(s, Trace)
    np.testing.assert_allclose(s.radar_t_s, [1.05, 2.05])
    assert s.meta.extra["time_offset_s"] == 0.05 and len(s.imu()) == 2


RIO = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "rio"


@pytest.mark.skipif(not (RIO / "ti_mmwave_rospkg_demo.bag").is_file(), reason="real RIO bag not in ../shared/realdata")
def test_real_rio_bag_offset_and_round_trip(tmp_path):
    """The RIO demo bag (IWR6843AOP point clouds + ADIS16448): the trigger-stamped scans lag the IMU by
    ~87 ms (a clear cost minimum, σ ≈ 2 ms); the written YAML reads back through the bag reader."""
    from unrio.datasets.rosbag import RosbagTrace
    from unrio.odometry.calibration import calibrate_trace

    tr = RosbagTrace(RIO / "ti_mmwave_rospkg_demo.bag", calib_yaml=RIO / "calib_ti_mmwave_rospkg_dataset.yaml")
    res = calibrate_trace(tr, source="pc")
    assert -0.100 < res.time_offset_s < -0.070 and res.time_offset_sigma_s < 0.005
    p = write_calibration_yaml(tmp_path / "rio.yaml", res, tr)
    back = RosbagTrace(RIO / "ti_mmwave_rospkg_demo.bag", calib_yaml=p)
    np.testing.assert_allclose(back.T_body_radar[:3, :3], res.R_body_radar, atol=1e-9)
    assert back.meta.extra["trigger_topic"] == tr.meta.extra["trigger_topic"]
