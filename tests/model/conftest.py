"""Fixtures for the model tests: a tiny in-memory trace of static point scatterers (closed-form IQ)."""

from __future__ import annotations

import pytest
import torch
from point_trace import PointTrace

from unrio.radar.config import RadarConfig, preset

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def radar() -> RadarConfig:
    return preset("iq1m-indoor")


@pytest.fixture(scope="session")
def tiny_cfg():
    from unrio.model.config import load_model_config

    return load_model_config("tiny")


@pytest.fixture(scope="session")
def tiny_entries(tmp_path_factory, radar, tiny_cfg):
    """Two cached 6-frame traces (built once per session; the cache is read-only for the tests)."""
    from unrio.model.data import build_cache

    tmp = tmp_path_factory.mktemp("tiny")
    return [build_cache(PointTrace(tmp / f"trace{k}", radar, n=6, seed=k), tiny_cfg, tmp / "cache",
                        progress=False) for k in range(2)]


