"""The prior's axes in the refined read-out's fusion (RefineSettings.fuse_prior_axes) and the per-preset refine settings
(network.REFINE_SETTINGS): ColoRadar's velocity head claims σ_y ≈ 0.01 m/s on longboard rides with a 0.04 m/s y error
(issue #12, H16), and the full product handed it the answer's y."""

from __future__ import annotations

import os

import numpy as np
import pytest

from unrio.errors import ConfigError
from unrio.radar.config import preset
from unrio.radar.spectrum import SpectrumConfig, spectrum_cube
from unrio.radar.synth import point_targets_iq, static_scene_targets
from unrio.velocity.refine import RefineSettings, SpectralRefiner

os.environ.setdefault("OMP_NUM_THREADS", "1")

CFG = preset("iq1m-indoor")
SPEC = SpectrumConfig(elevation_size=2, azimuth_size=8, range_crop=128)  # the network front end's cube (cpu preset)


def frame(v, seed=1, n=60, noise=0.05):
    """A closed-form static-scene frame (as tests/velocity/test_refine.py): the cube and the chirp sum's range FFT."""
    iq = point_targets_iq(CFG, static_scene_targets(n, seed, v, el_deg=20.0), noise_std=noise, seed=seed)
    return spectrum_cube(iq, CFG, SPEC), np.fft.fft(iq.sum(axis=0), axis=-1)[..., :128]


def refiner(**kw) -> SpectralRefiner:
    return SpectralRefiner(CFG, (64, 2, 8, 128), RefineSettings(**kw))

#: a forward-moving frame's network prior, wrong by 0.05 m/s in v_y with σ_y 0.01 (5σ, the gate still passes it: its
#: v_x, v_z are right within their σ) and off by 0.08 in v_z, where the spectrum of two elevation rows sees little
PRIOR_ERR = np.array([0.0, 0.05, 0.08])
PRIOR_COV = np.diag([0.15, 0.01, 0.05]) ** 2


@pytest.mark.parametrize("vx,seed", [(1.2, 1), (1.4, 4)])
def test_prior_fused_in_z_only_leaves_the_refined_y_and_keeps_the_prior_in_z(vx, seed):
    v = np.array([vx, 0.0, 0.0])
    cube, dc = frame(v, seed=seed)
    prior = v + PRIOR_ERR
    full = refiner().refine(cube, prior, PRIOR_COV, dc)
    zonly = refiner(fuse_prior_axes=(2,)).refine(cube, prior, PRIOR_COV, dc)
    unfused = refiner(fuse_prior=False).refine(cube, prior, PRIOR_COV, dc)
    assert full.reason == zonly.reason == unfused.reason == "refined"
    # the full product takes y from the overconfident prior (about half its error), the refined y alone is right
    assert abs(full.v[1] - v[1]) > 0.015 and abs(unfused.v[1] - v[1]) < 0.005
    # z only: the refined y stands, with its own σ_y (not the prior's 0.01 folded in)
    assert abs(zonly.v[1] - v[1]) < 0.005
    assert np.sqrt(zonly.cov[1, 1]) > 1.2 * np.sqrt(full.cov[1, 1])
    # ... and the prior still keeps z: the product with the prior's z marginal, exactly
    i_ref = np.linalg.inv(unfused.cov)
    i_pri = np.zeros((3, 3))
    i_pri[2, 2] = 1.0 / PRIOR_COV[2, 2]
    cov = np.linalg.inv(i_ref + i_pri)
    np.testing.assert_allclose(zonly.cov, cov, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(zonly.v, cov @ (i_ref @ unfused.v + i_pri @ prior), rtol=0, atol=1e-9)
    assert zonly.cov[2, 2] < 0.6 * unfused.cov[2, 2]


def test_coloradar_refined_velocity_fuses_the_prior_in_z_only_the_rest_in_all_axes(tmp_path):
    """ColoRadar's refined velocity read-out fuses only the prior's v_z; IQ1M presets, other branches on ColoRadar and
    presets without an entry keep the full product (their answers unchanged)."""
    from unrio.velocity.network import NetworkVelocityEstimator, random_checkpoint, refine_settings

    assert refine_settings("velocity", "default", "coloradar") == {"fuse_prior_axes": (2,)}
    for branch, name in (("doppler", "coloradar"), ("doppler-unc", "coloradar"), ("doppler", "iq1m-indoor"),
                         ("velocity", "a-preset-without-entry")):
        assert refine_settings(branch, "default", name) == {}
    # iq1m-indoor velocity: the cell direction model (H23) and the row calibration's floor (H24), the full product
    assert set(refine_settings("velocity", "default", "iq1m-indoor")) == {"elevation_spread_sine",
                                                                          "calibrated_z_floor_mps"}
    assert refine_settings("doppler", "unc", "coloradar") == {}
    for radar, want in ((CFG, (0, 1, 2)), (preset("iq1m-outdoor"), (0, 1, 2)), (preset("coloradar"), (2,))):
        est = NetworkVelocityEstimator("velocity", random_checkpoint("velocity", radar, directory=tmp_path / radar.name),
                                       radar)
        assert est.refiner("default").settings.fuse_prior_axes == want
        assert est.refiner("default").settings.fuse_prior   # the prior still keeps v_z on every preset


@pytest.mark.parametrize("value", [(), (3,), (2, 0), (1, 1), ("z",), (True,), (-1,), 2, "z"])
def test_fuse_prior_axes_out_of_range_names_the_field(value):
    with pytest.raises(ConfigError, match="'fuse_prior_axes'"):
        RefineSettings(fuse_prior_axes=value)


def test_fuse_prior_axes_accepts_a_list_and_stores_a_tuple():
    assert RefineSettings(fuse_prior_axes=[1, 2]).fuse_prior_axes == (1, 2)
