"""`unrio run BAG --calib YAML` on the real RIO ROS bag: the calibration reaches the reader, and the
point-cloud pose graph and EKF-RIO track a handheld rig at plausible speeds (no ground truth in the bag)."""

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from unrio.cli.app import app

#: real samples live next to the checkout: <repo>/../shared/realdata (read-only)
REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "rio"
BAG, CALIB = REAL / "ti_mmwave_rospkg_demo.bag", REAL / "calib_ti_mmwave_rospkg_dataset.yaml"


def test_run_on_real_bag_with_calibration(tmp_path):
    if not BAG.is_file() or not CALIB.is_file():
        pytest.skip(f"real bag not present: {BAG}")
    res = CliRunner().invoke(app, ["run", str(BAG), "-m", "pc", "-m", "ekf-rio", "--mode", "3d", "--out",
                                   str(tmp_path), "--no-progress", "--calib", str(CALIB)])
    assert res.exit_code == 0, res.output
    for method in ("pc", "ekf-rio"):
        d = np.loadtxt(tmp_path / BAG.stem / method / "latest" / "trajectory.tum")
        assert len(d) == 412  # one pose per radar scan
        speed = np.linalg.norm(np.diff(d[:, 1:4], axis=0), axis=1) / np.diff(d[:, 0])
        assert speed.max() < 3.0  # handheld rig; identity extrinsic (no --calib) reaches 26 m/s with EKF-RIO
