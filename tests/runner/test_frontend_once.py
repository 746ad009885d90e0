"""A front end with state (the refined read-outs' tracked priors) runs once per frame in both runner loops however
many arms use it: a constant-covariance arm reads its base's answer (H11 finding 1: with the IMU track every answer
was fused twice when the ablations' @const arm ran beside its base)."""

from __future__ import annotations

import numpy as np

from unrio.runner.config import RunConfig
from unrio.runner.frontends import FRONTENDS
from unrio.runner.methods import METHODS, Method
from unrio.velocity.measurement import VelocityMeasurement


class Counting:
    """A stateful front end: its answer is how many times it was called (as a track's state would drift)."""

    name = "counting"

    def __init__(self) -> None:
        self.calls = 0
        self.frames: set[float] = set()

    def __call__(self, frame):
        self.calls += 1
        self.frames.add(frame.t_s)
        return VelocityMeasurement(frame.t_s, np.array([float(self.calls), 0.0, 0.0]), 0.01 * np.eye(3), self.name)

    def describe(self) -> dict:
        return {"name": self.name}


def _setup(monkeypatch):
    made: list[Counting] = []
    monkeypatch.setitem(FRONTENDS, "counting", lambda trace, cfg: made.append(Counting()) or made[-1])
    base = Method("count", "count", "#000000", "counting")
    monkeypatch.setitem(METHODS, "count", base)
    monkeypatch.setitem(METHODS, "count@const", base.with_cov("count@const", 0.04 * np.eye(3)))
    return made


def test_run_frontends_runs_a_base_and_its_const_arm_once_per_frame(tiny, monkeypatch):
    from unrio.runner.loop import run_frontends

    made = _setup(monkeypatch)
    for order in (["count@const", "count"], ["count", "count@const"]):
        cfg = RunConfig(methods=order, runner={"max_frames": 12})
        run = run_frontends(tiny, cfg, progress=False)
        fe = made[-1]
        assert fe.calls == len(fe.frames) == 12
        np.testing.assert_array_equal(run.logs["count"].v_radar, run.logs["count@const"].v_radar)


def test_run_trace_runs_a_base_and_its_const_arm_once_per_frame(tiny, monkeypatch):
    from unrio.runner.loop import run_trace

    made = _setup(monkeypatch)
    for order in (["count@const", "count"], ["count", "count@const"]):
        cfg = RunConfig(methods=order, runner={"max_frames": 12})
        run_trace(tiny, cfg, progress=False)
        fe = made[-1]
        assert fe.calls == len(fe.frames) == 12
