"""Issue 15, the runner/CLI half: every fault below is injected into a tiny generated trace by a helper and must
end in a clear failure, a warning that reaches the user, or a counted rejection — asserted through the exit
code, the status in ``metrics.json`` and the message naming the file or field; never a traceback."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from unrio.cli.app import main
from unrio.datasets.registry import open_trace
from unrio.eval.runs import run_and_evaluate
from unrio.runner.config import RunConfig
from unrio.runner.loop import resolve_mode
from unrio.velocity.sanity import iq_sanity

REPO = Path(__file__).resolve().parents[2]



# ---- fault injectors -----------------------------------------------------------------------------------
def copy_trace(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def empty_imu(root: Path) -> None:
    """0-byte IMU channels (a recording whose IMU never wrote)."""
    for ch in (root / "imu").iterdir():
        if ch.is_file() and ch.name != "meta.json":
            ch.write_bytes(b"")


def garbage_iq(trace, kind: str):
    """Replace every radar frame of an opened trace by garbage of ``kind``."""
    shape = trace.radar.iq_shape
    rng = np.random.default_rng(0)

    def iq(i):
        if kind == "zero":
            return np.zeros(shape, np.complex64)
        if kind == "saturated":
            s = np.where(rng.random(shape) < 0.5, 32767, -32768).astype(np.float32)
            return (s + 1j * s[::-1]).astype(np.complex64)
        return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)).astype(np.complex64) * 300
    trace.iq = iq
    return trace


def cli(argv: list[str], capsys) -> tuple[int, str]:
    """Run ``unrio ARGV`` in-process through the real entry point: (exit code, stdout + stderr)."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    out = capsys.readouterr()
    code = e.value.code if isinstance(e.value.code, int) else (0 if e.value.code is None else 1)
    return code, out.out + out.err


def metrics_of(out: Path, method: str) -> dict:
    (d,) = [p for p in (out).glob(f"*/{method}/*") if p.is_dir() and not p.is_symlink()]
    return json.loads((d / "metrics.json").read_text())


# ---- the input-sanity gate -----------------------------------------------------------------------------
def test_sanity_gate_rejects_garbage_and_passes_real_frames(tiny_path):
    tr = open_trace(tiny_path)
    real = tr.iq(10)
    assert iq_sanity(real)[0] is None
    assert iq_sanity(np.zeros_like(real))[0] == "all_zero"
    assert iq_sanity(garbage_iq(open_trace(tiny_path), "saturated").iq(0))[0] == "clipped"
    assert iq_sanity(garbage_iq(open_trace(tiny_path), "random").iq(0))[0] == "no_structure"
    lim = 0.3 * np.abs(real.real).max()
    clipped = (np.clip(real.real, -lim, lim) + 1j * np.clip(real.imag, -lim, lim)).astype(np.complex64)
    assert iq_sanity(clipped)[0] == "clipped"
    nan = real.copy()
    nan[0, 0, 0, 0] = np.nan
    assert iq_sanity(nan)[0] == "non_finite"


def test_sanity_gate_passes_a_recorded_frame():
    data = REPO / ".." / "shared" / "realdata" / "OpenRadar" / "doppler_example_1.npy"
    if not data.is_file():
        pytest.skip(f"OpenRadar real-data frame not present at {data}")
    raw = np.load(data)

    def signed(u):
        return np.where(u > 32767, u - 65536, u)
    iq = (signed(raw.real) + 1j * signed(raw.imag)).astype(np.complex64).reshape(128, 2, 4, 128)
    reason, stats = iq_sanity(iq)
    assert reason is None and stats["structure_db"] > 15 and stats["clipped_fraction"] < 1e-3


@pytest.mark.parametrize("kind", ["zero", "saturated", "random"])
def test_garbage_radar_is_counted_rejections_and_a_degraded_run(tiny_path, tmp_path, kind):
    tr = garbage_iq(open_trace(tiny_path), kind)
    cfg = RunConfig.model_validate({"methods": ["pc", "unrio-velocity"],
                                    "frontends": {"network": {"weights": "random", "num_threads": 1}}})
    ev = run_and_evaluate(tr, cfg, tmp_path, progress=False)
    reason = {"zero": "input:all_zero", "saturated": "input:clipped", "random": "input:no_structure"}[kind]
    for name in ("pc", "unrio-velocity"):
        met = metrics_of(tmp_path, name)
        assert met["status"] == "degraded", (name, met["status"], met["error"])
        assert reason in met["error"] and "rejected on 80 of 80 frames" in met["error"]
        assert met["rejections"][reason] == 80 and met["n_measurements"] == 0
    assert ev.status("pc") == "degraded"


# ---- trace findings reach the method and the user -----------------------------------------------------
def test_no_usable_imu_fails_every_method_naming_the_channel_and_exits_1(tiny_path, tmp_path, capsys):
    root = copy_trace(tiny_path, tmp_path / "noimu")
    empty_imu(root)
    code, text = cli(["run", str(root), "-m", "gt-velocity", "-m", "pc", "--out", str(tmp_path / "runs"),
                      "--no-progress"], capsys)
    assert code == 1, text
    assert "every method failed" in text and "Traceback" not in text
    for name in ("gt-velocity", "pc"):
        met = metrics_of(tmp_path / "runs", name)
        assert met["status"] == "failed" and "imu" in met["error"] and "no usable IMU" in met["error"]
        assert any(f["severity"] == "error" and f["field"] == "imu" for f in met["trace_findings"])


def scale_f8(path: Path, factor: float) -> None:
    """Rewrite a raw float64 channel as ``x · factor`` (timestamps written in another unit)."""
    (np.fromfile(path, dtype="<f8") * factor).astype("<f8").tofile(path)


def edit_pose_times(root: Path, shift_s: float) -> None:
    """``_radar/pose.npz`` of another recording: the same poses, their times shifted."""
    path = root / "_radar" / "pose.npz"
    with np.load(path) as z:
        d = {k: np.asarray(z[k]) for k in z.files}
    d["t"] = d["t"] + shift_s
    np.savez(path, **d)


@pytest.mark.parametrize("fault, field, words", [
    ("imu_ms", "imu", "look like ms"),
    ("radar_ns", "radar/ts", "look like ns"),
    ("stale_pose", "_radar/pose.npz", "does not match the radar frames"),
])
def test_wrong_units_and_stale_files_fail_with_the_finding(tiny_path, tmp_path, capsys, fault, field, words):
    root = copy_trace(tiny_path, tmp_path / fault)
    if fault == "imu_ms":
        scale_f8(root / "imu" / "ts", 1e3)
    elif fault == "radar_ns":
        scale_f8(root / "radar" / "ts", 1e9)
    else:
        edit_pose_times(root, 0.5)
    code, text = cli(["run", str(root), "-m", "gt-velocity", "--out", str(tmp_path / "runs"), "--no-progress"],
                     capsys)
    assert code == 1 and "Traceback" not in text, text
    met = metrics_of(tmp_path / "runs", "gt-velocity")
    assert met["status"] == "failed" and words in met["error"] and field in met["error"], met["error"]
    assert any(f["field"] == field and f["severity"] == "error" for f in met["trace_findings"])


def imu_dropout(root: Path, t0_rel_s: float, length_s: float) -> None:
    """Remove the IMU samples of ``length_s`` seconds starting ``t0_rel_s`` after the first (a dropout)."""
    t = np.fromfile(root / "imu" / "ts", dtype="<f8")
    keep = ~((t >= t[0] + t0_rel_s) & (t < t[0] + t0_rel_s + length_s))
    t[keep].astype("<f8").tofile(root / "imu" / "ts")
    for ch in ("acc", "avel", "rot"):
        a = np.fromfile(root / "imu" / ch, dtype="<f4").reshape(-1, 3)
        a[keep].astype("<f4").tofile(root / "imu" / ch)


def test_imu_dropout_reaches_the_user_and_metrics(tiny_path, tmp_path, capsys):
    root = copy_trace(tiny_path, tmp_path / "gap")
    imu_dropout(root, 2.5, 0.5)
    code, text = cli(["run", str(root), "-m", "gt-velocity", "--out", str(tmp_path / "runs"), "--no-progress"],
                     capsys)
    assert code == 0 and "Traceback" not in text, text
    assert text.count("interpolated across a dropout") == 1 and "dropout" in text
    met = metrics_of(tmp_path / "runs", "gt-velocity")
    assert any("interpolated across a dropout" in w for w in met["warnings"])
    assert any(f["field"] == "imu" and f["severity"] == "warn" for f in met["trace_findings"])


def test_no_ground_truth_says_so_instead_of_ok_none(tiny_path, tmp_path, capsys, monkeypatch):
    from unrio.datasets.roverd.trace import RoverdTrace

    monkeypatch.setattr(RoverdTrace, "ground_truth", lambda self: None)
    code, text = cli(["run", str(tiny_path), "-m", "gt-velocity", "-m", "pc", "--out", str(tmp_path / "runs"),
                      "--no-progress"], capsys)
    assert "ok: None" not in text and "Traceback" not in text, text
    assert "no ground truth" in text


def test_mode_auto_picks_3d_on_a_non_planar_trace_and_2d_warns(tiny_path):
    tr = open_trace(tiny_path)
    assert resolve_mode(tr, RunConfig())[0].mode == "2d"
    tr.meta.extra["sim"]["planar"] = False
    cfg, notes = resolve_mode(tr, RunConfig())
    assert cfg.mode == "3d" and cfg.backends.pgo.mode == "3d" and notes[0].field == "mode"
    cfg, notes = resolve_mode(tr, RunConfig(mode="2d"))
    assert cfg.mode == "2d" and notes[0].severity == "warn" and "planar: false" in notes[0].message


def test_planarity_from_the_imu_when_the_trace_is_unmarked(tiny_path):
    from unrio.runner.loop import trace_planarity
    from unrio.types import ImuSamples

    tr = open_trace(tiny_path)
    tr.meta.extra["sim"].pop("planar")
    assert trace_planarity(tr)[0] is True
    imu = tr.imu()
    t = imu.t_s
    rocking = imu.gyro.copy()
    rocking[:, 0] += np.radians(20.0) * np.sin(2 * np.pi * 0.5 * (t - t[0]))  # a hand rolling the rig ±20°/s
    tr.imu = lambda: ImuSamples(t, imu.acc, rocking)
    planar, why = trace_planarity(tr)
    assert planar is False and "roll/pitch rate" in why
    assert resolve_mode(tr, RunConfig())[0].mode == "3d"


def test_divergence_beyond_physical_speed_fails_with_the_reason(tiny_path, tmp_path):
    cfg = RunConfig.model_validate({"methods": ["gt-velocity"], "runner": {"max_speed_mps": 0.05}})
    ev = run_and_evaluate(open_trace(tiny_path), cfg, tmp_path, progress=False)
    met = metrics_of(tmp_path, "gt-velocity")
    assert ev.status("gt-velocity") == "failed" and met["status"] == "failed"
    assert "runner.max_speed_mps" in met["error"] and "diverged: speed" in met["error"]


# ---- no tracebacks -------------------------------------------------------------------------------------
def test_unwritable_out_is_refused_before_the_pass(tiny_path, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for argv in (["run", str(tiny_path), "-m", "gt-velocity", "--out", str(blocker)],
                 ["evaluate", str(tmp_path), "--out", str(blocker)],
                 ["spectrum", "--example", "--out", str(blocker / "x.png")]):
        t0 = time.process_time()
        code, text = cli(argv, capsys)
        assert code == 2, (argv, text)
        assert str(blocker) in text and "--out" in text and "Traceback" not in text
        assert time.process_time() - t0 < 30  # refused up front, not after a pass
    assert not any(tmp_path.glob("*/gt-velocity"))


def test_one_bad_trace_does_not_stop_the_batch(tiny_path, tmp_path, capsys):
    bad = copy_trace(tiny_path, tmp_path / "bad")
    (bad / "radar" / "meta.json").write_text("[1, 2]")
    code, text = cli(["run", str(bad), str(tiny_path), "-m", "gt-velocity", "--out", str(tmp_path / "runs"),
                      "--no-progress"], capsys)
    assert code == 0, text
    assert f"{bad}: failed" in text and "meta.json" in text and "1 of 2 trace(s) could not be run" in text
    assert metrics_of(tmp_path / "runs", "gt-velocity")["status"] == "ok"


def test_debug_shows_the_traceback_only_when_asked(tmp_path, capsys, monkeypatch):
    code, text = cli(["evaluate", str(tmp_path / "nowhere")], capsys)
    assert code == 2 and "nowhere" in text and "Traceback" not in text
    code, text = cli(["evaluate", str(tmp_path / "nowhere"), "--debug"], capsys)
    assert code == 2 and "Traceback" in text and "nowhere" in text
    monkeypatch.setenv("UNRIO_DEBUG", "1")
    code, text = cli(["evaluate", str(tmp_path / "nowhere")], capsys)
    assert code == 2 and "Traceback" in text


# ---- evaluate: nothing ranked that should not be ------------------------------------------------------
@pytest.fixture(scope="module")
def two_runs(tiny_path, tmp_path_factory):
    """A full gt-velocity run and a --max-frames rerun of pc in one folder."""
    out = tmp_path_factory.mktemp("runs")
    run_and_evaluate(open_trace(tiny_path), RunConfig.model_validate({"methods": ["gt-velocity"]}), out,
                     progress=False)
    run_and_evaluate(open_trace(tiny_path), RunConfig.model_validate({"methods": ["pc"],
                                                                      "runner": {"max_frames": 60}}),
                     out, progress=False)
    return out


def test_evaluate_flags_partial_short_and_incomplete_runs(two_runs, tmp_path, capsys):
    out = tmp_path / "runs"
    shutil.copytree(two_runs, out, symlinks=True)
    code, text = cli(["evaluate", str(out), "--no-figures"], capsys)
    assert code == 0, text
    row = next(line for line in text.splitlines() if line.startswith("| indoor-forward"))
    assert "partial (60 of 80 frames)" in row and "**" not in row.split("|")[3]  # the partial pc run: not ranked
    assert "(" in row.split("|")[3]  # matched poses shown
    # a 2-pose trajectory: '—', flagged, never best
    (d,) = [p for p in out.glob("*/gt-velocity/*") if not p.is_symlink()]
    met = json.loads((d / "metrics.json").read_text())
    met["2d"]["n_matched"], met["2d"]["ape_rmse_m"] = 2, 0.0
    (d / "metrics.json").write_text(json.dumps(met))
    code, text = cli(["evaluate", str(out), "--no-figures"], capsys)
    row = next(line for line in text.splitlines() if line.startswith("| indoor-forward"))
    assert "too short (2 poses)" in row and "0.000" not in row and "**" not in row
    # metrics.json missing: a failure with the reason, not a blank cell
    (d / "metrics.json").unlink()
    code, text = cli(["evaluate", str(out), "--no-figures"], capsys)
    assert code == 0 and "metrics.json missing" in text


def test_a_killed_run_is_shown_as_incomplete_not_its_older_result(two_runs, tmp_path, tiny_path, capsys):
    from unrio.runner.rundir import RunStream

    out = tmp_path / "runs"
    shutil.copytree(two_runs, out, symlinks=True)
    cfg = RunConfig.model_validate({"methods": ["gt-velocity"]})
    stream = RunStream(out, open_trace(tiny_path), cfg)  # a pass that starts and is killed (never finishes)
    stream.close()
    code, text = cli(["evaluate", str(out), "--no-figures"], capsys)
    assert code == 0 and "has not finished (still running, or killed)" in text


def test_evaluate_recompute_names_a_bad_tum_file(two_runs, tmp_path, capsys):
    out = tmp_path / "runs"
    shutil.copytree(two_runs, out, symlinks=True)
    (d,) = [p for p in out.glob("*/gt-velocity/*") if not p.is_symlink()]
    (d / "trajectory.tum").write_text("1 2 x 4 5 6 7 8\n")
    code, text = cli(["evaluate", str(out), "--recompute", "--no-figures"], capsys)
    assert code == 2 and "trajectory.tum" in text and "Traceback" not in text
    (d / "trajectory.tum").unlink()
    code, text = cli(["evaluate", str(out), "--recompute", "--no-figures"], capsys)
    assert code == 2 and "trajectory.tum: missing" in text


# ---- nothing lost --------------------------------------------------------------------------------------
def test_sigint_writes_what_was_done_and_exits_130(tiny_path, tmp_path, sigint_default):
    out = tmp_path / "runs"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO / "src")}
    p = subprocess.Popen([sys.executable, "-m", "unrio.cli.app", "run", str(tiny_path), "-m", "pc", "-m",
                          "unrio-velocity", "--weights", "random", "--threads", "1", "--out", str(out),
                          "--no-progress"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=sigint_default)
    partial = None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        found = list(out.glob("*/pc/*/measurements.partial.csv"))
        if found and len(found[0].read_text().splitlines()) > 5:
            partial = found[0]
            break
        time.sleep(0.05)
    assert partial is not None, "the run streamed no measurements"
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 130, (stdout, stderr)
    assert "interrupted" in stderr and "Traceback" not in stderr
    met = json.loads((partial.parent / "metrics.json").read_text())
    assert met["status"] == "interrupted" and "of 80 frames" in met["error"]
    assert 5 <= met["n_frames"] < 80
    assert (partial.parent / "measurements.npz").is_file()
