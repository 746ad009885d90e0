"""Geometry of the floor: SO(3) helpers, the angle-bin directions of the radar cube, the Doppler WLS core.

Everything here is pure numpy and used by several packages (radar, sim, datasets, model, velocity,
odometry), which is why it sits below all of them. The differentiable torch twin of :func:`wls_velocity`
is :func:`unrio.model.wls.wls_velocity_torch` (torch stays out of the floor); it shares the shape checks
and error messages defined here.

Angle bins (DESIGN.md): uniform in sine for λ/2 spacing; azimuth bin ``a`` of ``A`` has
``u_y = 2(a − A/2)/A``, elevation bin ``e`` of ``E`` has ``u_z = 2(e − E/2)/E`` — bin indices grow toward the
left and upward; ``u = (cosφ cosθ, cosφ sinθ, sinφ)`` in the radar frame (FLU).

Doppler WLS: a static scatterer in direction ``u`` has radial velocity ``d = −v_radar · u``. Given a Doppler
image ``d (…, E, A)``, its per-bin log-variance ``ℓ`` (weights ``w = exp(−ℓ)``) and the bin directions ``D``,

    v = (DᵀWD)⁻¹ DᵀW(−d),      cov = scale · (DᵀWD)⁻¹

solved by Cholesky.
"""

from __future__ import annotations

import math

import numpy as np

from unrio.errors import EstimationError

#: log-variances are clipped to this range before ``exp`` so weights stay finite (e^±60 ≈ 1e±26)
LOG_VAR_CLIP = 60.0


# ---- SO(3) ---------------------------------------------------------------------------------------------
def skew(w: np.ndarray) -> np.ndarray:
    """``[w]× (3, 3)`` such that ``[w]× x = w × x``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation matrix ``(3, 3)`` of the rotation vector ``phi (3,)`` (rad)."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    a2 = x * x + y * y + z * z
    if a2 < 1e-16:
        A, B = 1.0, 0.5
    else:
        a = math.sqrt(a2)
        A, B = math.sin(a) / a, (1.0 - math.cos(a)) / a2
    return np.array([[1.0 - B * (y * y + z * z), B * x * y - A * z, B * x * z + A * y],
                     [B * x * y + A * z, 1.0 - B * (x * x + z * z), B * y * z - A * x],
                     [B * x * z - A * y, B * y * z + A * x, 1.0 - B * (x * x + y * y)]])


# ---- angle bins ----------------------------------------------------------------------------------------
def angle_bin_sines(n: int) -> np.ndarray:
    """Sine coordinate of each fftshifted angle bin for λ/2 spacing: ``2(k − n/2)/n`` in [−1, 1)."""
    return 2.0 * (np.arange(n) - n // 2) / n


def bin_directions(elevation_size: int, azimuth_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit direction ``u = (u_x, u_y, u_z)`` of each (elevation, azimuth) bin, radar frame (FLU).

    ``u_z = sin φ`` from the elevation bin and ``u_y = cos φ sin θ`` from the azimuth bin; ``u_x`` is the
    positive root. Returns ``(dirs (E, A, 3) float64, valid (E, A) bool)``; bins with ``u_y² + u_z² ≥ 1``
    (outside the visible hemisphere) are invalid and get ``u_x = 0`` and the direction renormalised.
    With a single elevation bin (no elevation FFT resolution) ``u_z = 0``.
    """
    s_e = angle_bin_sines(elevation_size) if elevation_size > 1 else np.zeros(1)
    s_a = angle_bin_sines(azimuth_size) if azimuth_size > 1 else np.zeros(1)
    uz, uy = np.meshgrid(s_e, s_a, indexing="ij")
    r2 = uy**2 + uz**2
    valid = r2 < 1.0
    ux = np.sqrt(np.clip(1.0 - r2, 0.0, None))
    d = np.stack([ux, uy, uz], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d, valid


def direction_to_bin(u: np.ndarray, elevation_size: int, azimuth_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Nearest (fractional) angle-bin coordinates of unit directions ``u (…, 3)``: ``(e, a)``."""
    u = np.asarray(u, dtype=np.float64)
    e = u[..., 2] * elevation_size / 2 + elevation_size // 2
    a = u[..., 1] * azimuth_size / 2 + azimuth_size // 2
    return e, a


# ---- Doppler WLS ---------------------------------------------------------------------------------------
def check_wls_shapes(d_shape: tuple, lv_shape: tuple, dirs_shape: tuple, valid_shape: tuple | None) -> None:
    """Raise :class:`EstimationError` naming the field when the WLS inputs do not fit together."""
    if len(dirs_shape) != 3 or dirs_shape[-1] != 3:
        raise EstimationError(f"wls_velocity: field 'dirs': expected shape (E, A, 3), found {tuple(dirs_shape)}")
    ea = tuple(dirs_shape[:2])
    if len(d_shape) < 2 or tuple(d_shape[-2:]) != ea:
        raise EstimationError(f"wls_velocity: field 'doppler': expected shape (..., {ea[0]}, {ea[1]}) matching "
                              f"dirs, found {tuple(d_shape)}")
    if tuple(lv_shape) != tuple(d_shape):
        raise EstimationError(f"wls_velocity: field 'log_var': expected shape {tuple(d_shape)} (same as "
                              f"doppler), found {tuple(lv_shape)}")
    if valid_shape is not None:
        vs = tuple(valid_shape)
        if not (vs == ea or vs == tuple(d_shape)):
            raise EstimationError(f"wls_velocity: field 'valid': expected shape {ea} or {tuple(d_shape)}, "
                                  f"found {vs}")


def wls_condition_error(cond: float, wsum: float, min_weight_sum: float, max_condition: float) -> str:
    """The message of the :class:`EstimationError` raised for a too-light or ill-conditioned system."""
    if wsum < min_weight_sum:
        return (f"wls_velocity: field 'weights': expected total weight ≥ {min_weight_sum:g} over valid bins, "
                f"found {wsum:g}")
    return (f"wls_velocity: field 'DᵀWD': expected condition number ≤ {max_condition:g} (weight spread over "
            f"directions spanning 3-D; pass ridge>0 to regularise), found {cond:g}")


def wls_velocity(doppler, log_var, dirs, valid=None, scale: float = 1.0, min_weight_sum: float = 1e-12,
                 ridge: float = 0.0, max_condition: float = 1e8) -> tuple[np.ndarray, np.ndarray]:
    """Radar ego-velocity from a Doppler image by Cholesky-solved WLS (numpy reference).

    ``doppler (…, E, A)`` m/s radial velocity per angle bin, ``log_var (…, E, A)`` per-bin log-variance
    (ln m²/s²; weight ``w = exp(−ℓ)``, ℓ clipped to ±60), ``dirs (E, A, 3)`` unit bin directions from
    :func:`bin_directions`, ``valid (E, A)`` or ``(…, E, A)`` bool (invalid bins get zero weight; their
    doppler/log_var may be NaN). ``scale`` multiplies the covariance (a calibration factor). ``ridge ≥ 0``
    adds ``ridge · tr(DᵀWD)/3 · I`` before solving (a conditioning guard; bias ≈ ridge).

    Returns ``(v (…, 3), cov (…, 3, 3))`` float64. Raises :class:`EstimationError` for wrong shapes, a total
    weight below ``min_weight_sum`` or (with ``ridge == 0``) a condition number of DᵀWD above
    ``max_condition`` in any batch element.
    """
    d = np.asarray(doppler, dtype=np.float64)
    lv = np.asarray(log_var, dtype=np.float64)
    u = np.asarray(dirs, dtype=np.float64)
    vm = None if valid is None else np.asarray(valid, dtype=bool)
    check_wls_shapes(d.shape, lv.shape, u.shape, None if vm is None else vm.shape)
    ok = np.isfinite(d) & np.isfinite(lv)
    if vm is not None:
        ok = ok & vm
    w = np.where(ok, np.exp(-np.clip(np.where(ok, lv, 0.0), -LOG_VAR_CLIP, LOG_VAR_CLIP)), 0.0)
    d0 = np.where(ok, d, 0.0)
    A = np.einsum("...ea,eai,eaj->...ij", w, u, u)
    b = np.einsum("...ea,eai->...i", w * (-d0), u)
    wsum = w.sum(axis=(-2, -1))
    if ridge > 0:
        tr = np.trace(A, axis1=-2, axis2=-1)[..., None, None]
        A = A + ridge * tr / 3.0 * np.eye(3)
    ev = np.linalg.eigvalsh(A)
    cond = ev[..., -1] / np.maximum(ev[..., 0], 1e-300)
    bad = (wsum < min_weight_sum) | (ev[..., 0] <= 0) | ((cond > max_condition) & (ridge <= 0))
    if np.any(bad):
        i = np.flatnonzero(np.ravel(bad))[0]
        raise EstimationError(wls_condition_error(float(np.ravel(cond)[i]), float(np.ravel(wsum)[i]),
                                                  min_weight_sum, max_condition))
    L = np.linalg.cholesky(A)
    # A⁻¹ via two triangular solves on the identity (batched), then v = A⁻¹ b
    eye = np.broadcast_to(np.eye(3), A.shape)
    Linv = np.linalg.solve(L, eye)
    Ainv = np.swapaxes(Linv, -1, -2) @ Linv
    v = np.einsum("...ij,...j->...i", Ainv, b)
    return v, scale * Ainv


def uniform_covariance(dirs, valid=None) -> np.ndarray:
    """``(DᵀD)⁻¹ (3, 3)`` over the valid bins: the covariance shape of an unweighted (unit-variance) solve.

    ``dirs (E, A, 3)``, ``valid (E, A)`` bool or None.
    """
    u = np.asarray(dirs, dtype=np.float64)
    if u.ndim != 3 or u.shape[-1] != 3:
        raise EstimationError(f"uniform_covariance: field 'dirs': expected shape (E, A, 3), found {u.shape}")
    m = np.ones(u.shape[:2], dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    D = u[m]
    A = D.T @ D
    ev = np.linalg.eigvalsh(A)
    if ev[0] <= 1e-12 * max(ev[-1], 1e-300):
        raise EstimationError(f"uniform_covariance: field 'dirs': expected valid bins spanning 3-D, found "
                              f"eigenvalues of DᵀD {ev.tolist()}")
    return np.linalg.inv(A)
