"""A tiny simulated trace shared by the runner tests (4 s: 2 s static start, then forward motion)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

DURATION_S = 4.0


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    from unrio.datasets.registry import open_trace
    from unrio.sim.suites import simulate_trace

    p = simulate_trace(tmp_path_factory.mktemp("sim"), "indoor-forward", split="test", index=0,
                       duration_s=DURATION_S)
    return open_trace(p)
