"""RoverdTrace on tiny traces in the exact IQ1M / simulator layouts: values end to end."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from unrio_dataset_fixtures import T0, imu_signal, write_iq1m_trace

from unrio.datasets.registry import open_trace
from unrio.datasets.roverd.lidar import destagger
from unrio.datasets.roverd.radar_config import load_radar_config
from unrio.datasets.roverd.splits import discover_traces, load_split
from unrio.datasets.roverd.trace import IQ1M_T_BODY_RADAR, RoverdTrace
from unrio.errors import DatasetError
from unrio.geometry import bin_directions
from unrio.radar.config import preset
from unrio.radar.iq import decode_iiqq
from unrio.radar.spectrum import SpectrumConfig, doppler_bins_mps, range_bins_m, spectrum_cube


@pytest.fixture(scope="module")
def iq1m(tmp_path_factory):
    root = tmp_path_factory.mktemp("iq1m") / "indoor" / "baker" / "baker.1.fwd"
    truth = write_iq1m_trace(root, n_frames=4, lidar_wall_m=3.0)
    return root, truth


def test_decoded_iq_equals_written(iq1m):
    root, truth = iq1m
    tr = RoverdTrace(root)
    cfg = truth["cfg"]
    assert tr.radar == preset("iq1m-indoor")  # matched from radar.json intrinsics
    assert tr.n_frames == 4 and tr.meta.kind == "iq1m"
    np.testing.assert_array_equal(tr.radar_t_s, truth["t"])
    for i in (0, 3):
        np.testing.assert_array_equal(tr.raw_iq(i), truth["iq_raw"][i])
        np.testing.assert_array_equal(tr.iq(i), decode_iiqq(truth["iq_raw"][i], cfg.iq_shape))
    assert tr.iq(1).dtype == np.complex64 and tr.iq(1).shape == (64, 3, 4, 256)
    np.testing.assert_array_equal(tr.T_body_radar, IQ1M_T_BODY_RADAR)
    assert tr.skipped == {}


def test_spectrum_peak_at_target(iq1m):
    root, truth = iq1m
    tr = RoverdTrace(root)
    cfg = tr.radar
    r_m, v_mps, az = truth["targets"][0]
    cube = spectrum_cube(tr.iq(0), cfg, SpectrumConfig(elevation_size=2, azimuth_size=32))
    d, e, a, r = np.unravel_index(np.argmax(np.abs(cube)), cube.shape)
    assert abs(range_bins_m(cfg)[r] - r_m) <= cfg.range_resolution_m
    assert abs(doppler_bins_mps(cfg)[d] - v_mps) <= cfg.velocity_resolution_mps
    dirs, _ = bin_directions(2, 32)
    assert abs(dirs[e, a, 1] / np.hypot(dirs[e, a, 0], dirs[e, a, 1]) - np.sin(az)) < 2.5 / 32


def test_imu_and_pose_rows_align(iq1m):
    root, truth = iq1m
    tr = RoverdTrace(root)
    imu = tr.imu()
    np.testing.assert_allclose(imu.t_s, truth["t_imu"])
    np.testing.assert_allclose(imu.acc, truth["acc"], atol=1e-5 * np.abs(truth["acc"]).max())
    gt = tr.ground_truth()
    np.testing.assert_array_equal(gt.frame_index, [1, 2])  # mask: all but first and last
    np.testing.assert_allclose(gt.t_s, tr.radar_t_s[gt.frame_index])
    tr_ = truth["traj"]
    np.testing.assert_allclose(gt.p_world_radar, tr_["pos"])
    # v_radar = R_world_radarᵀ v_world
    np.testing.assert_allclose(gt.v_radar, np.einsum("nji,nj->ni", tr_["rot"], tr_["vel"]))
    np.testing.assert_allclose(gt.w_radar, [[0, 0, 0.3]] * 2, atol=1e-9)  # differentiated yaw rate


def test_lidar_wall_depth(iq1m):
    root, truth = iq1m
    tr = RoverdTrace(root)
    E, A = 8, 32
    depth = tr.depth(1, E, A)
    assert depth.shape == (E, A) and depth.dtype == np.float32
    dirs, valid = bin_directions(E, A)
    # wall x = 3 m in the radar frame: the minimum range in a bin is 3 / (largest u_x in the bin)
    for e, a in [(4, 16), (4, 20), (2, 16), (5, 10), (6, 24)]:
        uy = np.clip(np.abs(dirs[e, a, 1]) - 1 / A, 0, None)
        uz = np.clip(np.abs(dirs[e, a, 2]) - 1 / E, 0, None)
        expected = 3.0 / np.sqrt(1 - uy**2 - uz**2)
        assert depth[e, a] == pytest.approx(expected, rel=0.02), (e, a)
    assert depth[4, 16] == pytest.approx(3.0, abs=0.01)
    assert np.isnan(depth[~valid]).all()
    # destaggering matters: rows are rolled by pixel_shift_by_row and inverse undoes it
    info = truth["lidar_info"]
    img = np.arange(info.rows * info.columns).reshape(info.rows, info.columns)
    d = destagger(img, info.pixel_shift_by_row)
    assert d[5, (7 + info.pixel_shift_by_row[5]) % info.columns] == img[5, 7]
    np.testing.assert_array_equal(destagger(d, info.pixel_shift_by_row, inverse=True), img)


def test_sim_trace_labels_and_extrinsic(tmp_path):
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, -0.05]
    truth = write_iq1m_trace(tmp_path / "sim0", n_frames=3, sim=True, cfg=preset("iq1m-bike"), T_body_radar=T)
    tr = open_trace(tmp_path / "sim0")
    assert isinstance(tr, RoverdTrace) and tr.meta.kind == "sim"
    assert tr.radar == preset("iq1m-bike")
    np.testing.assert_allclose(tr.T_body_radar, T)
    lab = tr.sim_labels(2)
    np.testing.assert_allclose(lab["depth"], truth["sim_depth"] + 2)
    np.testing.assert_allclose(lab["doppler"], -truth["sim_depth"] * 0.1 - 2, rtol=1e-6)
    np.testing.assert_allclose(tr.depth(2, 8, 32), truth["sim_depth"] + 2)
    assert tr.depth(0, 16, 64).shape == (16, 64)  # nearest-bin resampled label grid
    gt = tr.ground_truth()
    np.testing.assert_allclose(gt.w_radar, [[0, 0, 0.31]])  # from _sim/w_radar, frame 1


def test_radar_config_sources(tmp_path):
    write_iq1m_trace(tmp_path / "a", n_frames=2, cfg=preset("iq1m-outdoor"))
    assert load_radar_config(tmp_path / "a") == preset("iq1m-outdoor")
    (tmp_path / "a" / "config.yaml").write_text(
        "radar:\n  type: radar\n  args:\n    radar:\n      device: AWR1843\n      frequency: 77.0\n"
        "      idle_time: 120.0\n      adc_start_time: 5.7\n      ramp_end_time: 59.0\n      freq_slope: 33.506\n"
        "      adc_samples: 256\n      sample_rate: 5000\n      frame_length: 64\n      frame_period: 50.0\n")
    assert load_radar_config(tmp_path / "a") == preset("iq1m-outdoor")
    (tmp_path / "a" / "config.yaml").unlink()
    rj = tmp_path / "a" / "radar" / "radar.json"
    rj.write_text(json.dumps({"shape": [64, 3, 4, 256], "range_resolution": 0.05, "doppler_resolution": 0.1}))
    with pytest.raises(DatasetError, match="radar.json.*match no preset"):
        RoverdTrace(tmp_path / "a")


def test_discovery_and_split(tmp_path):
    for rel in ("indoor/baker/baker.1.fwd", "indoor/cic/cic.1.lat", "outdoor/out.a", "bike/point.back"):
        write_iq1m_trace(tmp_path / rel, n_frames=1)
    found = [p.relative_to(tmp_path).as_posix() for p in discover_traces(tmp_path)]
    assert found == ["bike/point.back", "indoor/baker/baker.1.fwd", "indoor/cic/cic.1.lat", "outdoor/out.a"]
    split = tmp_path / "indoor.yaml"
    split.write_text("# @package _global_\ndatamodule:\n  traces:\n    train:\n      indoor:\n"
                     "        baker: [\"baker.1.fwd\"]\n    test:\n      indoor:\n        cic: [\"cic.1.lat\"]\n"
                     "      bike:\n      - point.back\n")
    s = load_split(split, tmp_path)
    assert s["train"] == [tmp_path / "indoor/baker/baker.1.fwd"]
    assert s["test"] == [tmp_path / "indoor/cic/cic.1.lat", tmp_path / "bike/point.back"]
    split.write_text("train:\n  indoor:\n    baker: [baker.9.fwd]\n")
    with pytest.raises(DatasetError, match="baker.9.fwd"):
        load_split(split, tmp_path)


# ---- robustness ---------------------------------------------------------------------------------------
def test_missing_paths_name_what_was_expected(tmp_path):
    with pytest.raises(DatasetError, match="nothere.*radar/meta.json"):
        RoverdTrace(tmp_path / "nothere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="empty/radar"):
        RoverdTrace(tmp_path / "empty")
    write_iq1m_trace(tmp_path / "t", n_frames=2)
    (tmp_path / "t" / "imu" / "avel").unlink()
    tr = RoverdTrace(tmp_path / "t")
    with pytest.raises(DatasetError, match="imu/avel"):
        tr.imu()
    with pytest.raises(DatasetError, match="cannot tell the dataset kind.*single_chip"):
        open_trace(tmp_path / "empty")


def test_nonmonotonic_timestamps_and_nan_imu_are_dropped_and_counted(tmp_path, caplog):
    t = T0 + np.array([0.0, 0.05, 0.05, 0.15, 0.10, 0.20])
    mask = np.array([0, 1, 1, 1, 1, 0], bool)
    write_iq1m_trace(tmp_path / "t", n_frames=6, radar_ts=t, pose_mask=mask,
                     imu_nan_rows=(10, 11, 40), imu_duplicate_rows=(20,))
    with caplog.at_level(logging.WARNING, logger="unrio.datasets"):
        tr = RoverdTrace(tmp_path / "t")
        imu = tr.imu()
        gt = tr.ground_truth()
    assert tr.skipped["radar_ts_nonmonotonic"] == 2
    np.testing.assert_array_equal(tr.raw_index, [0, 1, 3, 5])
    assert np.all(np.diff(tr.radar_t_s) > 0)
    assert tr.skipped["imu_nan"] == 3 and tr.skipped["imu_ts_nonmonotonic"] == 1
    assert np.isfinite(imu.acc).all() and np.all(np.diff(imu.t_s) > 0)
    acc, _ = imu_signal(imu.t_s)
    np.testing.assert_allclose(imu.acc, acc, atol=1e-4)  # rows stay aligned with their timestamps
    # pose rows of raw frames 1 and 3 survive (frames 1, 2 of the trace); raw 2 and 4 were dropped
    np.testing.assert_array_equal(gt.frame_index, [1, 2])
    assert tr.skipped["gt_rows_of_dropped_frames"] == 2
    assert sum("dropped" in r.message for r in caplog.records) >= 3


def test_invalid_frames_exposed(tmp_path):
    write_iq1m_trace(tmp_path / "t", n_frames=4, valid=np.array([1, 0, 1, 1], bool))
    tr = RoverdTrace(tmp_path / "t")
    np.testing.assert_array_equal(tr.valid, [True, False, True, True])
    assert tr.meta.extra["n_invalid_frames"] == 1


def test_iteration_uses_memmap(iq1m):
    root, _ = iq1m
    tr = RoverdTrace(root)
    assert isinstance(tr._iq.array, np.memmap)
    raw = tr.raw_iq(0)
    assert raw.nbytes == 786_432


def test_iteration_memory_is_bounded(tmp_path):
    import tracemalloc

    from unrio.datasets.sync import Synchronizer

    write_iq1m_trace(tmp_path / "long", n_frames=16)
    tr = RoverdTrace(tmp_path / "long")
    tracemalloc.start()
    for b in Synchronizer(tr):
        tr.iq(b.index)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 4 * 786_432 * 2  # a few decoded frames, not the 16-frame trace (25 MB decoded)


def test_reads_what_the_simulator_writes(tmp_path):
    suites = pytest.importorskip("unrio.sim.suites")
    from unrio.datasets.sync import Synchronizer

    path = suites.simulate_trace(tmp_path, "indoor-forward", duration_s=0.3)
    tr = open_trace(path)
    assert isinstance(tr, RoverdTrace) and tr.meta.kind == "sim" and tr.skipped == {}
    assert tr.iq(0).shape == tr.radar.iq_shape
    sim = json.loads((path / "_sim" / "sim.json").read_text())
    np.testing.assert_allclose(tr.T_body_radar, sim["T_body_radar"])
    lab = tr.sim_labels(0)
    assert lab["depth"].shape == tuple(sim["label_grid"]) and lab["doppler"].shape == lab["depth"].shape
    gt = tr.ground_truth()
    np.testing.assert_allclose(gt.v_radar, [tr.sim_labels(int(i))["v_radar"] for i in gt.frame_index], atol=1e-9)
    bundles = list(Synchronizer(tr))
    assert all(b.imu_complete for b in bundles[1:])  # frame 0 may precede the IMU stream (flagged)
