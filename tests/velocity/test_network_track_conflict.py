"""A refined answer the IMU track disagrees with is emitted with the covariance of the two hypotheses' union
(:data:`unrio.velocity.network.TRACK_CONFLICT_INFLATE`, issue #12 H19): the answer is unchanged, its Σ grows to cover
the disagreement, an answer the track agrees with and the last-answer track are left alone."""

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
    """Stand-in for an ImuTrack: a fixed prior ``v`` with σ 0.03 m/s and the given ``source``."""

    def __init__(self, v, source="imu-anchored") -> None:
        self.v, self.source, self.counts, self.accepted = np.asarray(v, float), source, Counter(), 0

    def prior(self, t_s, key=None, imu=None):
        return self.v.copy(), np.diag([0.03, 0.03, 0.03]) ** 2

    def accept(self, *args, **kwargs) -> None:
        self.accepted += 1


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    d = tmp_path_factory.mktemp("w")
    est = network.NetworkVelocityEstimator("velocity", network.random_checkpoint("velocity", CFG, directory=d), CFG)
    iq = point_targets_iq(CFG, static_scene_targets(60, 1, V, el_deg=20.0), noise_std=0.05, seed=1)
    return est, est.infer(iq[None].astype(np.complex64))


def _measure(est, out, track, monkeypatch, on=True):
    monkeypatch.setattr(network, "TRACK_CONFLICT_INFLATE", on)
    monkeypatch.setattr(network, "EMITTED_SIGMA_AXIS_SCALE", {})   # the union alone (the σ factors apply after it)
    m = est.measurement(1.0, out, 0, "refined", track, "trace-a")
    assert isinstance(m, VelocityMeasurement) and m.info["refine"] == "refined"
    return m


def test_an_answer_the_track_disagrees_with_gets_the_union_covariance(frame, monkeypatch):
    est, out = frame
    off = V + [0.3, 0.0, 0.0]                                  # a (reset, unanchored) track 0.3 m/s off: 10 of its σ
    plain = _measure(est, out, Track(off, "imu"), monkeypatch, on=False)
    assert abs(plain.v_radar[0] - V[0]) < 0.03                 # the spectrum's answer along x, not the track's
    assert np.sqrt(plain.cov[0, 0]) < 0.1 and "refine_track_conflict" not in plain.info
    n0 = est.refine_prior_counts()["default"].get("track_conflict", 0)
    grown = _measure(est, out, Track(off, "imu"), monkeypatch)
    np.testing.assert_array_equal(grown.v_radar, plain.v_radar)             # the answer itself unchanged
    y = plain.v_radar - off
    np.testing.assert_allclose(grown.cov, plain.cov + np.diag([0.03] * 3) ** 2 + np.outer(y, y), atol=1e-12)
    assert np.sqrt(grown.cov[0, 0]) >= abs(y[0])                # the disagreement is inside 1σ
    assert grown.info["refine_track_conflict"] is True
    assert est.refine_prior_counts()["default"]["track_conflict"] == n0 + 1


@pytest.mark.parametrize("track_v, source", [(V, "imu-anchored"), (V + [0.3, 0.0, 0.0], "last")])
def test_agreeing_tracks_and_the_last_answer_track_leave_the_answer_alone(frame, monkeypatch, track_v, source):
    est, out = frame
    plain = _measure(est, out, Track(track_v, source), monkeypatch, on=False)
    shipped = _measure(est, out, Track(track_v, source), monkeypatch)
    np.testing.assert_array_equal(shipped.cov, plain.cov)
    assert "refine_track_conflict" not in shipped.info


def test_conflict_union_is_none_inside_the_gate_and_for_a_singular_sum():
    c = np.eye(3) * 0.01
    assert network._conflict_union(np.zeros(3), c, np.full(3, 0.1), c, 16.0) is None      # m2 = 1.5
    assert network._conflict_union(np.zeros(3), np.zeros((3, 3)), np.ones(3), np.zeros((3, 3)), 16.0) is None
    u = network._conflict_union(np.zeros(3), c, np.array([1.0, 0, 0]), c, 16.0)
    assert u is not None and np.isclose(u[0, 0], 1.02) and np.all(np.linalg.eigvalsh(u) > 0)
