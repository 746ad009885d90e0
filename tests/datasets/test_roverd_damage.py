"""Issue 15, the reader half: damaged, stale and mislabelled roverd traces give a clear error naming the file
and field, a counted skip, or a :class:`Finding` — never a traceback and never a silent wrong answer.

Each fault is injected into a tiny generated trace by one of the helpers below."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from unrio_dataset_fixtures import T0, imu_signal, write_iq1m_trace

from unrio.datasets.registry import open_trace
from unrio.datasets.roverd.channels import ChannelSpec, SensorWriter
from unrio.datasets.roverd.trace import RoverdTrace
from unrio.datasets.roverd.writer import COMPLETE_MARKER, TraceWriter, is_complete
from unrio.datasets.trace import Finding
from unrio.errors import DatasetError, UnrioError
from unrio.radar.config import preset


# ---- fault injectors ----------------------------------------------------------------------------------
def cut(path: Path, n_bytes: int) -> None:
    """Drop the last ``n_bytes`` of a file (a copy or recording cut short)."""
    data = path.read_bytes()
    path.write_bytes(data[: max(len(data) - n_bytes, 0)])


def scale_f8(path: Path, factor: float, offset: float = 0.0) -> None:
    """Rewrite a raw float64 channel as ``x · factor + offset`` (timestamps in another unit / clock)."""
    a = np.fromfile(path, dtype="<f8")
    (a * factor + offset).astype("<f8").tofile(path)


def rewrite_imu(root: Path, t: np.ndarray, acc: np.ndarray | None = None, gyro: np.ndarray | None = None) -> None:
    """Replace the IMU sensor of a trace by samples at ``t`` (default values: the fixture's signal)."""
    a, g = imu_signal(t)
    acc = a if acc is None else acc
    gyro = g if gyro is None else gyro
    spec = {"acc": ChannelSpec(type="f4", shape=(3,)), "avel": ChannelSpec(type="f4", shape=(3,)),
            "rot": ChannelSpec(type="f4", shape=(3,)), "ts": ChannelSpec(type="f8")}
    with SensorWriter(root / "imu", spec) as w:
        for k in range(t.size):
            w.write(acc=acc[k], avel=gyro[k], rot=np.zeros(3), ts=t[k])


def edit_pose(root: Path, **changes) -> None:
    """Rewrite ``_radar/pose.npz`` with some arrays replaced (``t``, ``rot``, ``mask``, …)."""
    path = root / "_radar" / "pose.npz"
    with np.load(path) as z:
        d = {k: np.asarray(z[k]) for k in z.files}
    d.update(changes)
    np.savez(path, **d)


def by_severity(findings: list[Finding], severity: str) -> list[Finding]:
    return [f for f in findings if f.severity == severity]


@pytest.fixture()
def sim_trace(tmp_path) -> Path:
    root = tmp_path / "sim-000"
    write_iq1m_trace(root, n_frames=4, sim=True)
    return root


@pytest.fixture()
def iq1m_trace(tmp_path) -> Path:
    root = tmp_path / "iq1m"
    write_iq1m_trace(root, n_frames=4)
    return root


# ---- clean traces: nothing to report ------------------------------------------------------------------
def test_clean_traces_have_no_warnings(sim_trace, iq1m_trace):
    for root in (sim_trace, iq1m_trace):
        tr = RoverdTrace(root)
        found = tr.check()  # does not raise
        assert by_severity(found, "error") == [] and by_severity(found, "warn") == [], found
    assert is_complete(sim_trace) and not is_complete(iq1m_trace)


def test_finding_severity_is_closed():
    with pytest.raises(ValueError, match="severity"):
        Finding("fatal", "imu/ts", "x")
    assert str(Finding("warn", "imu/ts", "m", "h")) == "warn: m — h"


# ---- completeness marker and atomic writing -----------------------------------------------------------
def test_simulated_trace_without_marker_is_refused(tmp_path):
    root = tmp_path / "sim-incomplete"
    write_iq1m_trace(root, n_frames=4, sim=True, marker=False)
    with pytest.raises(DatasetError, match=r"complete\.json.*--force"):
        open_trace(root)
    tr = RoverdTrace(root, require_complete=False)
    assert tr.n_frames == 4
    assert [f.field for f in by_severity(tr.validate(), "warn")] == [COMPLETE_MARKER.as_posix()]


def test_trace_writer_refuses_existing_and_leaves_it_untouched_on_failure(tmp_path, sim_trace):
    before = {p.relative_to(sim_trace): p.read_bytes() for p in sim_trace.rglob("*") if p.is_file()}
    with pytest.raises(DatasetError, match="already exists.*force"):
        with TraceWriter(sim_trace):
            pass
    with pytest.raises(RuntimeError, match="simulator crashed"):
        with TraceWriter(sim_trace, force=True) as tmp:
            (tmp / "radar").mkdir()
            (tmp / "radar" / "iq").write_bytes(b"new")
            raise RuntimeError("simulator crashed")
    after = {p.relative_to(sim_trace): p.read_bytes() for p in sim_trace.rglob("*") if p.is_file()}
    assert after == before  # old trace intact, nothing mixed in
    assert [p.name for p in sim_trace.parent.iterdir() if p.name.startswith(".")] == []  # no partial folders


def test_trace_writer_force_replaces_whole_trace(tmp_path, sim_trace):
    (sim_trace / "stale-extra-file").write_text("from the old trace")
    write_iq1m_trace(sim_trace, n_frames=2, sim=True)  # the fixture writer uses TraceWriter(force=True)
    assert not (sim_trace / "stale-extra-file").exists()
    assert RoverdTrace(sim_trace).n_frames == 2
    assert json.loads((sim_trace / COMPLETE_MARKER).read_text())["n_frames"] == 2


def test_partial_trace_is_invisible_to_discovery_while_written(tmp_path, sim_trace):
    from unrio.datasets.roverd.splits import discover_traces

    with TraceWriter(tmp_path / "sim-001") as tmp:
        shutil.copytree(sim_trace, tmp, dirs_exist_ok=True)
        (tmp / COMPLETE_MARKER).unlink()
        assert discover_traces(tmp_path) == [sim_trace]  # the half-written one is hidden
    assert discover_traces(tmp_path) == [sim_trace, tmp_path / "sim-001"]
    assert RoverdTrace(tmp_path / "sim-001").n_frames == 4


def test_simulate_trace_refuses_overwrite_without_force(tmp_path):
    from unrio.sim.suites import load_suite, simulate_trace

    cfg = load_suite("indoor-lateral")
    p = simulate_trace(tmp_path, cfg, split="val", index=0, duration_s=0.2)
    assert is_complete(p) and RoverdTrace(p).n_frames >= 1
    with pytest.raises(DatasetError, match="already exists"):
        simulate_trace(tmp_path, cfg, split="val", index=0, duration_s=0.2)
    marker = (p / COMPLETE_MARKER).read_bytes()
    p2 = simulate_trace(tmp_path, cfg, split="val", index=0, duration_s=0.2, force=True)
    assert p2 == p and (p / COMPLETE_MARKER).read_bytes() == marker  # same seed → same trace
    assert [q.name for q in p.parent.iterdir() if q.name.startswith(".")] == []


# ---- clear errors at open ------------------------------------------------------------------------------
def test_zero_length_radar_channel_is_a_clear_error(iq1m_trace):
    (iq1m_trace / "radar" / "iq").write_bytes(b"")
    with pytest.raises(DatasetError, match=r"radar/iq.*no complete frame"):
        RoverdTrace(iq1m_trace)


@pytest.mark.parametrize("content, match", [
    ([{"iq": 1}], "expected a JSON object"),
    ({"iq": [1, 2]}, "channel 'iq': expected an object"),
    ({"iq": {"type": "not-a-dtype", "shape": [2]}, "ts": {"type": "f8"}}, "channel 'iq'"),
    ({"iq": {"type": "i2", "shape": [-1]}, "ts": {"type": "f8"}}, "field 'shape'"),
    ("{not json", "expected JSON"),
])
def test_malformed_radar_meta_json_names_file_and_field(iq1m_trace, content, match):
    meta = iq1m_trace / "radar" / "meta.json"
    meta.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(DatasetError, match=match) as e:
        RoverdTrace(iq1m_trace)
    assert "radar/meta.json" in str(e.value)


def test_nan_in_ground_truth_rotation_fails_at_open(iq1m_trace):
    with np.load(iq1m_trace / "_radar" / "pose.npz") as z:
        rot = np.asarray(z["rot"]).copy()
    rot[1, 0, 0] = np.nan
    edit_pose(iq1m_trace, rot=rot)
    with pytest.raises(DatasetError, match=r"pose\.npz: field 'rot'.*row 1"):
        RoverdTrace(iq1m_trace)


@pytest.mark.parametrize("value", ["abc", [[1, 2]], [[float("nan")] * 4] * 4, (2 * np.eye(4)).tolist()])
def test_bad_extrinsic_in_sim_json_names_the_field(sim_trace, value):
    p = sim_trace / "_sim" / "sim.json"
    meta = json.loads(p.read_text())
    meta["T_body_radar"] = value
    p.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"sim\.json: field 'T_body_radar'"):
        RoverdTrace(sim_trace)


def _faults(root: Path):
    for p in sorted(root.rglob("*")):
        if p.is_file():
            yield "delete", p
            yield "empty", p
            yield "cut", p


def test_no_damaged_file_gives_a_traceback(tmp_path):
    """Every file of a simulated trace deleted, emptied or cut: opening, reading a frame, the IMU, the
    ground truth and validate() either work or raise an UnrioError naming a path inside the trace."""
    src = tmp_path / "src"
    write_iq1m_trace(src, n_frames=3, sim=True, lidar_wall_m=3.0)
    n_cases = 0
    for k, (fault, p) in enumerate(_faults(src)):
        root = tmp_path / f"case{k}"
        shutil.copytree(src, root)
        q = root / p.relative_to(src)
        if fault == "delete":
            q.unlink()
        elif fault == "empty":
            q.write_bytes(b"")
        else:
            cut(q, 7)
        try:
            tr = RoverdTrace(root)
            tr.iq(0)
            tr.imu()
            tr.ground_truth()
            tr.sim_labels(0)
            tr.depth(0, 8, 32)
            tr.validate()
        except UnrioError as exc:
            assert str(root) in str(exc), (fault, p.name, exc)
        n_cases += 1
        shutil.rmtree(root)
    assert n_cases >= 60


# ---- one bad record: the intact frames stay usable ----------------------------------------------------
def test_radar_iq_cut_mid_frame_keeps_intact_frames(tmp_path):
    root = tmp_path / "t"
    truth = write_iq1m_trace(root, n_frames=4, sim=True)
    cut(root / "radar" / "iq", 1000)
    tr = RoverdTrace(root)
    assert tr.n_frames == 3 and tr.skipped == {"radar_frame_cut_short": 1}
    np.testing.assert_array_equal(tr.raw_iq(2), truth["iq_raw"][2])
    warns = by_severity(tr.validate(), "warn")
    assert any(f.field == "radar/iq" and "radar_frame_cut_short" in f.message for f in warns), warns
    assert any(f.field == COMPLETE_MARKER.as_posix() and "radar/iq" in f.message for f in warns), warns
    assert by_severity(tr.validate(), "error") == []


def test_lidar_lzmaf_channel_cut_mid_frame_keeps_intact_frames(tmp_path):
    root = tmp_path / "t"
    write_iq1m_trace(root, n_frames=4, lidar_wall_m=3.0)  # 2 LiDAR scans (10 Hz) over the 4 radar frames
    full = RoverdTrace(root).lidar_points_radar(0)
    cut(root / "lidar" / "rng", 50)
    tr = RoverdTrace(root)
    np.testing.assert_array_equal(tr.lidar_points_radar(0), full)
    assert tr.skipped == {"lidar_frame_cut_short": 1}


def test_imu_cut_mid_sample_is_counted(iq1m_trace):
    cut(iq1m_trace / "imu" / "acc", 5)
    tr = RoverdTrace(iq1m_trace)
    n = len(tr.imu())
    assert tr.skipped == {"imu_sample_cut_short": 1} and n > 10


# ---- wrong units and stale files ----------------------------------------------------------------------
def test_imu_timestamps_in_ms_are_detected(iq1m_trace):
    scale_f8(iq1m_trace / "imu" / "ts", 1e3)
    errors = by_severity(RoverdTrace(iq1m_trace).validate(), "error")
    assert any(f.field == "imu" and "look like ms" in f.message for f in errors), errors
    with pytest.raises(DatasetError, match="IMU timestamps look like ms"):
        RoverdTrace(iq1m_trace).check()


def test_radar_timestamps_in_ns_are_detected(iq1m_trace):
    scale_f8(iq1m_trace / "radar" / "ts", 1e9)
    errors = by_severity(RoverdTrace(iq1m_trace).validate(), "error")
    assert any(f.field == "radar/ts" and "look like ns" in f.message for f in errors), errors


def test_imu_dropout_is_reported(iq1m_trace):
    t = np.arange(T0 - 3.0, T0 + 3.0, 0.01)
    t = t[(t < T0 - 2.8) | (t > T0 - 0.3)]  # a 2.5 s hole before the radar frames
    rewrite_imu(iq1m_trace, t)
    warns = by_severity(RoverdTrace(iq1m_trace).validate(), "warn")
    gap = [f for f in warns if "dropout" in f.message]
    assert len(gap) == 1 and gap[0].field == "imu" and "longest 2.51 s" in gap[0].message, warns


def test_nan_imu_rows_are_counted_and_reported(tmp_path):
    root = tmp_path / "t"
    write_iq1m_trace(root, n_frames=4, imu_nan_rows=(3, 7))
    tr = RoverdTrace(root)
    tr.imu()
    assert tr.skipped["imu_nan"] == 2
    assert any("imu_nan" in f.message and f.field == "imu" for f in by_severity(tr.validate(), "warn"))


@pytest.mark.parametrize("fault", ["empty", "all_nan"])
def test_no_usable_imu_is_an_error_naming_the_channel(iq1m_trace, fault):
    if fault == "empty":
        for ch in ("acc", "avel", "rot", "ts"):
            (iq1m_trace / "imu" / ch).write_bytes(b"")
    else:
        t = np.fromfile(iq1m_trace / "imu" / "ts", dtype="<f8")
        rewrite_imu(iq1m_trace, t, acc=np.full((t.size, 3), np.nan))
    tr = RoverdTrace(iq1m_trace)
    with pytest.raises(DatasetError, match=r"imu: no usable IMU"):
        tr.check()
    assert [f.field for f in by_severity(tr.validate(), "error")] == ["imu"]


def test_accelerations_in_g_are_detected(iq1m_trace):
    t = np.fromfile(iq1m_trace / "imu" / "ts", dtype="<f8")
    acc, _ = imu_signal(t)
    rewrite_imu(iq1m_trace, t, acc=acc / 9.80665)
    assert any("g units" in f.message for f in by_severity(RoverdTrace(iq1m_trace).validate(), "error"))


def test_stale_pose_npz_is_detected(iq1m_trace):
    with np.load(iq1m_trace / "_radar" / "pose.npz") as z:
        t = np.asarray(z["t"])
    edit_pose(iq1m_trace, t=t + 0.5)  # poses of another recording of the same length
    errors = by_severity(RoverdTrace(iq1m_trace).validate(), "error")
    assert any(f.field == "_radar/pose.npz" and "does not match the radar frames" in f.message for f in errors)


def test_pose_mask_of_another_length_is_reported(iq1m_trace):
    with np.load(iq1m_trace / "_radar" / "pose.npz") as z:
        mask = np.asarray(z["mask"])
    edit_pose(iq1m_trace, mask=np.concatenate([mask, np.zeros(5, bool)]))
    warns = by_severity(RoverdTrace(iq1m_trace).validate(), "warn")
    assert any(f.field == "_radar/pose.npz:mask" for f in warns), warns


def test_radar_config_start_frequency_disagreeing_with_data(sim_trace, iq1m_trace):
    wrong = preset("iq1m-indoor").model_copy(update={"start_frequency_hz": 76.0e9, "name": "wrong"})
    errors = by_severity(RoverdTrace(sim_trace, radar=wrong).validate(), "error")
    fields = {f.field for f in errors}
    assert {"radar/radar.json:config", "_sim/sim.json:radar_preset"} <= fields, errors
    assert all("start_frequency_hz" in f.message for f in errors if f.field in fields)
    # a real IQ1M trace records only Δr / Δv: Δv ∝ λ exposes a start frequency in another band
    wrong = wrong.model_copy(update={"start_frequency_hz": 60.0e9})
    errors = by_severity(RoverdTrace(iq1m_trace, radar=wrong).validate(), "error")
    assert [f.field for f in errors] == ["radar/radar.json"], errors


# ---- opening ------------------------------------------------------------------------------------------
def test_options_that_do_not_apply_are_a_clear_error(iq1m_trace):
    from unrio.errors import ConfigError

    with pytest.raises(ConfigError, match=r"\['calib_yaml'\] do not apply to a roverd trace"):
        open_trace(iq1m_trace, calib_yaml="calib.yaml")


def test_ros1_bag_without_suffix_is_recognised(tmp_path):
    from unrio.datasets.registry import guess_kind

    p = tmp_path / "recording"
    p.write_bytes(b"#ROSBAG V2.0\n")
    assert guess_kind(p) == "rosbag"


def test_interpolation_tolerates_duplicate_pose_times():
    from scipy.spatial.transform import Rotation

    from unrio.datasets.sync import interpolate_poses

    t = np.array([0.0, 1.0, 1.0, 2.0])
    R = Rotation.from_euler("z", [[0.0], [0.1], [0.1], [0.2]]).as_matrix()
    vals, inside = interpolate_poses(t, np.zeros((4, 3)), R, np.array([0.5, 1.5]))
    assert inside.all()
    np.testing.assert_allclose(Rotation.from_matrix(vals["R_world_radar"]).as_euler("xyz")[:, 2], [0.05, 0.15])


def test_cli_simulate_refuses_existing_traces_without_force(tmp_path):
    from typer.testing import CliRunner

    from unrio.cli.app import app

    args = ["simulate", "indoor-lateral", "--out", str(tmp_path), "--traces", "1", "--duration", "0.2",
            "--split", "val"]
    assert CliRunner().invoke(app, args).exit_code == 0
    r = CliRunner().invoke(app, args)
    assert r.exit_code != 0 and isinstance(r.exception, DatasetError) and "--force" in str(r.exception)
    r = CliRunner().invoke(app, [*args, "--force"])
    assert r.exit_code == 0, r.output
    assert is_complete(tmp_path / "indoor-lateral" / "val" / "indoor-lateral-val-000")


def test_synchronizer_flags_frames_bridging_an_imu_dropout(tmp_path):
    from unrio.datasets.sync import Synchronizer

    root = tmp_path / "t"
    write_iq1m_trace(root, n_frames=20)  # 1 s of radar at 20 Hz, IMU at 100 Hz
    t = np.arange(T0 - 0.3, T0 + 1.3, 0.01)
    rewrite_imu(root, t[(t < T0 + 0.3) | (t > T0 + 0.6)])  # a 0.3 s hole under frames 6…12
    sync = Synchronizer(RoverdTrace(root))
    gaps = [b.index for b in sync if b.imu_gap_s > sync.imu_gap_threshold_s]
    assert gaps == list(range(6, 14)) and sync.n_imu_gaps == 8  # every frame whose IMU is bridged across it
    assert sync.imu_gap_threshold_s == pytest.approx(0.2)
