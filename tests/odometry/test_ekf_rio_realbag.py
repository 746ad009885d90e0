"""Point-cloud ego-velocity + EKF-RIO on the real ROS bag (christopherdoer/rio demo: IWR6843AOP + ADIS16448, 40 s,
no ground truth). What can be known without a trajectory: it runs to the end without diverging, speeds stay
plausible for a handheld rig, few scans are rejected, the rig is back at rest at the end, and the radar update's
normalised innovation squared averages near its 3 degrees of freedom while moving.

Two settings that the bag needs (both reported to the dataset/back-end owners):
* the calibration's ``q_b_r`` is given for REVE's radar frame (x right, y forward, z up) while the
  ``ti_mmwave_rospkg`` points are x forward, y left: the points' frame is ``R_calib · Rz(+90°)``
  (with the YAML as is the velocity prediction is off by 90° in yaw and the filter diverges);
* IMU noise as EKF-RIO uses on this rig (0.03 m/s²/√Hz, 0.2 °/s/√Hz), and a 0.1 m/s per-axis covariance
  offset for TI clouds (Doppler quantised to 0.125 m/s); with datasheet densities the filter is overconfident.
"""

from pathlib import Path

import numpy as np
import pytest

from unrio.datasets.rosbag import RosbagTrace
from unrio.odometry.ekf_rio import EkfRio, EkfRioConfig, ekf_rio_imu_params
from unrio.velocity.measurement import VelocityMeasurement
from unrio.velocity.pointcloud import CfarVelocityEstimator, RansacConfig

#: real samples live next to the checkout: <repo>/../shared/realdata (read-only)
BAG_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "rio"
BAG = BAG_DIR / "ti_mmwave_rospkg_demo.bag"
CALIB = BAG_DIR / "calib_ti_mmwave_rospkg_dataset.yaml"


@pytest.fixture(scope="module")
def result():
    if not BAG.is_file() or not CALIB.is_file():
        pytest.skip(f"real bag not present: {BAG}")
    tr = RosbagTrace(BAG, CALIB)
    T = tr.T_body_radar  # the reader applies the RIO calibration's radar-frame rotation
    imu = tr.imu()
    front = CfarVelocityEstimator(None, ransac_cfg=RansacConfig(sigma_offset_mps=(0.1, 0.1, 0.1)))
    ekf = EkfRio(EkfRioConfig(mode="3d", init_duration_s=5.0), T, ekf_rio_imu_params())
    states, meas, zero_v, t_prev = [], [], [], -np.inf
    for i in range(tr.n_frames):
        t = float(tr.radar_t_s[i])
        m = front.from_points(t, tr.points(i))
        n0 = len(ekf.nis)
        states.append(ekf.step(imu.slice(t_prev, t), m if isinstance(m, VelocityMeasurement) else None, t))
        t_prev = t
        meas.append(m)
        if len(ekf.nis) > n0:
            zero_v.append(bool(m.info.get("zero_velocity")))
    return tr, front, ekf, states, meas, np.array(zero_v)


def test_runs_to_end_without_divergence(result):
    tr, front, ekf, states, meas, _ = result
    assert len(states) == tr.n_frames == 412
    assert all(np.isfinite(s.p_world_body).all() and np.isfinite(s.v_world).all() for s in states)
    speed = np.array([np.linalg.norm(s.v_world) for s in states])
    assert speed.max() < 3.0  # handheld
    assert speed[-10:].max() < 0.1  # at rest again at the end of the bag
    assert np.linalg.norm(states[-1].gyro_bias) < np.radians(2.0)


def test_rejections_and_nis(result):
    tr, front, ekf, states, meas, zero_v = result
    n_rej = sum(not isinstance(m, VelocityMeasurement) for m in meas)
    nis = np.array(ekf.nis)
    moving = nis[~zero_v]
    print(f"real bag: scans {len(meas)}, front-end rejections {n_rej} {dict(front.rejections)}, "
          f"zero-velocity {int(zero_v.sum())}, EKF gated {ekf.n_gated}, updates {ekf.n_updates}, "
          f"mean NIS all {nis.mean():.2f} / moving {moving.mean():.2f} (median {np.median(moving):.2f}), "
          f"max speed {max(np.linalg.norm(s.v_world) for s in states):.2f} m/s")
    assert n_rej <= 0.05 * len(meas)
    assert ekf.n_gated <= 0.05 * len(nis)
    assert 2.0 < moving.mean() < 4.5  # E[NIS] = 3 for a consistent filter
    assert ekf.n_rejected == 0
