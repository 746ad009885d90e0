"""RosbagTrace: the real ti_mmwave_rospkg ROS1 bag (SOURCE.md figures) and a written ROS2 fixture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from unrio_dataset_fixtures import write_ros2_bag

from unrio.datasets.registry import guess_kind, open_trace
from unrio.datasets.rosbag import RosbagTrace, read_calib_yaml
from unrio.datasets.sync import Synchronizer
from unrio.errors import DatasetError

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "rio"
BAG = REAL / "ti_mmwave_rospkg_demo.bag"
CALIB = REAL / "calib_ti_mmwave_rospkg_dataset.yaml"


@pytest.fixture(scope="module")
def real():
    if not BAG.is_file():
        pytest.skip(f"{BAG} not present (real ti_mmwave_rospkg demo bag, see {REAL / 'SOURCE.md'})")
    return open_trace(BAG, calib_yaml=CALIB)


def test_real_bag_matches_source_md(real):
    tr = real
    assert isinstance(tr, RosbagTrace) and tr.radar is None and not tr.has_iq
    assert tr.meta.extra["format"] == "ros1" and tr.meta.extra["clock"] == "header"
    assert tr.n_frames == 412 and tr.meta.extra["scan_stamps_from_trigger"] == 412  # header stamps are 0
    dt = np.diff(tr.radar_t_s)
    assert np.all(dt > 0) and 1 / np.median(dt) == pytest.approx(10.0, rel=0.05)
    assert tr.radar_t_s[-1] - tr.radar_t_s[0] == pytest.approx(40.3, abs=0.3)
    counts = np.array([len(tr.points(i).xyz) for i in range(tr.n_frames)])
    assert 35 <= counts.mean() <= 50  # "about 41 points per scan"
    imu = tr.imu()
    assert len(imu) == 8270
    assert (len(imu) - 1) / (imu.t_s[-1] - imu.t_s[0]) == pytest.approx(205, rel=0.03)
    p = tr.points(0)
    assert p.xyz.shape[1] == 3 and np.isfinite(p.doppler).all() and p.snr.shape == p.doppler.shape
    assert tr.skipped == {}


def test_real_bag_scans_ordered_against_imu(real):
    tr = real
    imu = tr.imu()
    # same clock: every scan lies inside the IMU stream, and the IMU brackets each scan closely
    assert imu.t_s[0] < tr.radar_t_s[0] and tr.radar_t_s[-1] < imu.t_s[-1]
    bundles = list(Synchronizer(tr))
    assert all(b.imu_complete for b in bundles[1:])
    n = np.array([len(b.imu) - 2 for b in bundles[1:]])  # recorded samples strictly inside each scan interval
    assert np.all(n >= 15) and np.all(n <= 25)  # ≈ 205 Hz × 0.098 s
    assert sum(len(b.imu) - 2 for b in bundles) <= len(imu)


def test_real_calibration_yaml():
    if not CALIB.is_file():
        pytest.skip(f"{CALIB} not present")
    c = read_calib_yaml(CALIB)
    assert c["topic_radar_scan"] == "/ti_mmwave/radar_scan_pcl"
    T = c["T_body_radar"]
    np.testing.assert_allclose(T[:3, 3], [0.03, 0.03, -0.06])
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    q_ref = np.array([0.923218461092, 0.375992995522, -0.0267831268675, -0.0746967504749])
    assert abs(abs(q @ q_ref) - 1) < 1e-9
    assert c["radar_frame_ms"] == 18.5


@pytest.mark.parametrize("zero_stamps", [False, True])
def test_ros2_bag_fixture(tmp_path, zero_stamps):
    bag = tmp_path / "bag2"
    truth = write_ros2_bag(bag, zero_stamps=zero_stamps, doppler_field="doppler" if zero_stamps else "velocity")
    assert guess_kind(bag) == "rosbag"
    tr = open_trace(bag, trigger_topic="/radar/trigger" if zero_stamps else None)
    assert tr.meta.extra["format"] == "ros2" and tr.meta.extra["clock"] == "header"
    assert tr.n_frames == 5
    np.testing.assert_allclose(tr.radar_t_s, truth["t_radar"], atol=1e-6)
    for i in (0, 4):
        p = tr.points(i)
        np.testing.assert_allclose(p.xyz, truth["scans"][i][:, :3], rtol=1e-6)
        np.testing.assert_allclose(p.snr, truth["scans"][i][:, 3], rtol=1e-6)
        np.testing.assert_allclose(p.doppler, truth["scans"][i][:, 4], rtol=1e-6)
    imu = tr.imu()
    np.testing.assert_allclose(imu.t_s, truth["t_imu"], atol=1e-6)
    np.testing.assert_allclose(imu.gyro, truth["gyro"], atol=1e-9)


def test_bag_errors(tmp_path):
    with pytest.raises(DatasetError, match="nothere.bag: ROS bag not found"):
        RosbagTrace(tmp_path / "nothere.bag")
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"not a bag")
    with pytest.raises(DatasetError, match="bad.bag: cannot open"):
        open_trace(bad)
    bag = tmp_path / "b2"
    write_ros2_bag(bag, n_scans=2)
    with pytest.raises(DatasetError, match="radar scan topic '/nope' not in bag"):
        RosbagTrace(bag, radar_topic="/nope")


def test_rio_calibration_radar_frame_is_rotated_into_the_point_frame():
    """RIO/REVE calibrations describe a radar frame −90° in yaw from the TI driver's points (x forward):
    the reader right-composes R_z(+90°) unless told the YAML is in the point frame."""
    if not BAG.is_file() or not CALIB.is_file():
        pytest.skip(f"real bag not present: {BAG}")
    raw = read_calib_yaml(CALIB)["T_body_radar"]
    reve = RosbagTrace(BAG, CALIB).T_body_radar
    pts = RosbagTrace(BAG, CALIB, calib_radar_frame="points").T_body_radar
    np.testing.assert_allclose(pts, raw)
    np.testing.assert_allclose(reve[:3, :3], raw[:3, :3] @ Rotation.from_euler("z", 90.0, degrees=True).as_matrix(),
                               atol=1e-12)
    np.testing.assert_allclose(reve[:3, 3], raw[:3, 3])
    with pytest.raises(DatasetError, match="calib_radar_frame"):
        RosbagTrace(BAG, CALIB, calib_radar_frame="flu")
