"""Issue 15, Ctrl-C outside the runner's pass: every command exits 130 with one line naming what was
interrupted (Typer alone exits 130 without a word; Click's standalone mode prints "Aborted!" and exits 1)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from unrio.cli import app as app_mod
from unrio.cli.app import main

REPO = Path(__file__).resolve().parents[2]



def cli(argv: list[str], capsys) -> tuple[int, str]:
    with pytest.raises(SystemExit) as e:
        main(argv)
    out = capsys.readouterr()
    return e.value.code, out.out + out.err


def test_sigint_during_simulate_exits_130_naming_it_and_leaves_no_half_trace(tmp_path, sigint_default):
    out = tmp_path / "sim"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO / "src")}
    p = subprocess.Popen([sys.executable, "-m", "unrio.cli.app", "simulate", "indoor-forward", "--traces", "1",
                          "--duration", "60", "--split", "test", "--out", str(out)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=sigint_default)
    split = out / "indoor-forward" / "test"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None and not (split.is_dir() and any(split.iterdir())):
        time.sleep(0.05)
    assert p.poll() is None, "simulate ended before it was interrupted"
    time.sleep(0.5)  # some frames into the trace
    p.send_signal(signal.SIGINT)
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 130, stderr[-2000:]
    lines = [ln for ln in stderr.splitlines() if ln.startswith("interrupted:")]
    assert len(lines) == 1 and "unrio simulate" in lines[0] and "discarded" in lines[0]
    assert "Traceback" not in stderr and "Aborted" not in stderr
    assert not any(split.iterdir())  # the temporary folder is gone, nothing half-written in place


def test_ctrl_c_while_run_opens_a_trace_exits_130_and_says_the_pass_keeps_partial_results(tmp_path, monkeypatch,
                                                                                        capsys):
    def opening(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr("unrio.cli.calibrate.open_user_trace", opening)
    code, text = cli(["run", str(tmp_path), "-m", "gt-velocity", "--out", str(tmp_path / "runs"),
                      "--no-progress"], capsys)
    assert code == 130
    assert "interrupted: unrio run" in text and "partial results" in text
    assert "Traceback" not in text and "Aborted" not in text


def test_ctrl_c_during_evaluate_exits_130(tmp_path, monkeypatch, capsys):
    (tmp_path / "runs").mkdir()

    def evaluating(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr("unrio.eval.report.evaluate_runs", evaluating)
    code, text = cli(["evaluate", str(tmp_path / "runs"), "--no-figures"], capsys)
    assert code == 130, text
    assert "interrupted: unrio evaluate" in text and "Traceback" not in text


def test_every_command_is_wrapped():
    names = [c.name for c in app_mod.app.registered_commands]
    assert set(app_mod.COMMAND_MODULES) <= set(names)
    assert all(getattr(c.callback, "__wrapped__", None) for c in app_mod.app.registered_commands)
