"""The emitted Σ of the refined read-out (issue #12, H35): the per-axis σ factors of
:data:`unrio.velocity.network.EMITTED_SIGMA_AXIS_SCALE` scale the pose graph's Σ and leave the answer and the IMU track's
view of it alone; :data:`~unrio.velocity.network.TRACK_CONFLICT_KEPT` grows the Σ of a kept (unrefined) prior that an
IMU track disagrees with to the two hypotheses' union."""

from __future__ import annotations

import os
from collections import Counter

import numpy as np
import pytest

import unrio.velocity.network as network
from unrio.radar.config import preset
from unrio.radar.synth import point_targets_iq, static_scene_targets
from unrio.velocity.measurement import VelocityMeasurement

os.environ.setdefault("OMP_NUM_THREADS", "1")

CFG = preset("iq1m-indoor")
V = np.array([0.8, 0.2, 0.0])


class Track:
    """Stand-in for an ImuTrack: a fixed prior ``v`` (σ 0.03 m/s); records the Σ of every accepted answer."""

    def __init__(self, v, source="imu-anchored") -> None:
        self.v, self.source, self.counts, self.accepted = np.asarray(v, float), source, Counter(), []

    def prior(self, t_s, key=None, imu=None):
        return self.v.copy(), np.diag([0.03, 0.03, 0.03]) ** 2

    def accept(self, t_s, v, cov, *args, **kwargs) -> None:
        self.accepted.append(np.array(cov))


@pytest.fixture(scope="module")
def est(tmp_path_factory):
    d = tmp_path_factory.mktemp("w")
    return network.NetworkVelocityEstimator("velocity", network.random_checkpoint("velocity", CFG, directory=d), CFG)


@pytest.fixture(scope="module")
def scene(est):
    iq = point_targets_iq(CFG, static_scene_targets(60, 1, V, el_deg=20.0), noise_std=0.05, seed=1)
    return est.infer(iq[None].astype(np.complex64))


@pytest.fixture(scope="module")
def noise(est):
    """A frame of white noise: nothing for the refinement to fit, the prior is kept."""
    rng = np.random.default_rng(3)
    shape = point_targets_iq(CFG, static_scene_targets(4, 1, V), noise_std=0.05, seed=1).shape
    iq = (rng.normal(0, 30, shape) + 1j * rng.normal(0, 30, shape)).astype(np.complex64)
    return est.infer(iq[None])


def test_the_axis_factors_scale_the_emitted_sigma_only(est, scene, monkeypatch):
    plain_track, scaled_track = Track(V), Track(V)
    monkeypatch.setattr(network, "EMITTED_SIGMA_AXIS_SCALE", {})
    plain = est.measurement(1.0, scene, 0, "refined", plain_track, "trace-a")
    monkeypatch.setitem(network.EMITTED_SIGMA_AXIS_SCALE, CFG.name, {("velocity", "default"): (1.0, 1.0, 0.5)})
    scaled = est.measurement(1.0, scene, 0, "refined", scaled_track, "trace-b")
    assert isinstance(plain, VelocityMeasurement) and plain.info["refine"] == "refined"
    np.testing.assert_array_equal(scaled.v_radar, plain.v_radar)
    d = np.array([1.0, 1.0, 0.5])
    np.testing.assert_allclose(scaled.cov, plain.cov * np.outer(d, d), rtol=1e-12)
    assert np.isclose(np.sqrt(scaled.cov[2, 2]), 0.5 * np.sqrt(plain.cov[2, 2]))
    np.testing.assert_array_equal(scaled_track.accepted[-1], plain_track.accepted[-1])   # the track saw the unscaled Σ
    assert scaled.info["emitted_sigma_axis_scale"] == (1.0, 1.0, 0.5) and "emitted_sigma_axis_scale" not in plain.info


def test_the_axis_factors_look_up_the_preset_then_the_default_table(monkeypatch):
    monkeypatch.setattr(network, "EMITTED_SIGMA_AXIS_SCALE", {"default": {("velocity", "default"): (1, 1, 0.8)},
                                                              "iq1m-outdoor": {("velocity", "default"): (1, 1, 0.5)}})
    assert network.emitted_sigma_axis_scale("velocity", "default", "iq1m-outdoor") == (1.0, 1.0, 0.5)
    assert network.emitted_sigma_axis_scale("velocity", "default", "iq1m-indoor") == (1.0, 1.0, 0.8)
    assert network.emitted_sigma_axis_scale("doppler", "default", "iq1m-indoor") is None


@pytest.mark.parametrize("on", [False, True])
def test_a_kept_prior_the_track_disagrees_with_gets_the_union_covariance_when_on(est, noise, monkeypatch, on):
    monkeypatch.setattr(network, "TRACK_CONFLICT_KEPT", False)
    monkeypatch.setattr(network, "EMITTED_SIGMA_AXIS_SCALE", {})
    v0, c0 = est.readout(noise, "default")
    far = v0[0] + np.array([3.0, 0.0, 0.0]) + 10 * np.sqrt(np.diag(c0[0]))   # far outside the gate
    plain = est.measurement(1.0, noise, 0, "refined", Track(far), "trace-c")
    assert isinstance(plain, VelocityMeasurement) and plain.info["refine"] != "refined"   # the prior was kept
    monkeypatch.setattr(network, "TRACK_CONFLICT_KEPT", on)
    n0 = est.refine_prior_counts()["default"].get("kept_conflict", 0)
    m = est.measurement(1.0, noise, 0, "refined", Track(far), "trace-d")
    np.testing.assert_array_equal(m.v_radar, plain.v_radar)
    if not on:
        np.testing.assert_array_equal(m.cov, plain.cov)
        assert "refine_track_conflict" not in m.info
        return
    y = plain.v_radar - far
    np.testing.assert_allclose(m.cov, plain.cov + np.diag([0.03] * 3) ** 2 + np.outer(y, y), rtol=1e-9, atol=1e-12)
    assert np.sqrt(m.cov[0, 0]) >= abs(y[0]) and m.info["refine_track_conflict"] is True
    assert est.refine_prior_counts()["default"]["kept_conflict"] == n0 + 1
