"""The refiner's second gate against an IMU track (``RefineSettings.track_gate_chi2``): a refined answer the network
prior's gate refuses stands when the IMU track agrees with it and not with the prior (two of three), on closed-form
point-target frames."""

from __future__ import annotations

import os

import numpy as np
import pytest

from unrio.radar.config import preset
from unrio.radar.spectrum import SpectrumConfig, spectrum_cube
from unrio.radar.synth import point_targets_iq, static_scene_targets
from unrio.velocity.refine import RefineSettings, SpectralRefiner

os.environ.setdefault("OMP_NUM_THREADS", "1")

CFG = preset("iq1m-indoor")
SPEC = SpectrumConfig(elevation_size=2, azimuth_size=8, range_crop=128)
V = np.array([1.0, 0.3, 0.0])
NET_COV = np.diag([0.05, 0.05, 0.05]) ** 2      # an overconfident network prior …
NET_V = V + [0.35, 0.0, 0.0]                    # … 7σ off along x
TRACK_COV = np.diag([0.03, 0.03, 0.03]) ** 2


@pytest.fixture(scope="module")
def cube():
    iq = point_targets_iq(CFG, static_scene_targets(60, 1, V, el_deg=20.0), noise_std=0.05, seed=1)
    return spectrum_cube(iq, CFG, SPEC)


def refine(cube, track_v, track_source="imu", track_cov=TRACK_COV, **kw):
    ref = SpectralRefiner(CFG, (64, 2, 8, 128), RefineSettings(search_sigmas=10.0, **kw))
    track = None if track_v is None else (np.asarray(track_v, float), track_cov)
    return ref, ref.refine(cube, NET_V, NET_COV, None, track=track, track_source=track_source)


def test_without_a_track_the_outlying_prior_is_kept(cube):
    ref, r = refine(cube, None)
    assert not r.ok and r.reason == "prior_disagreement"
    assert np.allclose(r.v, NET_V)


def test_an_imu_track_that_agrees_with_the_answer_lets_it_stand(cube):
    ref, r = refine(cube, V + [0.01, -0.01, 0.0])
    assert r.ok and r.reason == "refined"
    assert np.abs(r.v[:2] - V[:2]).max() < 0.03        # the spectrum's answer, not the prior's 0.35 m/s off
    assert ref.prior_counts["track_gate"] == 1
    # unfused: the spectrum's answer and covariance alone, not pulled towards the prior it disagrees with
    _, u = refine(cube, V + [0.01, -0.01, 0.0], fuse_prior=False)
    assert np.array_equal(r.v, u.v) and np.array_equal(r.cov, u.cov)


@pytest.mark.parametrize("setting", [{"track_gate_chi2": 0.0}, {}])
def test_the_gate_is_off_at_zero_and_never_for_the_last_answer_track(cube, setting):
    source = "imu" if setting else "last"
    ref, r = refine(cube, V, track_source=source, **setting)
    assert r.reason == "prior_disagreement" and ref.prior_counts["track_gate"] == 0


def test_a_track_that_agrees_with_the_prior_keeps_it(cube):
    """Two of three the other way: prior and track agree, the answer is the outlier (val: the first moving frames of a
    lateral ride, where a wrong refined answer sat within the young track's σ)."""
    # a loose track between the two: both the answer and the prior are within its gate, so it does not outvote the prior
    ref, r = refine(cube, 0.5 * (V + NET_V), track_cov=np.diag([0.1, 0.1, 0.1]) ** 2)
    assert not r.ok and r.reason == "prior_disagreement"
    assert ref.prior_counts["track_gate"] == 0


def test_a_track_that_agrees_with_neither_keeps_the_prior(cube):
    ref, r = refine(cube, V + [-0.4, 0.3, 0.0])
    assert r.reason == "prior_disagreement" and ref.prior_counts["track_gate"] == 0
