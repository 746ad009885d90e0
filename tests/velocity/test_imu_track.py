"""The IMU-propagated tracked prior (unrio.velocity.imu_track): propagation against closed-form motion, the gravity
init, bad input as counted resets, the reset of a wrong lock, and the refiner picking the track's interval."""

from __future__ import annotations

import os

import numpy as np
import pytest

from unrio.constants import GRAVITY_MPS2
from unrio.errors import ConfigError
from unrio.types import ImuSamples
from unrio.velocity.imu_track import ImuTrack, ImuTrackSettings

os.environ.setdefault("OMP_NUM_THREADS", "1")

RATE = 100.0


def imu_block(t0: float, t1: float, f, w) -> ImuSamples:
    """Samples on ``[t0, t1]`` at RATE with specific force ``f(t)`` and gyro ``w(t)`` (callables or constants)."""
    t = np.arange(np.ceil(t0 * RATE), np.floor(t1 * RATE) + 1) / RATE
    fa = np.array([f(x) if callable(f) else f for x in t], dtype=float)
    wa = np.array([w(x) if callable(w) else w for x in t], dtype=float)
    return ImuSamples(t, fa.reshape(-1, 3), wa.reshape(-1, 3))


def rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


LEVEL_F = np.array([0.0, 0.0, GRAVITY_MPS2])   # a level IMU at rest measures +g up


def test_prior_follows_acceleration_and_a_turn_with_the_lever_arm():
    """At rest 0.5 s, 2 m/s² forward for 2 s, then a 0.5 rad/s turn at 4 m/s for 1 s, no radar answer after the
    at-rest one: the predicted radar velocity (radar yawed 30°, lever arm 0.5/0.3 m) follows the truth."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rz(np.radians(30.0)), [0.5, 0.3, 0.0]
    tr = ImuTrack(T, "mti3")
    r_turn = 0.5

    t_go, t_turn = 0.55, 2.55     # the motion starts after the at-rest frame's accelerometer window

    def f(t):      # specific force in the body frame: a_b + ω × v_b − g_b
        if t < t_go:
            return LEVEL_F
        if t < t_turn:
            return LEVEL_F + [2.0, 0.0, 0.0]
        return LEVEL_F + [0.0, r_turn * 4.0, 0.0]   # centripetal: ω × v_b

    def w(t):
        return [0.0, 0.0, r_turn if t >= t_turn else 0.0]

    def v_body(t):
        return np.array([0.0 if t < t_go else min(2.0 * (t - t_go), 4.0), 0.0, 0.0])

    imu = imu_block(0.0, 3.5, f, w)
    assert tr.prior(0.5, "a", imu) is None            # nothing fused yet
    tr.accept(0.5, np.zeros(3), 0.04 ** 2 * np.eye(3), "a", at_rest=True)
    assert tr.anchored and tr.source == "imu-anchored"
    for t in np.arange(0.6, 3.5001, 0.1):
        v, cov = tr.prior(float(t), "a", imu)
    wb = np.array([0.0, 0.0, r_turn])
    truth = rz(np.radians(30.0)).T @ (v_body(3.5) + np.cross(wb, [0.5, 0.3, 0.0]))
    assert np.abs(v - truth).max() < 0.03
    # the lever arm term is in (0.25 m/s here), and σ covers the error without being useless
    assert np.abs(rz(np.radians(30.0)).T @ v_body(3.5) - truth).max() > 0.1
    # 3 s without a radar answer: σ ≈ gravity_sigma_rest · 3 s (0.6 m/s) covers the error, still under one v_max
    assert np.all(np.abs(v - truth) < 3 * np.sqrt(np.diag(cov))) and np.sqrt(cov[0, 0]) < 1.0


def test_gravity_from_the_accelerometer_at_rest_has_its_length_fixed():
    """A tilted IMU at rest with an accelerometer bias along gravity: g_b = −f̄·g/|f̄| (|g_b| = 9.81), so coasting at
    rest for 2 s does not invent a velocity."""
    roll = np.radians(10.0)
    f = 1.01 * GRAVITY_MPS2 * np.array([0.0, np.sin(roll), np.cos(roll)])   # 1 % scale error
    tr = ImuTrack(np.eye(4), "mti3")
    imu = imu_block(0.0, 3.0, f, [0.0, 0.0, 0.0])
    tr.prior(1.0, "a", imu)
    tr.accept(1.0, np.zeros(3), 0.04 ** 2 * np.eye(3), "a", at_rest=True)
    assert np.linalg.norm(tr.x[3:]) == pytest.approx(GRAVITY_MPS2)
    np.testing.assert_allclose(tr.x[3:] / GRAVITY_MPS2, -f / np.linalg.norm(f), atol=1e-9)
    v, _ = tr.prior(3.0, "a", imu)
    assert np.linalg.norm(v) < 0.25   # the 1 % (0.1 m/s²) along gravity is what is left


def test_bad_imu_and_time_are_counted_resets_never_a_prior():
    tr = ImuTrack(np.eye(4), "mti3")
    imu = imu_block(0.0, 2.0, LEVEL_F, [0.0, 0.0, 0.0])
    tr.prior(0.5, "a", imu)
    tr.accept(0.5, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
    assert tr.prior(0.6, "a", imu) is not None
    bad = ImuSamples(imu.t_s.copy(), imu.acc.copy(), imu.gyro.copy())
    bad.acc[65] = np.nan
    assert tr.prior(0.7, "a", bad) is None and tr.counts["bad_imu"] == 1
    assert tr.x is None and not tr.anchored                 # reset: the next prior waits for an answer
    assert tr.prior(0.8, "a", imu) is None
    tr.accept(0.8, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
    assert tr.prior(0.7, "a", imu) is None and tr.counts["time_backwards"] == 1
    tr.accept(0.7, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
    gap = ImuSamples(imu.t_s[imu.t_s < 0.75], imu.acc[imu.t_s < 0.75], imu.gyro[imu.t_s < 0.75])
    assert tr.prior(1.2, "a", gap) is None and tr.counts["imu_gap"] == 1
    back = ImuSamples(imu.t_s[::-1].copy(), imu.acc, imu.gyro)      # time going backwards inside the block
    assert tr.prior(1.3, "a", back) is None and tr.counts["bad_imu"] == 2
    with pytest.raises(ConfigError, match="imu_preset"):
        ImuTrack(np.eye(4), "no-such-imu")
    with pytest.raises(ConfigError, match="reset_after"):
        ImuTrackSettings(reset_after=0)
    with pytest.raises(ConfigError, match="T_body_radar"):
        ImuTrack(np.full((4, 4), np.nan), "mti3")


def test_a_track_locked_on_a_wrong_interval_is_reset_by_persistent_disagreement():
    """Anchored one interval (3.58 m/s) too high; every answer disagrees: the first reset_after − 1 are refused, then
    the velocity is reset onto the answers (gravity kept) and the track is no longer anchored."""
    st = ImuTrackSettings(reset_after=3)
    tr = ImuTrack(np.eye(4), "mti3", st)
    imu = imu_block(0.0, 3.0, LEVEL_F, [0.0, 0.0, 0.0])
    truth = np.array([2.0, 0.1, 0.0])
    tr.prior(0.5, "a", imu)
    tr.accept(0.5, truth + [3.58, 0.0, 0.0], 0.04 ** 2 * np.eye(3), "a", at_rest=True)   # a wrong lock
    g0 = tr.x[3:].copy()
    for k in range(1, 4):
        t = 0.5 + 0.1 * k
        v, _ = tr.prior(t, "a", imu)
        assert abs(v[0] - truth[0]) > 3.0                      # still the wrong interval before the reset
        tr.accept(t, truth, 0.03 ** 2 * np.eye(3), "a")
    assert tr.counts["gated"] == 3 and tr.counts["reset_disagreement"] == 1
    assert not tr.anchored and tr.source == "imu"
    np.testing.assert_allclose(tr.x[3:], g0)
    v, _ = tr.prior(0.9, "a", imu)
    assert np.abs(v - truth).max() < 0.05
    tr.accept(0.9, truth, 0.03 ** 2 * np.eye(3), "a")
    assert tr.counts["fused"] == 1


def test_an_answer_that_agrees_clears_the_disagreement_count():
    tr = ImuTrack(np.eye(4), "mti3", ImuTrackSettings(reset_after=3))
    imu = imu_block(0.0, 3.0, LEVEL_F, [0.0, 0.0, 0.0])
    tr.prior(0.5, "a", imu)
    tr.accept(0.5, np.zeros(3), 0.04 ** 2 * np.eye(3), "a", at_rest=True)
    for k, off in enumerate([3.58, 3.58, 0.0, 3.58, 3.58, 0.0]):   # never three in a row
        t = 0.6 + 0.1 * k
        tr.prior(t, "a", imu)
        tr.accept(t, np.array([off, 0.0, 0.0]), 0.03 ** 2 * np.eye(3), "a")
    assert tr.counts["gated"] == 4 and tr.counts["reset_disagreement"] == 0 and tr.anchored


# ---- the refiner with an IMU track (closed-form point-target frames, as tests/velocity/test_refine.py) -------------
def _frames():
    from unrio.radar.config import preset
    from unrio.radar.spectrum import SpectrumConfig, spectrum_cube
    from unrio.radar.synth import point_targets_iq, static_scene_targets

    cfg = preset("iq1m-indoor")
    spec = SpectrumConfig(elevation_size=2, azimuth_size=8, range_crop=128)

    def frame(v, seed):
        iq = point_targets_iq(cfg, static_scene_targets(60, seed, v, el_deg=20.0), noise_std=0.05, seed=seed)
        return spectrum_cube(iq, cfg, spec), np.fft.fft(iq.sum(axis=0), axis=-1)[..., :128]

    return cfg, frame


def _ride(tr, ref, frame, v_true, prior, n, t0=0.5, dt=0.1):
    imu = imu_block(0.0, t0 + n * dt + 0.1, LEVEL_F, [0.0, 0.0, 0.0])
    out = []
    for k in range(1, n + 1):
        t = t0 + k * dt
        tp = tr.prior(t, "a", imu)
        cube, dc = frame(v_true, 30 + k)
        r = ref.refine(cube, prior, np.diag([0.2, 0.2, 0.05]) ** 2, dc, track=tp, track_source=tr.source)
        if r.ok:
            tr.accept(t, r.v, r.cov, "a", at_rest=r.reason == "at_rest")
        out.append(r)
    return out


def test_an_anchored_track_picks_the_interval_the_network_prior_missed():
    from unrio.velocity.refine import SpectralRefiner

    cfg, frame = _frames()
    step = 2 * cfg.max_velocity_mps
    v = np.array([2.8, 0.1, 0.0])
    tr = ImuTrack(np.eye(4), "mti3")
    tr.prior(0.5, "a", imu_block(0.0, 0.5, LEVEL_F, [0.0, 0.0, 0.0]))
    tr.accept(0.5, v, 0.04 ** 2 * np.eye(3), "a", at_rest=True)       # anchored in the right interval
    ref = SpectralRefiner(cfg, (64, 2, 8, 128))
    res = _ride(tr, ref, frame, v, v + [0.1, 0.05, 0.0] - [step, 0.0, 0.0], 3)
    assert all(r.ok and r.picked and r.prior == "imu" for r in res)
    assert max(np.abs(r.v[:2] - v[:2]).max() for r in res) < 0.05
    # the slower network interval never challenges an anchored track (the support favours slower hypotheses)
    assert ref.prior_counts["imu"] == 3 and ref.prior_counts["challenged"] == 0 and tr.counts["fused"] == 3
    # the same frames with the last-answer competition alone (an unanchored IMU track) need the spectrum to decide
    assert SpectralRefiner(cfg, (64, 2, 8, 128)).track_picks(None) is False


def test_a_wrong_lock_loses_to_a_clearly_better_supported_network_interval_and_resets():
    from unrio.velocity.refine import SpectralRefiner

    cfg, frame = _frames()
    step = 2 * cfg.max_velocity_mps
    v = np.array([2.8, 0.1, 0.0])
    tr = ImuTrack(np.eye(4), "mti3", ImuTrackSettings(reset_after=3))
    tr.prior(0.5, "a", imu_block(0.0, 0.5, LEVEL_F, [0.0, 0.0, 0.0]))
    # locked one interval low: what a false "at rest" anchor makes (too-fast locks cannot come from one)
    tr.accept(0.5, v - [step, 0.0, 0.0], 0.04 ** 2 * np.eye(3), "a", at_rest=True)
    ref = SpectralRefiner(cfg, (64, 2, 8, 128))
    res = _ride(tr, ref, frame, v, v + [0.1, 0.05, 0.0], 10)
    assert ref.prior_counts["challenged"] >= 3                 # the network prior's own interval won the support
    # frames the refiner kept (weak support) neither fuse nor clear the count: three refused answers reset it
    assert tr.counts["gated"] == 3 and tr.counts["reset_disagreement"] == 1 and not tr.anchored
    assert np.abs(res[-1].v[:2] - v[:2]).max() < 0.05
    # the track's prediction is in the right interval after the reset
    p, _ = tr.prior(1.6, "a", imu_block(0.0, 1.7, LEVEL_F, [0.0, 0.0, 0.0]))
    assert abs(p[0] - v[0]) < 0.2


def test_network_front_end_uses_the_imu_track_only_on_traces_with_an_imu(tmp_path):
    from unrio.radar.config import preset
    from unrio.velocity.network import NetworkFrontEnd, NetworkVelocityEstimator, random_checkpoint

    cfg = preset("iq1m-indoor")
    est = NetworkVelocityEstimator("velocity", random_checkpoint("velocity", cfg, directory=tmp_path), cfg)
    fe = NetworkFrontEnd(est, "refined", imu_track=True, imu_preset="gx5")
    assert fe.imu_track is not None and "imu_track" in fe.describe()

    class NoImu:
        T_body_radar = np.eye(4)

        def imu(self):
            raise OSError("no imu channel")

    class WithImu(NoImu):
        def imu(self):
            return imu_block(0.0, 1.0, LEVEL_F, [0.0, 0.0, 0.0])

    class F:
        def __init__(self, trace):
            self.trace = trace

    assert fe._track_for(F(NoImu()), "k1") is fe.track
    assert fe._track_for(F(WithImu()), "k2") is fe.imu_track
    assert NetworkFrontEnd(est, "refined", imu_track=False).imu_track is None
    assert NetworkFrontEnd(est, "default", imu_track=True).imu_track is None


def test_a_clearly_moving_anchored_track_overrules_the_at_rest_test(monkeypatch):
    """At a whole number of intervals the static world wraps to zero Doppler and the at-rest tests fire (held-out
    test outdoor-fast-001 at 7.05 m/s); an anchored IMU track at 4.9 m/s ± 0.05 refines the frame instead."""
    from unrio.velocity.refine import SpectralRefiner

    cfg, frame = _frames()
    v = np.array([2 * 2 * cfg.max_velocity_mps, 0.0, 0.0])        # two intervals
    cube, dc = frame(v, 3)
    prior, pcov = np.array([0.05, 0.0, 0.0]), np.diag([0.2, 0.2, 0.05]) ** 2
    ref = SpectralRefiner(cfg, (64, 2, 8, 128))
    monkeypatch.setattr(ref, "dc_ratio", lambda dc_, x_: 1e3)     # what such a frame's zero-Doppler energy shows
    assert ref.refine(cube, prior, pcov, dc).reason == "at_rest"
    r = ref.refine(cube, prior, pcov, dc, track=(v, 0.05 ** 2 * np.eye(3)), track_source="imu-anchored")
    assert r.ok and r.reason == "refined" and r.prior == "imu" and np.abs(r.v[:2] - v[:2]).max() < 0.05
    assert ref.prior_counts["rest_overruled"] == 1
    # not anchored (the same track competing as the last answer does): the at-rest answer stands
    assert ref.refine(cube, prior, pcov, dc, track=(v, 0.05 ** 2 * np.eye(3)), track_source="imu").reason == "at_rest"
