"""RANSAC/LSQ ego-velocity: exact recovery, rejections with reasons, IQ → CFAR → velocity accuracy per motion."""

import numpy as np
import pytest

from unrio.radar.config import preset
from unrio.radar.synth import point_targets_iq, static_scene_targets
from unrio.types import RadarPoints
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




def run_iq(v_radar, n_frames=5, seed=0):
    est = CfarVelocityEstimator(CFG)
    out = [est(0.05 * i, point_targets_iq(CFG, static_scene_targets(60, seed + i, v_radar), noise_std=0.05, seed=i))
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


# ---- on the scene simulator (unrio.sim) -----------------------------------------------------------------
# Frames are synthesised directly (no trace on disk) at times inside the motion part of a test-split trace.
# (The simulator evaluates range migration exactly per chirp; its old block model put spurious Doppler
# sidelobes into frames above ~0.5 m/s.)
def sim_frames(suite: str, index: int, times):
    sim_mod = pytest.importorskip("unrio.sim.suites")
    from unrio.radar.iq import decode_iiqq
    from unrio.sim.radar import RadarSimulator, radar_pose

    cfg, scene, traj, _ = sim_mod.build_trace_world(suite, split="test", index=index, duration_s=12.0)
    rs = cfg.radar_sim
    rc = preset(cfg.radar_preset)
    T_br = cfg.T_body_radar()
    sim = RadarSimulator(rc, rs, scene, traj, T_br, seed=index)
    pose = radar_pose(traj, T_br, np.asarray(times, float))
    v_true = np.einsum("nji,nj->ni", pose.R, pose.v)
    rng = np.random.default_rng(index)
    iqs = [decode_iiqq(sim.frame(float(t), rng)[0], rc.iq_shape) for t in times]
    return rc, iqs, v_true


def sim_errors(suite, index=0, times=np.arange(4.0, 8.0, 0.5), **kw):
    rc, iqs, v_true = sim_frames(suite, index, times, **kw)
    est = CfarVelocityEstimator(rc)
    out = [est(float(t), iq) for t, iq in zip(times, iqs, strict=True)]
    ok = [(m, v) for m, v in zip(out, v_true, strict=True) if isinstance(m, VelocityMeasurement)]
    e = np.array([m.v_radar - v for m, v in ok]).reshape(-1, 3)
    return est, out, ok, e, v_true


@pytest.fixture(scope="module")
def sim_forward():
    return sim_errors("indoor-forward", index=2)  # test #0 cruises above v_max since the split-seed fix


@pytest.fixture(scope="module")
def sim_lateral():
    return sim_errors("indoor-lateral")


def test_sim_forward_boresight_rmse(sim_forward):
    est, out, ok, e, v_true = sim_forward
    assert np.linalg.norm(v_true, axis=1).min() > 0.2  # moving, below v_max (1.22 m/s)
    assert len(ok) >= 0.9 * len(out)
    rmse = np.sqrt((e**2).mean(axis=0))
    print(f"sim forward (|v| {np.linalg.norm(v_true, axis=1).mean():.2f} m/s): RMSE x/y/z {rmse.round(3)}, "
          f"norm {np.sqrt((e**2).sum(1).mean()):.3f} m/s, points/frame {np.mean([m.info['n_points'] for m, _ in ok]):.0f}")
    assert rmse[0] <= 0.05


def test_sim_lateral_vs_forward(sim_forward, sim_lateral):
    _, _, ok_f, e_f, _ = sim_forward
    _, out_l, ok_l, e_l, v_l = sim_lateral
    assert np.abs(v_l[:, 1]).mean() > 2 * np.abs(v_l[:, 0]).mean()  # radar moves sideways
    assert len(ok_l) >= 0.9 * len(out_l)
    # the lateral axis is the poorly observed one (points within ±60° azimuth: Σu_y² < Σu_x²)
    assert np.mean([m.info["cov_lsq"][1, 1] > m.info["cov_lsq"][0, 0] for m, _ in ok_l]) >= 0.8
    assert all(m.cov[1, 1] > m.cov[0, 0] for m, _ in ok_l)
    r_f = np.sqrt((e_f**2).sum(1).mean())
    r_l = np.sqrt((e_l**2).sum(1).mean())
    rl_axis = np.sqrt((e_l**2).mean(axis=0))
    print(f"sim lateral: RMSE x/y/z {rl_axis.round(3)}, norm {r_l:.3f} vs forward {r_f:.3f} m/s")
    assert r_l <= 0.1


def test_sim_above_vmax_biased_and_rejections_have_reasons():
    # outdoor-fast: 3–8 m/s with v_max 1.79 m/s — boresight Doppler aliases by 2k·v_max
    est, out, ok, e, v_true = sim_errors("outdoor-fast", times=np.arange(4.0, 7.0, 0.5))
    assert np.linalg.norm(v_true, axis=1).min() > 1.79
    for m in out:
        if isinstance(m, Rejection):
            assert m.reason in ("too_few_points", "too_few_inliers", "ill_conditioned", "sigma_gate")
        else:
            assert np.isfinite(m.v_radar).all()
    bias = e.mean(axis=0) if len(e) else np.full(3, np.nan)
    print(f"sim fast (|v| {np.linalg.norm(v_true, axis=1).mean():.2f} m/s): accepted {len(ok)}/{len(out)}, "
          f"mean error {bias.round(2)} m/s, rejections {dict(est.rejections)}")
    if len(e):
        assert np.abs(bias[0]) > 0.5  # biased: the aliased solution, not the true speed


def test_zero_velocity_from_static_returns_at_rest():
    # at rest every static return is at 0 m/s: DC removal leaves no points, the chirp-mean profile has them
    tgts = static_scene_targets(30, 9, [0.0, 0.0, 0.0])
    est = CfarVelocityEstimator(CFG)
    m = est(0.0, point_targets_iq(CFG, tgts, noise_std=0.05, seed=9))
    assert isinstance(m, VelocityMeasurement) and m.info["zero_velocity"]
    assert np.all(m.v_radar == 0) and m.cov[0, 0] >= 0.025**2
    rng = np.random.default_rng(0)
    noise = ((rng.standard_normal(CFG.iq_shape) + 1j * rng.standard_normal(CFG.iq_shape)) * 0.1).astype(np.complex64)
    assert est(0.1, noise).reason == "too_few_points"  # nothing at all: no claim of rest
    off = CfarVelocityEstimator(CFG, zero_velocity_from_static=False)
    assert off(0.0, point_targets_iq(CFG, tgts, noise_std=0.05, seed=9)).reason == "too_few_points"
