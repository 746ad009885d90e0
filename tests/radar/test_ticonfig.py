"""TI chirp configurations: mmWave SDK .cfg and mmWave Studio Lua logs → RadarConfig, with errors naming the
line for unsupported modes, and the real AWR1243 Studio log of ../shared/realdata/Radar-Musical-Instrument."""

from pathlib import Path

import numpy as np
import pytest

from unrio.errors import FormatError
from unrio.radar.ticonfig import load_ti_config, parse_sdk_cfg, parse_studio_log

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "Radar-Musical-Instrument"

SDK_1843 = """\
% IWR1843 TDM, chirp order TX1, TX3, TX2 (as Radarize)
sensorStop
flushCfg
dfeDataOutputMode 1
channelCfg 15 7 0
adcCfg 2 1
adcbufCfg -1 0 1 1 1
profileCfg 0 77 7 3 39 0 0 100 1 256 7200 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 4
chirpCfg 2 2 0 0 0 0 0 2
frameCfg 0 2 32 0 100 1 0
lowPower 0 0
sensorStart
"""


def _write(tmp_path, text, name="radar.cfg"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_sdk_cfg_waveform(tmp_path):
    s = parse_sdk_cfg(_write(tmp_path, SDK_1843), board_name="awr1843boost")
    r = s.radar
    assert r.start_frequency_hz == pytest.approx(77e9)
    assert r.frequency_slope_hz_per_s == pytest.approx(100e12)
    assert r.adc_sample_rate_hz == pytest.approx(7.2e6)
    assert r.iq_shape == (32, 3, 4, 256)
    assert r.tx_order == (0, 2, 1)  # chirp 1 fires TX3, chirp 2 fires TX2
    assert r.idle_time_s == pytest.approx(7e-6) and r.ramp_end_time_s == pytest.approx(39e-6)
    assert r.adc_start_time_s == pytest.approx(3e-6)
    assert r.frame_period_s == pytest.approx(0.1)
    assert s.iq_order == "qi" and s.adc_bits == 16 and s.n_frames == 0
    assert s.family == "xwr16"
    # derived once in RadarConfig: Δr = c / (2 S N / fs)
    assert r.range_resolution_m == pytest.approx(299792458 / (2 * 100e12 * 256 / 7.2e6))


@pytest.mark.parametrize("edit, match", [
    (("adcCfg 2 1", "adcCfg 2 0"), "real-only"),
    (("dfeDataOutputMode 1", "dfeDataOutputMode 3"), "advanced frames"),
    (("lowPower 0 0", "lowPower 0 0\nbpmCfg -1 1 0 1"), "BPM-MIMO"),
    (("chirpCfg 2 2 0 0 0 0 0 2", "chirpCfg 2 2 0 0 0 0 0 6"), "exactly one TX per chirp"),
    (("chirpCfg 2 2 0 0 0 0 0 2", "chirpCfg 2 2 0 0 0 0 0 1"), "exactly once per loop"),
    (("chirpCfg 2 2 0 0 0 0 0 2\n", ""), "have no chirpCfg"),
    (("profileCfg 0 77 7 3 39", "profileCfg 0 77 7 3 x"), "expected numbers"),
])
def test_sdk_cfg_errors_name_the_line(tmp_path, edit, match):
    p = _write(tmp_path, SDK_1843.replace(*edit))
    with pytest.raises(FormatError, match=match) as e:
        parse_sdk_cfg(p)
    assert str(p) in str(e.value)


def test_sdk_cfg_ant_geometry_lines_give_the_array(tmp_path):
    text = SDK_1843.replace("lowPower 0 0", "lowPower 0 0\nantGeometry0 -1 -1 0 0 -3 -3 -2 -2 -1 -1 0 0\n"
                            "antGeometry1 -1 0 -1 0 -3 -2 -3 -2 -3 -2 -3 -2\nantPhaseRot 1 -1 1 -1 1 -1 1 -1 1 -1 1 -1")
    s = parse_sdk_cfg(_write(tmp_path, text))
    assert s.radar.antenna.grid_indices[2:] == (4, 4)
    assert s.phase.tolist() == [[1, -1, 1, -1]] * 3


def _studio_log(f0_hz=77e9, slope_hz_s=29.982e12, idle_s=100e-6, adc_s=6e-6, ramp_s=60e-6, n=256, ksps=10000,
                period_s=0.04, loops=64, chip="AR1443", iq_swap=0):
    f_lsb, s_lsb = 3.6e9 / 2**26, 3.6e9 * 900 / 2**26 * 1e6
    lines = [f"select_chip_version,{chip},0,", "ChannelConfig,5,15,0,", "AdcOutConfig,2,1,0,",
             f"DataFmtConfig,15,2,1,{iq_swap},0,0,", "LaneConfig,15,0,",
             f"ProfileConfig,0,{round(f0_hz / f_lsb)},{round(idle_s / 10e-9)},{round(adc_s / 10e-9)},"
             f"{round(ramp_s / 10e-9)},0,0,{round(slope_hz_s / s_lsb)},0,{n},{ksps},0,0,30,0,",
             "ChirpConfig,0,0,0,0,0,0,0,1,0,", "ChirpConfig,1,1,0,0,0,0,0,4,0,",
             f"FrameConfig,0,1,8,{loops},{round(period_s / 5e-9)},0,{2 * n},0,"]
    return "".join(f"23-Nov-2020 12:48:11: API:{x}\n" for x in lines)


def test_studio_log_register_units(tmp_path):
    s = parse_studio_log(_write(tmp_path, _studio_log(), "cap_LogFile.txt"))
    r = s.radar
    assert r.start_frequency_hz == pytest.approx(77e9, abs=60)  # one 53.644 Hz step
    assert r.frequency_slope_hz_per_s == pytest.approx(29.982e12, rel=2e-3)  # 48.279 kHz/µs steps
    assert r.idle_time_s == pytest.approx(100e-6) and r.ramp_end_time_s == pytest.approx(60e-6)
    assert r.adc_start_time_s == pytest.approx(6e-6) and r.frame_period_s == pytest.approx(0.04)
    assert r.iq_shape == (64, 2, 4, 256)
    assert s.tx_enabled == (0, 2) and s.lanes == 4 and s.n_frames == 8 and s.iq_order == "iq"
    assert s.chip == "AR1443" and s.family == "xwr14" and s.board.name == "awr1443boost"
    assert r.antenna.tx == ((0.0, 0.0), (4.0, 0.0))  # TX1 and TX3 of the BOOST layout


def test_studio_log_60ghz_lsb_and_iq_swap(tmp_path):
    f_lsb60 = 2.7e9 / 2**26
    text = _studio_log(chip="AR6843", iq_swap=1).replace(
        f",{round(77e9 / (3.6e9 / 2**26))},", f",{round(60.25e9 / f_lsb60)},")
    s = parse_studio_log(_write(tmp_path, text, "x_LogFile.txt"))
    assert s.radar.start_frequency_hz == pytest.approx(60.25e9, abs=50)
    assert s.iq_order == "qi" and s.family == "xwr16"


def test_studio_log_errors(tmp_path):
    p = _write(tmp_path, _studio_log().replace("AdcOutConfig,2,1,0,", "AdcOutConfig,2,0,0,"), "a_LogFile.txt")
    with pytest.raises(FormatError, match="real-only"):
        parse_studio_log(p)
    p = _write(tmp_path, _studio_log().replace("FrameConfig", "AdvancedFrameConfig"), "b_LogFile.txt")
    with pytest.raises(FormatError, match="advanced frames"):
        parse_studio_log(p)
    p = _write(tmp_path, "nothing here\n", "c.txt")
    with pytest.raises(FormatError, match="neither"):
        load_ti_config(p)


@pytest.mark.skipif(not (REAL / "realTimeData_LogFile.txt").is_file(), reason="real capture not in ../shared/realdata")
def test_real_awr1243_studio_log():
    s = load_ti_config(REAL / "realTimeData_LogFile.txt")
    r = s.radar
    assert s.chip == "AR1243" and s.board.name == "awr1243boost" and s.family == "xwr14"
    assert s.tx_enabled == (0, 2) and s.rx_enabled == (0, 1, 2, 3) and s.lanes == 4 and s.iq_order == "iq"
    assert r.iq_shape == (1, 2, 4, 79)
    assert r.start_frequency_hz == pytest.approx(77.0e9, rel=1e-6)
    assert r.frequency_slope_hz_per_s == pytest.approx(100.036e12, rel=1e-4)
    assert r.adc_sample_rate_hz == 2e6 and r.idle_time_s == pytest.approx(10e-6)
    assert r.ramp_end_time_s == pytest.approx(39.98e-6) and r.frame_period_s == pytest.approx(5e-3)
    assert r.range_resolution_m == pytest.approx(0.0379, abs=2e-4)
    assert any("AdvancedFrameConfig ignored" in n for n in s.notes)
    assert np.isclose(r.max_range_m, 79 * r.range_resolution_m)
