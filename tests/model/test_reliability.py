"""Reliability acceptance test of the shipped uncertainty: a frame unlike anything in training (all-zero I/Q,
white noise, random int16 words) must get a σ at least 10× the σ of ordinary held-out frames, so the pose
graph leans on the IMU instead of trusting it. For the IQ1M files and the ColoRadar velocity file (trained on the
ColoRadar stream since 2026-12-21; the file before failed it: 0.14 against ≥ 0.40 m/s). Not the shipped ColoRadar
Doppler file: it never saw OOD negatives and its σ ratios are 2.4 / 0.67 / 0.67, a known failure; the retrained
candidate that passes (57-60×) lost accuracy with the shipped read-out (weights README, RESULTS_model.md H20)."""

import numpy as np
import pytest
import torch

from unrio.radar.config import preset
from unrio.radar.iq import decode_iiqq

torch.set_num_threads(1)


_HELD_OUT: dict[str, tuple] = {}


def held_out_iq(name: str):
    """Four ordinary frames of held-out stream scenes (val split) of radar preset ``name`` and three
    out-of-distribution ones (cached per preset)."""
    if name in _HELD_OUT:
        return _HELD_OUT[name]
    from unrio.radar.spectrum import SpectrumConfig
    from unrio.sim.stream import SimStream, StreamConfig

    radar = preset(name)
    s = SimStream(StreamConfig(split="val", presets={name: 1.0}, frames_per_scene=2, pedestrian_fraction=0.0,
                               max_speed_vmax={name: 0.9}),
                  {name: SpectrumConfig()}, {name: (1.0, 1.0)}, 1)
    ordinary = np.stack([s.sample(j, f)["_iq"] for j in range(2) for f in range(2)])
    rng = np.random.default_rng(0)
    shape = radar.iq_shape
    ood = {"zeros": np.zeros(shape, np.complex64),
           "noise": (30 * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))).astype(np.complex64),
           "garbage": decode_iiqq(rng.integers(-32768, 32768, size=shape[:3] + (2 * shape[3],), dtype=np.int16),
                                  shape)}
    _HELD_OUT[name] = radar, ordinary, ood
    return _HELD_OUT[name]


@pytest.mark.parametrize("radar_name, branch", [("iq1m-indoor", "velocity"), ("iq1m-indoor", "doppler-unc"),
                                                ("coloradar", "velocity")])
def test_sigma_grows_tenfold_on_inputs_unlike_training(radar_name, branch):
    from unrio.velocity.network import NetworkVelocityEstimator

    radar, ordinary, ood = held_out_iq(radar_name)
    est = NetworkVelocityEstimator(branch, radar_cfg=radar)
    typical = np.median(np.sqrt(np.diagonal(est.predict(ordinary)["cov"], axis1=1, axis2=2)))
    for name, iq in ood.items():
        sigma = np.sqrt(np.diagonal(est.predict(iq[None])["cov"][0]))
        assert sigma.min() >= 10 * typical, (name, sigma.tolist(), float(typical))
