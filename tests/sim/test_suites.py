"""Suites: every shipped suite loads and builds a collision-free world; coloradar layout; rate divider; CLI."""

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from unrio.datasets.roverd.channels import open_channel, read_meta
from unrio.radar.config import preset
from unrio.sim.radar import radar_pose
from unrio.sim.suites import build_trace_world, list_suites, load_suite, simulate_trace

EXPECTED = {"indoor-forward", "indoor-lateral", "indoor-mixed", "indoor-dynamic", "outdoor-forward", "outdoor-fast",
            "coloradar-handheld", "coloradar-longboard"}


def test_all_suites_load_and_build():
    assert EXPECTED <= set(list_suites())
    for name in sorted(EXPECTED):
        cfg = load_suite(name)
        _, scene, traj, info = build_trace_world(cfg, split="test", index=0, duration_s=12.0)
        assert info["trajectory_kind"] in cfg.trajectory_kinds and scene.kind == cfg.scene_kind
        assert not traj.info.get("collision_warning", False), name
        t = np.arange(0, 12.0, 0.1)
        assert scene.is_free(traj.position(t)[:, :2], 0.3).all(), name
        assert np.abs(traj.velocity(np.linspace(0, 1.9, 20))).max() < 1e-9  # stationary start


@pytest.mark.parametrize("name", ["outdoor-fast", "coloradar-longboard"])
def test_fast_suites_exceed_vmax(name):
    cfg = load_suite(name)
    vmax = preset(cfg.radar_preset).max_velocity_mps
    above = []
    for i in range(3):
        _, _, traj, _ = build_trace_world(cfg, split="train", index=i, duration_s=30.0)
        t = np.linspace(traj.stationary_s, 30.0, 200)
        above.append(np.mean(np.linalg.norm(radar_pose(traj, cfg.T_body_radar(), t).v, axis=1) > vmax))
    assert np.mean(above) > 0.6


@pytest.mark.parametrize("name", ["indoor-forward", "indoor-mixed"])
def test_indoor_suites_have_frames_above_vmax(name):
    """Issue 11: ≥ 10 % of the frames of indoor-forward and indoor-mixed above the 1.22 m/s v_max (the suites'
    trajectory kinds and speed ranges, in free space so the check stays fast)."""
    from unrio.sim.trajectory import make_trajectory

    cfg = load_suite(name)
    vmax = preset(cfg.radar_preset).max_velocity_mps
    speeds = []
    for i in range(24):
        kind = cfg.trajectory_kinds[i % len(cfg.trajectory_kinds)]
        traj = make_trajectory(kind, duration_s=cfg.duration_s, seed=1000 + i, planar=cfg.planar)
        t = np.arange(0.0, cfg.duration_s, 0.05)  # every frame, the static start included
        speeds.append(np.linalg.norm(traj.velocity(t), axis=1))
    v = np.concatenate(speeds)
    assert np.mean(v > vmax) >= 0.10 and v.max() < 2.1


def test_splits_get_different_scenes_and_paths():
    """Scene seeds of train / val / test differ only above bit 31: every bit must reach the generators (the
    same index used to give the same scene and trajectory in all three splits)."""
    worlds = [build_trace_world("indoor-forward", split=sp, index=1, duration_s=6.0) for sp in ("train", "val", "test")]
    t = np.array([5.0])
    for a in range(3):
        for b in range(a + 1, 3):
            sa, sb = worlds[a][1].scatterers, worlds[b][1].scatterers
            assert sa.n != sb.n or not np.allclose(sa.pos, sb.pos)
            assert not np.allclose(worlds[a][2].position(t), worlds[b][2].position(t))


def test_dynamic_suite_has_people():
    cfg = load_suite("indoor-dynamic")
    _, scene, _, info = build_trace_world(cfg, split="val", index=2, duration_s=10.0)
    assert info["dynamic"] and len(scene.pedestrians) >= 1


#: the stillness cue's scenario (a radar at rest among walkers), kept out of configs/suites
WAIT_SUITE = str(Path(__file__).resolve().parents[2] / "benchmarks" / "suites" / "indoor-dynamic-wait.yaml")


def test_benchmark_wait_suite_is_a_radar_at_rest_among_walkers():
    """benchmarks/suites/indoor-dynamic-wait.yaml (the stillness cue's case, RESULTS_refine H26c): the rig stands
    still for its first 6 s in a room with walkers (4–5 drawn; a walker the room has no free place for is dropped, and
    ``sim.json`` says how many stayed), then moves."""
    cfg, scene, traj, info = build_trace_world(WAIT_SUITE, split="val", index=0, seed=6)
    assert cfg.scene_layouts == ("room",) and info["dynamic"] and 4 <= info["n_pedestrians"] <= 5
    p = traj.position(np.array([0.0, 5.9, 12.0]))
    assert np.linalg.norm(p[1] - p[0]) < 1e-6 < np.linalg.norm(p[2] - p[1])


def test_walkers_without_a_free_place_are_said_not_silently_dropped(caplog):
    """A dynamic trace whose room has no free place for its walkers (wait suite, val seed 6, trace 7: 4–5 drawn,
    none placed) is said in the log and in ``info`` — it would otherwise count as a walker trace with no walker."""
    with caplog.at_level(logging.WARNING, logger="unrio.sim.suites"):
        _, scene, _, info = build_trace_world(WAIT_SUITE, split="val", index=7, seed=6)
    assert info["n_pedestrians_drawn"] >= 4 and info["n_pedestrians"] == len(scene.pedestrians) == 0
    assert not info["dynamic"]
    assert f"placed 0 of {info['n_pedestrians_drawn']} walkers" in caplog.text and "indoor-dynamic-wait val 7" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="unrio.sim.suites"):
        _, scene, _, info = build_trace_world(WAIT_SUITE, split="val", index=0, seed=6)
    assert info["n_pedestrians"] == info["n_pedestrians_drawn"] and "walkers drawn" not in caplog.text


def test_coloradar_preset_layout_and_rate_divider(tmp_path):
    cfg = load_suite("coloradar-handheld").model_copy(update={"duration_s": 1.0, "stationary_s": 0.5,
                                                              "dynamic_fraction": 0.0})
    p = simulate_trace(tmp_path, cfg, split="test", index=1, radar_rate_divider=2)
    rm = read_meta(p / "radar")
    assert list(rm["iq"].shape) == [128, 3, 4, 256] and rm["iq"].type == "i2"
    ts = open_channel(p / "radar", "ts").read_all()
    assert len(ts) == 5 and np.allclose(np.diff(ts), 0.2)  # 10 Hz, every 2nd frame
    assert len(open_channel(p / "imu", "ts")) == 101  # IMU stays at 100 Hz
    sim = json.loads((p / "_sim" / "sim.json").read_text())
    assert sim["radar_preset"] == "coloradar" and sim["radar_rate_divider"] == 2 and sim["imu_preset"] == "gx5"


def test_rate_divider_keeps_frames_and_drops_are_flagged(tmp_path):
    cfg = load_suite("indoor-forward").model_copy(update={"duration_s": 0.6, "stationary_s": 0.2})
    full = simulate_trace(tmp_path / "a", cfg, index=0)
    every3 = simulate_trace(tmp_path / "b", cfg, index=0, radar_rate_divider=3)
    a = open_channel(full / "radar", "iq").read_all()
    b = open_channel(every3 / "radar", "iq").read_all()
    assert len(a) == 12 and np.array_equal(a[::3], b)  # frame k is the same frame whatever the divider
    lossy = simulate_trace(tmp_path / "c", cfg.model_copy(update={"frame_drop_probability": 0.5}), index=0)
    valid = open_channel(lossy / "radar", "valid").read_all()
    iq = open_channel(lossy / "radar", "iq").read_all()
    assert 0 < (valid == 0).sum() < len(valid)
    for k in np.flatnonzero(valid == 0):
        assert (np.abs(iq[k]).reshape(iq.shape[1], -1).max(axis=1) == 0).any()  # some chirps zero-filled


def test_cli_simulate(tmp_path):
    from typer.testing import CliRunner

    from unrio.cli.app import app

    r = CliRunner().invoke(app, ["simulate", "list"])
    assert r.exit_code == 0 and "indoor-lateral" in r.output
    r = CliRunner().invoke(app, ["simulate", "indoor-lateral", "--out", str(tmp_path), "--traces", "1",
                                 "--duration", "0.5", "--split", "val", "--preview"])
    assert r.exit_code == 0, r.output
    trace = tmp_path / "indoor-lateral" / "val" / "indoor-lateral-val-000"
    assert (trace / "radar" / "iq").is_file() and (trace / "_sim" / "sim.json").is_file()
    assert (tmp_path / "indoor-lateral" / "val" / "indoor-lateral-val-000-preview.png").stat().st_size > 10_000
