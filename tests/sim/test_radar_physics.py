"""Geometry (depth, occlusion) and physics through the front end (static Doppler, aliasing, pedestrians)."""

import numpy as np
import pytest

from unrio.geometry import bin_directions
from unrio.radar.config import preset
from unrio.radar.iq import decode_iiqq
from unrio.radar.spectrum import doppler_bins_mps, range_doppler_power
from unrio.sim.lidar import label_images
from unrio.sim.radar import RadarSimConfig, RadarSimulator, beat_signal, radar_pose
from unrio.sim.trajectory import constant_velocity_trajectory
from unrio.sim.world import Pedestrian, Primitives, Scatterers, corner_scatterers, scene_from_primitives

CFG = preset("iq1m-indoor")
QUIET = RadarSimConfig(multipath=False, noise_std_counts=1.0, coupling_amplitude_counts=500.0)
T_ID = np.eye(4)


def _reflector_scene(points, prims=None):
    rng = np.random.default_rng(0)
    pts = np.asarray(points, float)
    sc = corner_scatterers(rng, pts, np.tile([-1.0, 0, 0], (len(pts), 1)), mean_dbsm=0.0)
    sc = Scatterers(sc.pos, np.zeros_like(sc.pos), np.ones(len(pts)), np.zeros(len(pts), bool), sc.tag)
    return scene_from_primitives(prims or Primitives(), scatterers=sc)


def _doppler_at(iq_int16, r_m):
    """Doppler (m/s) of the strongest cell within ±2 range bins of ``r_m`` (DC removal on)."""
    iq = decode_iiqq(iq_int16, CFG.iq_shape)
    p = range_doppler_power(iq, CFG)
    k = int(round(r_m / CFG.range_resolution_m))
    sub = p[:, max(k - 2, 0):k + 3]
    d, _ = np.unravel_index(np.argmax(sub), sub.shape)
    return doppler_bins_mps(CFG)[d]


def _wrap(v, vmax):
    return (v + vmax) % (2 * vmax) - vmax


def test_depth_to_wall_at_known_distance():
    prims = Primitives()
    prims.add_box((6.05, 0.0, 1.5), (0.05, 5.0, 1.5), tag="wall")  # face at x = 6.0
    prims.add_box((15.05, 20.0, 1.5), (0.05, 5.0, 1.5), tag="wall")  # far wall beyond r_max (off to the left)
    scene = scene_from_primitives(prims)
    p = np.array([1.0, 0.0, 1.0])
    depth, dop, dyn = label_images(scene, 0.0, p, np.eye(3), np.array([0.5, 0, 0]), 8, 32, CFG.max_range_m)
    dirs, valid = bin_directions(8, 32)
    e, a = 4, 16  # boresight bin (u_y = u_z = 0)
    assert depth[e, a] == pytest.approx(5.0, abs=1e-5)
    # off-axis bins: distance along the ray to the plane x = 6
    ok = valid & np.isfinite(depth)
    np.testing.assert_allclose(depth[ok] * dirs[ok][:, 0], 5.0, atol=1e-4)
    np.testing.assert_allclose(dop[ok], -0.5 * dirs[ok][:, 0], atol=1e-5)  # static: −v·u
    assert np.isnan(depth[~valid]).all() and not dyn.any()


def test_occlusion_hides_scatterer_behind_box():
    pts = [(5.0, 0.0, 0.8), (5.0, 1.5, 0.8)]
    box = Primitives()
    box.add_box((3.0, 0.0, 0.8), (0.3, 0.3, 0.5), tag="furniture")  # in front of the first point only
    traj = constant_velocity_trajectory([0.0, 0, 0], start=(0, 0, 0.8))
    open_sel = RadarSimulator(CFG, QUIET, _reflector_scene(pts), traj, T_ID, seed=0).select(0.5)
    hidden_sel = RadarSimulator(CFG, QUIET, _reflector_scene(pts, box), traj, T_ID, seed=0).select(0.5)
    assert sorted(open_sel["index"].tolist()) == [0, 1]
    assert hidden_sel["index"].tolist() == [1]


def _targets():
    # well separated in range, spread in azimuth, at radar height
    az = np.deg2rad([-45, -20, 0, 25, 50])
    r = np.array([3.0, 4.0, 5.0, 6.0, 7.0])
    return np.stack([r * np.cos(az), r * np.sin(az), np.full(5, 0.8)], axis=-1)


@pytest.mark.parametrize("v_world", [(0.8, 0.3, 0.0), (-0.5, 0.6, 0.0)])
def test_static_scene_doppler_matches_minus_v_dot_u(v_world):
    pts = _targets()
    traj = constant_velocity_trajectory(v_world, start=(0, 0, 0.8))
    sim = RadarSimulator(CFG, QUIET, _reflector_scene(pts), traj, T_ID, seed=0)
    t = 0.5
    iq, info = sim.frame(t, np.random.default_rng(0))
    assert info["n_scatterers"] == 5
    pose = radar_pose(traj, T_ID, np.array([t]))
    for q in pts:
        d = q - pose.p[0]
        u = d / np.linalg.norm(d)
        pred = -np.dot(pose.v[0], u)
        meas = _doppler_at(iq, np.linalg.norm(d))
        assert abs(meas - pred) <= CFG.velocity_resolution_mps, (q, meas, pred)


def test_above_vmax_doppler_aliases():
    pts = _targets()
    traj = constant_velocity_trajectory((3.0, 0.0, 0.0), start=(0, 0, 0.8))
    sim = RadarSimulator(CFG, QUIET, _reflector_scene(pts), traj, T_ID, seed=0)
    t = 0.3
    iq, _ = sim.frame(t, np.random.default_rng(0))
    pose = radar_pose(traj, T_ID, np.array([t]))
    vmax = CFG.max_velocity_mps
    n_aliased = 0
    for q in pts:
        d = q - pose.p[0]
        u = d / np.linalg.norm(d)
        pred = -np.dot(pose.v[0], u)
        meas = _doppler_at(iq, np.linalg.norm(d))
        n_aliased += abs(pred) > vmax
        err = _wrap(meas - pred, vmax)  # measured = pred − 2k·v_max
        # 15 cm of travel per frame: range migration and bearing change smear the peak by ~1–2 bins
        assert abs(err) <= 2.0 * CFG.velocity_resolution_mps, (q, meas, pred)
    assert n_aliased >= 4


def test_pedestrian_returns_violate_static_doppler():
    rng = np.random.default_rng(1)
    ped = Pedestrian.make(rng, (4.0, 0.0, 0.0), (1.0, 0.0), half_length_m=2.5, speed=1.0)
    ped.phase = 0.0  # at t = 0: centre, walking away from the radar at full speed
    scene = scene_from_primitives(Primitives(), scatterers=Scatterers.empty())
    scene.pedestrians.append(ped)
    traj = constant_velocity_trajectory((0.3, 0.0, 0.0), start=(0, 0, 1.0))
    sim = RadarSimulator(CFG, QUIET, scene, traj, T_ID, seed=0)
    t = 0.0
    iq, info = sim.frame(t, np.random.default_rng(0))
    assert info["n_dynamic"] > 10
    pose = radar_pose(traj, T_ID, np.array([t]))
    g, v_ped = ped.ground(np.array([t]))
    d = g[0] + np.array([0, 0, 1.0]) - pose.p[0]
    r = np.linalg.norm(d)
    u = d / r
    static_pred = -np.dot(pose.v[0], u)
    meas = _doppler_at(iq, r)
    assert abs(meas - static_pred) > 15 * CFG.velocity_resolution_mps
    assert abs(meas - np.dot(v_ped[0] - pose.v[0], u)) < 0.35  # body ± limb micro-motion
    # the label image shows the true (dynamic) radial velocity where the person is
    depth, dop, dyn = label_images(scene, t, pose.p[0], pose.R[0], pose.v[0], 8, 32, CFG.max_range_m)
    dirs, _ = bin_directions(8, 32)
    assert dyn.any()
    static = -(dirs[dyn] @ pose.v[0])
    assert np.all(np.abs(dop[dyn] - static) > 0.5)


def test_beat_signal_matches_direct_sum():
    """The non-uniform-FFT synthesis equals the literal per-sample beat-signal sum of the convention."""
    rng = np.random.default_rng(0)
    n = 3
    L, T, R, S = CFG.iq_shape
    base = rng.uniform(1, 8, n)
    ranges = base[None, None, :] + 1e-5 * np.arange(L * T).reshape(L, T)[..., None]
    u = rng.normal(0, 1, (n, 3))
    u[:, 0] = np.abs(u[:, 0]) + 1
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    amp = rng.uniform(10, 100, n)
    x = beat_signal(CFG, ranges, u, amp)
    from unrio.radar.config import C_MPS

    tau = 2 * ranges / C_MPS
    t_s = CFG.adc_start_time_s + np.arange(S) / CFG.adc_sample_rate_hz
    vp = CFG.antenna.virtual_positions()
    ph = (2 * np.pi * (CFG.start_frequency_hz * tau[:, :, None, :, None]
                       + CFG.frequency_slope_hz_per_s * tau[:, :, None, :, None] * t_s)
          + np.pi * (vp[None, :, :, 0, None, None] * u[:, 1][:, None] - vp[None, :, :, 1, None, None] * u[:, 2][:, None]))
    ref = (amp[:, None] * np.exp(1j * ph)).sum(axis=3)
    # exact per chirp: only the kernel approximation (≤ 3e-4) and float32 rounding remain
    assert np.max(np.abs(x - ref)) < 5e-4 * amp.sum()
