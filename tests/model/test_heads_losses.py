import math

import torch

from unrio.model.heads import LogVarHead, VelocityHead, soft_clamp
from unrio.model.losses import DepthLoss, DopplerLoss, VelocityLoss, directions, ego_doppler, gaussian_nll


def test_soft_clamp_bounds_and_unit_slope():
    z = torch.linspace(-1e4, 1e4, 2001, dtype=torch.float64)
    ell = soft_clamp(z)
    assert float(ell.min()) >= -12.0 and float(ell.max()) <= 6.0
    assert float(soft_clamp(torch.tensor(-1e6, dtype=torch.float64))) == -12.0
    z0 = torch.zeros((), dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(soft_clamp(z0), z0)
    assert math.isclose(float(g), 1.0, rel_tol=1e-12)
    assert math.isclose(float(soft_clamp(z0).detach()), -3.0)  # midpoint of (−12, 6)
    # gradient never exactly zero well inside saturation
    z1 = torch.tensor(30.0, dtype=torch.float64, requires_grad=True)
    (g1,) = torch.autograd.grad(soft_clamp(z1), z1)
    assert 0 < float(g1) < 1e-2


def test_velocity_head_positive_speed_unit_direction():
    torch.manual_seed(0)
    head = VelocityHead(16, 16, "softplus")
    v, s, n = head(torch.randn(64, 16) * 5)
    assert (s >= 0).all()
    assert torch.allclose(n.norm(dim=-1), torch.ones(64), atol=1e-5)
    assert torch.allclose(v, s[:, None] * n)
    for speed in ("square", "abs"):
        v2, s2, _ = VelocityHead(16, 16, speed)(torch.randn(8, 16))
        assert (s2 >= 0).all() and v2.shape == (8, 3)
    # the default |y0| speed keeps a unit gradient where softplus has died
    y0 = torch.tensor([-8.0], requires_grad=True)
    (g,) = torch.autograd.grad(y0.abs().sum(), y0)
    (g_sp,) = torch.autograd.grad(torch.nn.functional.softplus(y0).sum(), y0)
    assert abs(float(g)) == 1.0 and float(g_sp) < 1e-3
    lv = LogVarHead(16, 16, -12, 6)(torch.randn(8, 16) * 100).detach()
    assert lv.shape == (8, 3) and float(lv.min()) > -12 and float(lv.max()) < 6


def test_nll_detaches_estimate_and_is_minimised_at_true_variance():
    est = torch.tensor([1.0, 2.0], requires_grad=True)
    lv = torch.zeros(2, requires_grad=True)
    loss = gaussian_nll(est, torch.tensor([0.0, 0.0]), lv)
    loss.backward()
    assert est.grad is None and lv.grad is not None
    # optimum of e²/(2σ²) + ½ ln σ² is σ² = e²
    grid = torch.linspace(-4, 4, 801)
    vals = torch.stack([gaussian_nll(torch.tensor(2.0), torch.tensor(0.0), g) for g in grid])
    assert abs(float(grid[vals.argmin()]) - math.log(4.0)) < 0.02


def test_losses_units():
    b = {"v_radar": torch.tensor([[1.0, -0.5, 0.0]]), "v_max_mps": torch.tensor([2.0]),
         "depth_max_m": torch.tensor([10.0]), "depth_m": torch.full((1, 8, 32), 5.0)}
    out = {"velocity": torch.tensor([[0.5, -0.25, 0.0]]), "depth": torch.full((1, 8, 32), 0.5)}
    loss, m = VelocityLoss()(out, b)
    assert float(loss) == 0.0 and m["rmse_x_mps"] == 0.0
    out["velocity"] = torch.tensor([[0.6, -0.25, 0.0]])  # +0.1 v_max = +0.2 m/s in x
    loss, _ = VelocityLoss()(out, b)
    assert abs(float(loss) - 0.2) < 1e-6
    dl, dm = DepthLoss()(out, b)
    assert float(dl) == 0.0 and dm["depth_mae_m"] == 0.0
    u, vis = directions((8, 32))
    out["doppler"] = ego_doppler(b["v_radar"], u) / 2.0
    pl, _ = DopplerLoss((8, 32))(out, b)
    assert float(pl) < 1e-6
