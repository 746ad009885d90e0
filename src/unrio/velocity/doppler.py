"""Doppler-branch ego-velocity: weighted least squares over a per-angle-bin Doppler image.

A static scatterer seen in direction ``u`` (radar frame, unit) has radial velocity ``d = −v_radar · u``
(positive = range increasing, DESIGN.md). Given a Doppler image ``d (…, E, A)``, its per-bin log-variance
``ℓ`` (weights ``w = exp(−ℓ)``) and the bin directions ``D`` (rows ``u(e, a)``), the WLS estimate is

    v = (DᵀWD)⁻¹ DᵀW(−d),      cov = scale · (DᵀWD)⁻¹

solved by Cholesky. Both numpy arrays and torch tensors are accepted (dispatch on the type of ``doppler``);
leading axes are a batch. The torch path is differentiable (``torch.linalg.cholesky``/``cholesky_solve``).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from unrio.errors import EstimationError

#: log-variances are clipped to this range before ``exp`` so weights stay finite (e^±60 ≈ 1e±26)
LOG_VAR_CLIP = 60.0


def _is_torch(x: Any) -> bool:
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


def _check_shapes(d_shape: tuple, lv_shape: tuple, dirs_shape: tuple, valid_shape: tuple | None) -> None:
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


def _condition_error(cond: float, wsum: float, min_weight_sum: float, max_condition: float) -> str:
    if wsum < min_weight_sum:
        return (f"wls_velocity: field 'weights': expected total weight ≥ {min_weight_sum:g} over valid bins, "
                f"found {wsum:g}")
    return (f"wls_velocity: field 'DᵀWD': expected condition number ≤ {max_condition:g} (weight spread over "
            f"directions spanning 3-D; pass ridge>0 to regularise), found {cond:g}")


def wls_velocity(doppler, log_var, dirs, valid=None, scale: float = 1.0, min_weight_sum: float = 1e-12,
                 ridge: float = 0.0, max_condition: float = 1e8):
    """Radar ego-velocity from a Doppler image by Cholesky-solved WLS.

    ``doppler (…, E, A)`` m/s radial velocity per angle bin, ``log_var (…, E, A)`` per-bin log-variance
    (ln m²/s²; weight ``w = exp(−ℓ)``, ℓ clipped to ±60), ``dirs (E, A, 3)`` unit bin directions from
    :func:`unrio.radar.spectrum.bin_directions`, ``valid (E, A)`` or ``(…, E, A)`` bool (invalid bins get
    zero weight; their doppler/log_var may be NaN). ``scale`` multiplies the covariance (a calibration
    factor). ``ridge ≥ 0`` adds ``ridge · tr(DᵀWD)/3 · I`` before solving (a conditioning guard; bias ≈ ridge).

    Returns ``(v (…, 3), cov (…, 3, 3))`` of the same array type (numpy float64 or torch, dtype of
    ``doppler``). Raises :class:`EstimationError` for wrong shapes, a total weight below ``min_weight_sum``
    or (with ``ridge == 0``) a condition number of DᵀWD above ``max_condition`` in any batch element.
    """
    if _is_torch(doppler):
        return _wls_torch(doppler, log_var, dirs, valid, scale, min_weight_sum, ridge, max_condition)
    return _wls_numpy(doppler, log_var, dirs, valid, scale, min_weight_sum, ridge, max_condition)


def _wls_numpy(doppler, log_var, dirs, valid, scale, min_weight_sum, ridge, max_condition):
    d = np.asarray(doppler, dtype=np.float64)
    lv = np.asarray(log_var, dtype=np.float64)
    u = np.asarray(dirs, dtype=np.float64)
    vm = None if valid is None else np.asarray(valid, dtype=bool)
    _check_shapes(d.shape, lv.shape, u.shape, None if vm is None else vm.shape)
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
        raise EstimationError(_condition_error(float(np.ravel(cond)[i]), float(np.ravel(wsum)[i]),
                                               min_weight_sum, max_condition))
    L = np.linalg.cholesky(A)
    # A⁻¹ via two triangular solves on the identity (batched), then v = A⁻¹ b
    eye = np.broadcast_to(np.eye(3), A.shape)
    Linv = np.linalg.solve(L, eye)
    Ainv = np.swapaxes(Linv, -1, -2) @ Linv
    v = np.einsum("...ij,...j->...i", Ainv, b)
    return v, scale * Ainv


def _wls_torch(doppler, log_var, dirs, valid, scale, min_weight_sum, ridge, max_condition):
    import torch

    d = doppler
    lv = torch.as_tensor(log_var, dtype=d.dtype, device=d.device)
    u = torch.as_tensor(dirs, dtype=d.dtype, device=d.device)
    vm = None if valid is None else torch.as_tensor(valid, dtype=torch.bool, device=d.device)
    _check_shapes(tuple(d.shape), tuple(lv.shape), tuple(u.shape), None if vm is None else tuple(vm.shape))
    ok = torch.isfinite(d) & torch.isfinite(lv)
    if vm is not None:
        ok = ok & vm
    zero = torch.zeros((), dtype=d.dtype, device=d.device)
    # where() before exp so NaN bins contribute neither value nor gradient
    lv0 = torch.where(ok, lv, zero).clamp(-LOG_VAR_CLIP, LOG_VAR_CLIP)
    w = torch.where(ok, torch.exp(-lv0), zero)
    d0 = torch.where(ok, d, zero)
    A = torch.einsum("...ea,eai,eaj->...ij", w, u, u)
    b = torch.einsum("...ea,eai->...i", w * (-d0), u)
    if ridge > 0:
        tr = torch.diagonal(A, dim1=-2, dim2=-1).sum(-1)[..., None, None]
        A = A + ridge * tr / 3.0 * torch.eye(3, dtype=d.dtype, device=d.device)
    with torch.no_grad():
        wsum = w.sum(dim=(-2, -1))
        ev = torch.linalg.eigvalsh(A)
        cond = ev[..., -1] / ev[..., 0].clamp_min(1e-300)
        bad = (wsum < min_weight_sum) | (ev[..., 0] <= 0)
        if ridge <= 0:
            bad = bad | (cond > max_condition)
        if bool(bad.any()):
            i = int(torch.nonzero(bad.reshape(-1))[0])
            raise EstimationError(_condition_error(float(cond.reshape(-1)[i]), float(wsum.reshape(-1)[i]),
                                                   min_weight_sum, max_condition))
    L = torch.linalg.cholesky(A)
    v = torch.cholesky_solve(b.unsqueeze(-1), L).squeeze(-1)
    eye = torch.eye(3, dtype=d.dtype, device=d.device).expand(A.shape)
    Ainv = torch.cholesky_solve(eye, L)
    return v, scale * Ainv


def uniform_covariance(dirs, valid=None):
    """``(DᵀD)⁻¹ (3, 3)`` over the valid bins: the covariance shape of an unweighted (unit-variance) solve.

    ``dirs (E, A, 3)``, ``valid (E, A)`` bool or None. numpy in, numpy out (torch in, torch out).
    """
    if _is_torch(dirs):
        import torch

        m = torch.ones(dirs.shape[:2], dtype=torch.bool) if valid is None else torch.as_tensor(valid)
        D = dirs[m]
        A = D.transpose(0, 1) @ D
        return torch.cholesky_inverse(torch.linalg.cholesky(A))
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
