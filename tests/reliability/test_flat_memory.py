"""Issue 15, flat memory over a long pass: the runner's per-frame tables keep a bounded number of rows on the
heap and move the rest to a temporary file; the evaluation reads them back and gets the same answer."""

from __future__ import annotations

import numpy as np
import pytest

import unrio.runner.loop as loop
from unrio.datasets.registry import open_trace
from unrio.odometry.ekf_rio import NIS_HISTORY, EkfRio
from unrio.runner.config import RunConfig
from unrio.runner.loop import MeasurementRows, Rows
from unrio.velocity.measurement import Rejection, VelocityMeasurement


def test_rows_spill_to_a_file_and_read_back():
    r = Rows(3, chunk=8)
    rows = np.arange(300, dtype=float).reshape(100, 3)
    for row in rows:
        r.append(row)
        assert np.array_equal(r.last, row)
    assert r.spilled and len(r) == 100 and len(r._buf) == 8  # the heap holds one chunk
    a = r.array
    assert isinstance(a, np.memmap) and np.array_equal(a, rows)
    r.append([1.0, 2.0, 3.0])  # appending after a read goes on
    assert np.array_equal(r.array[-1], [1, 2, 3]) and len(r.array) == 101


def test_measurement_reasons_are_bounded():
    m = MeasurementRows(chunk=16)
    n = MeasurementRows.MAX_REASONS + 300
    for i in range(n):
        m.append(Rejection(float(i), f"input:noise_floor_high: frame {i}: noise floor -10.0 dBFS", "pc"))
    m.append(VelocityMeasurement(0.0, np.ones(3), np.eye(3), "pc"))
    m.append(None)
    assert len(m._reasons) <= MeasurementRows.MAX_REASONS + 1  # + the key
    log = m.log(np.arange(n + 2, dtype=float))
    assert log.reason[5].endswith("frame 5: noise floor -10.0 dBFS")  # early ones keep their detail
    assert log.reason[n - 1] == "input:noise_floor_high"  # later ones their key
    assert log.valid[n] and not log.valid[n + 1] and log.reason[n + 1] == "none"
    assert len(m.rejection_reasons()) == n


def test_a_pass_spilling_every_16_rows_gives_the_same_result(tiny_path, monkeypatch):
    cfg = RunConfig.model_validate({"methods": ["gt-velocity", "ekf-rio"], "mode": "2d"})
    ref = loop.run_trace(open_trace(tiny_path), cfg, progress=False)
    monkeypatch.setattr(loop, "ROWS_IN_MEMORY", 16)
    small = loop.run_trace(open_trace(tiny_path), cfg, progress=False)
    assert np.array_equal(ref.t_s, small.t_s) and np.array_equal(ref.v_gt, small.v_gt, equal_nan=True)
    for name, a in ref.methods.items():
        b = small.methods[name]
        assert a.status == b.status and len(a.trajectory.t_s) > 16
        np.testing.assert_allclose(a.trajectory.p, b.trajectory.p, atol=1e-9)
        assert np.array_equal(a.measurements.v_radar, b.measurements.v_radar, equal_nan=True)
        assert list(a.measurements.reason) == list(b.measurements.reason)
        assert a.timings["backend"]["n"] == b.timings["backend"]["n"]


def test_ekf_nis_history_is_bounded():
    ekf = EkfRio()
    ekf.initialize(0.0)
    for _ in range(NIS_HISTORY + 100):
        ekf.update(VelocityMeasurement(0.0, np.zeros(3), np.eye(3) * 0.01, "t"))
    assert len(ekf.nis) == NIS_HISTORY and ekf.nis_stats.n == NIS_HISTORY + 100
    assert ekf.counters.n_nis == NIS_HISTORY + 100 and ekf.counters.nis_mean == pytest.approx(ekf.nis_stats.mean)


def test_the_pass_trims_the_c_heap_every_n_frames(tiny_path, monkeypatch):
    calls = []
    monkeypatch.setattr(loop, "trim_heap", lambda: calls.append(1) or True)
    cfg = RunConfig.model_validate({"methods": ["gt-velocity"], "mode": "2d", "runner": {"trim_heap_every": 10}})
    run = loop.run_trace(open_trace(tiny_path), cfg, progress=False)
    assert len(calls) == len(run.t_s) // 10 > 0
    off = RunConfig.model_validate({"methods": ["gt-velocity"], "runner": {"trim_heap_every": None, "max_frames": 30}})
    calls.clear()
    loop.run_trace(open_trace(tiny_path), off, progress=False)
    assert calls == []
