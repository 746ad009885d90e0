"""IMU presets (match the simulator's) and static gravity-aligned initialisation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from unrio.constants import GRAVITY_MPS2
from unrio.errors import ConfigError, EstimationError
from unrio.odometry.imu import (
    IMU_PARAMS,
    imu_params,
    preintegration_params,
    rotation_from_gravity,
    static_bias_sigmas,
    static_init,
)
from unrio.types import ImuSamples

FIELDS = ("acc_noise_density", "gyro_noise_density", "acc_bias_random_walk", "gyro_bias_random_walk",
          "acc_bias_initial_sigma", "gyro_bias_initial_sigma")


@pytest.mark.parametrize("name", ["mti3", "gx5", "adis16448", "rio-handheld"])
def test_presets_come_from_the_one_floor_table(name):
    """Simulator and estimators read the same IMU_NOISE entry: a simulated trace is estimated with the noise
    it was generated with (and the datasheet numbers are pinned here once)."""
    from unrio.constants import IMU_NOISE
    from unrio.sim.imu import IMU_PRESETS

    ours, sim, floor = imu_params(name), IMU_PRESETS[name], IMU_NOISE[name]
    for f in FIELDS:
        assert getattr(ours, f) == getattr(sim, f) == getattr(floor, f), f
    if name == "mti3":  # Xsens MTi 1-series: 0.007 °/s/√Hz, 120 µg/√Hz
        assert ours.gyro_noise_density == pytest.approx(np.deg2rad(0.007))
        assert ours.acc_noise_density == pytest.approx(120 * 9.80665e-6)


def test_unknown_preset_raises():
    assert "adis16448" in IMU_PARAMS
    with pytest.raises(ConfigError, match="adis16448"):
        imu_params("nope")


def _static(R, bg, ba, n=300, rate=100.0, seed=0, noise=(1e-3, 1e-4)):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    f = R.T @ np.array([0.0, 0.0, GRAVITY_MPS2]) + ba
    acc = f + rng.normal(0, noise[0], (n, 3))
    gyro = bg + rng.normal(0, noise[1], (n, 3))
    return ImuSamples(t, acc, gyro)


def test_static_init_recovers_roll_pitch_and_gyro_bias():
    R_true = Rotation.from_euler("ZYX", [0.0, 0.2, -0.3]).as_matrix()  # yaw 0, pitch 0.2, roll -0.3
    bg = np.array([0.01, -0.02, 0.003])
    ba = 0.04 * (R_true.T @ np.array([0.0, 0.0, 1.0]))  # bias along gravity: observable
    R, bg_hat, ba_hat = static_init(_static(R_true, bg, ba), t_static_s=2.0)
    np.testing.assert_allclose(R, R_true, atol=1e-4)
    np.testing.assert_allclose(bg_hat, bg, atol=3e-5)
    np.testing.assert_allclose(ba_hat, ba, atol=3e-4)
    # yaw is set to zero
    assert abs(Rotation.from_matrix(R).as_euler("ZYX")[0]) < 1e-12
    # only the first t_static_s seconds are used
    later = _static(R_true, bg, ba, n=400)
    moved = ImuSamples(later.t_s, later.acc.copy(), later.gyro.copy())
    moved.acc[250:] += 5.0
    R2, _, _ = static_init(moved, t_static_s=2.0)
    np.testing.assert_allclose(R2, R_true, atol=1e-3)


def test_horizontal_acc_bias_is_absorbed_into_tilt():
    R_true = np.eye(3)
    ba = np.array([0.05, 0.0, 0.0])
    R, _, ba_hat = static_init(_static(R_true, np.zeros(3), ba, noise=(0.0, 0.0)))
    # the estimate explains all of f by gravity: residual zero, bias reported along gravity only
    f = R.T @ np.array([0.0, 0.0, GRAVITY_MPS2]) + ba_hat
    np.testing.assert_allclose(f, np.array([0, 0, GRAVITY_MPS2]) + ba, atol=1e-9)
    assert abs(np.cross(ba_hat, R.T @ [0, 0, 1])).max() < 1e-12


def test_rotation_from_gravity_level():
    np.testing.assert_allclose(rotation_from_gravity(np.array([0, 0, 9.81])), np.eye(3), atol=1e-15)


def test_static_init_errors():
    with pytest.raises(EstimationError, match="samples"):
        static_init(ImuSamples(np.arange(3) / 100, np.zeros((3, 3)) + [0, 0, 9.81], np.zeros((3, 3))))
    with pytest.raises(EstimationError, match="specific force"):
        static_init(ImuSamples(np.arange(50) / 100, np.zeros((50, 3)), np.zeros((50, 3))))


def test_preintegration_params_and_static_sigmas():
    p = imu_params("mti3")
    g = preintegration_params(p, combined=True)
    np.testing.assert_allclose(g.getGyroscopeCovariance(), p.gyro_noise_density**2 * np.eye(3))
    np.testing.assert_allclose(g.getBiasOmegaCovariance(), p.gyro_bias_random_walk**2 * np.eye(3))
    sa, sg = static_bias_sigmas(p, 2.0)
    assert sg == pytest.approx(p.gyro_noise_density / np.sqrt(2.0))
    assert sa == p.acc_bias_initial_sigma
