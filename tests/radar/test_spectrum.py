"""Physics and agreement tests of ``unrio.radar.spectrum`` against an independent closed-form generator.

The generator below is written from the beat-signal convention in DESIGN.md / the common brief, on
purpose without using ``unrio.radar.synth``: an ideal point scatterer at range ``r(t)`` (updated at the start
of every chirp, i.e. per loop and TX slot), direction ``u``, gives on virtual element ``(a, e) = tx + rx``
the sample ``A·exp(j[2π(f0·τ + S·τ·t_s) + π(a·u_y − e·u_z)])``, ``τ = 2r/c``.
"""

from __future__ import annotations

import numpy as np
import pytest

from unrio.errors import FormatError
from unrio.radar import spectrum as sp
from unrio.radar.config import C_MPS, PRESETS, preset
from unrio.radar.synth import point_targets_iq

PRESET_NAMES = sorted(PRESETS)
SPEC = sp.SpectrumConfig(elevation_size=8, azimuth_size=32)


# ---- independent generator ---------------------------------------------------------------------------
def beat_iq(cfg, targets, noise=0.0, seed=0):
    """Loop over (loop, TX slot, RX): one complex chirp of ``samples_per_chirp`` per virtual channel."""
    n_loops, n_tx, n_rx, n_s = cfg.iq_shape
    out = np.zeros(cfg.iq_shape, dtype=np.complex128)
    t_fast = cfg.adc_start_time_s + np.arange(n_s) / cfg.adc_sample_rate_hz
    for tgt in targets:
        az, el = tgt.get("az", 0.0), tgt.get("el", 0.0)
        u_y, u_z = np.cos(el) * np.sin(az), np.sin(el)
        for loop in range(n_loops):
            for m, tx in enumerate(cfg.tx_order):
                t0 = loop * n_tx * (cfg.idle_time_s + cfg.ramp_end_time_s) + m * (cfg.idle_time_s
                                                                                  + cfg.ramp_end_time_s)
                tau = 2.0 * (tgt["r"] + tgt.get("v", 0.0) * t0) / C_MPS
                chirp = np.exp(2j * np.pi * (cfg.start_frequency_hz * tau + cfg.frequency_slope_hz_per_s * tau
                                             * t_fast))
                for rx in range(n_rx):
                    a = cfg.antenna.tx[tx][0] + cfg.antenna.rx[rx][0]
                    e = cfg.antenna.tx[tx][1] + cfg.antenna.rx[rx][1]
                    out[loop, tx, rx] += tgt.get("amp", 1.0) * chirp * np.exp(1j * np.pi * (a * u_y - e * u_z))
    if noise:
        rng = np.random.default_rng(seed)
        out += noise * (rng.standard_normal(out.shape) + 1j * rng.standard_normal(out.shape))
    return out.astype(np.complex64)


def frame_mid_s(cfg):
    return 0.5 * cfg.chirp_loops * cfg.chirp_period_s


def target_at(cfg, spec, k_r, k_v, k_a=0.0, k_e=0.0, amp=1.0):
    """A target whose expected cube position is fractional bin (range k_r, signed Doppler k_v, signed
    azimuth k_a, signed elevation k_e); returns (target dict, expected absolute bins (D, E, A, R))."""
    v = k_v * cfg.velocity_resolution_mps
    r0 = k_r * cfg.range_resolution_m - v * frame_mid_s(cfg)
    u_z = 2.0 * k_e / spec.elevation_size
    u_y = 2.0 * k_a / spec.azimuth_size
    el = np.arcsin(u_z)
    az = np.arcsin(u_y / np.cos(el))
    tgt = {"r": r0, "v": v, "az": az, "el": el, "amp": amp}
    expected = (k_v + cfg.chirp_loops // 2, k_e + spec.elevation_size // 2, k_a + spec.azimuth_size // 2, k_r)
    return tgt, np.array(expected)


def peak(cube):
    return np.array(np.unravel_index(np.argmax(np.abs(cube)), cube.shape))


# ---- physics --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", PRESET_NAMES)
def test_point_target_peak_in_expected_bins(name):
    cfg = preset(name)
    # moving, left of boresight and above it: exercises Doppler, TDM compensation and both angle signs
    tgt, expected = target_at(cfg, SPEC, k_r=40.1, k_v=9.1, k_a=5.1, k_e=2.1)
    cube = sp.spectrum_cube(beat_iq(cfg, [tgt], noise=0.01), cfg, SPEC)
    assert cube.shape == (cfg.chirp_loops, 8, 32, cfg.samples_per_chirp)
    assert np.all(np.abs(peak(cube) - expected) <= 0.5), (peak(cube), expected)


@pytest.mark.parametrize("name", PRESET_NAMES)
@pytest.mark.parametrize("k", [1, -1, 2])
def test_velocity_beyond_vmax_aliases(name, k):
    cfg = preset(name)
    k_v = 7.1 if k > 0 else -11.1
    tgt, expected = target_at(cfg, SPEC, k_r=60.1, k_v=k_v)
    v_true = tgt["v"] + 2 * k * cfg.max_velocity_mps
    assert abs(v_true) > cfg.max_velocity_mps
    tgt = dict(tgt, v=v_true, r=60.1 * cfg.range_resolution_m - v_true * frame_mid_s(cfg))
    rd = sp.range_doppler_power(beat_iq(cfg, [tgt]), cfg)
    d, r = np.unravel_index(np.argmax(rd), rd.shape)
    v_alias = v_true - 2 * k * cfg.max_velocity_mps
    # range–Doppler coupling: the carrier sweeps B during a chirp, so a fast target's Doppler frequency
    # varies by |v|·N·B / (2·v_max·f_c) bins across the samples; |k| = 1 must still land within half a bin
    coupling_bins = (abs(v_true) * cfg.chirp_loops * cfg.bandwidth_hz
                     / (2 * cfg.max_velocity_mps * cfg.center_frequency_hz))
    tol = 0.5 if abs(k) == 1 else 0.5 + coupling_bins / 2
    assert abs(sp.doppler_bins_mps(cfg)[d] - v_alias) <= tol * cfg.velocity_resolution_mps
    migration_bins = abs(v_true) * cfg.chirp_loops * cfg.chirp_period_s / cfg.range_resolution_m
    assert abs(r - 60.1) <= 0.5 + migration_bins / 2


def _local_max(x, i):
    return x[i] >= x[max(i - 1, 0)] and x[i] >= x[min(i + 1, len(x) - 1)]


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_two_targets_resolved_in_range_doppler_and_azimuth(name):
    cfg = preset(name)
    t1, e1 = target_at(cfg, SPEC, k_r=30.0, k_v=-6.0, k_a=-6.0)
    t2, e2 = target_at(cfg, SPEC, k_r=34.0, k_v=-6.0, k_a=-6.0)   # 4 range bins apart
    t3, e3 = target_at(cfg, SPEC, k_r=30.0, k_v=-2.0, k_a=-6.0)   # 4 Doppler bins apart from t1
    t4, e4 = target_at(cfg, SPEC, k_r=30.0, k_v=-6.0, k_a=6.0)    # u_y 0.75 apart from t1 (res. 0.25)
    cube = np.abs(sp.spectrum_cube(beat_iq(cfg, [t1, t2, t3, t4]), cfg, SPEC))
    d, e, a, r = (int(round(x)) for x in e1)
    rng = cube[d, e, a, :]
    dop = cube[:, e, a, r]
    azi = cube[d, e, :, r]
    for prof, i1, i2 in ((rng, r, int(e2[3])), (dop, d, int(e3[0])), (azi, a, int(e4[2]))):
        assert _local_max(prof, i1) and _local_max(prof, i2)
        assert prof[min(i1, i2) + 1: max(i1, i2)].min() < 0.5 * min(prof[i1], prof[i2])


def test_tdm_compensation_follows_tx_order():
    cfg = preset("iq1m-indoor").model_copy(update={"tx_order": (2, 0, 1)})
    tgt, expected = target_at(cfg, SPEC, k_r=20.1, k_v=-20.1, k_a=-3.1, k_e=-2.1)
    iq = beat_iq(cfg, [tgt])
    assert np.all(np.abs(peak(sp.spectrum_cube(iq, cfg, SPEC)) - expected) <= 0.5)
    # without compensation a fast target's elevation/azimuth peak is pulled off (the check is meaningful)
    off = sp.spectrum_cube(iq, cfg, SPEC.model_copy(update={"tdm_compensation": False}))
    assert not np.all(np.abs(peak(off) - expected) <= 0.5)


def test_dc_removal_kills_static_coupling():
    cfg = preset("iq1m-indoor")
    tgt, expected = target_at(cfg, SPEC, k_r=50.0, k_v=10.0)
    rng = np.random.default_rng(3)
    coupling = 300.0 * (rng.standard_normal(cfg.iq_shape[1:]) + 1j * rng.standard_normal(cfg.iq_shape[1:]))
    iq = beat_iq(cfg, [tgt]) + coupling[None].astype(np.complex64)
    zero = cfg.chirp_loops // 2
    on = sp.range_doppler_power(iq, cfg)
    off = sp.range_doppler_power(iq, cfg, sp.SpectrumConfig(dc_removal=False))
    assert np.unravel_index(np.argmax(off), off.shape)[0] == zero            # coupling dominates
    assert np.unravel_index(np.argmax(on), on.shape) == (expected[0], expected[3])
    assert on[zero].max() < 1e-6 * on.max()


@pytest.mark.parametrize("axis", ["range", "doppler"])
def test_hann_window_suppresses_sidelobes(axis):
    cfg = preset("iq1m-indoor")
    tgt, expected = target_at(cfg, SPEC, k_r=80.5 if axis == "range" else 80.0,
                              k_v=10.5 if axis == "doppler" else 10.0)
    iq = beat_iq(cfg, [tgt])
    key = "range_window" if axis == "range" else "doppler_window"

    def sidelobe_db(win):
        # DC removal off: the removed slow-time mean of an off-bin tone would leak into zero Doppler
        p = sp.range_doppler_power(iq, cfg, sp.SpectrumConfig(dc_removal=False, **{key: win}))
        d, r = np.unravel_index(np.argmax(p), p.shape)
        prof = p[d] if axis == "range" else p[:, r]
        i = r if axis == "range" else d
        far = np.r_[prof[: i - 6], prof[i + 7:]]
        return 10 * np.log10(far.max() / prof[i])

    rect, hann_db = sidelobe_db(False), sidelobe_db(True)
    assert rect > -30.0                     # rectangular: sinc sidelobes (−13 dB first, ≈ −25 dB at 6 bins)
    assert hann_db < rect - 20.0            # Hann: far sidelobes at least 20 dB lower


def test_hann_is_unit_mean_and_positive():
    w = sp.hann(64)
    assert w.shape == (64,) and np.isclose(w.mean(), 1.0) and np.all(w > 0)


def test_range_crop_and_padding_shapes():
    cfg = preset("coloradar")
    spec = sp.SpectrumConfig(elevation_size=4, azimuth_size=16, range_crop=50)
    iq = beat_iq(cfg, [target_at(cfg, spec, 10.0, 0.0)[0]])
    assert sp.spectrum_cube(iq, cfg, spec).shape == (128, 4, 16, 50)
    assert sp.spectrum_cube(np.stack([iq, iq]), cfg, spec).shape == (2, 128, 4, 16, 50)


def test_synth_matches_independent_generator():
    cfg = preset("iq1m-bike")
    tgts = [{"r": 3.3, "v": -2.0, "az": 0.3, "el": -0.1, "amp": 2.0}, {"r": 9.0, "v": 5.0, "az": -0.6}]
    ours = beat_iq(cfg, tgts)
    theirs = point_targets_iq(cfg, [{"range_m": t["r"], "velocity_mps": t["v"], "azimuth_rad": t["az"],
                                     "elevation_rad": t.get("el", 0.0), "amplitude": t.get("amp", 1.0)}
                                    for t in tgts])
    assert theirs.dtype == np.complex64 and theirs.shape == cfg.iq_shape
    np.testing.assert_allclose(theirs, ours, atol=2e-4)


# ---- bin helpers ----------------------------------------------------------------------------------------
def test_physical_left_and_up_land_in_higher_bins():
    cfg = preset("iq1m-indoor")
    spec = sp.SpectrumConfig(elevation_size=8, azimuth_size=32)
    left_up = {"r": 3.0, "v": 0.3, "az": np.deg2rad(25.0), "el": np.deg2rad(20.0)}     # moving: DC removal
    right_down = {"r": 3.0, "v": 0.3, "az": np.deg2rad(-25.0), "el": np.deg2rad(-20.0)}  # keeps it
    pl = peak(sp.spectrum_cube(beat_iq(cfg, [left_up]), cfg, spec))
    pr = peak(sp.spectrum_cube(beat_iq(cfg, [right_down]), cfg, spec))
    assert pl[2] > 16 > pr[2] and pl[1] > 4 > pr[1]


def test_range_and_doppler_bins():
    cfg = preset("iq1m-indoor")
    r = sp.range_bins_m(cfg)
    assert r.shape == (256,) and r[0] == 0 and np.isclose(r[1], cfg.range_resolution_m)
    v = sp.doppler_bins_mps(cfg)
    assert v.shape == (64,) and v[32] == 0
    assert np.isclose(v[0], -cfg.max_velocity_mps) and v[-1] < cfg.max_velocity_mps


# ---- encodings ------------------------------------------------------------------------------------------
def test_encodings_values_and_shapes():
    x = np.array([[10j, -4.0 + 0j]], dtype=np.complex64)
    lp = sp.encode_log_phase(x, eps=0.0)
    assert lp.shape == (1, 2, 3) and lp.dtype == np.float32
    np.testing.assert_allclose(lp[0, 0], [1.0, 1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(lp[0, 1], [np.log10(4.0), 0.0, -1.0], atol=1e-6)
    g = sp.encode_grt(x, scale=1.0)
    assert g.shape == (1, 2, 2) and g.dtype == np.float32
    np.testing.assert_allclose(g[0, 1], [2.0, np.pi], atol=1e-6)
    np.testing.assert_allclose(g[0, 0], [np.sqrt(10.0), np.pi / 2], atol=1e-6)


# ---- errors ---------------------------------------------------------------------------------------------
def test_bad_shape_or_dtype_raises_format_error_naming_expected_shape():
    cfg = preset("iq1m-indoor")
    with pytest.raises(FormatError, match=r"64, 3, 4, 256"):
        sp.spectrum_cube(np.zeros((64, 3, 4, 128), np.complex64), cfg)
    with pytest.raises(FormatError, match=r"64, 3, 4, 256"):
        sp.spectrum_cube(np.zeros(cfg.iq_shape, np.float32), cfg)
    with pytest.raises(FormatError, match=r"padding"):
        sp.spectrum_cube(np.zeros(cfg.iq_shape, np.complex64), cfg,
                         sp.SpectrumConfig(elevation_size=1, azimuth_size=8))


@pytest.mark.parametrize("name", PRESET_NAMES)
@pytest.mark.parametrize("windows", [False, True])
def test_fast_range_doppler_matches_the_reference(name, windows):
    cfg = preset(name)
    spec = sp.SpectrumConfig(range_window=windows, doppler_window=windows)
    iq = beat_iq(cfg, [{"r": 2.0, "v": 0.4, "az": 0.2, "el": 0.0}, {"r": 4.5, "v": -0.3, "az": -0.4, "el": 0.1}])
    fast = sp.FastRangeDoppler(cfg, spec)
    out = fast(iq)
    ref = sp.range_doppler(iq, cfg, spec)
    assert out.dtype == np.complex64 and out.shape == ref.shape
    assert np.abs(out - ref).max() <= 1e-5 * np.abs(ref).max()
    np.testing.assert_allclose(fast.dc[0], iq.mean(axis=0), rtol=1e-5, atol=1e-7)
