"""The IMU-propagated tracked prior (unrio.velocity.imu_track): propagation against closed-form motion, the gravity
init, bad input as counted resets, the reset of a wrong lock, and the refiner picking the track's interval."""

from __future__ import annotations

import os

import numpy as np
import pytest

from unrio.constants import GRAVITY_MPS2, IMU_NOISE
from unrio.errors import ConfigError
from unrio.types import ImuSamples
from unrio.velocity.imu_track import ImuTrack, ImuTrackSettings, imu_noise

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


def test_gravity_at_rest_is_the_accelerometer_mean_so_coasting_at_rest_does_not_drift():
    """A tilted IMU at rest with a 1 % scale error along gravity: at rest g_b = −f̄ (the bias cancels), so coasting
    2 s at rest keeps v ≈ 0 (fixing |g_b| to 9.81 left 0.1 m/s² along gravity: |v| = 0.196 m/s, H11 finding 9); a
    moving init takes only the direction of f̄ (it carries the acceleration), |g_b| = 9.81."""
    roll = np.radians(10.0)
    f = 1.01 * GRAVITY_MPS2 * np.array([0.0, np.sin(roll), np.cos(roll)])   # 1 % scale error
    tr = ImuTrack(np.eye(4), "mti3")
    imu = imu_block(0.0, 3.0, f, [0.0, 0.0, 0.0])
    tr.prior(1.0, "a", imu)
    tr.accept(1.0, np.zeros(3), 0.04 ** 2 * np.eye(3), "a", at_rest=True)
    np.testing.assert_allclose(tr.x[3:], -f, atol=1e-9)
    v, _ = tr.prior(3.0, "a", imu)
    assert np.linalg.norm(v) < 0.01
    moving = ImuTrack(np.eye(4), "mti3")
    moving.prior(1.0, "a", imu)
    moving.accept(1.0, np.array([3.0, 0.0, 0.0]), 0.04 ** 2 * np.eye(3), "a", at_rest=False)
    assert np.linalg.norm(moving.x[3:]) == pytest.approx(GRAVITY_MPS2)


def test_bad_imu_and_time_are_counted_resets_never_a_prior():
    tr = ImuTrack(np.eye(4), "mti3")
    imu = imu_block(0.0, 2.0, LEVEL_F, [0.0, 0.0, 0.0])
    assert tr.prior(0.5, "a", None) is None and tr.counts["no_imu"] == 0   # nothing to forget yet
    tr.prior(0.5, "a", imu)
    tr.accept(0.5, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
    assert tr.prior(0.6, "a", imu) is not None
    # one non-finite sample is dropped (counted), not a reset of the whole track
    nan = ImuSamples(imu.t_s.copy(), imu.acc.copy(), imu.gyro.copy())
    nan.acc[65] = np.nan
    assert tr.prior(0.7, "a", nan) is not None and tr.counts["imu_dropped"] == 1 and tr.counts["bad_imu"] == 0
    short = ImuSamples(imu.t_s, imu.acc[:, :2], imu.gyro)           # the wrong shape
    assert tr.prior(0.75, "a", short) is None and tr.counts["bad_imu"] == 1
    assert tr.x is None and not tr.anchored                 # reset: the next prior waits for an answer
    assert tr.prior(0.8, "a", imu) is None
    tr.accept(0.8, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
    assert tr.prior(0.7, "a", imu) is None and tr.counts["time_backwards"] == 1
    tr = ImuTrack(np.eye(4), "mti3")          # a fresh buffer: the one above holds the whole block
    tr.prior(0.7, "a", imu_block(0.0, 0.7, LEVEL_F, [0.0, 0.0, 0.0]))
    tr.accept(0.7, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
    gap = ImuSamples(imu.t_s[imu.t_s < 0.75], imu.acc[imu.t_s < 0.75], imu.gyro[imu.t_s < 0.75])
    assert tr.prior(1.2, "a", gap) is None and tr.counts["imu_gap"] == 1
    tr.prior(1.25, "a", imu)
    tr.accept(1.25, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
    assert tr.prior(float("nan"), "a", imu) is None and tr.counts["bad_time"] == 1 and tr.x is None
    tr.prior(1.3, "a", imu)
    tr.accept(1.3, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
    assert tr.prior(1.4, "a", ImuSamples(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))) is not None  # buffered
    tr2 = ImuTrack(np.eye(4), "mti3")
    tr2.prior(0.5, "a", imu)
    tr2.accept(0.5, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
    back = ImuSamples(imu.t_s[::-1].copy(), imu.acc, imu.gyro)      # time going backwards inside the block
    assert tr2.prior(1.3, "a", back) is None and tr2.counts["bad_imu"] == 1
    with pytest.raises(ConfigError, match="imu_preset"):
        ImuTrack(np.eye(4), "no-such-imu")
    with pytest.raises(ConfigError, match="reset_after"):
        ImuTrackSettings(reset_after=0)
    for name in ("rest_gyro_rps", "rest_accel_spread_mps2"):
        with pytest.raises(ConfigError, match=name):
            ImuTrackSettings(**{name: float("nan")})
    with pytest.raises(ConfigError, match="T_body_radar"):
        ImuTrack(np.full((4, 4), np.nan), "mti3")
    from unrio.velocity.refine import RefineSettings

    for bad_mps in (float("nan"), -0.1):   # the refiner's moving-track rule: a NaN compared False (rule off)
        with pytest.raises(ConfigError, match="track_moving_mps"):
            RefineSettings(track_moving_mps=bad_mps)


def _tiles(imu: ImuSamples, times):
    """The runner's bundles: samples on [t_prev, t] (sharing the end sample), from sync.imu_between."""
    from unrio.datasets.sync import imu_between

    return [imu_between(imu, t0, t1)[0] for t0, t1 in zip(times[:-1], times[1:], strict=True)]


def test_a_frame_fed_but_refused_keeps_its_interval_and_a_frame_never_fed_is_a_counted_gap():
    """2 m/s² forward from 0.51 s, frames every 0.05 s (under max_gap_s): a frame whose IMU is fed but that never
    reaches prior() (the input gate, a WLS error) still moves the track; a frame never fed is ``imu_gap``, not a held
    sample (H11 finding 2: 0.11 m/s RMS prediction error per lost 0.05 s)."""
    imu = imu_block(0.0, 2.0, lambda t: LEVEL_F + ([2.0, 0.0, 0.0] if t >= 0.505 else 0.0), [0.0, 0.0, 0.0])
    times = np.round(np.arange(0.45, 1.5001, 0.05), 10)
    tiles = _tiles(imu, times)
    for skip_feed, expect_gap in ((False, 0), (True, 1)):
        tr = ImuTrack(np.eye(4), "mti3")
        tr.prior(times[1], "a", tiles[0])
        tr.accept(times[1], np.zeros(3), 0.01 ** 2 * np.eye(3), "a", at_rest=True)
        out = None
        for k in range(1, len(tiles)):
            t = times[k + 1]
            if k % 4 == 0:               # refused before the track: fed only
                if not skip_feed:
                    tr.feed(t, "a", tiles[k])
                continue
            out, t_out = tr.prior(t, "a", tiles[k]), t
            if out is not None:
                tr.accept(t, out[0], 0.3 ** 2 * np.eye(3), "a")
        assert tr.counts["imu_gap"] == expect_gap
        if not skip_feed:
            assert abs(out[0][0] - 2.0 * (t_out - 0.505)) < 0.01   # the samples' trapezoid: from 0.505 s


def test_a_reinitialisation_after_a_reset_anchors_only_when_the_imu_says_stationary():
    """After an imu_gap reset an at-rest answer on a vibrating ride (the simulator's 1.8 m/s² RMS) does not anchor:
    at whole intervals a fast frame looks at rest (H11 finding 5); with a still IMU it does."""
    rng = np.random.default_rng(0)
    t = np.arange(0, 300) / RATE
    shake = ImuSamples(t, LEVEL_F + rng.normal(0.0, 1.8, (len(t), 3)), rng.normal(0.0, 0.02, (len(t), 3)))
    still = imu_block(0.0, 2.99, LEVEL_F, [0.0, 0.0, 0.0])
    for imu, anchored in ((shake, False), (still, True)):
        tr = ImuTrack(np.eye(4), "mti3")
        tr.prior(0.5, "a", ImuSamples(imu.t_s[:51], imu.acc[:51], imu.gyro[:51]))
        tr.accept(0.5, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
        assert tr.anchored                                      # the trace's first init: as before
        cut = ImuSamples(imu.t_s[imu.t_s < 0.6], imu.acc[imu.t_s < 0.6], imu.gyro[imu.t_s < 0.6])
        assert tr.prior(1.0, "a", cut) is None and tr.counts["imu_gap"] == 1
        tr.prior(1.5, "a", imu)
        tr.accept(1.5, np.zeros(3), 0.01 * np.eye(3), "a", at_rest=True)
        assert tr.anchored is anchored and tr.counts["anchor_refused"] == (0 if anchored else 1)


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


def _anchored_track(**kw) -> tuple[ImuTrack, ImuSamples]:
    tr = ImuTrack(np.eye(4), "mti3", ImuTrackSettings(reset_after=3, **kw))
    imu = imu_block(0.0, 3.0, LEVEL_F, [0.0, 0.0, 0.0])
    tr.prior(0.5, "a", imu)
    tr.accept(0.5, np.zeros(3), 0.01 ** 2 * np.eye(3), "a", at_rest=True)
    return tr, imu


def _answers(tr, imu, vs, t0=0.55, dt=0.05, sigma=0.01):
    for k, v in enumerate(vs):
        tr.prior(t0 + dt * k, "a", imu)
        tr.accept(t0 + dt * k, np.asarray(v, dtype=float), sigma ** 2 * np.eye(3), "a")


def test_answers_whose_offsets_jump_from_frame_to_frame_do_not_reset_a_right_track():
    """A walker pulling the fit (held-out test indoor-dynamic-001): three refused answers in a row, 0.3–0.5 m/s off
    and apart from each other at σ 0.01 m/s. They say the answers are wrong, not the track: no reset; the old rule
    (any three refused answers, the default) resets onto the third."""
    walker = [[0.4, -0.3, 0.0], [-0.2, 0.3, 0.0], [0.3, 0.5, 0.0]]
    tr, imu = _anchored_track(reset_needs_agreement=True)
    _answers(tr, imu, walker)
    assert tr.counts["gated"] == 3 and tr.counts["reset_disagreement"] == 0 and tr.counts["gated_run_restarted"] == 2
    assert np.abs(tr.prior(0.75, "a", imu)[0]).max() < 0.05 and tr.anchored
    old, imu = _anchored_track(reset_needs_agreement=False, undo_reset=False)
    _answers(old, imu, walker)
    assert old.counts["reset_disagreement"] == 1 and np.abs(old.prior(0.75, "a", imu)[0] - walker[2]).max() < 0.05


def test_a_reset_onto_a_steady_wrong_answer_is_undone_by_the_next_answer_where_the_track_was():
    """Three answers with one steady offset (a walker moving steadily) reset the track onto them; the next answer
    back at the truth undoes the reset (fused there, anchoring restored). Without undo it is refused."""
    steady = [[0.3, -0.45, 0.0]] * 3
    tr, imu = _anchored_track()
    _answers(tr, imu, steady)
    assert tr.counts["reset_disagreement"] == 1 and not tr.anchored
    _answers(tr, imu, [np.zeros(3)], t0=0.70)
    assert tr.counts["reset_undone"] == 1 and tr.counts["fused"] == 1 and tr.anchored
    assert np.abs(tr.prior(0.75, "a", imu)[0]).max() < 0.03
    final, imu = _anchored_track(undo_reset=False)
    _answers(final, imu, steady + [np.zeros(3)])
    assert final.counts["reset_undone"] == 0 and final.counts["gated"] == 4 and final.counts["fused"] == 0


def test_an_undo_without_fusing_brings_the_old_velocity_back_as_it_was():
    """undo_fuses_answer=False: the answer that undoes the reset (0.06 m/s off the old velocity, inside its gate) is
    not fused, so the restored track predicts the old velocity; fused (the default) it moves towards the answer."""
    got = {}
    for fuse in (True, False):
        tr, imu = _anchored_track(undo_fuses_answer=fuse)
        _answers(tr, imu, [[0.3, -0.45, 0.0]] * 3 + [[0.06, 0.0, 0.0]])
        assert tr.counts["reset_undone"] == 1 and tr.counts["fused"] == (1 if fuse else 0) and tr.anchored
        got[fuse] = tr.prior(0.75, "a", imu)[0][0]
    assert abs(got[False]) < 0.01 and got[True] > 0.02


def test_the_hypothesis_kept_for_an_undo_turns_with_the_body():
    """Turning on the spot at 2 rad/s (velocity 0): a reset onto a steady wrong answer, then no answer for 0.25 s
    (0.5 rad of turn), then the truth. The kept hypothesis, turned with the body as the track is, is still the truth:
    the reset is undone (kept unturned it would be ≈ 0.53 m/s off, far outside the gate at these σ)."""
    tr = ImuTrack(np.eye(4), "mti3", ImuTrackSettings(reset_after=3))
    imu = imu_block(0.0, 3.0, LEVEL_F, [0.0, 0.0, 2.0])
    tr.prior(0.5, "a", imu)
    tr.accept(0.5, np.zeros(3), 0.01 ** 2 * np.eye(3), "a", at_rest=True)
    _answers(tr, imu, [[0.6, -0.9, 0.0]] * 3)
    assert tr.counts["reset_disagreement"] == 1
    for t in (0.75, 0.80, 0.85, 0.90):
        tr.prior(t, "a", imu)
    tr.accept(0.90, np.zeros(3), 0.01 ** 2 * np.eye(3), "a")
    assert tr.counts["reset_undone"] == 1 and tr.counts["fused"] == 1
    assert np.abs(tr.prior(0.95, "a", imu)[0]).max() < 0.03


def test_a_reset_confirmed_by_answers_is_not_undone_later():
    """After the reset, reset_after answers fuse on the new track: the old hypothesis is forgotten, and an answer at
    the old velocity is refused, not an undo (a track in the wrong interval stays out of it)."""
    tr, imu = _anchored_track()
    v = [0.3, -0.45, 0.0]
    _answers(tr, imu, [v] * 6)                  # 3 refused → reset; 3 fused on the new track
    assert tr.counts["reset_disagreement"] == 1 and tr.counts["fused"] == 3
    _answers(tr, imu, [np.zeros(3)], t0=0.85)
    assert tr.counts["reset_undone"] == 0 and tr.counts["gated"] == 4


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
    # control: the same frames without the track answer in the network prior's interval, one interval off
    ctrl = SpectralRefiner(cfg, (64, 2, 8, 128))
    for k in range(1, 4):
        cube, dc = frame(v, 30 + k)
        r = ctrl.refine(cube, v + [0.1, 0.05, 0.0] - [step, 0.0, 0.0], np.diag([0.2, 0.2, 0.05]) ** 2, dc)
        assert abs(r.v[0] - (v[0] - step)) < 0.2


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
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rz(np.radians(20.0)), [0.2, -0.1, 0.05]

    class NoImu:
        T_body_radar = T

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
    # bound to that trace: its extrinsic and the front end's IMU preset (not the default mti3)
    np.testing.assert_array_equal(fe.imu_track.R_br, T[:3, :3])
    np.testing.assert_array_equal(fe.imu_track.p_br, T[:3, 3])
    assert fe.imu_track.noise == imu_noise("gx5") != imu_noise("mti3")
    assert fe.describe()["imu_track"] == dict(fe.imu_track.counts)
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


def test_network_front_end_fuses_answers_into_the_imu_track_on_a_simulated_trace(tmp_path):
    """Through NetworkFrontEnd.__call__ on a 1 s simulated trace (static start) with the runner's frames: the IMU
    track is bound to the trace's extrinsic and preset, fed every frame's IMU and fuses answers; the last-answer track
    is fed beside it (H11 finding 6: imu=None by mistake would silently disable tracking)."""
    from unrio.datasets.registry import open_trace
    from unrio.datasets.sync import Synchronizer
    from unrio.sim.suites import simulate_trace
    from unrio.velocity.measurement import Frame
    from unrio.velocity.network import NetworkFrontEnd, NetworkVelocityEstimator, random_checkpoint

    trace = open_trace(simulate_trace(tmp_path / "sim", "indoor-forward", split="test", index=0, duration_s=1.0))
    est = NetworkVelocityEstimator("velocity", random_checkpoint("velocity", trace.radar, directory=tmp_path),
                                   trace.radar)
    fe = NetworkFrontEnd(est, "refined", imu_track=True, imu_preset="gx5")
    n = 0
    for b in Synchronizer(trace):
        fe(Frame(trace, b))
        n += 1
    c = fe.imu_track.counts
    assert c["initialised"] == 1 and c["fused"] > 0 and c["used"] == n - 1
    assert fe.imu_track.noise == imu_noise("gx5")
    np.testing.assert_array_equal(fe.imu_track.R_br, np.asarray(trace.T_body_radar)[:3, :3])
    assert fe.track.v is not None and fe.track.t_s == fe.imu_track.t_s   # the last answer, fed beside it


def test_still_says_what_the_imu_says_over_the_last_quarter_second():
    """``ImuTrack.still``: False before any sample, True on a still IMU, False on the simulator's riding vibration
    (1.8 m/s² RMS) and in a 0.2 rad/s turn — with or without a fused answer."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 100) / RATE
    shake = ImuSamples(t, LEVEL_F + rng.normal(0.0, 1.8, (len(t), 3)), np.zeros((len(t), 3)))
    for imu, still in ((imu_block(0.0, 0.99, LEVEL_F, [0.0, 0.0, 0.0]), True), (shake, False),
                       (imu_block(0.0, 0.99, LEVEL_F, [0.0, 0.0, 0.2]), False)):
        tr = ImuTrack(np.eye(4), "mti3")
        assert tr.still is False
        assert tr.prior(0.5, "a", imu) is None and tr.still is still      # nothing fused yet: still decided
        tr.accept(0.5, np.zeros(3), 0.04 ** 2 * np.eye(3), "a", at_rest=True)
        tr.prior(0.9, "a", imu)
        assert tr.still is still


def test_settled_refuses_a_ramp_into_motion_that_still_lets_through():
    """``ImuTrack.settled`` (the refiner's stillness cue): at rest with the preset's noise it agrees with ``still``;
    0.15 s into a forward ramp at 2 m/s³ (0.3 m/s² and 0.02 m/s at the frame) the window's spread still says
    stationary but the newest samples' mean has left the older ones': settled False."""
    rng = np.random.default_rng(5)
    white = IMU_NOISE["mti3"].acc_noise_density * np.sqrt(RATE)

    def run(f):
        imu = imu_block(0.0, 0.95, f, [0.0, 0.0, 0.0])
        imu = ImuSamples(imu.t_s, imu.acc + rng.normal(0.0, white, imu.acc.shape), imu.gyro)
        tr = ImuTrack(np.eye(4), "mti3")
        tr.prior(0.95, "a", imu)
        return tr.still, tr.settled

    assert run(LEVEL_F) == (True, True)
    ramp = run(lambda x: LEVEL_F + [2.0 * max(x - 0.8, 0.0), 0.0, 0.0])
    assert ramp == (True, False)
    # the guard's size: the same ramp 10× gentler (0.03 m/s² at the frame) stays under its 0.05 m/s² floor
    assert run(lambda x: LEVEL_F + [0.2 * max(x - 0.8, 0.0), 0.0, 0.0]) == (True, True)


def test_settled_refuses_a_constant_acceleration_once_the_track_knows_gravity():
    """A track fed at-rest answers every 0.1 s for 5 s (its g_b then known to a few cm/s²), then 0.5 m/s² forward from
    t = 5.0 s: at 5.3 s the gravity window holds the constant acceleration only (spread and mean steady: ``still``
    True, no onset), but ``|f̄ + g_b|`` is 0.5: settled False; at rest it was True. Without a state (no answer fused)
    the test cannot apply: settled as the window says."""
    f = lambda x: LEVEL_F + [0.5 if x > 5.0 else 0.0, 0.0, 0.0]   # noqa: E731
    imu = imu_block(0.0, 5.3, f, [0.0, 0.0, 0.0])
    tr = ImuTrack(np.eye(4), "mti3")
    for t in np.arange(0.5, 4.95, 0.1):
        tr.prior(t, "a", imu)
        tr.accept(t, np.zeros(3), 0.04 ** 2 * np.eye(3), "a", at_rest=True)
    tr.prior(5.0, "a", imu)
    assert tr.anchored and tr.still and tr.settled
    tr.prior(5.3, "a", imu)
    assert tr.still and not tr.settled
    fresh = ImuTrack(np.eye(4), "mti3")
    fresh.prior(5.3, "a", imu)
    assert fresh.still and fresh.settled


@pytest.mark.parametrize("field", ["onset_accel_mps2", "rest_linear_accel_mps2"])
def test_stillness_guards_must_be_positive(field):
    with pytest.raises(ConfigError, match=field):
        ImuTrackSettings(**{field: 0.0})


def test_network_front_end_tells_the_refiner_when_the_imu_is_still(tmp_path, monkeypatch):
    """Through NetworkFrontEnd on a 1 s simulated trace (all of it the 2 s static start): every frame after the
    first quarter second is refined with ``imu_still=True``, and the refiner carries the shipped threshold (on since
    H26c, benchmarks/RESULTS_refine.md)."""
    import unrio.velocity.network as network
    from unrio.datasets.registry import open_trace
    from unrio.datasets.sync import Synchronizer
    from unrio.sim.suites import simulate_trace
    from unrio.velocity.measurement import Frame
    from unrio.velocity.network import NetworkFrontEnd, NetworkVelocityEstimator, random_checkpoint

    trace = open_trace(simulate_trace(tmp_path / "sim", "indoor-forward", split="test", index=0, duration_s=1.0))
    est = NetworkVelocityEstimator("velocity", random_checkpoint("velocity", trace.radar, directory=tmp_path),
                                   trace.radar)
    fe = NetworkFrontEnd(est, "refined", imu_track=True)
    ref = est.refiner("default")
    assert network.IMU_STILL_REST_CELL_SHARE is not None
    assert ref.settings.rest_cell_share_still == network.IMU_STILL_REST_CELL_SHARE == 0.35
    seen, t_seen, orig = [], [], ref.refine
    monkeypatch.setattr(ref, "refine", lambda *a, **k: (seen.append(k["imu_still"]), orig(*a, **k))[1])
    for b in Synchronizer(trace):
        f = Frame(trace, b)
        fe(f)
        t_seen.append(f.t_s)
    late = [s for s, t in zip(seen, t_seen, strict=True) if t - t_seen[0] > 0.3]
    assert len(seen) == len(t_seen) and late and all(late)
