"""A tiny simulated trace (4 s, planar indoor-forward) for the reliability acceptance tests."""

from __future__ import annotations

import os
import signal

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def tiny_path(tmp_path_factory):
    from unrio.sim.suites import simulate_trace

    return simulate_trace(tmp_path_factory.mktemp("sim"), "indoor-forward", split="test", index=0, duration_s=4.0)


def _sigint_default() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def sigint_default():
    """``preexec_fn`` for a child that must receive Ctrl-C: SIGINT back to its default. A suite launched as a background
    job (``cmd &`` in a non-interactive shell) inherits SIGINT ignored, and Python then installs no KeyboardInterrupt
    handler, so the SIGINT the interrupt tests send would never arrive (both failed that way in a backgrounded
    .ci/run)."""
    return _sigint_default
