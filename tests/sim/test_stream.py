"""The training stream: reproducible per seed and position (any worker count), the held-out split rule,
motion coverage, out-of-distribution negatives."""

import numpy as np
import pytest
import torch

from unrio.errors import ConfigError
from unrio.radar.config import preset
from unrio.radar.spectrum import SpectrumConfig
from unrio.sim.stream import (
    STREAM_BASE,
    SimStream,
    StreamConfig,
    allowed_layouts,
    draw_velocity,
    scene_seed,
    split_of_scene_seed,
)
from unrio.sim.suites import scene_seed as suite_scene_seed

torch.set_num_threads(1)
SPEC = SpectrumConfig(elevation_size=2, azimuth_size=8, range_crop=32)


def _stream(split="train", batch=2, **kw) -> SimStream:
    kw = {"presets": {"iq1m-indoor": 1.0}, "max_scatterers": 48, "frames_per_scene": 2, "split": split, **kw}
    cfg = StreamConfig(**kw)
    r = preset("iq1m-indoor")
    return SimStream(cfg, {"iq1m-indoor": SPEC}, {"iq1m-indoor": (32 * r.range_resolution_m, r.max_velocity_mps)},
                     batch)


def test_batches_are_a_function_of_seed_and_index_whatever_the_workers():
    a, b = _stream(), _stream()
    first = a.make_batch(1)
    assert first["spectrum"].shape == (2, 64, 2, 8, 32, 2)
    assert torch.equal(first["spectrum"], b.make_batch(1)["spectrum"])
    assert not torch.equal(first["spectrum"], _stream(seed=1).make_batch(1)["spectrum"])
    # two DataLoader workers interleave batches 0, 1, 2 in order: same content as one process
    s = _stream()
    s.stop = 3
    with_workers = list(torch.utils.data.DataLoader(s, batch_size=None, num_workers=2,
                                                    multiprocessing_context="fork"))
    assert [torch.equal(x["v_radar"], s.make_batch(i)["v_radar"]) for i, x in enumerate(with_workers)] == [True] * 3
    # the position is one integer: the stream from batch 1 starts with batch 1
    assert torch.equal(next(iter(s.at(1)))["spectrum"], first["spectrum"])


def test_held_out_split_never_yields_a_training_scene():
    # seed ranges: disjoint per split, above every suite trace's scene seed
    top_train = scene_seed("train", (1 << 29) - 1, seed=1023)
    assert top_train < scene_seed("val", 0) < scene_seed("val", (1 << 29) - 1, 1023) < scene_seed("test", 0)
    assert split_of_scene_seed(suite_scene_seed("indoor-forward", "val", 999_999, seed=12345)) is None
    assert suite_scene_seed("indoor-forward", "train", 999_999, seed=99) < STREAM_BASE
    # layout families: training never sees the held-out ones; val/test do
    assert "hall" not in allowed_layouts("train", "indoor", ("hall",))
    assert "hall" in allowed_layouts("val", "indoor", ("hall",))
    val, train = _stream("val"), _stream("train")
    seen_val, seen_train = set(), set()
    for j in range(12):
        sv, st = val.scene(j), train.scene(j)
        assert split_of_scene_seed(sv["seed"]) == "val" and split_of_scene_seed(st["seed"]) == "train"
        seen_val.add(sv["layout"])
        seen_train.add(st["layout"])
    assert "hall" not in seen_train and "hall" in seen_val
    b = val.make_batch(0)
    assert all(split_of_scene_seed(int(s)) == "val" for s in b["scene_seed"])
    # not only the seeds: the worlds differ (scene seeds differ only above bit 32 between splits, which the
    # generators must use — they once kept the low 32 bits and gave every split the same rooms)
    from unrio.sim.world import make_scene

    for j in range(3):
        a, c = (make_scene("indoor", seed=scene_seed(sp, j), layout="room").scatterers.pos for sp in ("train", "val"))
        assert a.shape != c.shape or not np.allclose(a, c)
    with pytest.raises(ConfigError, match="held_out_layouts"):
        StreamConfig(presets={"iq1m-indoor": 1.0}, held_out_layouts=("room", "corridor", "hall"))


def test_motion_covers_static_aliased_and_every_axis():
    rng = np.random.default_rng(0)
    vmax = 1.2
    assert np.all(draw_velocity(rng, "static", 3.5 * vmax, vmax) == 0)
    speeds = np.array([np.linalg.norm(draw_velocity(rng, "random", 3.5 * vmax, vmax)) for _ in range(400)])
    assert speeds.max() > 3.0 * vmax and np.mean(speeds < vmax) > 0.4
    for motion, axis in (("forward", 0), ("lateral", 1), ("vertical", 2)):
        v = np.array([draw_velocity(rng, motion, vmax, vmax) for _ in range(50)])
        dominant = np.argmax(np.abs(v), axis=1)
        assert np.mean(dominant == axis) > 0.8
        assert (v[:, axis] > 0).any() and (v[:, axis] < 0).any()  # forward and backward, left and right …


def test_labels_follow_the_static_world_and_ood_frames_are_flagged():
    s = _stream(batch=4, motions={"forward": 1.0}, pedestrian_fraction=0.0)
    b = s.make_batch(0)
    assert not b["ood"].any()
    from unrio.geometry import bin_directions

    dirs, vis = bin_directions(8, 32)
    for i in range(4):
        dop, ok = b["doppler_true_mps"][i].numpy(), np.isfinite(b["doppler_true_mps"][i].numpy())
        want = -(dirs @ b["v_radar"][i].numpy())
        assert ok.sum() > 10 and np.allclose(dop[ok], want[ok], atol=1e-4)
    o = _stream(batch=4, ood_fraction=1.0).make_batch(0)
    assert o["ood"].all() and not np.isfinite(o["depth_m"].numpy()).any()
    assert torch.isfinite(o["spectrum"]).all()
