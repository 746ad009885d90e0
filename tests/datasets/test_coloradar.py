"""ColoradarTrace on tiny sequences in the exact ColoRadar layout; writer round trip; sim → ColoRadar."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from unrio_dataset_fixtures import (
    COLORADAR_T_BASE_IMU,
    COLORADAR_T_BASE_LIDAR,
    COLORADAR_T_BASE_RADAR,
    T0,
    imu_signal,
    write_coloradar_fixture,
    write_iq1m_trace,
)

from unrio.datasets.coloradar import ColoradarTrace, convert_sim_to_coloradar, read_coupling
from unrio.datasets.registry import open_trace
from unrio.datasets.roverd.trace import RoverdTrace
from unrio.datasets.sync import Synchronizer
from unrio.errors import DatasetError
from unrio.geometry import bin_directions
from unrio.radar.spectrum import SpectrumConfig, doppler_bins_mps, range_bins_m, spectrum_cube


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    d = tmp_path_factory.mktemp("coloradar") / "12_21_2020_ec_hallways_run0"
    return d, write_coloradar_fixture(d)


def test_layout_and_decoding(seq):
    d, truth = seq
    assert (d / "single_chip/adc_samples/data/frame_0.bin").stat().st_size == 128 * 3 * 4 * 128 * 2 * 2
    tr = open_trace(d)
    assert isinstance(tr, ColoradarTrace) and tr.meta.kind == "coloradar"
    cfg = truth["cfg"]
    assert tr.radar.iq_shape == cfg.iq_shape
    assert tr.radar.range_resolution_m == pytest.approx(cfg.range_resolution_m)
    assert tr.radar.velocity_resolution_mps == pytest.approx(cfg.velocity_resolution_mps)
    np.testing.assert_allclose(tr.radar.antenna.virtual_positions(), cfg.antenna.virtual_positions())
    np.testing.assert_allclose(tr.radar_t_s, truth["t"], atol=1e-6)
    np.testing.assert_allclose(read_coupling(d / "calib/single_chip/coupling_calib.txt"), truth["coupling"],
                               rtol=1e-6, atol=1e-3)
    for i in (0, 3):
        # coupling subtracted: what is left is the target (± int16 quantisation)
        np.testing.assert_allclose(tr.iq(i), truth["clean_iq"][i], atol=1.0)
    raw = ColoradarTrace(d, subtract_coupling=False).iq(0)
    np.testing.assert_allclose(raw, truth["frames"][0], atol=0.75)


def test_spectrum_peak_at_target(seq):
    d, truth = seq
    tr = ColoradarTrace(d)
    r_m, v_mps, az = truth["target"]
    cfg = tr.radar
    cube = spectrum_cube(tr.iq(0), cfg, SpectrumConfig(dc_removal=False, elevation_size=2, azimuth_size=32))
    dd, e, a, r = np.unravel_index(np.argmax(np.abs(cube)), cube.shape)
    assert abs(range_bins_m(cfg)[r] - r_m) <= cfg.range_resolution_m
    assert abs(doppler_bins_mps(cfg)[dd] - v_mps) <= cfg.velocity_resolution_mps
    dirs, _ = bin_directions(2, 32)
    assert abs(dirs[e, a, 1] / np.hypot(dirs[e, a, 0], dirs[e, a, 1]) - np.sin(az)) < 2.5 / 32


def test_calibration_transforms_compose(seq):
    d, _ = seq
    tr = ColoradarTrace(d)
    np.testing.assert_allclose(tr.T_base_radar, COLORADAR_T_BASE_RADAR, atol=1e-8)
    np.testing.assert_allclose(tr.T_body_radar, np.linalg.inv(COLORADAR_T_BASE_IMU) @ COLORADAR_T_BASE_RADAR,
                               atol=1e-8)
    p_radar = np.array([1.0, -2.0, 0.5, 1.0])
    # radar → body (IMU) → base equals radar → base
    np.testing.assert_allclose(COLORADAR_T_BASE_IMU @ (tr.T_body_radar @ p_radar), COLORADAR_T_BASE_RADAR @ p_radar,
                               atol=1e-8)
    np.testing.assert_allclose(COLORADAR_T_BASE_RADAR @ (tr.T_radar_lidar @ p_radar), COLORADAR_T_BASE_LIDAR @ p_radar,
                               atol=1e-8)


def test_imu_and_ground_truth(seq):
    d, truth = seq
    tr = ColoradarTrace(d)
    imu = tr.imu()
    np.testing.assert_allclose(imu.t_s, truth["t_imu"], atol=1e-6)
    acc, gyro = imu_signal(imu.t_s)
    np.testing.assert_allclose(imu.acc, acc, atol=1e-6)
    gt = tr.ground_truth()
    np.testing.assert_array_equal(gt.frame_index, [1, 2])  # GT spans frames 1 … n−2 only
    # truth: base with constant world velocity and yaw rate; radar lever arm adds ω × (R_wb t_br)
    tt = tr.radar_t_s[gt.frame_index] - T0
    R_wb = Rotation.from_euler("z", (truth["yaw_rate"] * tt)[:, None]).as_matrix()
    R_wr = R_wb @ COLORADAR_T_BASE_RADAR[:3, :3]
    np.testing.assert_allclose(gt.R_world_radar, R_wr, atol=1e-6)
    lever_w = R_wb @ COLORADAR_T_BASE_RADAR[:3, 3]
    v_w = truth["v_world"] + np.cross([0, 0, truth["yaw_rate"]], lever_w)
    np.testing.assert_allclose(gt.v_radar, np.einsum("nji,nj->ni", R_wr, v_w), atol=5e-3)
    w_expected = COLORADAR_T_BASE_RADAR[:3, :3].T @ np.array([0, 0, truth["yaw_rate"]])
    np.testing.assert_allclose(gt.w_radar, [w_expected] * 2, atol=1e-6)
    sync = Synchronizer(tr)
    assert [b.gt_status for b in sync] == ["outside_span", "exact", "exact", "outside_span"]


def test_lidar_wall_depth(seq):
    d, _ = seq
    tr = ColoradarTrace(d)
    depth = tr.depth(1, 8, 32)
    assert depth[4, 16] == pytest.approx(4.0, abs=0.02)
    dirs, valid = bin_directions(8, 32)
    e, a = 4, 22
    uy = abs(dirs[e, a, 1]) - 1 / 32
    assert depth[e, a] == pytest.approx(4.0 / np.sqrt(1 - uy**2), rel=0.02)


def test_frame_numbering_from_one(tmp_path):
    truth = write_coloradar_fixture(tmp_path / "s", n_frames=3, first_index=1, coupling=False, lidar_wall_m=None)
    assert (tmp_path / "s/single_chip/adc_samples/data/frame_1.bin").is_file()
    tr = ColoradarTrace(tmp_path / "s")
    assert tr.meta.extra["first_frame_index"] == 1 and tr.n_frames == 3
    np.testing.assert_allclose(tr.iq(2), truth["clean_iq"][2], atol=0.75)
    assert tr.depth(0, 8, 32) is None


def test_truncated_frame_and_missing_calib(tmp_path):
    write_coloradar_fixture(tmp_path / "s", n_frames=3, coupling=False, lidar_wall_m=None)
    f = tmp_path / "s/single_chip/adc_samples/data/frame_1.bin"
    f.write_bytes(f.read_bytes()[:-4])
    tr = ColoradarTrace(tmp_path / "s")
    tr.iq(0)
    with pytest.raises(DatasetError, match=r"frame_1\.bin: frame 1 truncated"):
        tr.iq(1)
    (tmp_path / "s/calib/single_chip/waveform_cfg.txt").unlink()
    with pytest.raises(DatasetError, match="waveform_cfg.txt"):
        ColoradarTrace(tmp_path / "s")
    with pytest.raises(DatasetError, match="single_chip/adc_samples"):
        ColoradarTrace(tmp_path / "s" / "imu")


def test_duplicate_timestamps_and_nan_imu(tmp_path):
    write_coloradar_fixture(tmp_path / "s", n_frames=4, coupling=False, lidar_wall_m=None)
    ts = tmp_path / "s/single_chip/adc_samples/timestamps.txt"
    t = np.loadtxt(ts)
    t[2] = t[1]
    ts.write_text("".join(f"{x:.6f}\n" for x in t))
    imu = tmp_path / "s/imu/imu_data.txt"
    lines = imu.read_text().splitlines()
    lines[5] = "nan " + " ".join(lines[5].split()[1:])
    imu.write_text("\n".join(lines) + "\n")
    tr = ColoradarTrace(tmp_path / "s")
    assert tr.n_frames == 3 and tr.skipped["radar_ts_nonmonotonic"] == 1
    np.testing.assert_array_equal(tr.file_index, [0, 1, 3])
    assert len(tr.imu()) == len(lines) - 1 and tr.skipped["imu_nan"] == 1


def test_convert_sim_to_coloradar(tmp_path):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 0.2).as_matrix()
    T[:3, 3] = [0.1, 0.05, -0.02]
    write_iq1m_trace(tmp_path / "sim", n_frames=5, sim=True, T_body_radar=T, pose_mask=np.ones(5, bool),
                     valid=np.array([1, 1, 0, 1, 1], bool))
    src = RoverdTrace(tmp_path / "sim")
    convert_sim_to_coloradar(tmp_path / "sim", tmp_path / "col")
    tr = ColoradarTrace(tmp_path / "col")
    assert tr.n_frames == 4  # the invalid frame is skipped
    np.testing.assert_allclose(tr.radar_t_s, src.radar_t_s[[0, 1, 3, 4]], atol=1e-6)
    np.testing.assert_array_equal(tr.iq(2), src.iq(3))
    np.testing.assert_allclose(tr.T_body_radar, T, atol=1e-8)
    assert tr.radar.iq_shape == src.radar.iq_shape
    assert tr.radar.velocity_resolution_mps == pytest.approx(src.radar.velocity_resolution_mps)
    g0, g1 = src.ground_truth(), tr.ground_truth()
    np.testing.assert_allclose(g1.p_world_radar, g0.p_world_radar[[0, 1, 3, 4]], atol=1e-6)
    np.testing.assert_allclose(g1.R_world_radar, g0.R_world_radar[[0, 1, 3, 4]], atol=1e-6)
    np.testing.assert_allclose(g1.v_radar, g0.v_radar[[0, 1, 3, 4]], atol=1e-2)
    label = src.sim_labels(3)["depth"]
    _, valid = bin_directions(8, 32)
    seen = valid & (label <= tr.radar.max_range_m)  # invisible bins and beyond-range labels become NaN
    assert seen.sum() > 20
    got = tr.depth(2, 8, 32)
    np.testing.assert_allclose(got[seen], label[seen], rtol=1e-5)
    assert np.isnan(got[~seen]).all()
    np.testing.assert_allclose(tr.imu().acc, src.imu().acc, atol=1e-5)
