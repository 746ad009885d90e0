"""``unrio --version`` and ``unrio spectrum`` through Typer's CliRunner."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from unrio.cli.app import app
from unrio.radar.config import preset
from unrio.radar.iq import encode_coloradar, encode_iiqq
from unrio.radar.synth import example_targets, point_targets_iq

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


def _text(result):
    out = result.output
    try:
        out += result.stderr
    except (ValueError, AttributeError):
        pass
    return out


def _is_png(path):
    return path.is_file() and path.read_bytes()[:8] == PNG_MAGIC


def test_version_reports_torch_gtsam_numpy(runner):
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    for name in ("unrio", "torch", "gtsam", "numpy"):
        assert name in result.output
    assert np.__version__ in result.output


def test_spectrum_complex_npy_writes_png(runner, tmp_path):
    cfg = preset("iq1m-indoor")
    frame = tmp_path / "frame.npy"
    np.save(frame, point_targets_iq(cfg, example_targets(cfg), noise_std=1.0))
    out = tmp_path / "x.png"
    result = runner.invoke(app, ["spectrum", str(frame), "--out", str(out)])
    assert result.exit_code == 0, _text(result)
    assert _is_png(out) and "wrote" in result.output


def test_spectrum_int16_iiqq_npy_and_coloradar_bin(runner, tmp_path):
    cfg = preset("iq1m-outdoor")
    iq = point_targets_iq(cfg, example_targets(cfg), noise_std=2.0)
    raw = tmp_path / "raw.npy"
    np.save(raw, encode_iiqq(iq))                                           # int16 [64, 3, 4, 512]
    result = runner.invoke(app, ["spectrum", str(raw), "--preset", "iq1m-outdoor", "--out",
                                 str(tmp_path / "a.png")])
    assert result.exit_code == 0, _text(result)
    assert _is_png(tmp_path / "a.png")
    cc = preset("coloradar")
    binf = tmp_path / "frame_0.bin"
    binf.write_bytes(encode_coloradar(point_targets_iq(cc, example_targets(cc), noise_std=2.0)).tobytes())
    result = runner.invoke(app, ["spectrum", str(binf), "--preset", "coloradar", "--out", str(tmp_path / "b.png")])
    assert result.exit_code == 0, _text(result)
    assert _is_png(tmp_path / "b.png")


def test_spectrum_example(runner, tmp_path):
    out = tmp_path / "ex.png"
    result = runner.invoke(app, ["spectrum", "--example", "--out", str(out)])
    assert result.exit_code == 0, _text(result)
    assert _is_png(out)


def test_spectrum_missing_file_is_a_clear_error(runner, tmp_path):
    missing = tmp_path / "nope.npy"
    result = runner.invoke(app, ["spectrum", str(missing), "--out", str(tmp_path / "x.png")])
    assert result.exit_code != 0
    assert str(missing) in _text(result) and "not found" in _text(result)
    assert not (tmp_path / "x.png").exists()


def test_spectrum_wrong_shape_names_expected_shape(runner, tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((64, 3, 4, 100), np.complex64))
    result = runner.invoke(app, ["spectrum", str(bad), "--out", str(tmp_path / "x.png")])
    assert result.exit_code != 0
    assert "64, 3, 4, 256" in _text(result) and str(bad) in _text(result)


def _trace_writer():
    """The datasets tests' tiny-trace writer (another suite's helper; skip if it is not there)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "datasets" / "fixtures.py"
    if not path.is_file():
        pytest.skip(f"trace fixture writer not present at {path}")
    spec = importlib.util.spec_from_file_location("unrio_spectrum_cli_trace_fixtures", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.write_iq1m_trace


def test_spectrum_trace_folder_with_frame(runner, tmp_path):
    pytest.importorskip("unrio.datasets.registry")
    trace = tmp_path / "trace"
    _trace_writer()(trace, n_frames=3)
    out = tmp_path / "t.png"
    result = runner.invoke(app, ["spectrum", str(trace), "--frame", "1", "--out", str(out)])
    assert result.exit_code == 0, _text(result)
    assert _is_png(out) and "frame 1" in result.output
    result = runner.invoke(app, ["spectrum", str(trace), "--frame", "7", "--out", str(tmp_path / "u.png")])
    assert result.exit_code != 0 and "--frame" in _text(result)
