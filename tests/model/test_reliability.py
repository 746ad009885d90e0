"""Reliability acceptance test of the shipped uncertainty: a frame unlike anything in training (all-zero I/Q,
white noise, random int16 words) must get a σ at least 10× the σ of ordinary held-out frames, so the pose
graph leans on the IMU instead of trusting it."""

import numpy as np
import pytest
import torch

from unrio.radar.config import preset
from unrio.radar.iq import decode_iiqq

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def held_out_iq():
    """Four ordinary frames of held-out stream scenes (val split) and three out-of-distribution ones."""
    from unrio.radar.spectrum import SpectrumConfig
    from unrio.sim.stream import SimStream, StreamConfig

    radar = preset("iq1m-indoor")
    s = SimStream(StreamConfig(split="val", presets={"iq1m-indoor": 1.0}, frames_per_scene=2, pedestrian_fraction=0.0,
                               max_speed_vmax={"iq1m-indoor": 0.9}),
                  {"iq1m-indoor": SpectrumConfig()}, {"iq1m-indoor": (1.0, 1.0)}, 1)
    ordinary = np.stack([s.sample(j, f)["_iq"] for j in range(2) for f in range(2)])
    rng = np.random.default_rng(0)
    shape = radar.iq_shape
    ood = {"zeros": np.zeros(shape, np.complex64),
           "noise": (30 * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))).astype(np.complex64),
           "garbage": decode_iiqq(rng.integers(-32768, 32768, size=shape[:3] + (2 * shape[3],), dtype=np.int16),
                                  shape)}
    return radar, ordinary, ood


@pytest.mark.parametrize("branch", ["velocity", "doppler-unc"])
def test_sigma_grows_tenfold_on_inputs_unlike_training(branch, held_out_iq):
    from unrio.velocity.network import NetworkVelocityEstimator

    radar, ordinary, ood = held_out_iq
    est = NetworkVelocityEstimator(branch, radar_cfg=radar)
    typical = np.median(np.sqrt(np.diagonal(est.predict(ordinary)["cov"], axis1=1, axis2=2)))
    for name, iq in ood.items():
        sigma = np.sqrt(np.diagonal(est.predict(iq[None])["cov"][0]))
        assert sigma.min() >= 10 * typical, (name, sigma.tolist(), float(typical))
