"""Training on the simulation stream: exact resume, held-out metrics and cumulative compute in the metadata."""

import json
import math

import pytest
import torch

from unrio.model.checkpoint import read_metadata
from unrio.model.training import load_train_config, train, velocity_metrics
from unrio.sim.stream import StreamConfig, split_of_scene_seed

torch.set_num_threads(1)
STREAM = StreamConfig(presets={"iq1m-indoor": 1.0}, max_scatterers=48, frames_per_scene=2, ood_fraction=0.25)


def _cfg(**kw):
    kw = {"preset": "tiny", "batch": 2, "max_steps": 6, "eval_every": 3, "val_frames": 4, "workers": 0,
          "lr": 1e-2, **kw}
    return load_train_config(2, "velocity", **kw)


def test_resume_continues_bit_for_bit(tmp_path):
    cache = tmp_path / "cache"
    straight = train(_cfg(), tmp_path / "a", stream=STREAM, cache_root=cache, progress=False)
    assert len(straight.losses) == 6 and all(math.isfinite(x) for x in straight.losses)

    def kill(n, rec):
        if n == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(_cfg(), tmp_path / "b", stream=STREAM, cache_root=cache, progress=False, on_epoch_end=kill)
    resumed = train(_cfg(), tmp_path / "b", stream=STREAM, cache_root=cache, resume=True, progress=False)
    assert resumed.losses == straight.losses[3:]  # exactly the same floats
    a = read_metadata(straight.checkpoint)
    b = read_metadata(resumed.checkpoint)
    assert b["compute"]["run"]["steps"] == a["compute"]["run"]["steps"] == 6
    assert b["compute"]["run"]["frames_seen"] == 12 and b["compute"]["total"]["cpu_hours"] > 0
    # validation is on held-out scenes of the stream's val split, and is reported per axis
    val_seeds = b["val_data"]["traces"][0]["scene_seeds"]
    assert {split_of_scene_seed(s) for s in val_seeds} == {"val"}
    rec = json.loads((tmp_path / "b" / "log.jsonl").read_text().splitlines()[-1])
    assert {"rmse_x_mps", "bias_y_mps", "vel_rmse_mps"} <= set(rec["val"])
    assert (tmp_path / "b" / "best.safetensors").is_file()


def test_resume_via_the_cli_reads_the_run_folder(tmp_path):
    from unrio.cli.train import resume_args

    r = train(_cfg(max_steps=3), tmp_path / "run", stream=STREAM, cache_root=tmp_path / "c", progress=False)
    kw = resume_args(tmp_path / "run", max_minutes=5.0)
    assert kw["stream"] == STREAM and kw["cfg"].max_steps == 3 and kw["cfg"].max_minutes == 5.0
    again = train(**kw, cache_root=tmp_path / "c", progress=False)
    assert again.steps == r.steps and again.losses == []  # already complete: nothing more to do


def test_stream_training_keeps_a_snapshot_every_k_evaluations(tmp_path):
    r = train(_cfg(keep_every=1), tmp_path / "k", stream=STREAM, cache_root=tmp_path / "c", progress=False)
    kept = sorted(p.name for p in (tmp_path / "k" / "checkpoints").iterdir())
    assert r.steps == 6 and kept == ["step0000003.safetensors", "step0000006.safetensors"]


def test_velocity_metrics_per_axis():
    e = torch.tensor([[0.1, -0.2, 0.0], [0.3, -0.2, 0.0]]).numpy()
    m = velocity_metrics(e, sigma=torch.full((2, 3), 0.25).numpy())
    assert m["bias_x_mps"] == pytest.approx(0.2) and m["bias_y_mps"] == pytest.approx(-0.2)
    assert m["rmse_x_mps"] == pytest.approx(math.sqrt(0.05))
    assert m["cov1_x"] == 0.5 and m["cov1_y"] == 1.0 and m["cov2_x"] == 1.0


def test_tiny_model_trained_on_the_stream_beats_a_constant_predictor_on_held_out_scenes(tmp_path):
    """~250 steps of the Doppler branch of a tiny model on frames of the stream's train split (pre-generated
    once, 160 frames), judged on 48 frames of held-out val scenes: the WLS velocity of its Doppler image
    beats the best constant velocity (the training mean) by ≥ 5 %."""
    import numpy as np
    import yaml

    from unrio.model.config import load_model_config
    from unrio.model.data import SpectrumDataset, collate, stream_pool
    from unrio.model.training import evaluate

    mc = load_model_config("tiny", name="tiny-stream", range_crop=64, d_model=32, head_hidden=32)
    path = tmp_path / "tiny-stream.yaml"
    path.write_text(yaml.safe_dump(json.loads(mc.model_dump_json())))
    sc = StreamConfig(presets={"iq1m-indoor": 1.0}, max_scatterers=100, frames_per_scene=8, pedestrian_fraction=0.0,
                      max_speed_vmax={"iq1m-indoor": 0.9}, yaw_rate_max_rps=0.3)
    tr = stream_pool(sc, mc, 160, tmp_path / "c", progress=False)
    va = stream_pool(sc.for_split("val"), mc, 48, tmp_path / "c", progress=False)
    cfg = load_train_config(2, "doppler", preset=str(path), epochs=100, batch=8, max_steps=250, lr=3e-3,
                            val_fraction=0.0, depth_weight=0.0)
    res = train(cfg, tmp_path / "run", entries=tr, progress=False)  # no per-epoch validation: one at the end
    held_out = torch.utils.data.DataLoader(SpectrumDataset(va), batch_size=16, collate_fn=collate)
    val = evaluate(res.model, cfg, held_out, torch.device("cpu"))
    v_val = np.concatenate([e.labels["v_radar"] for e in va])
    v_mean = np.concatenate([e.labels["v_radar"] for e in tr]).mean(0)
    constant = float(np.sqrt(((v_val - v_mean) ** 2).sum(1).mean()))
    # measured on the development machine: 0.575 vs 0.669 m/s
    assert val["wls_rmse_mps"] < 0.95 * constant, (val["wls_rmse_mps"], constant)



@pytest.mark.parametrize("stage,branch", [(1, "velocity"), (2, "doppler"), (2, "grt"), (3, "doppler")])
def test_every_branch_trains_on_the_stream(tmp_path, stage, branch):
    init = None
    if stage == 3:
        init = train(load_train_config(2, branch, preset="tiny", batch=2, max_steps=1, eval_every=1, val_frames=2,
                                       workers=0), tmp_path / "s2", stream=STREAM, cache_root=tmp_path / "c",
                     progress=False).checkpoint
    res = train(load_train_config(stage, branch, preset="tiny", batch=2, max_steps=2, eval_every=2, val_frames=4,
                                  workers=1, calibration_frames=4), tmp_path / "run", stream=STREAM, init=init, cache_root=tmp_path / "c",
                progress=False)
    assert res.steps == 2 and all(math.isfinite(x) for x in res.losses)
    meta = read_metadata(res.checkpoint)
    assert meta["branch"] == branch and meta["compute"]["run"]["frames_seen"] == 4
    if stage == 3:
        assert "calibration" in meta and {"ood_sigma_ratio_zeros", "nll"} <= set(res.val)


def test_loss_sequence_does_not_depend_on_the_worker_count(tmp_path):
    runs = [train(_cfg(max_steps=3, eval_every=3, workers=w), tmp_path / f"w{w}", stream=STREAM,
                  cache_root=tmp_path / "c", progress=False) for w in (0, 2)]
    assert runs[0].losses == runs[1].losses and len(runs[0].losses) == 3
    rec = json.loads((tmp_path / "w2" / "log.jsonl").read_text().splitlines()[-1])
    assert rec["frames_seen"] == 6 and rec["cpu_hours"] > 0


def test_pool_training_keeps_the_best_held_out_checkpoint_and_resumes(tmp_path):
    cfg = _cfg(pool_frames=8, epochs=3, max_steps=None, val_fraction=0.0, keep_every=2)
    r = train(cfg, tmp_path / "p", stream=STREAM, cache_root=tmp_path / "c", progress=False)
    assert r.steps == 12 and r.best is not None and len(r.history) == 3
    # keep_every=2: the weights after the 2nd of 3 evaluations (step 8) are kept, and only those
    kept = sorted(p.name for p in (tmp_path / "p" / "checkpoints").iterdir())
    assert kept == ["step0000008.safetensors"]
    assert read_metadata(tmp_path / "p" / "checkpoints" / kept[0])["history"][-1]["step"] == 8
    meta = read_metadata(r.best)
    best = meta["best_val"]["vel_rmse_mps"]
    assert best == min(h["val"]["vel_rmse_mps"] for h in r.history)
    assert "stream" in read_metadata(r.checkpoint)["data"]  # a pool run can be resumed from its folder


def test_pool_written_by_two_processes_equals_the_single_process_pool(tmp_path):
    import numpy as np

    from unrio.model.config import load_model_config
    from unrio.model.data import stream_pool

    mc = load_model_config("tiny")
    sc = STREAM.model_copy(update={"presets": {"iq1m-indoor": 0.5, "iq1m-outdoor": 0.5}})
    one = stream_pool(sc, mc, 10, tmp_path / "a", batch=4, progress=False)
    two = stream_pool(sc, mc, 10, tmp_path / "b", batch=4, progress=False, workers=2)
    assert [e.meta["radar_preset"] for e in one] == [e.meta["radar_preset"] for e in two]
    assert sum(e.n for e in one) == 10
    for a, b in zip(one, two, strict=True):
        assert np.array_equal(a.spectra(), b.spectra()) and np.array_equal(a.labels["v_radar"], b.labels["v_radar"])
        assert np.array_equal(a.labels["frame_index"], np.sort(a.labels["frame_index"]))
