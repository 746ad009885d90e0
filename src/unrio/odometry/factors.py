"""Radar body-velocity factors for the GTSAM pose graph.

Measurement model (paper §IV-C, following MRIO; frames DESIGN.md): the radar measures its own velocity in
the radar frame,

    v_radar = R_body_radarᵀ ( R_world_bodyᵀ v_world + (ω − b_g) × p_body_radar ),

with ``ω`` the gyro reading nearest the radar time (body frame), ``b_g`` the gyro bias and
``p_body_radar``/``R_body_radar`` the extrinsic (``T_body_radar``). The residual is the prediction minus the
measurement, whitened by the measurement's own 3×3 covariance (``noiseModel.Gaussian.Covariance``) and
wrapped in a Huber robust cost whose threshold ``k`` applies to the Mahalanobis norm of the 3-D residual.

Jacobians (GTSAM tangent conventions: Pose3 ``[δθ, δp]`` right-perturbation, ConstantBias ``[δb_a, δb_g]``):

    ∂e/∂pose = R_brᵀ [ [R_wbᵀ v_w]× | 0 ],   ∂e/∂v_w = R_brᵀ R_wbᵀ,   ∂e/∂bias = [ 0 | R_brᵀ [p_br]× ]

Two implementations (numbers in ``benchmarks/RESULTS_backend.md``):

* :func:`radar_velocity_factor` — exact, a ``gtsam.CustomFactor`` (Python callback, ~10–25 µs a call);
* :func:`world_velocity_prior` — C++ ``PriorFactorVector`` on ``v_world``: the measurement is mapped to a
  body-frame velocity and rotated into the world with the *current* attitude estimate, so it carries no
  attitude information (and freezes the attitude at insertion); GTSAM has no built-in factor for ``Rᵀv``.
"""

from __future__ import annotations

import gtsam
import numpy as np

from unrio.errors import EstimationError
from unrio.geometry import skew


def body_velocity_from_radar(v_radar: np.ndarray, cov_radar: np.ndarray, omega_body: np.ndarray,
                             gyro_bias: np.ndarray, T_body_radar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame velocity ``R_br v_radar − (ω − b_g) × p_br`` and its covariance ``R_br Σ R_brᵀ``."""
    R_br, p = T_body_radar[:3, :3], T_body_radar[:3, 3]
    w = np.asarray(omega_body, float) - np.asarray(gyro_bias, float)
    lever = _cross(w, p)
    return R_br @ v_radar - lever, R_br @ cov_radar @ R_br.T


def velocity_residual(R_world_body: np.ndarray, v_world: np.ndarray, gyro_bias: np.ndarray,
                      omega_body: np.ndarray, T_body_radar: np.ndarray, v_radar_measured: np.ndarray,
                      jacobians: bool = False):
    """Unwhitened residual ``e (3,)`` of the radar velocity factor (module docstring).

    With ``jacobians=True`` returns ``(e, H_pose (3, 6), H_vel (3, 3), H_bias (3, 6))``.
    """
    R_br, p_br = T_body_radar[:3, :3], T_body_radar[:3, 3]
    v_body = R_world_body.T @ v_world
    w = omega_body - gyro_bias
    e = R_br.T @ (v_body + np.cross(w, p_br)) - v_radar_measured
    if not jacobians:
        return e
    H_pose = np.zeros((3, 6))
    H_pose[:, :3] = R_br.T @ skew(v_body)
    H_vel = R_br.T @ R_world_body.T
    H_bias = np.zeros((3, 6))
    H_bias[:, 3:] = R_br.T @ skew(p_br)
    return e, H_pose, H_vel, H_bias


def noise_model(cov: np.ndarray, huber_k: float | None, checked: bool = False):
    """Gaussian noise with full covariance ``cov (3, 3)``, Huber-robustified when ``huber_k`` is given.

    ``checked=True`` skips the finiteness / positive-definiteness check (the caller validated ``cov``).
    """
    c = np.asarray(cov, dtype=float)
    if c.shape != (3, 3) or not (checked or np.isfinite(c).all()):
        raise EstimationError(f"velocity factor: field 'cov': expected finite (3, 3), found {c.shape}")
    c = 0.5 * (c + c.T)
    if not checked and np.linalg.eigvalsh(c).min() <= 0:
        raise EstimationError(f"velocity factor: field 'cov': expected positive definite, found eigenvalues "
                              f"{np.linalg.eigvalsh(c).tolist()}")
    base = gtsam.noiseModel.Gaussian.Covariance(c)
    if huber_k is None or huber_k <= 0:
        return base
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(float(huber_k)), base)


def _cross(w: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``w × p`` written out: 2.6 µs a call against np.cross's 32 µs on 3-vectors (this machine, timeit)."""
    return np.array([w[1] * p[2] - w[2] * p[1], w[2] * p[0] - w[0] * p[2], w[0] * p[1] - w[1] * p[0]])


def _pose_vel_jacobians(R_rb: np.ndarray, R: np.ndarray, vb: np.ndarray, H: list) -> None:
    """``H[0] = ∂e/∂pose = R_brᵀ [[R_wbᵀ v_w]× | 0]`` and ``H[1] = ∂e/∂v_w = R_brᵀ R_wbᵀ`` of every variant."""
    Hp = np.zeros((3, 6), order="F")
    Hp[:, :3] = R_rb @ np.array([[0.0, -vb[2], vb[1]], [vb[2], 0.0, -vb[0]], [-vb[1], vb[0], 0.0]])
    H[0] = Hp
    H[1] = np.asfortranarray(R_rb @ R.T)


def _factor_constants(T_body_radar: np.ndarray, v_radar: np.ndarray, omega_body: np.ndarray):
    """What every velocity factor's callback closes over: ``R_brᵀ``, ``p_br``, ``∂e/∂bias`` (constant, Fortran
    order: ``[0 | R_brᵀ [p_br]×]``), the measurement ``z`` and the gyro reading ``ω``."""
    R_rb = np.ascontiguousarray(T_body_radar[:3, :3], dtype=float).T.copy()
    p_br = np.asarray(T_body_radar[:3, 3], dtype=float).copy()
    H_bias = np.zeros((3, 6), order="F")
    H_bias[:, 3:] = R_rb @ skew(p_br)
    return R_rb, p_br, H_bias, np.asarray(v_radar, dtype=float).copy(), np.asarray(omega_body, dtype=float).copy()


def radar_velocity_factor(pose_key: int, vel_key: int, bias_key: int | None, v_radar: np.ndarray,
                          cov_radar: np.ndarray, omega_body: np.ndarray, T_body_radar: np.ndarray,
                          huber_k: float | None = None, gyro_bias_fixed: np.ndarray | None = None,
                          checked: bool = False, yaw_key: int | None = None) -> gtsam.CustomFactor:
    """Exact radar velocity factor as a ``gtsam.CustomFactor`` on (Pose3, Vector3[, ConstantBias]).

    With ``bias_key=None`` the lever-arm term uses ``gyro_bias_fixed`` (default 0) and the factor has two keys.
    With ``yaw_key`` (a ``Vector1`` δ, rad) the measurement is turned about the radar's z axis before it is
    compared, ``e = R_brᵀ(v_b + lever) − R_z(δ) z`` (:func:`yawed_velocity_factor`), one more key last.
    """
    if yaw_key is not None:
        return yawed_velocity_factor(pose_key, vel_key, bias_key, yaw_key, v_radar, cov_radar, omega_body,
                                     T_body_radar, huber_k, gyro_bias_fixed, checked)
    R_rb, p_br, H_bias, z, om = _factor_constants(T_body_radar, v_radar, omega_body)
    model = noise_model(cov_radar, huber_k, checked)
    if bias_key is None:
        bg0 = np.zeros(3) if gyro_bias_fixed is None else np.asarray(gyro_bias_fixed, float)
        # constant lever-arm contribution, measured minus it: e = R_rb R_wbᵀ v − z'
        z_eff = z - R_rb @ np.cross(om - bg0, p_br)

        def err2(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
            R = values.atPose3(pose_key).rotation().matrix()
            v = values.atVector(vel_key)
            vb = R.T @ v
            if H is not None:
                _pose_vel_jacobians(R_rb, R, vb, H)
            return R_rb @ vb - z_eff

        return gtsam.CustomFactor(model, [pose_key, vel_key], err2)

    def err3(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        R = values.atPose3(pose_key).rotation().matrix()
        v = values.atVector(vel_key)
        bg = values.atConstantBias(bias_key).gyroscope()
        vb = R.T @ v
        lever = _cross(om - bg, p_br)
        if H is not None:
            _pose_vel_jacobians(R_rb, R, vb, H)
            H[2] = H_bias
        return R_rb @ (vb + lever) - z

    return gtsam.CustomFactor(model, [pose_key, vel_key, bias_key], err3)


def yaw_rotation(delta_rad: float) -> np.ndarray:
    """``R_z(δ)``: a turn by ``δ`` about the radar's z axis."""
    c, s = np.cos(delta_rad), np.sin(delta_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yawed_velocity_factor(pose_key: int, vel_key: int, bias_key: int | None, yaw_key: int, v_radar: np.ndarray,
                          cov_radar: np.ndarray, omega_body: np.ndarray, T_body_radar: np.ndarray,
                          huber_k: float | None = None, gyro_bias_fixed: np.ndarray | None = None,
                          checked: bool = False) -> gtsam.CustomFactor:
    """The radar velocity factor with the array's yaw ``δ`` (key ``yaw_key``, ``Vector1``) as a variable.

    The array's residual channel phase errors have a linear slope across the azimuth columns that turns every
    answer about the radar's z axis by a fixed small angle (``refine._offset_covariance``, ``b_az``); a front end
    cannot see it in one frame, and in radar coordinates it is indistinguishable from a turned mount. As a variable
    of the pose graph it is observed through the IMU whenever the velocity changes (the accelerometer's direction
    against the turned Doppler velocity), like ``unrio calibrate``'s rotation fit, but online.

    ``e = R_brᵀ(R_wbᵀ v_w + (ω − b_g) × p_br) − R_z(δ) z``, ``∂e/∂δ = R_z(δ) (z_y, −z_x, 0)ᵀ``; the covariance is
    the measurement's (the turn of Σ by δ ≈ 1e-2 rad is left out). Keys ``[pose, vel(, bias), yaw]``.
    """
    R_rb, p_br, H_bias, z, om = _factor_constants(T_body_radar, v_radar, omega_body)
    bg0 = np.zeros(3) if gyro_bias_fixed is None else np.asarray(gyro_bias_fixed, float)
    model = noise_model(cov_radar, huber_k, checked)
    with_bias = bias_key is not None

    def err(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        R = values.atPose3(pose_key).rotation().matrix()
        v = values.atVector(vel_key)
        bg = values.atConstantBias(bias_key).gyroscope() if with_bias else bg0
        d = float(values.atVector(yaw_key)[0])
        Rz = yaw_rotation(d)
        vb = R.T @ v
        lever = _cross(om - bg, p_br)
        if H is not None:
            _pose_vel_jacobians(R_rb, R, vb, H)
            if with_bias:
                H[2] = H_bias
            H[3 if with_bias else 2] = np.asfortranarray((Rz @ np.array([z[1], -z[0], 0.0]))[:, None])
        return R_rb @ (vb + lever) - Rz @ z

    keys = [pose_key, vel_key] + ([bias_key] if with_bias else []) + [yaw_key]
    return gtsam.CustomFactor(model, keys, err)


def world_velocity_prior(vel_key: int, v_radar: np.ndarray, cov_radar: np.ndarray, omega_body: np.ndarray,
                         gyro_bias: np.ndarray, R_world_body: np.ndarray, T_body_radar: np.ndarray,
                         huber_k: float | None = None, checked: bool = False) -> gtsam.PriorFactorVector:
    """C++ alternative: ``PriorFactorVector`` on ``v_world`` at ``R_world_body · v_body`` (attitude frozen).

    ``v_body, Σ_body`` from :func:`body_velocity_from_radar` with the given gyro bias; the world covariance
    is ``R Σ_body Rᵀ``. Cheaper (no Python callback) but it ignores the attitude coupling of ``Rᵀv``.
    """
    v_b, c_b = body_velocity_from_radar(np.asarray(v_radar, float), np.asarray(cov_radar, float), omega_body,
                                        gyro_bias, T_body_radar)
    R = np.asarray(R_world_body, float)
    return gtsam.PriorFactorVector(vel_key, R @ v_b, noise_model(R @ c_b @ R.T, huber_k, checked))
