"""A tiny simulated trace (4 s, planar indoor-forward) for the reliability acceptance tests."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def tiny_path(tmp_path_factory):
    from unrio.sim.suites import simulate_trace

    return simulate_trace(tmp_path_factory.mktemp("sim"), "indoor-forward", split="test", index=0, duration_s=4.0)
