"""The online pitch calibration (unrio.velocity.pitch_calib): a known pitch of the answers is recovered from the IMU
and taken off; without forward motion (lateral, at rest) it stays at zero and changes nothing; per-trace reset."""

from __future__ import annotations

import os

import numpy as np
import pytest

from unrio.constants import GRAVITY_MPS2
from unrio.errors import ConfigError
from unrio.types import ImuSamples
from unrio.velocity.pitch_calib import PitchCalibration, PitchCalibSettings

os.environ.setdefault("OMP_NUM_THREADS", "1")

RATE, FRAME = 100.0, 0.1
ACC_BIAS = np.array([0.04, -0.03, 0.05])     # the simulator's turn-on residuals are ≈ 0.05 m/s², 0.003 rad/s
GYRO_BIAS = np.array([0.002, -0.003, 0.001])
T_BR = np.eye(4)
T_BR[:3, 3] = [0.06, 0.0, -0.11]             # the suites' lever arm


def ride(direction, speed: float = 1.2, t_rest: float = 2.0, t_end: float = 12.0, pitch: float = 0.0,
         seed: int = 0, axis_noise: float = 0.01):
    """A level rig at rest for ``t_rest`` s, then accelerating over 1.5 s to ``speed`` along ``direction`` (body =
    radar axes) and cruising; IMU with biases and the mti3 white noise; per radar frame the true velocity, and the
    answer: truth + ``(0, 0, pitch·v_x)`` + noise, ``at_rest`` while at rest."""
    rng = np.random.default_rng(seed)
    d = np.asarray(direction, float)

    def vel(t):
        return d * speed * np.clip((t - t_rest) / 1.5, 0.0, 1.0)

    def acc(t):
        return d * (speed / 1.5) * ((t > t_rest) & (t < t_rest + 1.5))

    t = np.arange(0.0, t_end + 1e-9, 1.0 / RATE)
    f = np.array([acc(x) for x in t]) + [0.0, 0.0, GRAVITY_MPS2] + ACC_BIAS
    f = f + rng.normal(0.0, 120e-6 * 9.81 * np.sqrt(RATE), f.shape)
    w = np.zeros_like(f) + GYRO_BIAS + rng.normal(0.0, np.radians(0.007) * np.sqrt(RATE), f.shape)
    imu = ImuSamples(t, f, w)
    frames = []
    for tf in np.arange(FRAME, t_end + 1e-9, FRAME):
        v = vel(tf)
        rest = tf <= t_rest
        ans = np.zeros(3) if rest else v + [0.0, 0.0, pitch * v[0]] + rng.normal(0.0, axis_noise, 3)
        frames.append((float(tf), v, ans, "at_rest" if rest else "refined"))
    return imu, frames


def run(imu, frames, cal: PitchCalibration, key="trace"):
    out, t_prev = [], None
    for tf, _v, ans, why in frames:
        m = (imu.t_s > (tf - 0.25 if t_prev is None else t_prev)) & (imu.t_s <= tf)
        cal.feed(tf, key, ImuSamples(imu.t_s[m], imu.acc[m], imu.gyro[m]))
        t_prev = tf
        out.append(cal.apply(tf, key, ans, 0.03 ** 2 * np.eye(3), why))
    return out


@pytest.mark.parametrize("pitch", [0.04, -0.03])
def test_a_known_pitch_is_recovered_and_taken_off(pitch):
    """Forward at 1.2 m/s with the answers pitched by p (v_z error p·v_x = ±0.04–0.05 m/s): p̂ within 0.006 of p, and
    the corrected answers' mean v_z error over the last 5 s below 0.01 m/s (uncorrected: |p|·1.2)."""
    imu, frames = ride([1.0, 0.0, 0.0], pitch=pitch)
    cal = PitchCalibration(T_BR, "mti3")
    out = run(imu, frames, cal)
    p, sp = cal.pitch()
    assert cal.active and cal.counts["anchored"] == 1
    assert abs(p - pitch) < 0.006 and sp < 0.01
    late = [j for j, f in enumerate(frames) if f[0] > 7.0]
    err_after = np.mean([out[j][0][2] - frames[j][1][2] for j in late])
    err_before = np.mean([frames[j][2][2] - frames[j][1][2] for j in late])
    assert abs(err_before) > 0.03
    assert abs(err_after) < 0.01
    # the covariance grows by var(p̂)·v_x² in z, never shrinks
    assert out[late[-1]][1][2, 2] >= 0.03 ** 2


def test_lateral_motion_gives_no_evidence_and_no_correction():
    """Sideways at 0.8 m/s (v_x = 0) with the same IMU: the fit never reaches its evidence threshold (Σ v_x² ≈ 0),
    p̂ stays at its prior mean 0 within 0.01, and every answer comes back unchanged."""
    imu, frames = ride([0.0, 1.0, 0.0], speed=0.8, pitch=0.04)
    cal = PitchCalibration(T_BR, "mti3")
    out = run(imu, frames, cal)
    assert not cal.active and cal.counts["corrected"] == 0
    assert abs(cal.pitch()[0]) < 0.01
    for (_, _, ans, _), (v, c) in zip(frames, out, strict=True):
        assert np.array_equal(v, ans) and np.array_equal(c, 0.03 ** 2 * np.eye(3))


def test_at_rest_all_along_stays_at_zero():
    """A ride that never moves: no anchored segment is used, p̂ = 0 exactly, nothing corrected."""
    imu, frames = ride([1.0, 0.0, 0.0], t_rest=20.0, t_end=6.0)
    cal = PitchCalibration(T_BR, "mti3")
    run(imu, frames, cal)
    assert cal.counts["used"] == 0 and cal.pitch()[0] == 0.0 and not cal.active


def test_without_an_at_rest_anchor_nothing_is_used():
    """A ride that starts moving (no at-rest answer): the IMU reference has no anchor, so no answer is used."""
    imu, frames = ride([1.0, 0.0, 0.0], pitch=0.04)
    moving = [f for f in frames if f[3] == "refined"]
    cal = PitchCalibration(T_BR, "mti3")
    run(imu, moving, cal)
    assert cal.counts["anchored"] == 0 and cal.counts["used"] == 0 and not cal.active


def test_a_new_trace_resets_the_fit():
    """After a pitched forward ride, the first frames of another trace are not corrected (the fit is per trace)."""
    imu, frames = ride([1.0, 0.0, 0.0], pitch=0.04)
    cal = PitchCalibration(T_BR, "mti3")
    run(imu, frames, cal, key="a")
    assert cal.active
    imu2, frames2 = ride([1.0, 0.0, 0.0], pitch=0.0, seed=1)
    out = run(imu2, frames2[:25], cal, key="b")
    assert cal.counts["trace_change"] == 1 and not cal.active
    assert all(np.array_equal(v, f[2]) for (v, _), f in zip(out, frames2[:25], strict=True))


def test_bad_settings_and_extrinsic_are_refused():
    with pytest.raises(ConfigError, match="prior_sigma"):
        PitchCalibSettings(prior_sigma=float("nan"))
    with pytest.raises(ConfigError, match="min_frames"):
        PitchCalibSettings(min_frames=0)
    with pytest.raises(ConfigError, match="T_body_radar"):
        PitchCalibration(np.eye(3))


def test_correct_gives_the_front_ends_measurement_with_the_fit_in_its_info():
    """``correct`` (the call the runner's front end and eval_velocity make) answers what ``apply`` answers, and says
    the pitch so far and whether it was applied."""
    from unrio.velocity.measurement import VelocityMeasurement

    imu, frames = ride([1.0, 0.0, 0.0], pitch=0.04)
    ref = run(imu, frames, PitchCalibration(T_BR, "mti3"))
    cal, t_prev, out = PitchCalibration(T_BR, "mti3"), None, []
    for tf, _v, ans, why in frames:
        m = (imu.t_s > (tf - 0.25 if t_prev is None else t_prev)) & (imu.t_s <= tf)
        cal.feed(tf, "trace", ImuSamples(imu.t_s[m], imu.acc[m], imu.gyro[m]))
        t_prev = tf
        out.append(cal.correct("trace", VelocityMeasurement(tf, ans, 0.03 ** 2 * np.eye(3), "net", {"refine": why})))
    assert all(np.array_equal(o.v_radar, r[0]) and np.array_equal(o.cov, r[1]) for o, r in zip(out, ref, strict=True))
    assert out[0].info["pitch_active"] is False and out[-1].info["pitch_active"] is True
    assert abs(out[-1].info["pitch"] - 0.04) < 0.006 and out[-1].info["refine"] == "refined"


@pytest.mark.parametrize("on", [True, False])
def test_network_front_end_corrects_through_the_calibration_only_when_on(tmp_path, monkeypatch, on):
    """``network.PITCH_CALIB`` on: the refined front end binds a calibration to the trace's extrinsic, feeds it every
    frame's IMU and hands out its measurements (``info['pitch']``); off: none, and the info has no pitch."""
    from unrio.datasets.registry import open_trace
    from unrio.datasets.sync import Synchronizer
    from unrio.sim.suites import simulate_trace
    from unrio.velocity import network
    from unrio.velocity.measurement import Frame, VelocityMeasurement

    monkeypatch.setattr(network, "PITCH_CALIB", on)
    trace = open_trace(simulate_trace(tmp_path / "sim", "indoor-forward", split="test", index=0, duration_s=3.0))
    est = network.NetworkVelocityEstimator("velocity", network.random_checkpoint("velocity", trace.radar,
                                                                                 directory=tmp_path), trace.radar)
    fe = network.NetworkFrontEnd(est, "refined", imu_track=True, imu_preset="gx5")
    ms = [fe(Frame(trace, b)) for b in Synchronizer(trace)]
    ms = [m for m in ms if isinstance(m, VelocityMeasurement)]
    assert ms
    if not on:
        assert fe.pitch_calib is None and fe.describe()["pitch_calib"] is None
        assert all("pitch" not in m.info for m in ms)
        return
    assert all("pitch" in m.info for m in ms)
    # no correction before the calibration has min_frames refined moving answers (the static start and the first
    # moving second carry pitch_active False)
    first = next((k for k, m in enumerate(ms) if m.info["pitch_active"]), len(ms))
    assert sum(m.info.get("refine") == "refined" for m in ms[:first]) >= fe.pitch_calib.settings.min_frames
    assert not any(m.info["pitch_active"] for m in ms if m.info.get("refine") == "at_rest")
    np.testing.assert_array_equal(fe.pitch_calib.R_br, np.asarray(trace.T_body_radar)[:3, :3])
    assert fe.describe()["pitch_calib"] == dict(fe.pitch_calib.counts) and fe.pitch_calib.counts["anchored"] >= 1


def test_run_config_switches_the_calibration_on_for_the_runner_front_end(tmp_path):
    """``frontends.network.pitch_calib`` in a run config (default None → ``network.pitch_calib_default``) switches the
    runner's refined front end's calibration on or off; a wrong type is refused naming the field."""
    from pydantic import ValidationError

    from unrio.datasets.registry import open_trace
    from unrio.runner.config import load_run_config
    from unrio.runner.frontends import build_frontend
    from unrio.runner.methods import method
    from unrio.sim.suites import simulate_trace
    from unrio.velocity import network

    trace = open_trace(simulate_trace(tmp_path / "sim", "indoor-forward", split="test", index=0, duration_s=1.0))

    def front(over):
        cfg = load_run_config(None, {"frontends": {"network": {"weights": "random", **over}}})
        fe = build_frontend(method("unrio-velocity"), trace, cfg, {})
        while not isinstance(fe, network.NetworkFrontEnd):   # the input gate / ImuFirst wrappers
            fe = getattr(fe, "inner", None) or getattr(fe, "front", None) or fe.frontend
        return fe

    # default (None): on for the IQ1M presets (H23), so this iq1m-indoor trace gets one; the run config switches it off
    assert network.PITCH_CALIB is True and front({}).pitch_calib is not None
    assert front({"pitch_calib": False}).pitch_calib is None
    assert front({"pitch_calib": True}).pitch_calib is not None
    with pytest.raises((ValidationError, ConfigError), match="pitch_calib"):
        load_run_config(None, {"frontends": {"network": {"pitch_calib": "sometimes"}}})


def test_pitch_calibration_default_is_per_radar_preset(monkeypatch):
    """On by default for the IQ1M presets, whose val trajectories decided it (H23); off on ColoRadar (not measured end
    to end) and on presets without an entry; ``PITCH_CALIB = False`` switches it off everywhere."""
    from unrio.velocity import network

    assert network.pitch_calib_default("iq1m-indoor") and network.pitch_calib_default("iq1m-outdoor")
    assert not network.pitch_calib_default("coloradar") and not network.pitch_calib_default("a-preset-without-entry")
    monkeypatch.setattr(network, "PITCH_CALIB", False)
    assert not network.pitch_calib_default("iq1m-indoor")


def test_row_offset_scale_is_one_until_the_fit_is_active_then_its_sigma_ratio():
    """The refiner's row-offset factor (H24): 1 while the fit has too little evidence (the static start, lateral
    motion), then σ_p / prior_sigma (< 0.25 on a forward ride) — the offset σ_b stood for is what the fit removes."""
    imu, frames = ride([1.0, 0.0, 0.0], pitch=0.04)
    cal = PitchCalibration(T_BR, "mti3")
    scales, t_prev = [], None
    for tf, _v, ans, why in frames:
        m = (imu.t_s > (tf - 0.25 if t_prev is None else t_prev)) & (imu.t_s <= tf)
        cal.feed(tf, "trace", ImuSamples(imu.t_s[m], imu.acc[m], imu.gyro[m]))
        t_prev = tf
        scales.append((cal.active, cal.row_offset_scale("trace")))
        cal.apply(tf, "trace", ans, 0.03 ** 2 * np.eye(3), why)
    assert all(s == 1.0 for on, s in scales if not on)
    assert scales[-1][0] and 0.0 < scales[-1][1] < 0.25
    assert cal.row_offset_scale("trace") == pytest.approx(cal.pitch()[1] / cal.settings.prior_sigma)
    imu, frames = ride([0.0, 1.0, 0.0], speed=0.8, pitch=0.04)
    lat = PitchCalibration(T_BR, "mti3")
    run(imu, frames, lat)
    assert lat.row_offset_scale("trace") == 1.0
