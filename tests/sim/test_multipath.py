"""Simulator v2 physics: exact range migration (no Doppler sidebands), specular wall ghosts at the unfolded
path length with the path-rate Doppler, attenuated through-wall returns, frames from a given pose."""

import numpy as np
import pytest

from unrio.radar.config import preset
from unrio.radar.iq import decode_iiqq
from unrio.radar.spectrum import SpectrumConfig, doppler_bins_mps, range_doppler, range_doppler_power
from unrio.sim.radar import (
    RadarSimConfig,
    RadarSimulator,
    SimPhysics,
    beat_signal,
    chirp_times,
    draw_physics,
    nominal_physics,
    simulate_frame,
)
from unrio.sim.trajectory import constant_velocity_trajectory
from unrio.sim.world import MATERIAL_RF, Primitives, Scatterers, scene_from_primitives

CFG = preset("iq1m-indoor")
QUIET = RadarSimConfig(noise_std_counts=1.0, coupling_amplitude_counts=0.0, dc_offset_counts=0.0,
                       phase_noise_deg=0.0, channel_gain_error_db=0.0, channel_phase_error_deg=0.0,
                       iq_gain_imbalance_db=0.0, iq_phase_imbalance_deg=0.0, randomize=False)
T_ID = np.eye(4)


def _points(pts, rcs=1.0):
    pts = np.atleast_2d(np.asarray(pts, float))
    n = len(pts)
    return Scatterers(pts, np.zeros_like(pts), np.full(n, rcs), np.zeros(n, bool), np.zeros(n, np.int16))


@pytest.mark.parametrize("v_mps", [0.5, 1.5, 3.0])
def test_moving_point_target_has_no_doppler_sidebands(v_mps):
    tc = chirp_times(CFG, -0.5 * CFG.chirp_loops * CFG.chirp_period_s)  # (L, T) around the frame centre
    iq = beat_signal(CFG, (5.0 + v_mps * tc)[..., None], np.array([[1.0, 0.0, 0.0]]), np.array([1000.0]))
    p = (np.abs(range_doppler(iq, CFG, SpectrumConfig(dc_removal=False, range_window=True,
                                                      doppler_window=True))) ** 2).sum(axis=(1, 2))
    d, k = np.unravel_index(int(np.argmax(p)), p.shape)
    n = p.shape[0]
    dist = np.abs(((np.arange(n) - d + n // 2) % n) - n // 2)
    worst_db = 10 * np.log10(p[:, k - 3:k + 4][dist > 3].max() / p.max())
    assert worst_db <= -45.0  # the block model put sidebands at ≈ −30 dB


def _wall_scene(target, transmission_power=None):
    prims = Primitives()
    prims.add_box((3.0, 1.56, 1.5), (8.0, 0.06, 1.5), tag="wall")  # inner face: the plane y = 1.5
    return scene_from_primitives(prims, scatterers=_points([target]))


def test_single_wall_ghost_at_unfolded_range_with_path_rate_doppler():
    q = np.array([3.0, 0.5, 0.8])
    v = np.array([0.0, 0.8, 0.0])  # sideways: the ghost's Doppler differs from both of its neighbours
    traj = constant_velocity_trajectory(v, start=(0.0, 0.0, 0.8))
    sim = RadarSimulator(CFG, QUIET, _wall_scene(q), traj, T_ID, seed=0)
    t = 0.05
    p = traj.position(np.array([t]))[0]
    q_img = q * [1, -1, 1] + [0, 3.0, 0]  # mirrored in y = 1.5
    r_q, r_img = np.linalg.norm(q - p), np.linalg.norm(q_img - p)
    u_q, u_img = (q - p) / r_q, (q_img - p) / r_img
    r_ghost = 0.5 * (r_q + r_img)
    d_ghost = -0.5 * v @ (u_q + u_img)  # rate of the half path length
    sel = sim.select(t)
    r_mid = sel["ranges"][CFG.chirp_loops // 2, 0]
    g = sel["ghost"]
    # one direct path, two single-bounce paths (apparent directions q and the specular point), one image
    assert (~g).sum() == 1 and g.sum() == 3
    single = g & np.isclose(r_mid, r_ghost, atol=0.02)
    assert single.sum() == 2 and np.isclose(r_mid[g & ~single], r_img, atol=0.02).all()
    dirs = sel["dirs"][single]
    assert np.isclose(dirs @ u_q, 1.0, atol=1e-3).sum() == 1 and np.isclose(dirs @ u_img, 1.0, atol=1e-3).sum() == 1
    # amplitude: |Γ| of a smooth wall (roughness factor near 1) times the spreading ratio, times the gain
    a_direct = sel["amps"][~g][0]
    assert 0.05 < sel["amps"][single].max() / a_direct < 0.6
    # in the spectrum: a return at the unfolded range whose Doppler is the path rate, NOT −v·u of either
    iq = decode_iiqq(sim.frame(t, np.random.default_rng(0))[0], CFG.iq_shape)
    pw = range_doppler_power(iq, CFG, SpectrumConfig(range_window=True, doppler_window=True))
    k = int(round(r_ghost / CFG.range_resolution_m))
    sub = pw[:, k - 1:k + 2].max(axis=1)
    d_meas = doppler_bins_mps(CFG)[int(np.argmax(sub))]
    dv = CFG.velocity_resolution_mps
    assert abs(d_meas - d_ghost) <= 1.5 * dv
    assert abs(d_meas - (-v @ u_q)) > 4 * dv and abs(d_meas - (-v @ u_img)) > 4 * dv
    assert sub.max() > 100 * np.median(pw[:, k])  # well above the floor of that range bin


def test_no_ghosts_without_multipath_or_mirrors():
    q = np.array([3.0, 0.5, 0.8])
    traj = constant_velocity_trajectory([0.0, 0.8, 0.0], start=(0.0, 0.0, 0.8))
    off = RadarSimConfig(**{**QUIET.model_dump(), "multipath": False})
    assert not RadarSimulator(CFG, off, _wall_scene(q), traj, T_ID, seed=0).select(0.05)["ghost"].any()
    free = scene_from_primitives(Primitives(), scatterers=_points([q]))
    assert not RadarSimulator(CFG, QUIET, free, traj, T_ID, seed=0).select(0.05)["ghost"].any()


def test_wall_transmission_attenuates_the_room_behind():
    behind = np.array([6.0, 3.0, 0.8])  # beyond the wall at y = 1.5 … 1.62
    traj = constant_velocity_trajectory([0.0, 0.0, 0.0], start=(0.0, 0.0, 0.8))
    free = RadarSimulator(CFG, QUIET, scene_from_primitives(Primitives(), scatterers=_points([behind])), traj,
                          T_ID, seed=0).select(0.05)
    walled = RadarSimulator(CFG, QUIET, _wall_scene(behind), traj, T_ID, seed=0).select(0.05)
    direct = ~walled["ghost"]
    assert direct.sum() == 1 and walled["through_wall"][direct].all()
    ratio = walled["amps"][direct][0] / free["amps"][0]
    assert ratio == pytest.approx(MATERIAL_RF["wall"][2], rel=1e-6)  # one wall: × its one-way power transmission
    opaque = RadarSimConfig(**{**QUIET.model_dump(), "transmission": False})
    hidden = RadarSimulator(CFG, opaque, _wall_scene(behind), traj, T_ID, seed=0).select(0.05)
    assert (~hidden["ghost"]).sum() == 0


def test_frame_at_pose_matches_trajectory_frame_and_static_doppler():
    q = np.array([[4.0, 1.0, 0.8], [6.0, -1.5, 0.8]])
    v = np.array([0.7, 0.2, 0.0])
    scene = scene_from_primitives(Primitives(), scatterers=_points(q))
    traj = constant_velocity_trajectory(v, start=(0.0, 0.0, 0.8))
    t = 0.4
    a = RadarSimulator(CFG, QUIET, scene, traj, T_ID, seed=1).frame(t, np.random.default_rng(2))[0]
    p = traj.position(np.array([t]))[0]
    b, info = simulate_frame(CFG, scene, p_world_radar=p, R_world_radar=np.eye(3), v_world_radar=v, t_s=t,
                             sim=QUIET, seed=1, rng=np.random.default_rng(2))
    assert info["n_scatterers"] == 2
    assert np.abs(a.astype(int) - b.astype(int)).max() <= 1  # same physics, float rounding of positions only
    pw = range_doppler_power(decode_iiqq(b, CFG.iq_shape), CFG)
    for qi in q:
        u = (qi - p) / np.linalg.norm(qi - p)
        k = int(round(np.linalg.norm(qi - p) / CFG.range_resolution_m))
        d = doppler_bins_mps(CFG)[int(np.argmax(pw[:, k - 1:k + 2].max(axis=1)))]
        assert abs(d - (-v @ u)) <= CFG.velocity_resolution_mps


def test_draw_physics_is_seeded_and_within_ranges():
    a = draw_physics(np.random.default_rng(5))
    assert a == draw_physics(np.random.default_rng(5)) and a != draw_physics(np.random.default_rng(6))
    nom = nominal_physics()
    assert isinstance(a, SimPhysics)
    assert 0.7 * nom.noise_std_counts <= a.noise_std_counts <= 1.4 * nom.noise_std_counts
    assert abs(a.az_half_power_deg - nom.az_half_power_deg) <= 6.0
    draws = [draw_physics(np.random.default_rng(s)).reflection_scale for s in range(40)]
    assert 0.6 <= min(draws) < 0.8 and 1.3 < max(draws) <= 1.5  # spans its documented range
