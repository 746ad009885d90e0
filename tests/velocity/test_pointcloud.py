"""RANSAC/LSQ ego-velocity: exact recovery, rejections with reasons, IQ → CFAR → velocity accuracy per motion."""

import numpy as np
import pytest

from unrio.datasets.trace import RadarPoints
from unrio.radar.config import preset
from unrio.radar.synth import point_targets_iq
from unrio.velocity.measurement import Rejection, VelocityMeasurement
from unrio.velocity.pointcloud import CfarVelocityEstimator, PointCloudVelocityEstimator, RansacConfig

CFG = preset("iq1m-indoor")


def cloud(v_radar, n=40, n_out=0, noise=0.0, seed=0, t_s=0.0, az_deg=60.0, el_deg=20.0):
    rng = np.random.default_rng(seed)
    az = np.radians(rng.uniform(-az_deg, az_deg, n))
    el = np.radians(rng.uniform(-el_deg, el_deg, n))
    u = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    d = -(u @ np.asarray(v_radar, float)) + noise * rng.standard_normal(n)
    d[:n_out] += rng.uniform(0.5, 1.5, n_out) * rng.choice([-1, 1], n_out)  # movers
    return RadarPoints(t_s, u * rng.uniform(1, 8, n)[:, None], d, np.full(n, 20.0))


def scene_targets(n, seed, v_radar, az_deg=60.0, el_deg=20.0):
    rng = np.random.default_rng(seed)
    rr = rng.uniform(1.0, 9.0, n)
    az = np.radians(rng.uniform(-az_deg, az_deg, n))
    el = np.radians(rng.uniform(-el_deg, el_deg, n))
    u = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    vel = -(u @ np.asarray(v_radar, float))
    amp = rng.uniform(0.3, 1.5, n) * 3.0 / rr
    return [dict(range_m=float(a), velocity_mps=float(b), azimuth_rad=float(c), elevation_rad=float(d),
                 amplitude=float(e)) for a, b, c, d, e in zip(rr, vel, az, el, amp, strict=True)]


def run_iq(v_radar, n_frames=5, seed=0):
    est = CfarVelocityEstimator(CFG)
    out = [est(0.05 * i, point_targets_iq(CFG, scene_targets(60, seed + i, v_radar), noise_std=0.05, seed=i))
           for i in range(n_frames)]
    return est, out


def test_ransac_iterations_follow_formula():
    # ⌈ln(1e-4)/ln(1 − 0.6³)⌉ = ⌈37.9⌉ (REVE floors it to 37)
    assert RansacConfig().n_iterations == 38
    assert RansacConfig(outlier_probability=0.5).n_iterations == 69


def test_exact_recovery_with_outliers():
    v = np.array([0.8, -0.3, 0.1])
    m = PointCloudVelocityEstimator().estimate(cloud(v, n=50, n_out=15, noise=0.01, seed=1, t_s=2.0))
    assert isinstance(m, VelocityMeasurement) and m.t_s == 2.0
    assert np.allclose(m.v_radar, v, atol=0.02)
    assert m.info["n_inliers"] >= 33 and m.is_valid()


def test_bad_clouds_are_rejected_and_counted():
    est = PointCloudVelocityEstimator()
    empty = RadarPoints(0.0, np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    nan = cloud([1, 0, 0], n=10)
    nan = RadarPoints(0.1, np.full_like(nan.xyz, np.nan), nan.doppler, nan.snr)
    few = cloud([1, 0, 0], n=4)
    r = [est.estimate(c) for c in (empty, nan, few)]
    assert all(isinstance(x, Rejection) for x in r)
    assert [x.reason for x in r] == ["too_few_points", "nan_input", "too_few_points"]
    assert est.rejections == {"too_few_points": 2, "nan_input": 1}
    # one NaN point among good ones is dropped, not propagated
    c = cloud([1, 0, 0], n=30, seed=4)
    c.doppler[3] = np.nan
    m = est.estimate(c)
    assert isinstance(m, VelocityMeasurement) and np.isfinite(m.v_radar).all()


def test_zero_velocity_detection():
    m = PointCloudVelocityEstimator().estimate(cloud([0.0, 0.0, 0.0], n=30, n_out=5, noise=0.005))
    assert isinstance(m, VelocityMeasurement) and m.info["zero_velocity"]
    assert np.all(m.v_radar == 0) and m.cov[0, 0] == pytest.approx(0.025**2)


def test_ill_conditioned_and_sigma_gate():
    est = PointCloudVelocityEstimator()
    c = cloud([1, 0, 0], n=30, az_deg=0.5, el_deg=0.5)  # all points along boresight: y/z unobservable
    assert est.estimate(c).reason == "ill_conditioned"
    noisy = cloud([1, 0.2, 0], n=30, noise=0.06, seed=2)
    strict = PointCloudVelocityEstimator(RansacConfig(max_sigma_mps=(0.002, 0.002, 0.002)))
    assert strict.estimate(noisy).reason == "sigma_gate"


def test_iq_forward_1mps_boresight_rmse():
    est, out = run_iq([1.0, 0.0, 0.0])
    ok = [m for m in out if isinstance(m, VelocityMeasurement)]
    assert len(ok) == len(out)
    e = np.array([m.v_radar - [1.0, 0.0, 0.0] for m in ok])
    rmse = np.sqrt((e**2).mean(axis=0))
    assert rmse[0] <= 0.05
    assert np.linalg.norm(rmse) <= 0.1
    print(f"forward 1 m/s: RMSE x/y/z {rmse.round(4)} m/s")


def test_iq_lateral_covariance_larger_on_poorly_observed_axis():
    _, fwd = run_iq([1.0, 0.0, 0.0], n_frames=3)
    _, lat = run_iq([0.0, 1.0, 0.0], n_frames=3)
    assert all(isinstance(m, VelocityMeasurement) for m in fwd + lat)
    for m in lat:
        # points spread ±60° in azimuth: Σu_y² < Σu_x², so the lateral axis is the poorly observed one
        assert m.info["cov_lsq"][1, 1] > m.info["cov_lsq"][0, 0]
        assert m.cov[1, 1] > m.cov[0, 0]
    e_f = np.array([m.v_radar - [1, 0, 0] for m in fwd])
    e_l = np.array([m.v_radar - [0, 1, 0] for m in lat])
    r_f, r_l = np.sqrt((e_f**2).sum(1).mean()), np.sqrt((e_l**2).sum(1).mean())
    assert r_l < 0.05
    # Point-scatterer scenes: lateral is NOT worse than forward here (forward motion crowds points into
    # few Doppler cells near −v, lateral spreads them); the paper's effect needs extended surfaces.
    print(f"norm RMSE forward {r_f:.4f}, lateral {r_l:.4f} m/s")


@pytest.mark.parametrize("speed", [1.6, 2.5])
def test_iq_above_vmax_biased_or_rejected(speed):
    # v_max 1.22 m/s: boresight points alias; their TDM phase compensation is then wrong by 2π·m/3, so
    # their AoA lands outside the lobe/visible region and they are gated. Off-axis points with
    # |v cos θ| < v_max still give the right answer up to v_max/cos 60° ≈ 2.4 m/s; beyond, rejected.
    est, out = run_iq([speed, 0.0, 0.0], n_frames=3)
    for m in out:
        if isinstance(m, VelocityMeasurement):
            assert np.isfinite(m.v_radar).all()
            assert abs(m.v_radar[0] - speed) < 0.3
        else:
            assert m.reason in ("too_few_points", "too_few_inliers", "ill_conditioned", "sigma_gate")
    if speed > 2.4:
        assert sum(isinstance(m, Rejection) for m in out) == len(out)
        assert est.rejections["too_few_points"] == len(out)


def test_from_points_and_nan_iq():
    est = CfarVelocityEstimator(CFG)
    m = est.from_points(3.0, cloud([0.5, 0.1, 0.0], n=30, seed=5))
    assert isinstance(m, VelocityMeasurement) and m.t_s == 3.0 and m.source == "pc"
    iq = np.full(CFG.iq_shape, np.nan, dtype=np.complex64)
    assert est(0.0, iq).reason == "nan_input" and est.rejections["nan_input"] == 1


def test_point_cloud_only_estimator():
    from unrio.errors import ConfigError

    est = CfarVelocityEstimator(None)
    assert isinstance(est.from_points(0.0, cloud([0.3, 0.0, 0.0], n=20)), VelocityMeasurement)
    with pytest.raises(ConfigError):
        est(0.0, np.zeros(CFG.iq_shape, np.complex64))
