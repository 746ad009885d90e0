"""Issue 15 for ROS bags: damaged bags keep their intact scans (counted), calibration fallbacks are said once
and loudly, and a bad calibration is a clear error. Faults are injected into a tiny written ROS1 bag."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from unrio_dataset_fixtures import write_ros1_bag

pytest.importorskip("rosbags", reason="ROS-bag reading is the optional [rosbag] extra (pip install 'unrio[rosbag]')")

from unrio.datasets.rosbag import RosbagTrace, read_calib_yaml
from unrio.errors import DatasetError

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "rio"
CALIB_KEYS = ("topic_imu: /imu/data\ntopic_radar_scan: /radar/points\ntopic_radar_trigger: /radar/trigger\n"
              "l_b_r_x: 0.1\nl_b_r_y: 0.0\nl_b_r_z: 0.0\nq_b_r_x: 0\nq_b_r_y: 0\nq_b_r_z: 0\nq_b_r_w: 1\n")


@pytest.fixture()
def bag(tmp_path) -> tuple[Path, Path, dict]:
    path = tmp_path / "tiny.bag"
    truth = write_ros1_bag(path)
    calib = tmp_path / "calib.yaml"
    calib.write_text(CALIB_KEYS)
    return path, calib, truth


def corrupt(path: Path, at_fraction: float, n_bytes: int = 300) -> None:
    """Overwrite ``n_bytes`` with 0xFF at a fraction of the file (a damaged copy)."""
    b = bytearray(path.read_bytes())
    k = int(len(b) * at_fraction)
    b[k:k + n_bytes] = b"\xff" * n_bytes
    path.write_bytes(bytes(b))


def cut(path: Path, keep_fraction: float) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep_fraction)])


def test_intact_bag_is_read_through_its_index_without_findings(bag):
    path, calib, truth = bag
    tr = RosbagTrace(path, calib)
    assert tr.n_frames == 30 and tr.meta.extra["clock"] == "header" and tr.skipped == {}
    np.testing.assert_allclose(tr.radar_t_s, truth["t_radar"], atol=1e-6)
    np.testing.assert_allclose(tr.points(3).xyz, truth["scans"][3][:, :3], rtol=1e-6)
    assert [f for f in tr.validate() if f.severity != "info"] == []


def test_bag_missing_its_tail_keeps_intact_scans_and_suggests_reindex(bag, caplog):
    path, calib, truth = bag
    cut(path, 0.6)
    with caplog.at_level(logging.WARNING, logger="unrio"):
        tr = RosbagTrace(path, calib)
    assert 10 <= tr.n_frames < 30
    np.testing.assert_allclose(tr.radar_t_s, truth["t_radar"][: tr.n_frames], atol=1e-6)  # intact prefix
    np.testing.assert_allclose(tr.points(2).xyz, truth["scans"][2][:, :3], rtol=1e-6)
    assert tr.skipped == {"bag_record_cut_off": 1}
    f = [x for x in tr.findings if x.field == "bag"]
    assert len(f) == 1 and f[0].severity == "warn" and "rosbag reindex" in f[0].hint
    assert sum("read the bag sequentially" in r.getMessage() for r in caplog.records) == 1  # said once


def test_bag_corrupted_in_the_middle_skips_the_damaged_chunk(bag):
    path, calib, truth = bag
    corrupt(path, 0.5)
    tr = RosbagTrace(path, calib)
    assert 15 <= tr.n_frames < 30
    assert set(tr.skipped) <= {"bag_chunk_damaged", "bag_message_undecodable", "radar_scan_without_trigger"}
    assert tr.skipped.get("bag_chunk_damaged", 0) + tr.skipped.get("bag_message_undecodable", 0) >= 1
    # every scan that is left is an intact one at its true time
    k = np.searchsorted(truth["t_radar"], tr.radar_t_s - 1e-6)
    np.testing.assert_allclose(tr.radar_t_s, truth["t_radar"][k], atol=1e-6)
    assert any(f.field == "bag" and f.severity == "warn" for f in tr.validate())


def test_bag_with_a_damaged_chunk_header_resumes_at_the_next_chunk(bag):
    path, calib, truth = bag
    data = bytearray(path.read_bytes())
    k = [i for i in range(len(data)) if data.startswith(b"\x04\x00\x00\x00op=\x05", i)][10]  # 11th chunk
    data[k - 40:k + 8] = b"\xff" * 48  # its record header is garbage now
    path.write_bytes(bytes(data))
    tr = RosbagTrace(path, calib)
    assert 25 <= tr.n_frames < 30  # only the scans of that chunk are lost, not everything after it
    assert tr.skipped["bag_chunk_damaged"] == 1
    k = np.searchsorted(truth["t_radar"], tr.radar_t_s - 1e-6)
    np.testing.assert_allclose(tr.radar_t_s, truth["t_radar"][k], atol=1e-6)
    np.testing.assert_allclose(tr.radar_t_s[-1], truth["t_radar"][-1], atol=1e-6)


@pytest.mark.parametrize("damage", ["header", "garbage"])
def test_unreadable_bag_is_a_clear_error(tmp_path, damage):
    path = tmp_path / "bad.bag"
    path.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 3 if damage == "header" else b"not a bag at all")
    with pytest.raises(DatasetError, match=str(path)):
        RosbagTrace(path)


def test_no_calibration_says_what_was_assumed_once(bag, caplog):
    path, _, _ = bag
    with caplog.at_level(logging.WARNING, logger="unrio"):
        tr = RosbagTrace(path)
    warn = {f.field: f for f in tr.validate() if f.severity == "warn"}
    assert "identity" in warn["calibration"].message and "no calibration given" in warn["calibration"].message
    # no trigger topic known and the scans carry stamp 0: the bag clock, said so
    assert tr.meta.extra["clock"] == "bag" and "bag receive clock" in warn["clock"].message
    np.testing.assert_array_equal(tr.T_body_radar, np.eye(4))
    msgs = [r.getMessage() for r in caplog.records]
    assert sum("T_body_radar = identity" in m for m in msgs) == 1
    tr.validate()
    assert sum("T_body_radar = identity" in r.getMessage() for r in caplog.records) == 1  # once per trace


def test_empty_calibration_and_calibration_without_trigger(bag, tmp_path):
    path, _, _ = bag
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing here\n")
    tr = RosbagTrace(path, empty)
    assert "is empty" in next(f for f in tr.findings if f.field == "calibration").message
    no_trig = tmp_path / "no_trigger.yaml"
    no_trig.write_text(CALIB_KEYS.replace("topic_radar_trigger: /radar/trigger\n", ""))
    tr = RosbagTrace(path, no_trig)
    clock = [f for f in tr.findings if f.field == "clock"]
    assert len(clock) == 1 and "has no topic_radar_trigger" in clock[0].message
    assert not any(f.field == "calibration" for f in tr.findings)  # the extrinsic came from the file


@pytest.mark.parametrize("q", ["0, 0, 0, 0", "0, 0, .nan, 1"])
def test_zero_or_nan_quaternion_in_calibration_is_a_clear_error(tmp_path, q):
    qx, qy, qz, qw = (v.strip() for v in q.split(","))
    p = tmp_path / "calib.yaml"
    p.write_text(CALIB_KEYS.replace("q_b_r_x: 0\nq_b_r_y: 0\nq_b_r_z: 0\nq_b_r_w: 1\n",
                                    f"q_b_r_x: {qx}\nq_b_r_y: {qy}\nq_b_r_z: {qz}\nq_b_r_w: {qw}\n"))
    with pytest.raises(DatasetError, match=r"calib\.yaml: fields q_b_r_x.*non-zero quaternion"):
        read_calib_yaml(p)


def test_real_bag_missing_its_tail():
    bag = REAL / "ti_mmwave_rospkg_demo.bag"
    if not bag.is_file():
        pytest.skip(f"{bag} not present (real ti_mmwave_rospkg demo bag, see {REAL / 'SOURCE.md'})")
    full = RosbagTrace(bag, REAL / "calib_ti_mmwave_rospkg_dataset.yaml")
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "cut.bag"
        p.write_bytes(bag.read_bytes()[: int(bag.stat().st_size * 0.9)])
        tr = RosbagTrace(p, REAL / "calib_ti_mmwave_rospkg_dataset.yaml")
        assert 300 <= tr.n_frames < full.n_frames and tr.meta.extra["clock"] == "header"
        np.testing.assert_array_equal(tr.radar_t_s, full.radar_t_s[: tr.n_frames])
        np.testing.assert_array_equal(tr.points(5).xyz, full.points(5).xyz)
