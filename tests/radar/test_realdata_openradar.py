"""Real AWR-class radar data: OpenRadar's ``doppler_example_1.npy`` (read-only, referenced by path).

``(128 chirps, 8 virtual antennas = 2 TX × 4 RX, 128 samples)``, I and Q stored as unsigned 16-bit values in
float64. Per its SOURCE.md the frame holds a moving target at range bin ~60 / Doppler bin 71 of 128
(fftshifted) and static returns at range bins ~1–4 and ~106–107. Waveform from the OpenRadar notebooks:
128 samples at 2500 ksps, 60 MHz/µs, start 77.4201 GHz, idle 30 µs, ramp end 62 µs (ADC start not stated).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from unrio.radar import spectrum as sp
from unrio.radar.config import AntennaArray, RadarConfig

#: real samples live next to the checkout: <repo>/../shared/realdata (read-only)
REALDATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata"
DATA = REALDATA / "OpenRadar" / "doppler_example_1.npy"
pytestmark = pytest.mark.skipif(not DATA.is_file(), reason=f"OpenRadar real-data frame not present at {DATA}")


def _signed(u: np.ndarray) -> np.ndarray:
    u = u.astype(np.float64)
    return np.where(u > 32767, u - 65536, u)


@pytest.fixture(scope="module")
def openradar():
    raw = np.load(DATA)
    assert raw.shape == (128, 8, 128)
    iq = (_signed(raw.real) + 1j * _signed(raw.imag)).astype(np.complex64).reshape(128, 2, 4, 128)
    cfg = RadarConfig(
        name="openradar-example", start_frequency_hz=77.4201e9, frequency_slope_hz_per_s=60e12,
        adc_sample_rate_hz=2.5e6, samples_per_chirp=128, chirp_loops=128, tx_order=(0, 1), rx_count=4,
        idle_time_s=30e-6, ramp_end_time_s=62e-6, adc_start_time_s=6e-6, frame_period_s=0.1,
        antenna=AntennaArray(tx=((0, 0), (4, 0)), rx=((0, 0), (1, 0), (2, 0), (3, 0)), name="2x4-ula"))
    return iq, cfg


def test_range_profile_peaks(openradar):
    iq, cfg = openradar
    assert np.isclose(cfg.range_resolution_m, 0.0488, atol=5e-4)       # the notebooks' c·fs/(2·S·N)
    # static returns dominate without DC removal: range FFT power summed over chirps and channels
    power = sp.range_doppler_power(iq, cfg, sp.SpectrumConfig(dc_removal=False)).sum(axis=0)
    top = set(np.argsort(power)[::-1][:8].tolist())
    assert top & {1, 2, 3, 4} and top & {106, 107} and top & {59, 60, 61}


def test_moving_target_doppler_bin(openradar):
    iq, cfg = openradar
    rd = sp.range_doppler_power(iq, cfg)                                # DC removal on (paper default)
    d, r = np.unravel_index(np.argmax(rd), rd.shape)
    assert abs(int(r) - 60) <= 1 and int(d) == 71
    assert sp.doppler_bins_mps(cfg)[d] > 0                              # bin 71 > 64: range increasing


def test_full_cube_on_real_frame(openradar):
    iq, cfg = openradar
    cube = sp.spectrum_cube(iq, cfg, sp.SpectrumConfig(elevation_size=1, azimuth_size=32, range_crop=80))
    assert cube.shape == (128, 1, 32, 80) and np.isfinite(cube).all()
    d, _, _, r = np.unravel_index(np.argmax(np.abs(cube)), cube.shape)
    assert int(d) == 71 and abs(int(r) - 60) <= 1
