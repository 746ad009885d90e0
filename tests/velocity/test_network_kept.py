"""What the refined read-out emits on a frame where the refiner kept the prior in a picked interval
(:data:`unrio.velocity.network.KEPT_PRIOR`, issue #12 H15): the kept prior's covariance is inflated by the fitted σ
(or, with the ``reject`` policy, the frame becomes a Rejection the runner counts), frames kept without a picked
interval are left as they were."""

from __future__ import annotations

import os
from collections import Counter

import numpy as np
import pytest

import unrio.velocity.network as network
from unrio.errors import ConfigError
from unrio.radar.config import preset
from unrio.runner.loop import _summary_key
from unrio.velocity.measurement import Rejection, VelocityMeasurement

os.environ.setdefault("OMP_NUM_THREADS", "1")

CFG = preset("iq1m-indoor")


class AnchoredTrack:
    """Stand-in for an :class:`~unrio.velocity.imu_track.ImuTrack` anchored at rest and now moving at 5 m/s along the
    boresight with σ 0.05 m/s: certain enough to pick the interval (and to overrule the at-rest test)."""

    source = "imu-anchored"

    def __init__(self) -> None:
        self.counts: Counter = Counter()
        self.accepted = 0

    def prior(self, t_s, key=None, imu=None):
        return np.array([5.0, 0.0, 0.0]), np.diag([0.05, 0.05, 0.05]) ** 2

    def accept(self, *args, **kwargs) -> None:
        self.accepted += 1


@pytest.fixture(scope="module")
def kept_frame(tmp_path_factory):
    """A random-weight velocity estimator and the network pass of an empty frame (zero IQ: no cell to refine on,
    so the refiner keeps the prior)."""
    d = tmp_path_factory.mktemp("w")
    est = network.NetworkVelocityEstimator("velocity", network.random_checkpoint("velocity", CFG, directory=d), CFG)
    out = est.infer(np.zeros((1,) + CFG.iq_shape, dtype=np.complex64))
    return est, out


def _measure(est, out, policy, monkeypatch, track=True):
    monkeypatch.setattr(network, "KEPT_PRIOR", policy)
    tk = AnchoredTrack() if track else None
    return est.measurement(1.0, out, 0, "refined", tk, "trace-a"), tk


def test_shipped_policy_inflates_a_kept_picked_frame_by_the_fitted_sigma(kept_frame, monkeypatch):
    est, out = kept_frame
    keep, tk = _measure(est, out, "keep", monkeypatch)
    assert isinstance(keep, VelocityMeasurement)
    assert keep.info["refine"] not in ("refined", "at_rest") and keep.info["refine_picked"] is True
    assert tk.accepted == 0                               # a kept frame never feeds the track
    monkeypatch.undo()
    assert network.KEPT_PRIOR == "inflate"                # the shipped read-out
    shipped, _ = _measure(est, out, network.KEPT_PRIOR, monkeypatch)
    add = np.square(np.asarray(network.KEPT_PRIOR_SIGMA_MPS))
    np.testing.assert_array_equal(shipped.v_radar, keep.v_radar)      # the same prior, only its Σ grows
    np.testing.assert_allclose(shipped.cov - keep.cov, np.diag(add), atol=1e-12)
    # the fitted horizontal σ (val kept frames, ≤2σ ≥ 0.95) is a floor under every kept frame, however confident the
    # head is on it
    floor = np.asarray(network.KEPT_PRIOR_SIGMA_MPS[:2])
    assert (floor > 0).all() and (np.sqrt(np.diag(shipped.cov))[:2] >= floor - 1e-12).all()
    assert shipped.info["refine_kept_sigma_mps"] == tuple(network.KEPT_PRIOR_SIGMA_MPS)


def test_reject_policy_turns_a_kept_picked_frame_into_a_counted_rejection(kept_frame, monkeypatch):
    est, out = kept_frame
    keep, _ = _measure(est, out, "keep", monkeypatch)
    rej, tk = _measure(est, out, "reject", monkeypatch)
    assert isinstance(rej, Rejection) and rej.source.endswith(":refined")
    assert rej.reason == f"refine_kept:{keep.info['refine']}"
    assert _summary_key(rej.reason) == rej.reason          # metrics.json 'rejections' counts it under this key
    assert tk.accepted == 0


@pytest.mark.parametrize("policy", ["inflate", "reject"])
def test_a_frame_kept_without_a_picked_interval_is_unchanged(kept_frame, monkeypatch, policy):
    est, out = kept_frame
    keep, _ = _measure(est, out, "keep", monkeypatch, track=False)
    other, _ = _measure(est, out, policy, monkeypatch, track=False)
    assert keep.info["refine_picked"] is False and isinstance(other, VelocityMeasurement)
    np.testing.assert_array_equal(other.cov, keep.cov)


def test_an_unknown_policy_names_the_constant(kept_frame, monkeypatch):
    est, out = kept_frame
    with pytest.raises(ConfigError, match="KEPT_PRIOR"):
        _measure(est, out, "drop", monkeypatch)
