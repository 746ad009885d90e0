"""Stage freezing, checkpoint save/load/resume, transfer to the ColoRadar shape, shipped-weights smoke test."""

import json

import numpy as np
import pytest
import torch
from point_trace import PointTrace

from unrio.model.checkpoint import load_checkpoint, read_metadata
from unrio.model.data import build_cache
from unrio.model.network import UNCERTAINTY_MODULES
from unrio.model.training import load_train_config, train
from unrio.radar.config import preset


def _state(model):
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def _changed(a, b):
    return {k for k in a if not torch.equal(a[k], b[k])}


def _is_unc(name):
    return name.split(".")[0] in UNCERTAINTY_MODULES


def _tc(stage, branch, **kw):
    kw = {"preset": "tiny", "epochs": 1, "batch": 4, "max_steps": 2, "val_fraction": 0.0, "lr": 1e-2, **kw}
    return load_train_config(stage, branch, **kw)


@pytest.fixture(scope="module")
def stage1_ckpt(tmp_path_factory, tiny_entries):
    return train(_tc(1, "velocity"), tmp_path_factory.mktemp("s1"), entries=tiny_entries, progress=False).checkpoint


@pytest.mark.parametrize("branch", ["velocity", "doppler"])
def test_stage2_leaves_uncertainty_and_stage3_only_trains_it(tmp_path, tiny_entries, stage1_ckpt, branch):
    before, _ = load_checkpoint(stage1_ckpt)
    s2 = train(_tc(2, branch), tmp_path / f"s2{branch}", entries=tiny_entries, init=stage1_ckpt, progress=False)
    after2, meta2 = load_checkpoint(s2.checkpoint)
    ch2 = _changed(_state(before), _state(after2))
    assert ch2 and not any(_is_unc(k) for k in ch2)
    assert meta2["stage"] == 2 and meta2["branch"] == branch and "git_revision" in meta2
    s3 = train(_tc(3, branch), tmp_path / f"s3{branch}", entries=tiny_entries, init=s2.checkpoint, progress=False)
    after3, meta3 = load_checkpoint(s3.checkpoint)
    ch3 = _changed(_state(after2), _state(after3))
    assert ch3 and all(_is_unc(k) for k in ch3)
    target = "logvar_head" if branch == "velocity" else "unc_decoder"
    assert all(k.startswith(target) for k in ch3)
    assert "calibration" in meta3 and "constant_sigma_mps" in meta3["calibration"]


def test_checkpoint_roundtrip_and_resume(tmp_path, tiny_entries):
    out = tmp_path / "run"
    cfg = _tc(1, "velocity", epochs=2, max_steps=None, val_fraction=0.2)
    r1 = train(cfg, out, entries=tiny_entries, progress=False)
    model, meta = load_checkpoint(r1.checkpoint)
    assert meta["model"]["name"] == "tiny" and meta["data"]["n_traces"] == 2
    assert json.loads((out / "config.json").read_text())["stage"] == 1
    x = {"spectrum": torch.randn(1, 64, 2, 8, 32, 2)}
    model2, _ = load_checkpoint(r1.checkpoint)
    assert torch.equal(model(x)["depth"], model2(x)["depth"])
    # a 3-epoch run killed after epoch 2, then resumed, equals the uninterrupted run
    cfg3 = _tc(1, "velocity", epochs=3, max_steps=None, val_fraction=0.2)

    def kill(epoch, rec):
        if epoch == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(cfg3, tmp_path / "killed", entries=tiny_entries, progress=False, on_epoch_end=kill)
    r2 = train(cfg3, tmp_path / "killed", entries=tiny_entries, resume=True, progress=False)
    assert r2.steps == r1.steps * 3 // 2 and len(r2.history) == 3
    r3 = train(cfg3, tmp_path / "straight", entries=tiny_entries, progress=False)
    a, _ = load_checkpoint(r2.checkpoint)
    b, _ = load_checkpoint(r3.checkpoint)
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.allclose(va, vb, atol=1e-5), k


def test_transfer_to_coloradar_shape(tmp_path, tiny_entries, stage1_ckpt, tiny_cfg):
    s2 = train(_tc(2, "velocity"), tmp_path / "s2", entries=tiny_entries, init=stage1_ckpt, progress=False)
    col = preset("coloradar")
    ents = [build_cache(PointTrace(tmp_path / "col0", col, n=6, seed=3), tiny_cfg, tmp_path / "cache",
                        progress=False)]
    assert ents[0].geometry.cube_shape == (128, 2, 8, 32)
    r = train(_tc(2, "velocity"), tmp_path / "col", entries=ents, init=s2.checkpoint, progress=False)
    meta = read_metadata(r.checkpoint)
    assert list(meta["radar_presets"]) == ["coloradar"]
    model, _ = load_checkpoint(r.checkpoint)
    out = model({"spectrum": torch.randn(1, 128, 2, 8, 32, 2)})
    assert out["velocity"].shape == (1, 3) and torch.isfinite(out["velocity"]).all()


def test_estimator_on_trained_tiny_checkpoint(tmp_path, tiny_entries, stage1_ckpt, radar):
    from unrio.velocity.network import NetworkVelocityEstimator

    s2 = train(_tc(2, "doppler"), tmp_path / "s2", entries=tiny_entries, init=stage1_ckpt, progress=False)
    s3 = train(_tc(3, "doppler"), tmp_path / "s3", entries=tiny_entries, init=s2.checkpoint, progress=False)
    iq = PointTrace(tmp_path / "x", radar, n=2, seed=9).iq(0)
    for branch in ("doppler", "doppler-unc"):
        est = NetworkVelocityEstimator(branch, weights=s3.checkpoint, radar_cfg=radar)
        m = est(0.0, iq)
        assert m.is_valid() and m.source == f"unrio-{branch}"
    from unrio.errors import ModelError

    with pytest.raises(ModelError, match="coloradar"):
        NetworkVelocityEstimator("doppler", weights=s3.checkpoint, radar_cfg=preset("coloradar"))
    with pytest.raises(ModelError, match="branch"):
        NetworkVelocityEstimator("velocity", weights=s3.checkpoint, radar_cfg=radar)


SHIPPED = [("velocity", "iq1m-indoor"), ("doppler", "iq1m-indoor"), ("doppler-unc", "iq1m-outdoor"),
           ("grt", "iq1m-indoor"), ("velocity", "coloradar"), ("doppler", "coloradar")]


@pytest.mark.parametrize("branch,radar_name", SHIPPED)
def test_shipped_weights_give_finite_pd_measurements(tmp_path, branch, radar_name):
    from unrio.velocity.network import NetworkVelocityEstimator, default_weights

    radar = preset(radar_name)
    try:
        default_weights(branch, radar_name)
    except Exception:
        pytest.skip(f"no shipped weights for {branch} on {radar_name} yet")
    iq = PointTrace(tmp_path / "x", radar, n=1, seed=1, n_targets=20).iq(0)
    est = NetworkVelocityEstimator(branch, radar_cfg=radar)
    m = est(0.05, iq)
    assert m.is_valid(), m
    assert np.all(np.linalg.eigvalsh(m.cov) > 0) and np.isfinite(m.v_radar).all()
