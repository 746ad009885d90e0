"""The torch twin of the Doppler WLS core: parity with the numpy reference, gradients, guards."""

import numpy as np
import pytest
import torch

from unrio.errors import EstimationError
from unrio.geometry import bin_directions, wls_velocity
from unrio.model.wls import wls_velocity_torch

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def grid():
    return bin_directions(8, 32)


def _doppler(v, dirs):
    return -np.einsum("...i,eai->...ea", v, dirs)


def test_numpy_equals_torch_and_torch_is_differentiable(grid):
    dirs, valid = grid
    rng = np.random.default_rng(3)
    d = _doppler(rng.normal(size=(4, 3)), dirs) + rng.normal(0, 0.05, (4,) + dirs.shape[:2])
    lv = rng.normal(size=d.shape)
    vn, cn = wls_velocity(d, lv, dirs, valid)
    dt = torch.tensor(d, dtype=torch.float64, requires_grad=True)
    lt = torch.tensor(lv, dtype=torch.float64, requires_grad=True)
    vt, ct = wls_velocity_torch(dt, lt, torch.tensor(dirs), torch.tensor(valid))
    assert isinstance(vt, torch.Tensor)
    np.testing.assert_allclose(vt.detach().numpy(), vn, atol=1e-10)
    np.testing.assert_allclose(ct.detach().numpy(), cn, atol=1e-10)
    (vt.sum() + ct.diagonal(dim1=-2, dim2=-1).sum()).backward()
    assert torch.isfinite(dt.grad).all() and torch.isfinite(lt.grad).all()
    assert dt.grad.abs().sum() > 0 and lt.grad.abs().sum() > 0
    # float32 path works too
    v32, _ = wls_velocity_torch(dt.detach().float(), lt.detach().float(), dirs, valid)
    assert v32.dtype == torch.float32
    np.testing.assert_allclose(v32.numpy(), vn, atol=1e-4)


def test_torch_gradient_matches_finite_difference(grid):
    dirs, valid = grid
    rng = np.random.default_rng(4)
    d = torch.tensor(_doppler(rng.normal(size=3), dirs), requires_grad=True)
    lv = torch.tensor(rng.normal(size=d.shape), requires_grad=True)
    dirs_t = torch.tensor(dirs)
    assert torch.autograd.gradcheck(lambda a, b: wls_velocity_torch(a, b, dirs_t, valid)[0], (d, lv))


def test_torch_guards_match_numpy(grid):
    dirs, valid = grid
    d = _doppler(np.array([1.0, 0.3, 0.2]), dirs)
    lv = np.full(d.shape, 40.0)
    lv[4, :] = 0.0  # all the weight in one elevation row -> ill-conditioned
    with pytest.raises(EstimationError, match="condition"):
        wls_velocity_torch(torch.tensor(d), torch.tensor(lv), dirs, valid)
    with pytest.raises(EstimationError, match="doppler"):
        wls_velocity_torch(torch.zeros(8, 31), torch.zeros(8, 31), dirs)
    v, _ = wls_velocity_torch(torch.tensor(d), torch.tensor(lv), dirs, valid, ridge=1e-6)
    np.testing.assert_allclose(v.numpy(), wls_velocity(d, lv, dirs, valid, ridge=1e-6)[0], atol=1e-8)
