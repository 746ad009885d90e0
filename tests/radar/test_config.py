import numpy as np
import pytest

from unrio.errors import ConfigError, FormatError
from unrio.radar.config import PRESETS, AntennaArray, RadarConfig, preset


def sig3(x):
    return float(f"{x:.3g}")


@pytest.mark.parametrize(
    "name, dr, rmax, vmax, dv",
    [
        ("iq1m-indoor", 0.0437, 11.18, 1.219, 0.0381),
        ("iq1m-outdoor", 0.0874, 22.37, 1.788, 0.0559),
        ("iq1m-bike", 0.0874, 22.37, 7.983, 0.2495),
    ],
)
def test_iq1m_presets_match_design_table(name, dr, rmax, vmax, dv):
    c = preset(name)
    assert sig3(c.range_resolution_m) == sig3(dr)
    assert sig3(c.max_range_m) == sig3(rmax)
    assert sig3(c.max_velocity_mps) == sig3(vmax)
    assert sig3(c.velocity_resolution_mps) == sig3(dv)
    assert c.iq_shape == (64, 3, 4, 256)
    assert c.frame_rate_hz == pytest.approx(20.0)


def test_coloradar_preset_stand_in():
    c = preset("coloradar")
    assert c.iq_shape == (128, 3, 4, 128)
    assert c.range_resolution_m == pytest.approx(0.125, rel=0.01)
    assert c.max_range_m == pytest.approx(16.0, rel=0.01)
    assert c.max_velocity_mps == pytest.approx(2.5, rel=0.02)
    assert c.frame_rate_hz == pytest.approx(10.0)


def test_chirp_period_and_wavelength_indoor():
    c = preset("iq1m-indoor")
    assert c.chirp_period_s == pytest.approx(777e-6)
    # λ at the centre of the ADC window: 77 GHz + slope·(5.7 µs + 25.6 µs)
    assert c.center_frequency_hz == pytest.approx(77e9 + 67.012e12 * 31.3e-6)
    assert c.bandwidth_hz == pytest.approx(3431e6, rel=1e-3)


def test_awr1843_virtual_grid():
    row, col, nr, nc = AntennaArray.awr1843boost().grid_indices
    assert (nr, nc) == (2, 8)
    assert row[1].tolist() == [0, 0, 0, 0] and col[1].tolist() == [2, 3, 4, 5]  # TX2 elevated
    assert row[0].tolist() == [1, 1, 1, 1] and col[0].tolist() == [0, 1, 2, 3]
    assert col[2].tolist() == [4, 5, 6, 7]


def test_unknown_preset_lists_choices():
    with pytest.raises(ConfigError, match="iq1m-indoor"):
        preset("nope")


def test_adc_window_beyond_ramp_is_rejected():
    base = PRESETS["iq1m-indoor"].model_dump()
    base["ramp_end_time_s"] = 30e-6
    with pytest.raises(ConfigError, match="ramp end"):
        RadarConfig(**base)


def test_coloradar_cfg_files(tmp_path):
    (tmp_path / "antenna_cfg.txt").write_text(
        "num_rx 4\nnum_tx 3\nF_design 77\n"
        "rx 0 0 0\nrx 1 1 0\nrx 2 2 0\nrx 3 3 0\ntx 0 0 0\ntx 1 2 1\ntx 2 4 0\n")
    arr, f = AntennaArray.from_coloradar_cfg(tmp_path / "antenna_cfg.txt")
    assert f == pytest.approx(77e9)
    assert arr.grid_indices[2:] == (2, 8)
    (tmp_path / "waveform_cfg.txt").write_text(
        "num_rx 4\nnum_tx 3\nnum_adc_samples_per_chirp 128\nnum_chirps_per_frame 128\n"
        "adc_sample_frequency 3200000\nstart_frequency 77000000000\nidle_time 7.8e-05\n"
        "adc_start_time 5e-06\nramp_end_time 5e-05\nfrequency_slope 30000000000000\n")
    c = RadarConfig.from_coloradar_waveform(tmp_path / "waveform_cfg.txt", arr)
    assert c.max_range_m == pytest.approx(preset("coloradar").max_range_m)
    assert c.max_velocity_mps == pytest.approx(preset("coloradar").max_velocity_mps)
    (tmp_path / "bad.txt").write_text("num_rx 4\n")
    with pytest.raises(FormatError, match="missing"):
        RadarConfig.from_coloradar_waveform(tmp_path / "bad.txt")
    assert np.isfinite(c.wavelength_m)
