"""The floor's geometry: SO(3) helpers, angle-bin directions, the numpy Doppler WLS core."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from unrio.errors import EstimationError
from unrio.geometry import (
    angle_bin_sines,
    bin_directions,
    direction_to_bin,
    skew,
    so3_exp,
    uniform_covariance,
    wls_velocity,
)


@pytest.fixture(scope="module")
def grid():
    return bin_directions(8, 32)


def _doppler(v, dirs):
    return -np.einsum("...i,eai->...ea", v, dirs)


def test_skew_is_the_cross_product():
    w, x = np.array([0.3, -1.2, 0.7]), np.array([2.0, 0.5, -0.4])
    np.testing.assert_allclose(skew(w) @ x, np.cross(w, x), atol=1e-15)
    np.testing.assert_allclose(skew(w), -skew(w).T)


@pytest.mark.parametrize("phi", [[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0], [0.3, -0.2, 1.1], [0.0, 3.0, 0.0]])
def test_so3_exp_matches_scipy(phi):
    np.testing.assert_allclose(so3_exp(np.array(phi)), Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)


def test_angle_bin_sines():
    np.testing.assert_allclose(angle_bin_sines(4), [-1.0, -0.5, 0.0, 0.5])


@pytest.mark.parametrize("n_e, n_a", [(1, 8), (4, 16), (8, 32), (64, 64)])
def test_bin_directions_unit_norm_and_signs(n_e, n_a):
    dirs, valid = bin_directions(n_e, n_a)
    assert dirs.shape == (n_e, n_a, 3) and valid.shape == (n_e, n_a)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0, atol=1e-12)
    assert np.all(dirs[valid][:, 0] > 0)
    # higher azimuth bin → further left (+y); higher elevation bin → further up (+z)
    e0 = n_e // 2
    assert np.all(np.diff(dirs[e0, :, 1]) > 0)
    if n_e > 1:
        assert np.all(np.diff(dirs[:, n_a // 2, 2]) > 0)
    e, a = direction_to_bin(dirs[valid], n_e, n_a)
    ee, aa = np.nonzero(valid)
    np.testing.assert_allclose(a, aa, atol=1e-9)
    if n_e > 1:
        np.testing.assert_allclose(e, ee, atol=1e-9)



def test_recovers_known_velocity_exactly(grid):
    dirs, valid = grid
    v = np.array([1.3, -0.4, 0.25])
    d = _doppler(v, dirs)
    lv = np.random.default_rng(0).normal(size=d.shape)
    v_hat, cov = wls_velocity(d, lv, dirs, valid)
    np.testing.assert_allclose(v_hat, v, atol=1e-10)
    assert cov.shape == (3, 3)
    np.testing.assert_allclose(cov, cov.T, atol=1e-15)
    assert np.linalg.eigvalsh(cov).min() > 0


def test_covariance_is_inverse_information_and_scales(grid):
    dirs, valid = grid
    d = _doppler(np.array([1.0, 0.0, 0.0]), dirs)
    lv = np.full(d.shape, np.log(0.01))  # σ² = 0.01 everywhere
    _, cov = wls_velocity(d, lv, dirs, valid)
    np.testing.assert_allclose(cov, 0.01 * uniform_covariance(dirs, valid), rtol=1e-10, atol=1e-15)
    _, cov2 = wls_velocity(d, lv, dirs, valid, scale=4.0)
    np.testing.assert_allclose(cov2, 4.0 * cov, rtol=1e-12, atol=1e-18)


def test_weights_down_weight_outlier_bins(grid):
    dirs, valid = grid
    v = np.array([1.0, 0.2, -0.1])
    d = _doppler(v, dirs)
    rng = np.random.default_rng(1)
    out = rng.random(d.shape) < 0.15  # 15 % of bins see a moving object
    d_bad = np.where(out, d + rng.normal(0, 2.0, d.shape), d)
    flat = np.zeros(d.shape)
    informed = np.where(out, 12.0, 0.0)  # the model says those bins are unreliable
    err_flat = np.linalg.norm(wls_velocity(d_bad, flat, dirs, valid)[0] - v)
    err_w = np.linalg.norm(wls_velocity(d_bad, informed, dirs, valid)[0] - v)
    assert err_flat > 0.05
    assert err_w < 0.01 * err_flat


def test_invalid_and_nan_bins_are_ignored(grid):
    dirs, valid = grid
    v = np.array([0.7, 0.1, 0.05])
    d = _doppler(v, dirs)
    m = valid.copy()
    m[:, :3] = False
    d[:, :3] = np.nan
    v_hat, _ = wls_velocity(d, np.zeros(d.shape), dirs, m)
    np.testing.assert_allclose(v_hat, v, atol=1e-10)


def test_batch_equals_loop(grid):
    dirs, valid = grid
    rng = np.random.default_rng(2)
    v = rng.normal(size=(2, 3, 3))
    d = _doppler(v, dirs) + rng.normal(0, 0.05, (2, 3) + dirs.shape[:2])
    lv = rng.normal(size=d.shape)
    vb, cb = wls_velocity(d, lv, dirs, valid)
    assert vb.shape == (2, 3, 3) and cb.shape == (2, 3, 3, 3)
    for i in range(2):
        for j in range(3):
            vi, ci = wls_velocity(d[i, j], lv[i, j], dirs, valid)
            np.testing.assert_allclose(vb[i, j], vi, atol=1e-12)
            np.testing.assert_allclose(cb[i, j], ci, atol=1e-12)


def test_wrong_shapes_raise(grid):
    dirs, valid = grid
    d = np.zeros((8, 32))
    with pytest.raises(EstimationError, match="doppler"):
        wls_velocity(np.zeros((8, 31)), np.zeros((8, 31)), dirs)
    with pytest.raises(EstimationError, match="log_var"):
        wls_velocity(d, np.zeros((2, 8, 32)), dirs)
    with pytest.raises(EstimationError, match="dirs"):
        wls_velocity(d, d, dirs[..., :2])
    with pytest.raises(EstimationError, match="valid"):
        wls_velocity(d, d, dirs, valid[:, :5])


def test_thin_band_is_ill_conditioned_unless_ridge(grid):
    dirs, valid = grid
    v = np.array([1.0, 0.3, 0.2])
    d = _doppler(v, dirs)
    lv = np.full(d.shape, 40.0)
    lv[4, :] = 0.0  # all the weight in one elevation row: u_z is (almost) constant -> x/z degenerate
    with pytest.raises(EstimationError, match="condition"):
        wls_velocity(d, lv, dirs, valid)
    v_hat, cov = wls_velocity(d, lv, dirs, valid, ridge=1e-6)
    assert np.isfinite(v_hat).all() and np.isfinite(cov).all()
    with pytest.raises(EstimationError, match="total weight"):
        wls_velocity(d, d, dirs, np.zeros_like(valid))
