"""The pose graph on the real ROS bag (christopherdoer/rio demo: IWR6843AOP + ADIS16448, 40 s, no ground
truth), fed by the point-cloud front end. Without a trajectory we check what a user would: it runs to the end
with no rejection or recovery, speeds stay plausible for a handheld rig and it is at rest at the end.
Frame and noise settings as in ``test_ekf_rio_realbag.py`` (REVE radar frame → TI points: Rz(+90°); IMU noise
0.03 m/s²/√Hz, 0.2 °/s/√Hz; 0.1 m/s covariance offset for the quantised TI Doppler)."""

from pathlib import Path

import numpy as np
import pytest

from unrio.datasets.rosbag import RosbagTrace
from unrio.odometry.imu import imu_params
from unrio.odometry.smoother import Odometry, PoseGraphConfig
from unrio.velocity.measurement import VelocityMeasurement
from unrio.velocity.pointcloud import CfarVelocityEstimator, RansacConfig

#: real samples live next to the checkout: <repo>/../shared/realdata (read-only)
BAG_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "rio"
BAG = BAG_DIR / "ti_mmwave_rospkg_demo.bag"
CALIB = BAG_DIR / "calib_ti_mmwave_rospkg_dataset.yaml"


def test_pose_graph_on_the_real_bag():
    if not BAG.is_file() or not CALIB.is_file():
        pytest.skip(f"real bag not present: {BAG}")
    tr = RosbagTrace(BAG, CALIB)
    T = tr.T_body_radar  # the reader applies the RIO calibration's radar-frame rotation
    imu = tr.imu()
    front = CfarVelocityEstimator(None, ransac_cfg=RansacConfig(sigma_offset_mps=(0.1, 0.1, 0.1)))
    params = imu_params("adis16448").model_copy(update=dict(acc_noise_density=0.03,
                                                            gyro_noise_density=np.radians(0.2)))
    odo = Odometry(PoseGraphConfig(mode="3d", static_init_s=5.0), T, params)
    states, t_prev = [], -np.inf
    for i in range(tr.n_frames):
        t = float(tr.radar_t_s[i])
        m = front.from_points(t, tr.points(i))
        states.append(odo.step(imu.slice(t_prev, t), m if isinstance(m, VelocityMeasurement) else None, t))
        t_prev = t
    assert len(states) == tr.n_frames
    assert odo.initialized and odo.n_recovered == 0 and odo.n_rejected == 0
    assert odo.n_measurements >= 0.8 * (tr.n_frames - odo.n_init_frames)
    speed = np.array([np.linalg.norm(s.v_world) for s in states])
    assert np.isfinite(speed).all() and speed.max() < 3.0
    assert speed[-10:].max() < 0.1
    assert np.linalg.norm(states[-1].gyro_bias) < np.radians(2.0)
