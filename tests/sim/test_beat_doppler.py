"""The simulator's chirp-to-chirp phase advances at the carrier of the ADC-window centre, with no jump
between range-migration blocks (regression: Doppler was 2.7 % low and smeared above ~0.5 m/s)."""

import numpy as np
import pytest

from unrio.radar.config import preset
from unrio.radar.spectrum import SpectrumConfig, doppler_bins_mps, range_doppler
from unrio.sim.radar import beat_signal


def _peak_velocity(cfg, v, n_blocks):
    L = cfg.chirp_loops
    t = np.arange(L)[:, None] * cfg.chirp_period_s + np.arange(cfg.n_tx)[None, :] * cfg.single_chirp_time_s
    ranges = (8.0 + v * t)[..., None]
    iq = beat_signal(cfg, ranges, np.array([[1.0, 0.0, 0.0]]), np.array([1000.0]), n_blocks=n_blocks)
    p = (np.abs(range_doppler(iq, cfg, SpectrumConfig(dc_removal=False))) ** 2).sum(axis=(1, 2))
    d, r = np.unravel_index(p.argmax(), p.shape)
    y = np.log(p[d - 1 : d + 2, r])
    frac = 0.5 * (y[0] - y[2]) / (y[0] - 2 * y[1] + y[2])
    return doppler_bins_mps(cfg)[d] + frac * cfg.velocity_resolution_mps, p[:, r].max() / p[:, r].sum()


@pytest.mark.parametrize("n_blocks", [1, 4, 8])
def test_doppler_scale_and_no_block_smear(n_blocks):
    cfg = preset("iq1m-outdoor")
    v_est, peak_share = _peak_velocity(cfg, 1.5, n_blocks)
    assert v_est == pytest.approx(1.5, rel=0.006)  # was 2.7 % low with the start-frequency carrier
    assert peak_share > 0.85  # energy stays in one Doppler bin, whatever the block count
