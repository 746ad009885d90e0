"""Issue 15 for ColoRadar: one truncated frame file is flagged invalid and counted while the other frames stay
usable, and no deleted, emptied or cut file of a sequence gives a traceback."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from unrio_dataset_fixtures import write_coloradar_fixture

from unrio.datasets.coloradar import ColoradarTrace
from unrio.datasets.sync import Synchronizer
from unrio.errors import DatasetError, UnrioError


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("colo") / "seq"
    truth = write_coloradar_fixture(root, n_frames=4, lidar_wall_m=None)
    return root, truth


def test_truncated_frame_is_flagged_and_counted(seq, tmp_path):
    src, _ = seq
    root = tmp_path / "seq"
    shutil.copytree(src, root)
    f = root / "single_chip" / "adc_samples" / "data" / "frame_2.bin"
    f.write_bytes(f.read_bytes()[:1000])
    tr = ColoradarTrace(root)
    assert tr.n_frames == 4 and tr.valid.tolist() == [True, True, False, True]
    assert tr.skipped == {"radar_frame_wrong_size": 1}
    np.testing.assert_array_equal(tr.iq(3), ColoradarTrace(src).iq(3))  # intact frames unaffected
    with pytest.raises(DatasetError, match=r"frame_2\.bin: frame 2 truncated"):
        tr.iq(2)
    sync = Synchronizer(tr, skip_invalid=True)
    assert [b.index for b in sync] == [0, 1, 3] and sync.n_invalid == 1
    assert any("radar_frame_wrong_size" in f.message for f in tr.validate() if f.severity == "warn")


def test_no_damaged_file_gives_a_traceback(seq, tmp_path):
    src, _ = seq
    files = [p for p in sorted(src.rglob("*")) if p.is_file() and not p.name.startswith("frame_")]
    files.append(src / "single_chip" / "adc_samples" / "data" / "frame_0.bin")
    n = 0
    for k, p in enumerate(files):
        for fault in ("delete", "empty", "cut"):
            root = tmp_path / f"c{k}{fault}"
            shutil.copytree(src, root)
            q = root / p.relative_to(src)
            if fault == "delete":
                q.unlink()
            elif fault == "empty":
                q.write_bytes(b"")
            else:
                q.write_bytes(q.read_bytes()[: max(q.stat().st_size - 9, 0)])
            try:
                tr = ColoradarTrace(root)
                tr.imu()
                tr.ground_truth()
                tr.validate()
                tr.iq(1)
            except UnrioError as exc:
                assert str(root) in str(exc), (fault, p.name, exc)
            shutil.rmtree(root)
            n += 1
    assert n >= 30  # 11 text/calibration files + one frame file, three faults each


@pytest.mark.parametrize("q", ["0 0 0 0", "0 0 nan 1"])
def test_zero_or_nan_quaternion_in_a_transform_is_a_clear_error(seq, tmp_path, q):
    src, _ = seq
    root = tmp_path / "seq"
    shutil.copytree(src, root)
    (root / "calib" / "transforms" / "base_to_imu.txt").write_text(f"0 0 0\n{q}\n")
    with pytest.raises(DatasetError, match=r"base_to_imu\.txt: line 2 'qx qy qz qw': expected a finite non-zero"):
        ColoradarTrace(root)
