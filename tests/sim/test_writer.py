"""Trace writer: exact layout, bit-exact round trip, same seed → identical bytes, disjoint split seeds."""

import json

import numpy as np
import pytest

from unrio.datasets.roverd.channels import ChannelSpec, SensorWriter, open_channel, read_meta
from unrio.radar.config import preset
from unrio.sim.radar import RadarSimulator, radar_pose
from unrio.sim.suites import build_trace_world, load_suite, scene_seed, simulate_trace


@pytest.fixture(scope="module")
def tiny_suite():
    base = load_suite("indoor-dynamic")
    return base.model_copy(update={"name": "tiny", "duration_s": 1.2, "stationary_s": 0.4})


@pytest.fixture(scope="module")
def traces(tmp_path_factory, tiny_suite):
    a = simulate_trace(tmp_path_factory.mktemp("a"), tiny_suite, split="val", index=3, seed=7)
    b = simulate_trace(tmp_path_factory.mktemp("b"), tiny_suite, split="val", index=3, seed=7)
    return a, b


def test_layout(traces):
    p, _ = traces
    assert p.name == "tiny-val-003" and p.parent.name == "val" and p.parent.parent.name == "tiny"
    rm = read_meta(p / "radar")
    assert rm["iq"].type == "i2" and list(rm["iq"].shape) == [64, 3, 4, 512]
    assert {k: (v.type, list(v.shape)) for k, v in rm.items()} == {
        "iq": ("i2", [64, 3, 4, 512]), "ts": ("f8", []), "valid": ("u1", [])}
    im = read_meta(p / "imu")
    assert {k: (v.type, list(v.shape)) for k, v in im.items()} == {
        "acc": ("f4", [3]), "avel": ("f4", [3]), "rot": ("f4", [3]), "ts": ("f8", [])}
    sm = read_meta(p / "_sim")
    assert {k: (v.type, list(v.shape)) for k, v in sm.items()} == {
        "depth": ("f4", [8, 32]), "doppler": ("f4", [8, 32]), "v_radar": ("f8", [3]), "w_radar": ("f8", [3]),
        "ts": ("f8", [])}
    rj = json.loads((p / "radar" / "radar.json").read_text())
    assert rj["shape"] == [64, 3, 4, 256] and rj["config"]["name"] == "iq1m-indoor"
    z = np.load(p / "_radar" / "pose.npz")
    n = len(open_channel(p / "radar", "ts"))
    assert n == 24 and z["t"].shape == (n,) and z["rot"].shape == (n, 3, 3) and z["mask"].all()
    sim = json.loads((p / "_sim" / "sim.json").read_text())
    for key in ("generator_version", "seed", "suite", "split", "scene_kind", "scene_seed", "trajectory_kind",
                "planar", "radar_preset", "imu_preset", "label_grid", "T_body_radar", "acc_bias", "gyro_bias",
                "dynamic", "duration_s"):
        assert key in sim
    assert sim["dynamic"] and sim["n_pedestrians"] >= 1
    # the trace's drawn physics is recorded, reproducible from its arguments and inside the documented ranges
    from unrio.sim.radar import PHYSICS_RANGES, SimPhysics
    from unrio.sim.suites import trace_physics

    phys = SimPhysics(**sim["physics"])
    assert sim["physics_randomized"] and phys == trace_physics(load_suite("indoor-dynamic").model_copy(
        update={"name": "tiny"}), split="val", index=3, seed=7)
    assert set(sim["physics_ranges"]) == set(PHYSICS_RANGES)
    assert 0.8 <= phys.clutter_density <= 1.0 and -2.0 <= phys.rcs_offset_db <= 2.0
    # IMU at rest during the stationary start reads gravity (+ bias + noise)
    acc = open_channel(p / "imu", "acc").read_all()
    assert abs(np.median(acc[:20, 2]) - 9.81) < 0.2


def test_same_seed_identical_bytes(traces):
    a, b = traces
    files = sorted(f.relative_to(a) for f in a.rglob("*") if f.is_file())
    assert len(files) >= 15
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_writer_round_trip_bit_exact(tmp_path, tiny_suite):
    cfg, scene, traj, _ = build_trace_world(tiny_suite, split="train", index=0, seed=1)
    rc = preset(cfg.radar_preset)
    sim = RadarSimulator(rc, cfg.radar_sim, scene, traj, cfg.T_body_radar(), seed=3)
    frames = [sim.frame(t, np.random.default_rng(i))[0] for i, t in enumerate((0.9, 1.0))]
    depth = np.random.default_rng(0).normal(size=(2, 8, 32)).astype(np.float32)
    depth[0, 0, 0] = np.nan
    with SensorWriter(tmp_path / "s", {"iq": ChannelSpec(type="i2", shape=frames[0].shape),
                                       "depth": ChannelSpec(type="f4", shape=(8, 32))}) as w:
        for f, d in zip(frames, depth, strict=True):
            w.write(iq=f, depth=d)
    iq = open_channel(tmp_path / "s", "iq")
    dd = open_channel(tmp_path / "s", "depth").read_all()
    for i, f in enumerate(frames):
        assert np.array_equal(iq[i], f) and iq[i].dtype == np.dtype("<i2")
    assert np.array_equal(dd.view(np.uint32), depth.view(np.uint32))


def test_trace_reads_back_with_consistent_ground_truth(traces):
    from unrio.datasets.roverd.trace import RoverdTrace

    p, _ = traces
    tr = RoverdTrace(p)
    gt = tr.ground_truth()
    assert tr.n_frames == len(gt) == 24
    cfg, scene, traj, _ = build_trace_world(load_suite("indoor-dynamic").model_copy(
        update={"name": "tiny", "duration_s": 1.2, "stationary_s": 0.4}), split="val", index=3, seed=7)
    pose = radar_pose(traj, cfg.T_body_radar(), tr.radar_t_s)
    np.testing.assert_allclose(gt.p_world_radar, pose.p, atol=1e-9)
    np.testing.assert_allclose(tr.T_body_radar, cfg.T_body_radar())
    lab = tr.sim_labels(20)
    np.testing.assert_allclose(lab["v_radar"], gt.v_radar[20], atol=1e-9)


def test_split_scene_seeds_disjoint():
    seeds = {sp: {scene_seed("indoor-forward", sp, i, s) for i in range(200) for s in range(3)}
             for sp in ("train", "val", "test")}
    assert not (seeds["train"] & seeds["val"]) and not (seeds["train"] & seeds["test"])
    assert not (seeds["val"] & seeds["test"])
