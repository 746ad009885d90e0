"""Trajectories (analytic derivatives, stationary start, kinds) and the IMU simulator (integration to mm)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from unrio.constants import GRAVITY_MPS2
from unrio.sim.imu import IMU_PRESETS, simulate_imu
from unrio.sim.trajectory import KINDS, make_trajectory


@pytest.mark.parametrize("kind", KINDS)
def test_derivatives_match_finite_differences(kind):
    tr = make_trajectory(kind, duration_s=12.0, seed=3, planar=kind != "mixed")
    t = np.linspace(0.1, 11.9, 200)
    h = 1e-5
    v_fd = (tr.position(t + h) - tr.position(t - h)) / (2 * h)
    a_fd = (tr.velocity(t + h) - tr.velocity(t - h)) / (2 * h)
    np.testing.assert_allclose(tr.velocity(t), v_fd, atol=1e-6)
    np.testing.assert_allclose(tr.acceleration(t), a_fd, atol=1e-5)
    # body angular velocity: R^T dR/dt = [w]x
    R = tr.rotation(t)
    dR = (tr.rotation(t + h) - tr.rotation(t - h)) / (2 * h)
    W = np.einsum("nji,njk->nik", R, dR)
    w_fd = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=-1)
    np.testing.assert_allclose(tr.angular_velocity(t), w_fd, atol=1e-6)
    # stationary start
    t0 = np.linspace(0, 2.0, 50)
    assert np.abs(tr.velocity(t0)).max() < 1e-9 and np.abs(tr.angular_velocity(t0)).max() < 1e-9


def test_speed_ranges_and_lateral_look():
    fwd = make_trajectory("forward", duration_s=20.0, seed=1)
    fast = make_trajectory("fast", duration_s=20.0, seed=1)
    lat = make_trajectory("lateral", duration_s=20.0, seed=1)
    t = np.linspace(6, 20, 100)
    assert 0.2 < np.median(fwd.speed(t)) < 1.9  # forward cruise 0.3–1.8 m/s
    assert 2.5 < np.median(fast.speed(t)) < 8.5
    v_body = np.einsum("nji,nj->ni", lat.rotation(t), lat.velocity(t))
    ang = np.degrees(np.abs(np.arctan2(v_body[:, 1], v_body[:, 0])))
    assert np.median(ang) > 75 and np.median(ang) < 105
    v_body_f = np.einsum("nji,nj->ni", fwd.rotation(t), fwd.velocity(t))
    assert np.median(np.degrees(np.abs(np.arctan2(v_body_f[:, 1], v_body_f[:, 0])))) < 10
    assert fwd.planar and np.ptp(fwd.position(t)[:, 2]) < 1e-9


def test_long_free_space_trace():
    tr = make_trajectory("forward", duration_s=150.0, seed=5, scene=None)
    p = tr.position(np.linspace(0, 150, 3000))
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).sum() > 100.0
    fixed = make_trajectory("mixed", duration_s=95.0, seed=3, scene=None, speed_mps=1.2)
    p = fixed.position(np.linspace(0, 95, 3000))
    assert 100.0 < np.linalg.norm(np.diff(p, axis=0), axis=1).sum() < 1.2 * 93


def test_imu_at_rest_reads_gravity():
    tr = make_trajectory("forward", duration_s=4.0, seed=0)
    imu, truth = simulate_imu(tr, noise=IMU_PRESETS["none"], seed=0, t_end=1.5)
    np.testing.assert_allclose(imu.acc, np.tile([0, 0, GRAVITY_MPS2], (len(imu), 1)), atol=1e-9)
    assert np.abs(imu.gyro).max() < 1e-12 and np.abs(truth["acc_bias"]).max() == 0


@pytest.mark.parametrize("kind", ["handheld", "mixed", "fast"])
def test_imu_integration_reproduces_trajectory(kind):
    """Strapdown integration of the noise-free 100 Hz IMU (cubic interpolation of the samples, RK-style
    rotation sub-steps) reproduces position to < 2 mm and attitude to < 1e-4 rad over 2 s."""
    from scipy.interpolate import CubicSpline

    tr = make_trajectory(kind, duration_s=10.0, seed=2, planar=False)
    t0, t1 = 4.0, 6.0
    imu, _ = simulate_imu(tr, noise=IMU_PRESETS["none"], seed=0, t_start=t0, t_end=t1, rate_hz=100.0)
    g = np.array([0, 0, -GRAVITY_MPS2])
    gyro = CubicSpline(imu.t_s, imu.gyro)
    R = tr.rotation(np.array([t0]))[0]
    Rs = [R]
    sub = 4
    for k in range(len(imu) - 1):
        ta, tb = imu.t_s[k], imu.t_s[k + 1]
        h = (tb - ta) / sub
        for j in range(sub):
            tm = ta + (j + 0.5) * h
            w = gyro(tm)
            w_dot = gyro(tm, 1)
            # midpoint rotation vector with the second-order coning correction
            R = R @ Rotation.from_rotvec(w * h + np.cross(w, w_dot) * h**3 / 12).as_matrix()
        Rs.append(R)
    a_w = np.einsum("nij,nj->ni", np.asarray(Rs), imu.acc) + g
    acc = CubicSpline(imu.t_s, a_w)
    vel = acc.antiderivative(1)
    pos = acc.antiderivative(2)
    p0 = tr.position(np.array([t0]))[0]
    v0 = tr.velocity(np.array([t0]))[0]
    p = p0 + v0 * (t1 - t0) + pos(t1) - pos(t0) - vel(t0) * (t1 - t0)
    p_true = tr.position(np.array([t1]))[0]
    assert np.linalg.norm(p - p_true) < 2e-3
    assert np.linalg.norm(Rotation.from_matrix(R.T @ tr.rotation(np.array([t1]))[0]).as_rotvec()) < 1e-4


def test_imu_noise_statistics_and_determinism():
    tr = make_trajectory("forward", duration_s=30.0, seed=0)
    noise = IMU_PRESETS["mti3"]
    a, ta = simulate_imu(tr, noise=noise, seed=4, t_end=1.9, jitter_s=1e-4)
    b, _ = simulate_imu(tr, noise=noise, seed=4, t_end=1.9, jitter_s=1e-4)
    assert np.array_equal(a.acc, b.acc) and np.array_equal(a.t_s, b.t_s)
    assert np.all(np.diff(a.t_s) > 0)
    sd = np.std(a.gyro - ta["gyro_bias"], axis=0)
    np.testing.assert_allclose(sd, noise.gyro_noise_density * 10.0, rtol=0.3)


def test_vibration_adds_small_fast_velocity_once_moving():
    base = make_trajectory("forward", duration_s=10.0, seed=3)
    vib = make_trajectory("forward", duration_s=10.0, seed=3, vibration_mps=0.05)
    t_rest = np.linspace(0.0, 1.9, 40)
    t = np.linspace(5.0, 10.0, 2000)
    dv = vib.velocity(t) - base.velocity(t)
    assert np.abs(vib.velocity(t_rest)).max() < 1e-9  # still at rest during the stationary start
    assert np.sqrt(np.mean(dv[:, :2] ** 2)) == pytest.approx(0.05, rel=0.35)
    assert np.abs(vib.position(t) - base.position(t)).max() < 0.01  # millimetres, not a different path
    assert np.abs(dv[:, 2]).max() < 1e-12  # planar: no vertical shake
