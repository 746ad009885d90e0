""""Use your own radar" end to end on a simulated recording written as a DCA1000 capture folder
(``export_capture``: SDK .cfg + adc_data.bin + imu.csv + groundtruth.tum + timestamps.txt): ``unrio doctor``,
``unrio calibrate`` (with an injected IMU time offset) and ``unrio run CAPTURE --imu --board --calib``."""

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from unrio.cli.app import app
from unrio.datasets.dca1000 import Dca1000Trace, export_capture, write_imu_csv
from unrio.datasets.registry import open_trace
from unrio.sim.suites import load_suite, simulate_trace
from unrio.types import ImuSamples


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    cfg = load_suite("indoor-mixed").model_copy(update={"name": "ti-cli", "trajectory_kinds": ("mixed",),
                                                        "dynamic_fraction": 0.0, "speed_scale": 0.6})
    sim = open_trace(simulate_trace(tmp_path_factory.mktemp("sim"), cfg, split="test", index=1, duration_s=6.0))
    out = export_capture(sim, tmp_path_factory.mktemp("cap") / "my_capture")
    (out / "calibration.yaml").unlink()  # a user's first recording: no calibration yet
    imu = sim.imu()
    write_imu_csv(out / "imu.csv", ImuSamples(imu.t_s + 0.060, imu.acc, imu.gyro))  # IMU clock 60 ms ahead
    return sim, out


def test_export_round_trip(capture):
    sim, out = capture
    tr = Dca1000Trace(out, board="awr1843boost")
    assert tr.n_frames == sim.n_frames and tr.radar.iq_shape == sim.radar.iq_shape
    np.testing.assert_array_equal(tr.iq(7), sim.iq(7))
    np.testing.assert_allclose(tr.radar_t_s, sim.radar_t_s, atol=1e-9)
    assert tr.radar.max_velocity_mps == pytest.approx(sim.radar.max_velocity_mps)


def test_doctor_then_calibrate_then_run(capture, tmp_path):
    _, out = capture
    r = CliRunner()
    res = r.invoke(app, ["doctor", str(out), "--board", "awr1843boost", "--no-progress", "--json",
                         str(tmp_path / "doctor.json")])
    line = [x for x in res.output.splitlines() if "time offset" in x][0]
    assert line.startswith("FAIL") and 55 < float(line.split("=")[1].split("ms")[0]) < 65, res.output
    cal = tmp_path / "calib.yaml"
    res = r.invoke(app, ["calibrate", str(out), "--board", "awr1843boost", "-o", str(cal), "--no-progress"])
    assert res.exit_code == 0, res.output
    d = yaml.safe_load(cal.read_text())
    assert d["time_offset_s"] == pytest.approx(0.060, abs=0.005)
    res = r.invoke(app, ["doctor", str(out), "--board", "awr1843boost", "--calib", str(cal), "--no-progress"])
    line = [x for x in res.output.splitlines() if "time offset" in x][0]
    assert line.startswith("PASS"), res.output
    # calibrating again on top of the first calibration refines it: the YAML keeps the total offset
    res = r.invoke(app, ["calibrate", str(out), "--board", "awr1843boost", "--calib", str(cal), "-o",
                         str(tmp_path / "again.yaml"), "--no-progress"])
    assert yaml.safe_load((tmp_path / "again.yaml").read_text())["time_offset_s"] == pytest.approx(0.060, abs=0.005)
    res = r.invoke(app, ["run", str(out), "--imu", str(out / "imu.csv"), "--board", "awr1843boost", "--calib",
                         str(cal), "-m", "pc", "--out", str(tmp_path / "runs"), "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "APE" in res.output
    traj = np.loadtxt(tmp_path / "runs" / "my_capture" / "pc" / "latest" / "trajectory.tum")
    assert traj.shape[0] > 100


def test_board_option_on_a_non_capture_is_an_error(capture):
    sim, _ = capture
    res = CliRunner().invoke(app, ["doctor", str(sim.path), "--board", "awr1843boost", "--no-progress"])
    assert res.exit_code != 0 and "DCA1000 capture folders only" in str(res.exception or res.output)


def test_calib_yaml_on_a_simulated_trace(capture, tmp_path):
    """``unrio calibrate`` prints ``unrio run TRACE --calib YAML`` for a roverd / simulated trace too: the YAML's
    extrinsic becomes the trace's ``T_body_radar`` (it used to fail: the roverd reader takes no ``calib_yaml``)."""
    import json

    from scipy.spatial.transform import Rotation

    from unrio.cli.calibrate import open_user_trace
    from unrio.errors import ConfigError

    sim, _ = capture
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [0.0, 0.0, 0.8], degrees=True).as_matrix()
    T[:3, 3] = [0.05, 0.01, -0.1]
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    cal = tmp_path / "calib.yaml"
    cal.write_text(yaml.safe_dump({"l_b_r_x": 0.05, "l_b_r_y": 0.01, "l_b_r_z": -0.1, "q_b_r_x": float(q[0]),
                                   "q_b_r_y": float(q[1]), "q_b_r_z": float(q[2]), "q_b_r_w": float(q[3]),
                                   "time_offset_s": 0.004}))
    tr = open_user_trace(sim.path, calib=cal)
    np.testing.assert_allclose(tr.T_body_radar, T, atol=1e-12)
    assert not np.allclose(np.asarray(sim.T_body_radar), T)
    np.testing.assert_allclose(tr.radar_t_s, sim.radar_t_s + 0.004, atol=1e-9)  # the YAML's time offset applied
    res = CliRunner().invoke(app, ["run", str(sim.path), "--calib", str(cal), "-m", "pc", "--out",
                                   str(tmp_path / "runs"), "--no-progress"])
    assert res.exit_code == 0, res.output
    got = json.loads((tmp_path / "runs" / sim.path.name / "pc" / "latest" / "config.json").read_text())
    np.testing.assert_allclose(got["trace"]["T_body_radar"], T, atol=1e-12)
    bare = tmp_path / "no_extrinsic.yaml"
    bare.write_text(yaml.safe_dump({"time_offset_s": 0.004}))
    with pytest.raises(ConfigError, match="no_extrinsic.yaml: no radar→IMU extrinsic"):
        open_user_trace(sim.path, calib=bare)
