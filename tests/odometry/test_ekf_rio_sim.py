"""The whole classical baseline on a simulated trace written to disk: IQ → CFAR → RANSAC velocity → EKF-RIO.

Trace: ``indoor-forward`` test split, 14 s (2 s at rest, then ~0.7 m/s), radar at 10 Hz (every 2nd frame),
MTi-3 IMU at 100 Hz, the suite's simulator settings (exact per-chirp range migration). Bounds: the front end's per-axis error here is ≈ 0.03 m/s, including a
−2.7 % Doppler scale error of the simulator (f0 instead of the ADC-window centre frequency, reported), i.e. a
≈ 0.02 m/s bias along travel → ≈ 0.25 m over 12 s; the rest integrates like the GT+noise case
(test_ekf_rio.py). APE (rigid alignment) ≤ 0.3 m, RPE over 2 m ≤ 0.15 m.
"""

import numpy as np
import pytest
from test_ekf_rio import umeyama_rigid  # same folder (pytest puts it on sys.path)

from unrio.odometry.ekf_rio import EkfRio, EkfRioConfig
from unrio.odometry.imu import imu_params
from unrio.velocity.measurement import VelocityMeasurement
from unrio.velocity.pointcloud import CfarVelocityEstimator


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    suites = pytest.importorskip("unrio.sim.suites")
    from unrio.datasets.registry import open_trace

    cfg = suites.load_suite("indoor-forward")
    path = suites.simulate_trace(tmp_path_factory.mktemp("sim"), cfg, split="test", index=1, seed=0,
                                 duration_s=14.0, radar_rate_divider=2)
    tr = open_trace(path)
    gt = tr.ground_truth()
    imu = tr.imu()
    truth = np.load(path / "_sim" / "imu_truth.npz")
    front = CfarVelocityEstimator(tr.radar)
    ekf = EkfRio(EkfRioConfig(mode="2d"), tr.T_body_radar, imu_params(cfg.imu_preset))
    states, meas, t_prev = [], [], -np.inf
    for i in range(tr.n_frames):
        t = float(tr.radar_t_s[i])
        m = front(t, tr.iq(i))
        meas.append(m)
        states.append(ekf.step(imu.slice(t_prev, t), m if isinstance(m, VelocityMeasurement) else None, t))
        t_prev = t
    return tr, gt, truth, front, ekf, states, meas


def test_cfar_ekf_rio_on_simulated_trace(run):
    tr, gt, truth, front, ekf, states, meas = run
    # radar poses from body states; ground truth is the radar pose at radar timestamps
    T = tr.T_body_radar
    p_est = np.array([s.p_world_body + s.R_world_body @ T[:3, 3] for s in states])[gt.frame_index]
    p_gt = gt.p_world_radar
    R, t = umeyama_rigid(p_est, p_gt)
    err = p_est @ R.T + t - p_gt
    ape = float(np.sqrt((err**2).sum(1).mean()))
    dist = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(p_gt, axis=0), axis=1))])
    R_est = np.array([s.R_world_body @ T[:3, :3] for s in states])[gt.frame_index]
    rpe, i = [], 0
    while (j := int(np.searchsorted(dist, dist[i] + 2.0))) < len(dist):
        d_gt = gt.R_world_radar[i].T @ (p_gt[j] - p_gt[i])
        d_est = R_est[i].T @ (p_est[j] - p_est[i])
        rpe.append(np.linalg.norm(d_est - d_gt))
        i = j
    rpe = float(np.sqrt(np.mean(np.square(rpe))))
    n_rej = sum(not isinstance(m, VelocityMeasurement) for m in meas)
    print(f"sim CFAR+EKF-RIO: path {dist[-1]:.1f} m, APE {ape:.3f} m, RPE(2 m) {rpe:.3f} m, front-end rejections "
          f"{n_rej}/{len(meas)} {dict(front.rejections)}, gated {ekf.n_gated}, mean NIS {np.mean(ekf.nis):.2f}")
    assert dist[-1] > 3.0
    assert ape <= 0.3
    assert rpe <= 0.15
    assert all(np.isfinite(s.p_world_body).all() for s in states)
    # frames at rest give no moving points (DC removal) but a static range profile → zero-velocity updates
    n_zv = sum(isinstance(m, VelocityMeasurement) and m.info.get("zero_velocity", False) for m in meas)
    assert n_zv >= 10
    assert n_rej <= 0.05 * len(meas)
    bg_err = states[-1].gyro_bias - truth["gyro_bias"][-1]
    assert np.abs(bg_err[2]) < 3e-4  # yaw-rate bias (the one 2-D mode estimates)
