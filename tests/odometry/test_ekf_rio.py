"""EKF-RIO on simulated trajectories (unrio.sim) with IMU and radar ego-velocities (truth + noise).

Error budget behind the bounds (40 s forward trace, ~30 m, MTi-3 IMU, σ_v = 0.03 m/s per axis at 20 Hz):
* velocity white noise integrates to a position random walk σ_p ≈ σ_v √(Δt T) = 0.03·√(0.05·40) ≈ 0.04 m
  per axis at the end;
* the gyro z bias after a 1 s static initialisation is known to σ_g/√T ≈ 1.2e-4 rad/s and is only weakly
  observable on a straight path, so the yaw error grows ≈ σ_bg t and the lateral position error
  ≈ v σ_bg T²/2 ≈ 0.1 m (1σ) at 40 s.
APE RMSE (after rigid alignment) ≤ 0.25 m and RPE over 5 m path segments ≤ 0.1 m allow ~2.5σ.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from unrio.odometry.ekf_rio import EkfRio, EkfRioConfig
from unrio.odometry.imu import imu_params
from unrio.sim.imu import imu_preset, simulate_imu
from unrio.sim.trajectory import make_trajectory
from unrio.velocity.measurement import Rejection, VelocityMeasurement

SIGMA_V = 0.03
T_BR = np.eye(4)
T_BR[:3, :3] = Rotation.from_euler("z", 5.0, degrees=True).as_matrix()
T_BR[:3, 3] = [0.12, -0.03, 0.05]


def radar_velocity(traj, t, T_br):
    R = traj.rotation(np.array([t]))[0]
    v = traj.velocity(np.array([t]))[0]
    w = traj.angular_velocity(np.array([t]))[0]
    return T_br[:3, :3].T @ (R.T @ v + np.cross(w, T_br[:3, 3]))


def run(kind="forward", mode="3d", duration_s=40.0, seed=3, corrupt=None, sigma_v=SIGMA_V):
    traj = make_trajectory(kind, duration_s=duration_s, seed=seed, planar=(mode == "2d"))
    imu, truth = simulate_imu(traj, rate_hz=100.0, noise=imu_preset("mti3"), seed=seed)
    ekf = EkfRio(EkfRioConfig(mode=mode), T_BR, imu_params("mti3"))
    rng = np.random.default_rng(seed)
    ts = np.arange(0.05, duration_s, 0.05)
    states, t_prev = [], -1.0
    for i, t in enumerate(ts):
        z = radar_velocity(traj, t, T_BR) + rng.normal(0.0, sigma_v, 3)
        m = VelocityMeasurement(float(t), z, np.eye(3) * sigma_v**2, source="gt+noise")
        if corrupt is not None:
            m = corrupt(i, m)
        states.append(ekf.step(imu.slice(t_prev, t), m, float(t)))
        t_prev = t
    return traj, truth, ekf, ts, states


def umeyama_rigid(src, dst):
    """R, t minimising ‖R src + t − dst‖ (no scale)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    U, _, Vt = np.linalg.svd((dst - mu_d).T @ (src - mu_s))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    return R, mu_d - R @ mu_s


def ape_rpe(traj, ts, states, delta_m=5.0):
    p_est = np.array([s.p_world_body for s in states])
    p_gt = traj.position(ts)
    R, t = umeyama_rigid(p_est, p_gt)
    ape = np.sqrt(np.mean(np.sum((p_est @ R.T + t - p_gt) ** 2, axis=1)))
    # RPE: non-overlapping segments of delta_m path length (on the reference), translation part
    R_est = np.array([s.R_world_body for s in states])
    R_gt = traj.rotation(ts)
    dist = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(p_gt, axis=0), axis=1))])
    errs, i = [], 0
    while True:
        j = np.searchsorted(dist, dist[i] + delta_m)
        if j >= len(ts):
            break
        d_gt = R_gt[i].T @ (p_gt[j] - p_gt[i])
        d_est = R_est[i].T @ (p_est[j] - p_est[i])
        errs.append(np.linalg.norm(d_est - d_gt))
        i = j
    return ape, np.sqrt(np.mean(np.square(errs))), len(errs)


@pytest.fixture(scope="module")
def forward3d():
    return run("forward", "3d")


def test_forward_ape_rpe_and_consistency(forward3d):
    traj, truth, ekf, ts, states = forward3d
    ape, rpe, n_seg = ape_rpe(traj, ts, states)
    print(f"forward 3d: APE {ape:.3f} m, RPE(5 m) {rpe:.3f} m over {n_seg} segments, "
          f"mean NIS {np.mean(ekf.nis):.2f}, gated {ekf.n_gated}/{len(ekf.nis)}")
    assert n_seg >= 4
    assert ape <= 0.25
    assert rpe <= 0.1
    assert 2.5 < np.mean(ekf.nis) < 3.5  # consistent: E[NIS] = 3
    assert ekf.n_gated <= 0.03 * len(ekf.nis)  # 99 % gate
    assert ekf.n_rejected == 0


def test_biases_converge(forward3d):
    traj, truth, ekf, ts, states = forward3d
    ba_err = states[-1].acc_bias - truth["acc_bias"][-1]
    bg_err = states[-1].gyro_bias - truth["gyro_bias"][-1]
    assert np.all(np.abs(ba_err) < 0.015), ba_err
    assert np.linalg.norm(ba_err) < 0.5 * np.linalg.norm(truth["acc_bias"][-1])
    assert np.all(np.abs(bg_err) < 3e-4), bg_err
    assert np.linalg.norm(bg_err) < 0.2 * np.linalg.norm(truth["gyro_bias"][-1])


def test_2d_mode_holds_z_and_tilt():
    traj, truth, ekf, ts, states = run("forward", "2d", duration_s=20.0, seed=5)
    z = np.array([s.p_world_body[2] for s in states[30:]])
    vz = np.array([s.v_world[2] for s in states[30:]])
    rp = np.array([Rotation.from_matrix(s.R_world_body).as_euler("ZYX")[1:] for s in states[30:]])
    assert np.ptp(z) == 0.0 and np.all(vz == 0.0)
    assert np.ptp(rp, axis=0).max() < 1e-9
    ape, rpe, _ = ape_rpe(traj, ts, states)
    assert ape <= 0.25 and rpe <= 0.1
    assert 2.0 < np.mean(ekf.nis) < 3.5  # 2-D: v_z held, so the third component is nearly noise-only


def test_bad_measurements_rejected_and_counted():
    nan_v = VelocityMeasurement(0.0, np.array([np.nan, 0, 0]), np.eye(3) * 1e-3)
    not_pd = VelocityMeasurement(0.0, np.zeros(3), -np.eye(3))
    bad_shape = VelocityMeasurement(0.0, np.zeros(2), np.eye(2))

    def corrupt(i, m):
        if i in (60, 61, 62):
            return [nan_v, not_pd, bad_shape][i - 60]
        if i == 100:
            return VelocityMeasurement(m.t_s, m.v_radar + [3.0, 0, 0], m.cov)  # outlier → χ² gate
        if i % 50 == 7:
            return Rejection(m.t_s, "too_few_points", "pc")  # front end produced nothing
        return m

    _, _, ekf, _, states = run("forward", "3d", duration_s=8.0, seed=7, corrupt=corrupt)
    assert ekf.n_rejected == 3
    assert ekf.rejections["invalid_measurement"] == 3
    assert ekf.n_gated >= 1 and ekf.rejections["chi2_gate"] == ekf.n_gated
    assert all(np.isfinite(s.p_world_body).all() and np.isfinite(s.v_world).all() for s in states)


def test_static_init_before_motion():
    traj, truth, ekf, ts, states = run("forward", "3d", duration_s=4.0, seed=9)
    # the first second is the static window: no state moves, then roll/pitch match the truth
    assert states[0].p_world_body.tolist() == [0.0, 0.0, 0.0]
    R_gt = traj.rotation(np.array([1.5]))[0]
    R_est = [s for s in states if abs(s.t_s - 1.5) < 1e-6][0].R_world_body
    rp_gt = Rotation.from_matrix(R_gt).as_euler("ZYX")[1:]
    rp_est = Rotation.from_matrix(R_est).as_euler("ZYX")[1:]
    # static init absorbs the horizontal accelerometer bias into tilt: |Δ| ≲ |b_a,xy| / g ≈ 0.4°
    assert np.degrees(np.abs(rp_est - rp_gt)).max() < 0.6
    assert np.abs(states[-1].gyro_bias - truth["gyro_bias"][-1]).max() < 3e-4


def test_extrinsic_states_run():
    traj = make_trajectory("mixed", duration_s=10.0, seed=11, planar=False)
    imu, _ = simulate_imu(traj, rate_hz=100.0, noise=imu_preset("mti3"), seed=11)
    ekf = EkfRio(EkfRioConfig(mode="3d", estimate_extrinsics=True), T_BR, imu_params("mti3"))
    rng = np.random.default_rng(0)
    t_prev = -1.0
    for t in np.arange(0.05, 10.0, 0.05):
        z = radar_velocity(traj, t, T_BR) + rng.normal(0, SIGMA_V, 3)
        ekf.step(imu.slice(t_prev, t), VelocityMeasurement(float(t), z, np.eye(3) * SIGMA_V**2), float(t))
        t_prev = t
    assert ekf.P.shape == (21, 21)
    assert np.linalg.norm(ekf.T_body_radar[:3, 3] - T_BR[:3, 3]) < 0.05
    assert 2.0 < np.mean(ekf.nis) < 4.0
