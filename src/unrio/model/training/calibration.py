"""Held-out velocity metrics and the post-stage-3 calibration.

:func:`velocity_metrics` is what training reports on the held-out validation scenes and what
``benchmarks/eval_velocity.py`` reports per suite: per-axis RMSE and bias (mean error), per-axis share of
errors within 1σ / 2σ, and the mean per-axis Gaussian NLL (nats, incl. ½ ln 2π).

:func:`calibrate` fits, on (un-augmented) *training* frames, what evaluation compares against:

* ``constant_sigma_mps`` (3,): per-axis RMS velocity error — the constant-σ baseline;
* Doppler branch: the global scale ``s`` of the WLS covariance ``s·(DᵀWD)⁻¹`` for each weighting
  (``depth``: w = exp(−ℓ_r), ``doppler``: w = exp(−ℓ_d)), the closed-form NLL optimum
  ``s = mean(eᵀ (DᵀWD) e) / 3`` — the paper's covariance is defined only up to such a scale.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import torch

from unrio.model.losses import directions, in_distribution
from unrio.model.network import UnrioNet
from unrio.model.wls import wls_velocity_torch

AXES = "xyz"


def velocity_metrics(err: np.ndarray, sigma: np.ndarray | None = None, prefix: str = "") -> dict[str, float]:
    """Per-axis metrics of velocity errors ``err (N, 3)`` m/s (estimate − truth) and predicted ``sigma
    (N, 3)`` m/s: ``rmse_{x,y,z}_mps``, ``bias_{x,y,z}_mps``, ``vel_rmse_mps`` (norm), and with ``sigma``
    ``cov1_{axis}``/``cov2_{axis}`` (share of |e| < 1σ / 2σ), ``cov1``/``cov2`` (all axes) and ``nll``."""
    e = np.asarray(err, np.float64).reshape(-1, 3)
    if e.shape[0] == 0:
        return {}
    rmse = np.sqrt(np.mean(e**2, axis=0))
    out = {f"{prefix}vel_rmse_mps": float(np.sqrt(np.sum(rmse**2)))}
    for i, a in enumerate(AXES):
        out[f"{prefix}rmse_{a}_mps"] = float(rmse[i])
        out[f"{prefix}bias_{a}_mps"] = float(np.mean(e[:, i]))
    if sigma is not None:
        s = np.clip(np.asarray(sigma, np.float64).reshape(-1, 3), 1e-9, None)
        z = np.abs(e) / s
        for i, a in enumerate(AXES):
            out[f"{prefix}cov1_{a}"] = float(np.mean(z[:, i] < 1))
            out[f"{prefix}cov2_{a}"] = float(np.mean(z[:, i] < 2))
        out[f"{prefix}cov1"] = float(np.mean(z < 1))
        out[f"{prefix}cov2"] = float(np.mean(z < 2))
        out[f"{prefix}nll"] = float(np.mean(0.5 * z**2 + np.log(s) + 0.5 * math.log(2 * math.pi)))
        out[f"{prefix}sigma_median_mps"] = float(np.median(s))
    return out


def predict_velocity(model: UnrioNet, batch: dict, branch: str, wls_scale: dict | None = None
                     ) -> dict[str, torch.Tensor]:
    """Velocity estimates of one batch in SI units: ``{name: (v (B, 3), sigma (B, 3) | None, cov (B, 3, 3) |
    None)}`` per
    estimator the branch offers (``velocity``; Doppler branch: WLS with ``depth`` and, if present,
    ``doppler`` log-variance weights, covariance scaled by ``wls_scale[name]``; GRT: no σ)."""
    vmax = batch["v_max_mps"].float()[:, None]
    if branch in ("velocity", "grt"):
        heads = ("velocity", "velocity_unc") if model.cfg.uncertainty else ("velocity",)
        o = model(batch, heads=heads)
        v = (o["velocity"].float() * vmax).double()
        sig = (torch.exp(0.5 * o["velocity_logvar"].float()) * vmax).double() if "velocity_logvar" in o else None
        return {"velocity": (v, sig, None)}
    heads = ("dense", "dense_unc") if model.cfg.uncertainty else ("dense",)
    o = model(batch, heads=heads)
    dirs, vis = directions(model.cfg.output_grid, o["doppler"].device)
    dop = (o["doppler"].float() * vmax[:, :, None]).double()
    weights = {"uniform": torch.zeros_like(dop)}
    if "depth_logvar" in o:
        weights["depth"] = ((o["depth_logvar"].float() + 2 * torch.log(batch["depth_max_m"].float())[:, None, None]
                             ).double())
    if "doppler_logvar" in o:
        weights["doppler"] = (o["doppler_logvar"].float() + 2 * torch.log(vmax)[:, :, None]).double()
    out = {}
    for name, lv in weights.items():
        v, cov = wls_velocity_torch(dop, lv, dirs.double(), vis, ridge=1e-6)
        scale = float((wls_scale or {}).get(name, 1.0))
        sig = torch.sqrt(torch.clamp(torch.diagonal(cov, dim1=-2, dim2=-1) * scale, min=1e-18))
        out[name] = (v, sig if name != "uniform" else None, cov)
    return out


def calibrate(model: UnrioNet, batches: Iterable[dict], branch: str, device: torch.device) -> dict:
    """Fit the constant-σ baseline and the WLS covariance scales (module docstring) on ``batches``."""
    errs: dict[str, list] = {}
    mahal: dict[str, list] = {}
    was = model.training
    model.eval()
    n = 0
    with torch.no_grad():
        for b in batches:
            b = {k: v.to(device) for k, v in b.items()}
            ind = in_distribution(b, b["v_radar"].shape[0], device)
            gt = b["v_radar"].double()[ind]
            n += int(ind.sum())
            for name, res in predict_velocity(model, b, branch).items():
                e = res[0][ind] - gt
                errs.setdefault(name, []).append(e.cpu())
                if res[2] is not None and name != "uniform":
                    info = torch.linalg.inv(res[2][ind])
                    mahal.setdefault(name, []).append(torch.einsum("bi,bij,bj->b", e, info, e).cpu())
    model.train(was)
    res: dict = {"n_frames": n}
    for name, es in errs.items():
        if name == "uniform":
            continue
        e = torch.cat(es)
        res.setdefault("constant_sigma_mps", {})[name] = e.pow(2).mean(0).sqrt().tolist()
        if name in mahal:
            res.setdefault("wls_scale", {})[name] = float(torch.cat(mahal[name]).mean() / 3.0)
    return res
