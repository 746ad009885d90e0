"""The simulator's Doppler scale: exact per-chirp delays put a moving target's energy in one Doppler bin at
the right velocity (regression: Doppler was 2.7 % low and smeared above ~0.5 m/s with the block model)."""

import numpy as np
import pytest

from unrio.radar.config import preset
from unrio.radar.spectrum import SpectrumConfig, doppler_bins_mps, range_doppler
from unrio.sim.radar import beat_signal


def _peak_velocity(cfg, v):
    L = cfg.chirp_loops
    t = np.arange(L)[:, None] * cfg.chirp_period_s + np.arange(cfg.n_tx)[None, :] * cfg.single_chirp_time_s
    ranges = (8.0 + v * t)[..., None]
    iq = beat_signal(cfg, ranges, np.array([[1.0, 0.0, 0.0]]), np.array([1000.0]))
    p = (np.abs(range_doppler(iq, cfg, SpectrumConfig(dc_removal=False))) ** 2).sum(axis=(1, 2))
    d, r = np.unravel_index(p.argmax(), p.shape)
    y = np.log(p[d - 1 : d + 2, r])
    frac = 0.5 * (y[0] - y[2]) / (y[0] - 2 * y[1] + y[2])
    return doppler_bins_mps(cfg)[d] + frac * cfg.velocity_resolution_mps, p[:, r].max() / p[:, r].sum()


@pytest.mark.parametrize("v", [0.5, 1.5])
def test_doppler_scale_and_no_smear(v):
    cfg = preset("iq1m-outdoor")
    v_est, peak_share = _peak_velocity(cfg, v)
    assert v_est == pytest.approx(v, rel=0.006)  # was 2.7 % low with the start-frequency carrier
    assert peak_share > 0.85  # energy stays in one Doppler bin
