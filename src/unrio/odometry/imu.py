"""IMU error models for the back ends, and gravity-aligned initialisation from a static period.

Noise parameters are continuous-time densities (per √Hz), the convention of GTSAM's
``PreintegrationParams`` and of :mod:`unrio.sim.imu`. World z-up, gravity ``(0, 0, −GRAVITY_MPS2)``; an IMU
at rest measures the specific force ``f = R_world_bodyᵀ (0, 0, +g) + b_a``.

This module imports neither gtsam nor the simulator; :func:`preintegration_params` (gtsam) is built lazily.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from unrio.constants import GRAVITY_MPS2, IMU_NOISE
from unrio.errors import ConfigError, EstimationError
from unrio.types import ImuSamples


class ImuParams(BaseModel):
    """IMU noise model used by the estimators (densities continuous-time, sigmas 1σ)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = "custom"
    acc_noise_density: float = Field(1e-3, gt=0, description="m/s²/√Hz")
    gyro_noise_density: float = Field(1e-4, gt=0, description="rad/s/√Hz")
    acc_bias_random_walk: float = Field(4e-4, gt=0, description="m/s³/√Hz")
    gyro_bias_random_walk: float = Field(3e-5, gt=0, description="rad/s²/√Hz")
    integration_sigma: float = Field(1e-4, gt=0, description="preintegration position noise (GTSAM)")
    acc_bias_initial_sigma: float = Field(0.05, gt=0, description="m/s²")
    gyro_bias_initial_sigma: float = Field(3.5e-3, gt=0, description="rad/s")


#: Estimator presets: every IMU of :data:`unrio.constants.IMU_NOISE` (the simulator's ``mti3``/``gx5`` are the
#: same entries, so a simulated trace is estimated with the noise it was generated with).
IMU_PARAMS: dict[str, ImuParams] = {name: ImuParams(name=name, **asdict(d)) for name, d in IMU_NOISE.items()}


def imu_params(name: str) -> ImuParams:
    """The preset ``name`` (one of :data:`IMU_PARAMS`)."""
    try:
        return IMU_PARAMS[name]
    except KeyError:
        raise ConfigError(f"imu preset: expected one of {sorted(IMU_PARAMS)}, found {name!r}") from None


def rotation_from_gravity(f_body: np.ndarray) -> np.ndarray:
    """``R_world_body`` with yaw 0 whose roll/pitch make the body measure specific force ``f_body`` at rest.

    ``roll = atan2(f_y, f_z)``, ``pitch = atan2(−f_x, √(f_y² + f_z²))``, ``R = Ry(pitch)·Rx(roll)``.
    """
    f = np.asarray(f_body, dtype=float)
    roll = np.arctan2(f[1], f[2])
    pitch = np.arctan2(-f[0], np.hypot(f[1], f[2]))
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return Ry @ Rx


def static_init(imu: ImuSamples, t_static_s: float = 2.0, min_samples: int = 10
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gravity-aligned initial attitude and biases from the first ``t_static_s`` seconds at rest.

    Returns ``(R_world_body (3, 3), gyro_bias (3,) rad/s, acc_bias (3,) m/s²)``:
    roll/pitch from the mean specific force ``f̄`` (:func:`rotation_from_gravity`), yaw = 0 (unobservable);
    gyro bias = mean gyro; accelerometer bias only along the measured gravity direction,
    ``b_a = (‖f̄‖ − g) · f̄/‖f̄‖`` — the horizontal components of ``b_a`` cannot be told apart from a tilt at rest,
    so they are absorbed into roll/pitch and reported as 0.
    Raises :class:`EstimationError` with fewer than ``min_samples`` finite samples in the window.
    """
    t = np.asarray(imu.t_s, dtype=float)
    if t.size == 0:
        raise EstimationError("static_init: field 'imu': expected samples in the static window, found none")
    m = (t <= t[0] + t_static_s) & np.isfinite(imu.acc).all(axis=1) & np.isfinite(imu.gyro).all(axis=1)
    n = int(m.sum())
    if n < min_samples:
        raise EstimationError(f"static_init: field 'imu': expected ≥ {min_samples} finite samples in the first "
                              f"{t_static_s} s, found {n}")
    f = np.asarray(imu.acc, dtype=float)[m].mean(axis=0)
    g_meas = float(np.linalg.norm(f))
    if not 0.5 * GRAVITY_MPS2 < g_meas < 1.5 * GRAVITY_MPS2:
        raise EstimationError(f"static_init: field 'acc': expected mean specific force ≈ {GRAVITY_MPS2} m/s² "
                              f"at rest, found {g_meas:.3f}")
    R = rotation_from_gravity(f)
    gyro_bias = np.asarray(imu.gyro, dtype=float)[m].mean(axis=0)
    acc_bias = (g_meas - GRAVITY_MPS2) * f / g_meas
    return R, gyro_bias, acc_bias


def static_bias_sigmas(params: ImuParams, t_static_s: float, floor: float = 1e-5) -> tuple[float, float]:
    """1σ of the biases after :func:`static_init` over ``t_static_s``: ``(acc_bias_sigma, gyro_bias_sigma)``.

    Gyro: white noise averaged over the window, ``σ_g/√T`` (floored at ``floor`` rad/s). Accelerometer: the
    horizontal components are unobservable at rest (absorbed into the tilt), so the preset's turn-on sigma
    is kept.
    """
    sg = max(params.gyro_noise_density / np.sqrt(max(t_static_s, 1e-3)), floor)
    return params.acc_bias_initial_sigma, float(sg)


def preintegration_params(params: ImuParams, combined: bool = True):
    """GTSAM preintegration parameters (z-up, gravity ``GRAVITY_MPS2``) for ``params`` (imports gtsam)."""
    import gtsam

    p = (gtsam.PreintegrationCombinedParams.MakeSharedU(GRAVITY_MPS2) if combined
         else gtsam.PreintegrationParams.MakeSharedU(GRAVITY_MPS2))
    eye = np.eye(3)
    p.setAccelerometerCovariance(params.acc_noise_density**2 * eye)
    p.setGyroscopeCovariance(params.gyro_noise_density**2 * eye)
    p.setIntegrationCovariance(params.integration_sigma**2 * eye)
    if combined:
        p.setBiasAccCovariance(params.acc_bias_random_walk**2 * eye)
        p.setBiasOmegaCovariance(params.gyro_bias_random_walk**2 * eye)
    return p
