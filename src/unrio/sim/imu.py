"""IMU simulator: specific force and angular rate in the IMU (= body) frame from a :class:`Trajectory`.

Model (continuous-time densities, discretised at ``rate_hz``):
``acc_k = R_kᵀ (a_k − g) + b_a,k + n_a``, ``gyro_k = ω_k + b_g,k + n_g`` with ``g = (0, 0, −GRAVITY_MPS2)``
(so a level body at rest reads ``acc = (0, 0, +9.81)``), white noise ``σ = density · √rate`` and bias
random walks ``b_{k+1} = b_k + rw · √Δt · N(0, 1)`` starting from ``N(0, initial_sigma²)``.
Timestamp jitter: the sample is taken on the nominal grid; the reported time gets ``N(0, jitter_s²)``
(clipped to ±0.3 Δt so timestamps stay strictly increasing).
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from unrio.constants import GRAVITY_MPS2, IMU_NOISE
from unrio.errors import ConfigError
from unrio.sim.trajectory import Trajectory
from unrio.types import ImuSamples


class ImuNoise(BaseModel):
    """IMU error model. Densities are continuous-time (per √Hz); sigmas are 1σ."""

    model_config = ConfigDict(frozen=True)

    name: str = "custom"
    acc_noise_density: float = Field(0.0, ge=0, description="m/s²/√Hz")
    gyro_noise_density: float = Field(0.0, ge=0, description="rad/s/√Hz")
    acc_bias_random_walk: float = Field(0.0, ge=0, description="m/s³/√Hz")
    gyro_bias_random_walk: float = Field(0.0, ge=0, description="rad/s²/√Hz")
    acc_bias_initial_sigma: float = Field(0.0, ge=0, description="m/s²")
    gyro_bias_initial_sigma: float = Field(0.0, ge=0, description="rad/s")


#: Simulator presets: every IMU of :data:`unrio.constants.IMU_NOISE` plus ``none`` (noise-free).
IMU_PRESETS: dict[str, ImuNoise] = {
    **{name: ImuNoise(name=name, **asdict(d)) for name, d in IMU_NOISE.items()},
    "none": ImuNoise(name="none"),
}


def imu_preset(name: str) -> ImuNoise:
    try:
        return IMU_PRESETS[name]
    except KeyError:
        raise ConfigError(f"imu preset: expected one of {sorted(IMU_PRESETS)}, found {name!r}") from None


def ideal_imu(traj: Trajectory, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free ``(acc (N,3) specific force, gyro (N,3))`` in the body frame at times ``t``."""
    R = traj.rotation(t)
    a = traj.acceleration(t)
    a[:, 2] += GRAVITY_MPS2  # a − g with g = (0, 0, −9.81)
    acc = np.einsum("nji,nj->ni", R, a)
    return acc, traj.angular_velocity(t)


def simulate_imu(traj: Trajectory, *, rate_hz: float = 100.0, noise: ImuNoise, seed: int,
                 t_start: float = 0.0, t_end: float | None = None, jitter_s: float = 0.0
                 ) -> tuple[ImuSamples, dict[str, np.ndarray]]:
    """Simulate IMU samples on ``[t_start, t_end]`` (default end: ``traj.duration_s``).

    Returns ``(ImuSamples(t_s, acc, gyro), truth)`` with ``truth = {acc_bias (N,3), gyro_bias (N,3),
    t_true (N,), acc_true (N,3), gyro_true (N,3)}`` (biases are the true values added to each sample).
    """
    if rate_hz <= 0:
        raise ConfigError(f"simulate_imu rate_hz: expected > 0, found {rate_hz}")
    t_end = traj.duration_s if t_end is None else float(t_end)
    dt = 1.0 / rate_hz
    n = int(np.floor((t_end - t_start) * rate_hz + 1e-9)) + 1
    t = t_start + dt * np.arange(n)
    acc_true, gyro_true = ideal_imu(traj, t)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 1013])
    ba0 = rng.normal(0, noise.acc_bias_initial_sigma, 3)
    bg0 = rng.normal(0, noise.gyro_bias_initial_sigma, 3)
    sq = np.sqrt(dt)
    steps_a = rng.normal(0, 1, (n, 3)) * noise.acc_bias_random_walk * sq
    steps_g = rng.normal(0, 1, (n, 3)) * noise.gyro_bias_random_walk * sq
    steps_a[0] = 0.0
    steps_g[0] = 0.0
    ba = ba0 + np.cumsum(steps_a, axis=0)
    bg = bg0 + np.cumsum(steps_g, axis=0)
    na = rng.normal(0, 1, (n, 3)) * noise.acc_noise_density * np.sqrt(rate_hz)
    ng = rng.normal(0, 1, (n, 3)) * noise.gyro_noise_density * np.sqrt(rate_hz)
    acc = acc_true + ba + na
    gyro = gyro_true + bg + ng
    t_rep = t.copy()
    if jitter_s > 0:
        t_rep = t + np.clip(rng.normal(0, jitter_s, n), -0.3 * dt, 0.3 * dt)
    samples = ImuSamples(t_s=t_rep, acc=acc, gyro=gyro)
    truth = {"acc_bias": ba, "gyro_bias": bg, "t_true": t, "acc_true": acc_true, "gyro_true": gyro_true}
    return samples, truth
