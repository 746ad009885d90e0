"""Radar velocity factor: residual, analytic Jacobians vs numerical derivatives, whitening, Huber."""

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, V, X
from scipy.spatial.transform import Rotation

from unrio.errors import EstimationError
from unrio.odometry.factors import (
    body_velocity_from_radar,
    noise_model,
    radar_velocity_factor,
    velocity_residual,
    world_velocity_prior,
    yaw_rotation,
)


@pytest.fixture()
def setup():
    rng = np.random.default_rng(0)
    T_br = np.eye(4)
    T_br[:3, :3] = Rotation.from_euler("xyz", [0.05, -0.1, 0.3]).as_matrix()
    T_br[:3, 3] = [0.12, -0.05, 0.08]
    R = Rotation.from_euler("xyz", [0.1, -0.2, 1.1]).as_matrix()
    v = np.array([1.2, -0.3, 0.1])
    bg = np.array([0.01, -0.02, 0.005])
    ba = np.array([0.05, 0.02, -0.03])
    om = np.array([0.2, -0.1, 0.6])
    z = rng.normal(size=3)
    values = gtsam.Values()
    values.insert(X(0), gtsam.Pose3(gtsam.Rot3(R), np.array([3.0, 1.0, 0.2])))
    values.insert(V(0), v)
    values.insert(B(0), gtsam.imuBias.ConstantBias(ba, bg))
    return dict(T_br=T_br, R=R, v=v, bg=bg, om=om, z=z, values=values)


def _num_jac(f, x0_values, key, dim, retract, eps=1e-6):
    cols = []
    for i in range(dim):
        d = np.zeros(dim)
        d[i] = eps
        vp, vm = retract(x0_values, key, d), retract(x0_values, key, -d)
        cols.append((f(vp) - f(vm)) / (2 * eps))
    return np.stack(cols, axis=1)


def _retract(values, key, d):
    out = gtsam.Values(values)
    if key == X(0):
        out.update(key, values.atPose3(key).retract(d))
    elif key == V(0):
        out.update(key, values.atVector(key) + d)
    else:
        out.update(key, values.atConstantBias(key).retract(d))
    return out


def test_residual_is_zero_for_the_true_measurement(setup):
    s = setup
    R_br, p_br = s["T_br"][:3, :3], s["T_br"][:3, 3]
    v_radar = R_br.T @ (s["R"].T @ s["v"] + np.cross(s["om"] - s["bg"], p_br))
    e = velocity_residual(s["R"], s["v"], s["bg"], s["om"], s["T_br"], v_radar)
    np.testing.assert_allclose(e, 0, atol=1e-14)
    # the body-frame mapping inverts the model
    v_b, _ = body_velocity_from_radar(v_radar, np.eye(3), s["om"], s["bg"], s["T_br"])
    np.testing.assert_allclose(v_b, s["R"].T @ s["v"], atol=1e-14)


@pytest.mark.parametrize("with_bias", [True, False])
def test_custom_factor_jacobians_match_numerical(setup, with_bias):
    s = setup
    f = radar_velocity_factor(X(0), V(0), B(0) if with_bias else None, s["z"], np.eye(3), s["om"], s["T_br"],
                              gyro_bias_fixed=s["bg"])
    vals = s["values"]
    e0 = f.unwhitenedError(vals)
    np.testing.assert_allclose(e0, velocity_residual(s["R"], s["v"], s["bg"], s["om"], s["T_br"], s["z"]),
                               atol=1e-12)
    _, Hp, Hv, Hb = velocity_residual(s["R"], s["v"], s["bg"], s["om"], s["T_br"], s["z"], jacobians=True)
    jf = f.linearize(vals)  # unit covariance: whitened Jacobian = Jacobian
    A, _ = jf.jacobian()
    np.testing.assert_allclose(A[:, :6], Hp, atol=1e-12)
    np.testing.assert_allclose(A[:, 6:9], Hv, atol=1e-12)
    keys = [X(0), V(0)] + ([B(0)] if with_bias else [])
    dims = [6, 3, 6]
    analytic = [Hp, Hv, Hb]
    for k, dim, H in zip(keys, dims, analytic, strict=False):
        num = _num_jac(lambda vv: f.unwhitenedError(vv), vals, k, dim, _retract)
        np.testing.assert_allclose(num, H, atol=1e-7)
    if with_bias:
        np.testing.assert_allclose(A[:, 9:15], Hb, atol=1e-12)


@pytest.mark.parametrize("with_bias", [True, False])
def test_yawed_factor_turns_the_measurement_and_its_jacobians_match_numerical(setup, with_bias):
    """The array-yaw variant (``yaw_key``): at δ = 0 it is the plain factor; at δ it compares ``R_z(δ) z`` — so a
    measurement turned by −δ has zero residual at the true state; every Jacobian (δ included) is the derivative."""
    s = setup
    D = gtsam.symbol("d", 0)
    R_br, p_br = s["T_br"][:3, :3], s["T_br"][:3, 3]
    true_z = R_br.T @ (s["R"].T @ s["v"] + np.cross(s["om"] - s["bg"], p_br))
    delta = 0.013
    z = yaw_rotation(-delta) @ true_z   # what a radar whose array is turned by −δ reads
    bk = B(0) if with_bias else None
    f = radar_velocity_factor(X(0), V(0), bk, z, np.eye(3), s["om"], s["T_br"], gyro_bias_fixed=s["bg"], yaw_key=D)
    plain = radar_velocity_factor(X(0), V(0), bk, z, np.eye(3), s["om"], s["T_br"], gyro_bias_fixed=s["bg"])
    vals = gtsam.Values(s["values"])
    vals.insert(D, np.array([0.0]))
    np.testing.assert_allclose(f.unwhitenedError(vals), plain.unwhitenedError(s["values"]), atol=1e-14)
    assert np.linalg.norm(f.unwhitenedError(vals)) > 1e-3
    vals.update(D, np.array([delta]))
    np.testing.assert_allclose(f.unwhitenedError(vals), 0, atol=1e-12)
    vals.update(D, np.array([0.004]))

    def retract(values, key, d):
        if key == D:
            out = gtsam.Values(values)
            out.update(key, values.atVector(key) + d)
            return out
        return _retract(values, key, d)

    A, _ = f.linearize(vals).jacobian()
    keys = [X(0), V(0)] + ([B(0)] if with_bias else []) + [D]
    col = 0
    for k, dim in zip(keys, [6, 3] + ([6] if with_bias else []) + [1], strict=True):
        num = _num_jac(lambda vv: f.unwhitenedError(vv), vals, k, dim, retract)
        np.testing.assert_allclose(A[:, col:col + dim], num, atol=1e-7)
        col += dim


def test_whitening_uses_measurement_covariance(setup):
    s = setup
    L = np.array([[0.1, 0, 0], [0.02, 0.05, 0], [0.01, -0.03, 0.3]])
    cov = L @ L.T
    f = radar_velocity_factor(X(0), V(0), B(0), s["z"], cov, s["om"], s["T_br"])
    e = f.unwhitenedError(s["values"])
    np.testing.assert_allclose(f.error(s["values"]), 0.5 * e @ np.linalg.solve(cov, e), rtol=1e-9)


def test_huber_caps_the_influence_of_a_large_residual(setup):
    s = setup
    k = 1.5
    f_l2 = radar_velocity_factor(X(0), V(0), B(0), s["z"] + 50.0, np.eye(3) * 0.01, s["om"], s["T_br"])
    f_h = radar_velocity_factor(X(0), V(0), B(0), s["z"] + 50.0, np.eye(3) * 0.01, s["om"], s["T_br"],
                                huber_k=k)
    r = np.sqrt(2 * f_l2.error(s["values"]))  # Mahalanobis norm
    assert r > 100
    # Huber cost grows linearly: k·r − k²/2
    np.testing.assert_allclose(f_h.error(s["values"]), k * r - 0.5 * k * k, rtol=1e-6)


def test_world_prior_matches_exact_factor_at_the_linearisation_point(setup):
    s = setup
    f = radar_velocity_factor(X(0), V(0), None, s["z"], np.eye(3) * 0.01, s["om"], s["T_br"],
                              gyro_bias_fixed=s["bg"])
    g = world_velocity_prior(V(0), s["z"], np.eye(3) * 0.01, s["om"], s["bg"], s["R"], s["T_br"])
    np.testing.assert_allclose(g.error(s["values"]), f.error(s["values"]), rtol=1e-9)


def test_noise_model_rejects_non_pd():
    with pytest.raises(EstimationError, match="positive definite"):
        noise_model(np.diag([1.0, 1.0, -1.0]), None)
    with pytest.raises(EstimationError, match="finite"):
        noise_model(np.full((3, 3), np.nan), None)
