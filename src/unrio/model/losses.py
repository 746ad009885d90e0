"""Training objectives (paper §III-C). Each is a callable ``(outputs, batch) -> (loss, metrics)``.

``outputs`` is the :class:`~unrio.model.network.UnrioNet` dict (normalised units); ``batch`` holds the
labels as produced by :class:`unrio.model.data.SpectrumDataset` (SI units) plus the per-sample normalisers
``depth_max_m (B,)`` and ``v_max_mps (B,)``, and optionally ``ood (B,)`` bool: out-of-distribution
negatives (all-zero or noise-only I/Q from :mod:`unrio.sim.stream`) that carry no usable label. Supervised
terms ignore them; the stage-3 objectives require them to get a large variance
(:func:`ood_logvar_loss`). Losses are scalars; metrics are floats in SI units.
"""

from __future__ import annotations

import torch

from unrio.geometry import bin_directions

Batch = dict[str, torch.Tensor]


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    m = mask.to(x.dtype)
    return (x * m).sum() / m.sum().clamp_min(1.0)


def in_distribution(batch: Batch, n: int, device=None) -> torch.Tensor:
    """``(B,)`` bool: the frames that are not flagged ``ood`` (all of them when the batch has no flag)."""
    if "ood" not in batch:
        return torch.ones(n, dtype=torch.bool, device=device)
    return ~batch["ood"].to(torch.bool)


def ood_logvar_loss(log_var: torch.Tensor, ood: torch.Tensor, target: float) -> torch.Tensor:
    """Mean ``softplus(target − ℓ)`` over the elements of OOD frames (``log_var (B, …)`` normalised units,
    ``ood (B,)``); 0 when the batch has none. Pushes ℓ above ``target`` (0 ↔ σ = v_max resp. depth_max), and
    costs nothing once it is a few units above. Only the variance model gets this gradient."""
    if not bool(ood.any()):
        return log_var.new_zeros(())
    return torch.nn.functional.softplus(target - log_var[ood]).mean()


def directions(grid: tuple[int, int], device=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit bin directions ``(O_E, O_A, 3)`` (radar frame) and validity ``(O_E, O_A)`` as torch tensors."""
    d, v = bin_directions(*grid)
    return torch.as_tensor(d, dtype=torch.float32, device=device), torch.as_tensor(v, device=device)


def ego_doppler(v_radar: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
    """Rigid-body Doppler image ``d*(e, a) = −v · u(e, a)`` (m/s): ``v_radar (B, 3)``, ``dirs (E, A, 3)``."""
    return -torch.einsum("bi,eai->bea", v_radar, dirs)


class DepthLoss:
    """Masked L1 on normalised depth + ``λ_g`` × masked L1 on its spatial gradients (paper Eq. 2).

    Parameterisation: ``outputs["depth"] (B, O_E, O_A)`` = depth / depth_max. Target ``batch["depth_m"]`` (m,
    NaN = no return); valid pixels ``V`` = finite and < depth_max. The gradient term compares forward
    differences along elevation and azimuth where both pixels are valid. Metric ``depth_mae_m`` in metres.
    """

    def __init__(self, lambda_grad: float = 0.5):
        self.lambda_grad = lambda_grad

    def __call__(self, outputs: dict, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        pred = outputs["depth"]
        dmax = batch["depth_max_m"].to(pred.dtype)[:, None, None]
        gt_m = batch["depth_m"]
        valid = torch.isfinite(gt_m) & (gt_m < dmax) & in_distribution(batch, pred.shape[0], pred.device)[:, None, None]
        gt = torch.where(valid, gt_m, torch.zeros_like(gt_m)) / dmax
        err = (pred - gt).abs()
        l1 = _masked_mean(err, valid)
        gl = pred.new_zeros(())
        for dim in (1, 2):
            dp, dg = torch.diff(pred, dim=dim), torch.diff(gt, dim=dim)
            vm = valid.narrow(dim, 0, valid.shape[dim] - 1) & valid.narrow(dim, 1, valid.shape[dim] - 1)
            gl = gl + _masked_mean((dp - dg).abs(), vm)
        loss = l1 + self.lambda_grad * gl
        with torch.no_grad():
            mae_m = _masked_mean(err * dmax, valid)
        return loss, {"depth_l1": float(l1.detach()), "depth_grad": float(gl.detach()), "depth_mae_m": float(mae_m)}


def direction_loss(outputs: dict, v_radar: torch.Tensor, min_speed_mps: float = 0.05,
                   mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean ``1 − cos(n̂, v*)`` over frames moving faster than ``min_speed_mps`` (dimensionless).

    Why: with ``v = s·n`` the direction's gradient is proportional to the speed, and a frame whose
    direction starts wrong pulls its speed to 0 — where the direction no longer learns (measured: after
    stage 2 the cpu preset predicted 0 m/s on every lateral frame). This term trains ``n`` on its own.
    """
    n = outputs["direction"]
    speed = torch.linalg.vector_norm(v_radar, dim=-1)
    moving = speed > min_speed_mps
    if mask is not None:
        moving = moving & mask
    cos = (n * v_radar).sum(-1) / speed.clamp_min(1e-6)
    return _masked_mean(1.0 - cos, moving)


class VelocityLoss:
    """L1 on the radar-frame velocity in m/s: ``mean_b Σ_axes |v̂ − v*|`` (+ ``direction_weight`` ×
    :func:`direction_loss`).

    Parameterisation: ``outputs["velocity"] (B, 3)`` in units of v_max (so one network serves waveforms
    with different v_max); ``v̂ = velocity · v_max``. Target ``batch["v_radar"] (B, 3)`` m/s.
    Metrics: ``vel_l1_mps`` and per-axis RMSE ``rmse_{x,y,z}_mps``.
    """

    def __init__(self, direction_weight: float = 0.0):
        self.direction_weight = direction_weight

    def __call__(self, outputs: dict, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        v_hat = outputs["velocity"] * batch["v_max_mps"].to(outputs["velocity"].dtype)[:, None]
        ind = in_distribution(batch, v_hat.shape[0], v_hat.device)
        err = (v_hat - batch["v_radar"].to(v_hat.dtype))[ind]
        l1 = err.abs().sum(-1).mean() if err.shape[0] else v_hat.sum() * 0.0
        loss = l1
        metrics = {"vel_l1_mps": float(l1.detach())}
        if self.direction_weight > 0 and "direction" in outputs:
            dl = direction_loss(outputs, batch["v_radar"].to(v_hat.dtype), mask=ind)
            loss = loss + self.direction_weight * dl
            metrics["direction_loss"] = float(dl.detach())
        with torch.no_grad():
            rmse = err.pow(2).mean(0).sqrt()
        return loss, {**metrics, **{f"rmse_{a}_mps": float(r) for a, r in zip("xyz", rmse, strict=True)}}


class DopplerLoss:
    """L1 on the normalised Doppler image against ``d* = −v*·u(e, a) / v_max`` over visible angle bins.

    Parameterisation: ``outputs["doppler"] (B, O_E, O_A)`` = radial velocity / v_max. With
    ``depth_weight > 0`` the :class:`DepthLoss` is added (keeps the shared decoder's depth channel, whose
    log-variance later weights the Doppler WLS, from drifting during stage 2). Metric ``doppler_mae_mps``.
    """

    def __init__(self, grid: tuple[int, int], depth_weight: float = 0.0, lambda_grad: float = 0.5):
        self.grid = grid
        self.depth_weight = depth_weight
        self.depth = DepthLoss(lambda_grad)
        self._dirs: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    def dirs(self, device) -> tuple[torch.Tensor, torch.Tensor]:
        k = str(device)
        if k not in self._dirs:
            self._dirs[k] = directions(self.grid, device)
        return self._dirs[k]

    def __call__(self, outputs: dict, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        pred = outputs["doppler"]
        u, vis = self.dirs(pred.device)
        vmax = batch["v_max_mps"].to(pred.dtype)[:, None, None]
        target = ego_doppler(batch["v_radar"].to(pred.dtype), u) / vmax
        err = (pred - target).abs()
        mask = vis.expand_as(err) & in_distribution(batch, pred.shape[0], pred.device)[:, None, None]
        loss = _masked_mean(err, mask)
        metrics = {"doppler_l1": float(loss.detach()), "doppler_mae_mps": float(_masked_mean(err.detach() * vmax, mask))}
        if self.depth_weight > 0:
            dl, dm = self.depth(outputs, batch)
            loss = loss + self.depth_weight * dl
            metrics.update(dm)
        return loss, metrics


def gaussian_nll(est: torch.Tensor, gt: torch.Tensor, log_var: torch.Tensor,
                 mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over (masked) elements of ``(est − gt)² / (2σ²) + ½ ln σ²`` with ``σ² = exp(log_var)``.

    ``est`` is detached: only the variance model receives gradients (paper §III-C stage 3). Units of
    ``est``/``gt`` and ``log_var`` must agree (e.g. m and ln m²). The constant ½ ln 2π is omitted.
    """
    r2 = (est.detach() - gt) ** 2
    nll = 0.5 * r2 * torch.exp(-log_var) + 0.5 * log_var
    if mask is None:
        return nll.mean()
    return _masked_mean(torch.where(mask, nll, torch.zeros_like(nll)), mask)


class VelocityNLL:
    """Stage-3 NLL of the velocity branch, per axis, in SI units (+ ``ood_weight`` × :func:`ood_logvar_loss`).

    ``est = velocity · v_max`` (m/s), ``ℓ_v = velocity_logvar + ln v_max²`` (ln (m/s)²); the NLL is over
    in-distribution frames, the OOD term over flagged frames (normalised ``velocity_logvar`` ≥ ``ood_log_var``).
    Metrics: NLL and the share of per-axis errors within 1σ / 2σ.
    """

    def __init__(self, ood_weight: float = 1.0, ood_log_var: float = 0.0):
        self.ood_weight, self.ood_log_var = ood_weight, ood_log_var

    def __call__(self, outputs: dict, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        vmax = batch["v_max_mps"].to(outputs["velocity"].dtype)[:, None]
        est = outputs["velocity"] * vmax
        lv = outputs["velocity_logvar"] + 2.0 * torch.log(vmax)
        ind = in_distribution(batch, est.shape[0], est.device)
        mask = ind[:, None].expand_as(est)
        loss = gaussian_nll(est, batch["v_radar"].to(est.dtype), lv, mask)
        metrics = {"vel_nll": float(loss.detach())}
        if self.ood_weight > 0 and not bool(ind.all()):
            ol = ood_logvar_loss(outputs["velocity_logvar"], ~ind, self.ood_log_var)
            loss = loss + self.ood_weight * ol
            metrics["ood_loss"] = float(ol.detach())
        with torch.no_grad():
            z = ((est - batch["v_radar"]).abs() * torch.exp(-0.5 * lv))[ind]
        return loss, {**metrics, "within_1sigma": float((z < 1).float().mean()) if z.numel() else float("nan"),
                      "within_2sigma": float((z < 2).float().mean()) if z.numel() else float("nan")}


class DenseNLL:
    """Stage-3 NLL of the Doppler branch: metric depth (paper) + optionally per-pixel Doppler.

    Depth: ``est = depth · depth_max`` (m) vs ``depth_m`` on valid pixels, ``ℓ_r = depth_logvar +
    ln depth_max²`` (ln m²). Doppler ("beyond the paper", when ``doppler_logvar`` is present): ``est =
    doppler · v_max`` (m/s) vs the simulator's TRUE per-bin radial velocity ``doppler_true_mps`` where it
    has a return, and vs the ego projection ``−v*·u`` in visible bins without a return (empty space moves
    with the ego-motion); ``ℓ_d = doppler_logvar + ln v_max²``.
    """

    def __init__(self, grid: tuple[int, int], doppler_weight: float = 1.0, ood_weight: float = 1.0,
                 ood_log_var: float = 0.0):
        self.grid = grid
        self.doppler_weight = doppler_weight
        self.ood_weight, self.ood_log_var = ood_weight, ood_log_var
        self._dop = DopplerLoss(grid)

    def __call__(self, outputs: dict, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        dmax = batch["depth_max_m"].to(outputs["depth"].dtype)[:, None, None]
        gt_m = batch["depth_m"]
        ind = in_distribution(batch, gt_m.shape[0], gt_m.device)
        valid = torch.isfinite(gt_m) & (gt_m < dmax) & ind[:, None, None]
        gt = torch.where(valid, gt_m, torch.zeros_like(gt_m))
        est = outputs["depth"] * dmax
        lv = outputs["depth_logvar"] + 2.0 * torch.log(dmax)
        loss = gaussian_nll(est, gt, lv, valid)
        metrics = {"depth_nll": float(loss.detach())}
        if "doppler_logvar" in outputs and self.doppler_weight > 0:
            u, vis = self._dop.dirs(est.device)
            vmax = batch["v_max_mps"].to(est.dtype)[:, None, None]
            true = batch["doppler_true_mps"]
            target = torch.where(torch.isfinite(true), true, ego_doppler(batch["v_radar"].to(est.dtype), u))
            dl = gaussian_nll(outputs["doppler"] * vmax, target, outputs["doppler_logvar"] + 2.0 * torch.log(vmax),
                              vis.expand_as(target) & ind[:, None, None])
            loss = loss + self.doppler_weight * dl
            metrics["doppler_nll"] = float(dl.detach())
        if self.ood_weight > 0 and not bool(ind.all()):
            ood = ~ind
            ol = ood_logvar_loss(outputs["depth_logvar"], ood, self.ood_log_var)
            if "doppler_logvar" in outputs:
                ol = ol + ood_logvar_loss(outputs["doppler_logvar"], ood, self.ood_log_var)
            loss = loss + self.ood_weight * ol
            metrics["ood_loss"] = float(ol.detach())
        return loss, metrics


class GrtVelocityLoss:
    """GRT's velocity objective: ``mean_b sqrt(‖v̂ − v*‖² + ε)`` (m/s, ε = 1 as NRDK), parameterised as
    :class:`VelocityLoss`."""

    def __init__(self, eps: float = 1.0, direction_weight: float = 0.0):
        self.eps = eps
        self.direction_weight = direction_weight
        self._l1 = VelocityLoss()

    def __call__(self, outputs: dict, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        _, metrics = self._l1(outputs, batch)
        v_hat = outputs["velocity"] * batch["v_max_mps"].to(outputs["velocity"].dtype)[:, None]
        ind = in_distribution(batch, v_hat.shape[0], v_hat.device)
        per = torch.sqrt((v_hat - batch["v_radar"].to(v_hat.dtype)).pow(2).sum(-1) + self.eps)
        loss = _masked_mean(per, ind)
        if self.direction_weight > 0 and "direction" in outputs:
            loss = loss + self.direction_weight * direction_loss(outputs, batch["v_radar"].to(v_hat.dtype), mask=ind)
        return loss, metrics
