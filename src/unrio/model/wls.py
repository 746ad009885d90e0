"""Differentiable torch twin of the Doppler WLS core :func:`unrio.geometry.wls_velocity`.

Same equation, inputs, clipping, guards and error messages as the numpy reference (parity-tested); batched
over leading axes, gradients through ``torch.linalg.cholesky``/``cholesky_solve``. Used by training and
calibration (where the Doppler image is a tensor); the runner's front ends call the numpy reference.
"""

from __future__ import annotations

import torch

from unrio.errors import EstimationError
from unrio.geometry import LOG_VAR_CLIP, check_wls_shapes, wls_condition_error


def wls_velocity_torch(doppler: torch.Tensor, log_var, dirs, valid=None, scale: float = 1.0,
                       min_weight_sum: float = 1e-12, ridge: float = 0.0,
                       max_condition: float = 1e8) -> tuple[torch.Tensor, torch.Tensor]:
    """Radar ego-velocity ``(v (…, 3), cov (…, 3, 3))`` from a Doppler image tensor ``(…, E, A)`` m/s;
    see :func:`unrio.geometry.wls_velocity` for every argument. Returns tensors of ``doppler``'s dtype."""
    d = doppler
    lv = torch.as_tensor(log_var, dtype=d.dtype, device=d.device)
    u = torch.as_tensor(dirs, dtype=d.dtype, device=d.device)
    vm = None if valid is None else torch.as_tensor(valid, dtype=torch.bool, device=d.device)
    check_wls_shapes(tuple(d.shape), tuple(lv.shape), tuple(u.shape), None if vm is None else tuple(vm.shape))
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
            raise EstimationError(wls_condition_error(float(cond.reshape(-1)[i]), float(wsum.reshape(-1)[i]),
                                                      min_weight_sum, max_condition))
    L = torch.linalg.cholesky(A)
    v = torch.cholesky_solve(b.unsqueeze(-1), L).squeeze(-1)
    eye = torch.eye(3, dtype=d.dtype, device=d.device).expand(A.shape)
    Ainv = torch.cholesky_solve(eye, L)
    return v, scale * Ainv
