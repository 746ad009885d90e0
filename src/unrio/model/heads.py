"""Readout-token heads (paper §III-B "Velocity and uncertainty heads") and the log-variance soft clamp."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def soft_clamp(z: torch.Tensor, lo: float = -12.0, hi: float = 6.0) -> torch.Tensor:
    """Paper Eq. (1): ``ℓ = lo + (hi − lo)·sigmoid(4z / (hi − lo))``.

    Bounded to ``(lo, hi)``; slope 1 at ``z = 0`` (sigmoid'(0) = 1/4); gradients never vanish exactly, so
    a saturated pixel can recover. Note ``ℓ(0) = (lo + hi)/2`` (−3 for the default bounds).
    """
    span = hi - lo
    return lo + span * torch.sigmoid(4.0 * z / span)


def mlp(d_in: int, hidden: int, d_out: int, dropout: float = 0.0) -> nn.Sequential:
    """3-layer MLP: Linear-GELU-(Dropout)-Linear-GELU-(Dropout)-Linear."""
    return nn.Sequential(nn.Linear(d_in, hidden), nn.GELU(), nn.Dropout(dropout),
                         nn.Linear(hidden, hidden), nn.GELU(), nn.Dropout(dropout),
                         nn.Linear(hidden, d_out))


class VelocityHead(nn.Module):
    """Readout ``(B, d)`` → velocity ``(B, 3)`` in units of v_max as ``v = s·n``.

    The MLP emits 4 numbers ``y``; speed ``s = |y0|`` (or ``softplus(y0)``, or GRT's ``y0²``) ≥ 0, direction
    ``n = y[1:] / ‖y[1:]‖`` (unit). Returns ``(v, s, n)``.
    """

    def __init__(self, d_model: int, hidden: int, speed: str = "abs", dropout: float = 0.0):
        super().__init__()
        self.net = mlp(d_model, hidden, 4, dropout)
        self.speed = speed

    def forward(self, readout: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        y = self.net(readout).float()
        if self.speed == "softplus":
            s = F.softplus(y[:, 0])
        elif self.speed == "square":
            s = y[:, 0] ** 2
        else:
            s = y[:, 0].abs()
        n = y[:, 1:] / torch.linalg.vector_norm(y[:, 1:], dim=-1, keepdim=True).clamp_min(1e-6)
        return s[:, None] * n, s, n


class LogVarHead(nn.Module):
    """Readout ``(B, d)`` → per-axis velocity log-variance ``(B, 3)``, soft-clamped (normalised units)."""

    def __init__(self, d_model: int, hidden: int, lo: float, hi: float, dropout: float = 0.0):
        super().__init__()
        self.net = mlp(d_model, hidden, 3, dropout)
        self.lo, self.hi = lo, hi

    def forward(self, readout: torch.Tensor) -> torch.Tensor:
        return soft_clamp(self.net(readout).float(), self.lo, self.hi)
