"""Board antenna layouts: virtual-array shapes, TX subsets, TI antGeometry round trip, phase flips, and that a
point target decodes at its azimuth through the unchanged spectrum code."""

import numpy as np
import pytest

from unrio.errors import ConfigError
from unrio.geometry import direction_to_bin
from unrio.radar.boards import BOARDS, apply_phase_flips, array_from_ti_geometry, board, board_for_chip
from unrio.radar.config import AntennaArray, RadarConfig
from unrio.radar.spectrum import SpectrumConfig, spectrum_cube
from unrio.radar.synth import direction, point_targets_iq


def test_required_boards_present_and_valid_grids():
    for name in ("awr1843boost", "awr1443boost", "iwr1642boost", "iwr6843isk", "iwr6843aop", "awr2944evm",
                 "iwr6843isk-ods"):
        arr = board(name).array()
        row, col, n_rows, n_cols = arr.grid_indices
        assert row.shape == (arr.n_tx, arr.n_rx)
    shapes = {n: board(n).array().grid_indices[2:] for n in BOARDS}
    assert shapes["awr1843boost"] == (2, 8)
    assert shapes["iwr1642boost"] == (1, 8)
    assert shapes["iwr6843aop"] == (4, 4)
    assert shapes["iwr6843isk-ods"] == (4, 4)
    assert shapes["awr2944evm"] == (2, 12)
    assert shapes["awr1843aop"] == (4, 3)


def test_awr1843boost_matches_design_layout():
    assert board("awr1843boost").array().virtual_positions().tolist() == \
        AntennaArray.awr1843boost().virtual_positions().tolist()


def test_aop_has_12_distinct_elements_and_rx_phase_flips():
    b = board("IWR6843AOP")
    v = b.array().virtual_positions().reshape(-1, 2)
    assert len({tuple(x) for x in v.tolist()}) == 12
    assert b.phase_flips().tolist() == [[1, -1, 1, -1]] * 3
    assert board("iwr6843isk-ods").phase_flips()[0].tolist() == [1, -1, -1, 1]
    assert board("awr1843boost").phase_flips() is None


def test_ti_geometry_of_the_isk_is_the_boost_layout():
    # TI's IWR6843ISK antGeometry0/1 (TX-major, TI signs) → the AWR1843BOOST layout of DESIGN.md
    arr = array_from_ti_geometry([0, -1, -2, -3, -2, -3, -4, -5, -4, -5, -6, -7],
                                 [0, 0, 0, 0, -1, -1, -1, -1, 0, 0, 0, 0], 3, 4)
    assert arr.virtual_positions().tolist() == AntennaArray.awr1843boost().virtual_positions().tolist()
    with pytest.raises(ConfigError, match="expected 12 virtual offsets"):
        array_from_ti_geometry([0, 1], [0, 0], 3, 4)


def test_tx_subset_of_awr1243_is_a_linear_8_element_array():
    arr = board("awr1243boost").array(tx_enabled=(0, 2))
    assert arr.tx == ((0.0, 0.0), (4.0, 0.0))
    assert arr.grid_indices[2:] == (1, 8)
    with pytest.raises(ConfigError, match="tx_enabled"):
        board("awr1243boost").array(tx_enabled=(0, 3))


def test_lookup_and_chip_defaults():
    assert board("IWR6843_AOP").name == "iwr6843aop"
    assert board_for_chip("AR1243").name == "awr1243boost"
    assert board_for_chip("xWR1843").name == "awr1843boost"
    assert board_for_chip("nonsense") is None
    with pytest.raises(ConfigError, match="expected one of"):
        board("awr9999")


@pytest.mark.parametrize("name", ["iwr6843aop", "awr1843boost", "iwr1642boost"])
def test_point_target_peaks_at_its_azimuth_after_phase_flip_correction(name):
    b = board(name)
    cfg = RadarConfig(name=name, start_frequency_hz=77e9, frequency_slope_hz_per_s=60e12, adc_sample_rate_hz=5e6,
                      samples_per_chirp=64, chirp_loops=16, tx_order=tuple(range(b.n_tx)), rx_count=4,
                      idle_time_s=20e-6, ramp_end_time_s=20e-6, adc_start_time_s=5e-6, frame_period_s=0.05,
                      antenna=b.array())
    az = np.radians(20.0)
    iq = point_targets_iq(cfg, [{"range_m": 2.0, "velocity_mps": 0.0, "azimuth_rad": az}]).astype(np.complex64)
    flips = b.phase_flips()
    if flips is not None:  # the board's feed flips these channels; decoding multiplies them back
        iq = apply_phase_flips(iq, flips)
        iq = apply_phase_flips(iq, flips)
    cube = np.abs(spectrum_cube(iq, cfg, SpectrumConfig(dc_removal=False, elevation_size=8, azimuth_size=64)))
    _, _, a_pk, _ = np.unravel_index(np.argmax(cube), cube.shape)
    _, a_true = direction_to_bin(direction(az, 0.0), 8, 64)
    assert abs(a_pk - a_true) <= 1.0


def test_uncorrected_aop_phase_flips_move_the_target_in_elevation():
    # RX2/RX4 of the AOP sit one row below RX1/RX3: their 180° flip reads as a half-grid elevation steer
    b = board("iwr6843aop")
    cfg = RadarConfig(name="aop", start_frequency_hz=60e9, frequency_slope_hz_per_s=60e12, adc_sample_rate_hz=5e6,
                      samples_per_chirp=64, chirp_loops=16, tx_order=(0, 1, 2), rx_count=4, idle_time_s=20e-6,
                      ramp_end_time_s=20e-6, adc_start_time_s=5e-6, frame_period_s=0.05, antenna=b.array())
    iq = point_targets_iq(cfg, [{"range_m": 2.0, "azimuth_rad": 0.0}]).astype(np.complex64)
    spec = SpectrumConfig(dc_removal=False, elevation_size=8, azimuth_size=64)

    def peak_elevation_bin(x):
        c = np.abs(spectrum_cube(x, cfg, spec))
        return np.unravel_index(np.argmax(c), c.shape)[1]

    assert peak_elevation_bin(iq) == 4  # u_z = 0
    assert abs(peak_elevation_bin(apply_phase_flips(iq.copy(), b.phase_flips())) - 4) >= 3
