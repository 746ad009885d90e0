"""Spectral refinement of a prior velocity (unrio.velocity.refine): closed-form point-target frames and a
tiny simulated trace (3 s: static start, then forward motion)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from unrio.errors import ConfigError, EstimationError
from unrio.radar.config import preset
from unrio.radar.spectrum import SpectrumConfig, spectrum_cube
from unrio.radar.synth import point_targets_iq, static_scene_targets
from unrio.velocity.refine import RefineSettings, SpectralRefiner

os.environ.setdefault("OMP_NUM_THREADS", "1")

CFG = preset("iq1m-indoor")
SPEC = SpectrumConfig(elevation_size=2, azimuth_size=8, range_crop=128)  # the network front end's cube (cpu preset)
PRIOR_COV = np.diag([0.15, 0.15, 0.05]) ** 2


def dc_of(iq: np.ndarray, n_range: int = 128) -> np.ndarray:
    """What DC removal takes out: the range FFT of the chirp sum ``(tx, rx, R)`` (as the network infer gives)."""
    return np.fft.fft(iq.sum(axis=0), axis=-1)[..., :n_range]


def frame(v, seed=1, n=60, noise=0.05, el_deg=20.0):
    iq = point_targets_iq(CFG, static_scene_targets(n, seed, v, el_deg=el_deg), noise_std=noise, seed=seed)
    return spectrum_cube(iq, CFG, SPEC), dc_of(iq)


def refiner(**kw) -> SpectralRefiner:
    return SpectralRefiner(CFG, (64, 2, 8, 128), RefineSettings(**kw))


def test_lateral_offset_prior_is_refined_to_truth():
    v = np.array([1.0, 0.3, 0.0])
    ref = refiner()
    cube, dc = frame(v)
    r = ref.refine(cube, v + [0.0, 0.3, 0.0], PRIOR_COV, dc)
    assert r.ok and r.reason == "refined"
    assert np.abs(r.v[:2] - v[:2]).max() < 0.02
    assert ref.counts["refined"] == 1


def test_aliased_frame_refines_to_unwrapped_velocity():
    v = np.array([3.0, 0.1, 0.0])  # 2.5 × v_max = 1.22 m/s: every static Doppler is wrapped
    assert v[0] > 2 * CFG.max_velocity_mps
    cube, dc = frame(v)
    r = refiner().refine(cube, v + [0.15, 0.1, 0.0], np.diag([0.2, 0.2, 0.05]) ** 2, dc)
    assert r.ok
    assert np.abs(r.v[:2] - v[:2]).max() < 0.03
    # the wrapped answer (one ambiguity interval 2·v_max lower along the boresight) is far away
    assert abs(r.v[0] - (v[0] - 2 * CFG.max_velocity_mps)) > 2.0


def test_tdm_wrap_recompensation_matters_on_aliased_frames():
    """Without the wrap's slot phase the three TX mis-align: fewer cells, less power on the static curve."""
    v = np.array([3.0, 0.1, 0.0])
    cube, _ = frame(v)
    ref = refiner()
    x = ref.virtual_array(cube)
    q = np.round(-(np.stack([np.sqrt(1 - ref.az_sines ** 2), ref.az_sines, 0 * ref.az_sines], -1) @ v)
                 / ref.dv).astype(int)
    n = np.floor_divide(q + 32, 64)
    k = q + 32 - n * 64
    j = np.arange(ref.n_az)
    right = sum((np.abs(ref.beams(x, int(m))[k[n == m], j[n == m]]) ** 2).sum() for m in np.unique(n))
    wrong = (np.abs(ref.beams(x, 0)[k, j]) ** 2).sum()
    assert n.min() != 0 and right > 2 * wrong


@pytest.mark.parametrize("kind", ["zeros", "noise"])
def test_structureless_input_keeps_the_prior_and_counts(kind):
    rng = np.random.default_rng(0)
    iq = np.zeros(CFG.iq_shape, np.complex64) if kind == "zeros" else \
        (rng.normal(size=CFG.iq_shape) + 1j * rng.normal(size=CFG.iq_shape)).astype(np.complex64)
    cube = spectrum_cube(iq, CFG, SPEC)
    ref = refiner()
    v0 = np.array([0.8, 0.1, 0.0])
    r = ref.refine(cube, v0, PRIOR_COV, dc_of(iq))
    assert not r.ok and r.reason in ("too_few_cells", "ill_conditioned", "weak_support")
    np.testing.assert_array_equal(r.v, v0)
    np.testing.assert_array_equal(r.cov, PRIOR_COV)
    assert sum(ref.counts.values()) == 1 and ref.counts["refined"] == 0


def test_radar_at_rest_answers_zero_velocity():
    cube, dc = frame(np.zeros(3))
    ref = refiner()
    r = ref.refine(cube, np.array([0.2, -0.1, 0.0]), PRIOR_COV, dc)
    assert r.ok and r.reason == "at_rest"
    assert np.abs(r.v[:2]).max() < 0.05 and np.sqrt(np.diag(r.cov)).max() < 0.05
    # without the zero-Doppler content the same frame keeps the prior
    assert not ref.refine(cube, np.array([0.2, -0.1, 0.0]), PRIOR_COV).ok


def test_refined_covariance_covers_the_error():
    from unrio.velocity.network import refine_cov_scale  # the scale fitted on validation scenes

    ref = refiner(cov_scale=refine_cov_scale("velocity", "default", CFG.name))
    rng = np.random.default_rng(3)
    z = []
    for i in range(24):
        v = np.array([rng.uniform(0.3, 1.5), rng.uniform(-0.6, 0.6), 0.0])
        cube, dc = frame(v, seed=10 + i, n=30, noise=0.1)
        r = ref.refine(cube, v + rng.normal(0, 0.1, 3) * [1, 1, 0.3], PRIOR_COV, dc)
        if r.ok:
            z.append((r.v[:2] - v[:2]) / np.sqrt(np.diag(r.cov)[:2]))
    z = np.abs(np.array(z))
    assert len(z) >= 20
    assert (z < 2).mean() >= 0.85   # 2σ coverage of x, y
    assert (z < 0.1).mean() < 0.5   # and not absurdly wide


def test_bad_shapes_and_settings_name_the_field():
    with pytest.raises(ConfigError, match="cube_shape"):
        SpectralRefiner(CFG, (32, 2, 8, 128))
    with pytest.raises(ConfigError, match="fine_azimuth"):
        RefineSettings(fine_azimuth=2)
    with pytest.raises(EstimationError, match="'cube'"):
        refiner().refine(np.zeros((64, 2, 8, 64), np.complex64), np.zeros(3), PRIOR_COV)


@pytest.fixture(scope="module")
def sim_trace(tmp_path_factory):
    from unrio.datasets.registry import open_trace
    from unrio.sim.suites import simulate_trace

    return open_trace(simulate_trace(tmp_path_factory.mktemp("sim"), "indoor-forward", split="test", index=0,
                                     duration_s=3.0, radar_rate_divider=4))


def test_simulated_trace_lateral_offset_prior(sim_trace):
    tr, gt = sim_trace, sim_trace.ground_truth()
    ref = SpectralRefiner(tr.radar, (64, 2, 8, 128))
    errs, rest = [], []
    for k, f in enumerate(gt.frame_index):
        if not tr.valid[f]:
            continue
        iq = tr.iq(int(f))
        v = gt.v_radar[k]
        r = ref.refine(spectrum_cube(iq, tr.radar, SPEC), v + [0.0, 0.3, 0.0], PRIOR_COV, dc_of(iq))
        if np.linalg.norm(v) < 1e-3:
            rest.append(r.reason == "at_rest" and np.abs(r.v).max() < 0.03)  # v = 0 fused with the prior
        elif np.linalg.norm(v) > 0.3 and r.ok:
            errs.append(np.abs(r.v[:2] - v[:2]).max())
    assert rest and np.mean(rest) >= 0.8
    assert len(errs) >= 3 and np.median(errs) < 0.03


def test_network_refined_readout_reuses_the_pass_and_reports_the_gate(tmp_path):
    from unrio.velocity.network import NetworkFrontEnd, NetworkVelocityEstimator, random_checkpoint

    est = NetworkVelocityEstimator("velocity", random_checkpoint("velocity", CFG, directory=tmp_path), CFG)
    assert "refined" in est.readouts()
    iq = point_targets_iq(CFG, static_scene_targets(60, 1, [1.0, 0.2, 0.0]), noise_std=0.05, seed=1)
    out = est.infer(iq[None])
    n_r = est.frontend.out_shape[-1]
    assert out["cube"].shape == (1,) + est.frontend.out_shape and out["dc"].shape == (1, CFG.n_tx, CFG.n_rx, n_r)
    m = est.measurement(0.0, out, 0, "refined")
    # an untrained prior: refined (or at rest) or kept and counted, never silently
    assert m.info["refine"] in est.refine_counts()["default"]
    assert m.source.endswith(":refined")
    raw = est.measurement(0.0, out, 0, "default")
    if m.info["refine"] not in ("refined", "at_rest"):
        np.testing.assert_array_equal(m.v_radar, raw.v_radar)
    fe = NetworkFrontEnd(est, "refined")
    assert fe.name == "net:velocity:refined" and "refine" in fe.describe()


def test_refined_covariance_scale_is_per_radar_preset_with_a_default(tmp_path):
    """ColoRadar's and iq1m-outdoor's velocity read-outs (the latter: the residual model) have their own fitted
    scales (their val fits differ from the default's); read-outs and presets without their own entry take the default
    table's, branches without a fit 1."""
    from unrio.velocity.network import (
        REFINE_COV_SCALE,
        NetworkVelocityEstimator,
        random_checkpoint,
        refine_cov_scale,
    )

    default = REFINE_COV_SCALE["default"]
    own = REFINE_COV_SCALE["coloradar"][("velocity", "default")]
    assert own != default[("velocity", "default")]
    assert refine_cov_scale("velocity", "default", "coloradar") == own
    assert refine_cov_scale("doppler", "default", "coloradar") == default[("doppler", "default")]
    assert refine_cov_scale("doppler", "default", "iq1m-outdoor") == default[("doppler", "default")]
    outdoor = REFINE_COV_SCALE["iq1m-outdoor"][("velocity", "default")]
    assert outdoor != default[("velocity", "default")] and refine_cov_scale("velocity", "default", "iq1m-outdoor") == outdoor
    for name in ("iq1m-indoor", "a-preset-without-entry"):
        assert refine_cov_scale("velocity", "default", name) == default[("velocity", "default")]
    assert refine_cov_scale("grt", "default", "coloradar") == 1.0
    for radar, want in ((CFG, default[("velocity", "default")]), (preset("coloradar"), own)):
        est = NetworkVelocityEstimator("velocity", random_checkpoint("velocity", radar, directory=tmp_path / radar.name),
                                       radar)
        assert est.refiner("default").settings.cov_scale == want


def ride(ref: SpectralRefiner, track, vs, priors, dt: float = 0.1, key="trace-a", t0: float = 0.0):
    """Feed a sequence of closed-form frames (true ``vs``, network ``priors``) through ``ref`` with the tracked
    prior ``track`` (None: per frame), updating it as the network read-out does. Returns the results."""
    out = []
    for i, (v, p) in enumerate(zip(vs, priors, strict=True)):
        cube, dc = frame(np.asarray(v), seed=20 + i)
        t = t0 + i * dt
        tp = track.prior(t, key) if track is not None else None
        r = ref.refine(cube, p, np.diag([0.2, 0.2, 0.05]) ** 2, dc, track=tp)
        if track is not None and r.ok:
            track.accept(t, r.v, r.cov, key)
        out.append(r)
    return out


def test_tracking_recovers_an_aliased_ride_with_the_prior_in_the_wrong_interval():
    from unrio.velocity.refine import PriorTrack

    step = 2 * CFG.max_velocity_mps                    # one ambiguity interval
    vs = [np.array([2.8 + 0.05 * i, 0.1, 0.0]) for i in range(6)]
    # the network prior is right for 2 frames, then one interval low (what it does on outdoor-fast)
    priors = [v + [0.1, 0.05, 0.0] - ([step, 0.0, 0.0] if i >= 2 else 0.0) for i, v in enumerate(vs)]
    ref, track = refiner(), PriorTrack()
    res = ride(ref, track, vs, priors)
    err = [np.abs(r.v[:2] - v[:2]).max() for r, v in zip(res, vs, strict=True)]
    assert max(err) < 0.05
    assert all(r.prior == "track" for r in res[2:]) and ref.prior_counts["track"] == 4
    # per frame (no track) the wrong-interval prior is not recovered
    flat = ride(refiner(), None, vs, priors)
    assert all(np.abs(r.v[0] - v[0]) > 1.0 for r, v in zip(flat[2:], vs[2:], strict=True))


def test_track_resets_on_trace_change_time_reversal_and_age():
    from unrio.velocity.refine import PriorTrack, TrackSettings

    tr = PriorTrack(TrackSettings(accel_mps2=10.0, max_age_s=0.5))
    assert tr.prior(1.0, "a") is None
    tr.accept(1.0, np.array([3.0, 0.0, 0.0]), 0.01 * np.eye(3), "a")
    v, cov = tr.prior(1.1, "a")
    np.testing.assert_allclose(v, [3.0, 0.0, 0.0])
    np.testing.assert_allclose(np.diag(cov), 0.01 + (10.0 * 0.1) ** 2)  # σ grows by a_max·Δt
    assert tr.prior(1.2, "b") is None and tr.counts["trace_change"] == 1   # next trace: never the last one's
    tr.accept(2.0, np.zeros(3), 0.01 * np.eye(3), "b")
    assert tr.prior(1.5, "b") is None and tr.counts["time_backwards"] == 1
    tr.accept(3.0, np.zeros(3), 0.01 * np.eye(3), "b")
    assert tr.prior(3.6, "b") is None and tr.counts["too_old"] == 1
    assert tr.prior(3.7, "b") is None                                      # and stays reset until accepted
    with pytest.raises(ConfigError, match="accel_mps2"):
        TrackSettings(accel_mps2=0.0)


def test_shared_estimator_never_carries_a_track_into_the_next_trace(tmp_path):
    from unrio.velocity.network import NetworkFrontEnd, NetworkVelocityEstimator, random_checkpoint

    est = NetworkVelocityEstimator("velocity", random_checkpoint("velocity", CFG, directory=tmp_path), CFG)
    fe = NetworkFrontEnd(est, "refined")
    iq = point_targets_iq(CFG, static_scene_targets(60, 1, [1.0, 0.2, 0.0]), noise_std=0.05, seed=1)
    out = est.infer(iq[None])
    fe.track.accept(0.0, np.array([3.0, 0.0, 0.0]), 0.01 * np.eye(3), "trace-a")  # a track on trace a
    m = est.measurement(0.05, out, 0, "refined", fe.track, "trace-b")
    assert m.info["refine_tracked"] is False and fe.track.counts["trace_change"] == 1
    assert fe.track.key == "trace-b"
    assert "track" in fe.describe() and "refine_prior" in fe.describe()


def test_refined_z_sigma_has_the_val_floor():
    """Two elevation rows barely see v_z: the refined answer claims at least z_sigma_floor_mps there."""
    v = np.array([1.0, 0.3, 0.0])
    cube, dc = frame(v)
    wide_z = np.diag([0.15, 0.15, 1.0]) ** 2            # a prior that knows nothing of v_z
    r = refiner().refine(cube, v + [0.05, 0.05, 0.0], wide_z, dc)
    assert r.ok and r.reason == "refined"
    assert np.sqrt(r.cov[2, 2]) >= 0.045                 # floor 0.05 fused with the σ_z = 1 prior
    r0 = refiner(z_sigma_floor_mps=0.0).refine(cube, v + [0.05, 0.05, 0.0], wide_z, dc)
    assert np.sqrt(r0.cov[2, 2]) < np.sqrt(r.cov[2, 2])


def test_readout_refined_refines_on_the_velocity_branch_too():
    """``readout(out, 'refined')`` on the velocity branch refines (it returned the raw head before): on a synthetic
    static world the refined velocity is closer to the truth than the network's own."""
    from unrio.velocity.network import NetworkVelocityEstimator

    cfg = preset("iq1m-indoor")
    est = NetworkVelocityEstimator("velocity", radar_cfg=cfg)
    v = np.array([0.6, 0.3, 0.0]) * cfg.max_velocity_mps
    out = est.infer(point_targets_iq(cfg, static_scene_targets(200, 0, v), noise_std=0.05)[None])
    raw, _ = est.readout(out, "default")
    ref, cov = est.readout(out, "refined")
    assert not np.allclose(ref, raw)
    assert np.linalg.norm(ref[0, :2] - v[:2]) < 0.5 * np.linalg.norm(raw[0, :2] - v[:2])
    assert np.linalg.norm(ref[0, :2] - v[:2]) < 0.02


def _offset_frames(b: float, v, n_frames: int = 4):
    """Closed-form static frames whose elevated TX carries a phase offset: every monopulse sine reads ``+b``
    (what the channels' residual phase errors do to the two rows' partial beams)."""
    el_tx = int(np.argmax(np.array(CFG.antenna.tx)[:, 1]))
    for seed in range(n_frames):
        iq = point_targets_iq(CFG, static_scene_targets(80, seed, v, el_deg=20.0), noise_std=0.05, seed=seed)
        iq[:, el_tx] *= np.exp(-1j * np.pi * b)   # the elevated row's phase is −π·u_z (sim.radar convention)
        yield spectrum_cube(iq, CFG, SPEC), dc_of(iq)


def test_row_phase_offset_pitches_v_z_and_its_calibration_removes_it():
    """The forward v_z bias of the refined read-out: a monopulse offset b reads as v_z ≈ b·v_x·⟨1/u_x⟩ (a shifted
    elevation axis is a tilted radar); with the offset known (``elevation_offset_sine``) v_z is unbiased."""
    v = np.array([1.1, 0.1, 0.0])
    prior = np.diag([0.15, 0.15, 0.05]) ** 2

    def vz(b: float, **kw) -> float:
        ref = refiner(fuse_prior=False, z_sigma_floor_mps=0.0, **kw)
        rs = [ref.refine(c, v + [0.05, 0.05, 0.0], prior, dc) for c, dc in _offset_frames(b, v)]
        assert all(r.ok for r in rs)
        return float(np.mean([r.v[2] for r in rs]))

    assert vz(0.04) > 0.03 and vz(-0.04) < -0.03                 # sign and size follow the offset
    assert abs(vz(0.04, elevation_offset_sine=0.04)) < 0.01
    assert abs(vz(0.0)) < 0.01


def test_refined_sigma_z_carries_the_unknown_row_offset():
    """Without a row calibration the refined σ_z includes σ_b·|∂v/∂b| (``monopulse_phase_sigma_deg``): an offset
    of 1.5 σ_b lies within 2σ; the spectrum's own (DᵀWD)⁻¹ alone claims it is many σ away."""
    v = np.array([1.1, 0.1, 0.0])
    prior = np.diag([0.15, 0.15, 0.05]) ** 2
    for kw, lo, hi in ((dict(), 0.0, 2.0), (dict(monopulse_phase_sigma_deg=0.0), 3.0, np.inf)):
        ref = refiner(fuse_prior=False, z_sigma_floor_mps=0.0, **kw)
        z = [abs(r.v[2] - v[2]) / np.sqrt(r.cov[2, 2]) for r in
             (ref.refine(c, v + [0.05, 0.05, 0.0], prior, dc) for c, dc in _offset_frames(0.04, v))]
        assert lo < np.median(z) < hi, (kw, z)


def _azimuth_offset_frames(b: float, v, n_frames: int = 4):
    """Closed-form static frames whose channels carry a linear phase slope across the azimuth columns (the LS-line
    part of the channels' residual phase errors): every azimuth sine reads ``+b``."""
    _, col, _, _ = CFG.antenna.grid_indices
    for seed in range(n_frames):
        iq = point_targets_iq(CFG, static_scene_targets(80, seed, v, el_deg=20.0), noise_std=0.05, seed=seed)
        iq *= np.exp(1j * np.pi * b * col)[None, :, :, None]   # the spatial phase is +π·az·u_y (radar.synth)
        yield spectrum_cube(iq, CFG, SPEC), dc_of(iq)


def _unfused(b: float, v, **kw) -> tuple[np.ndarray, np.ndarray]:
    """Mean refined error and σ per axis (the refiner's own answer, no fusion, no σ_z floor) over the frames."""
    ref = refiner(fuse_prior=False, z_sigma_floor_mps=0.0, **kw)
    rs = [ref.refine(c, np.asarray(v) + [0.05, 0.05, 0.0], PRIOR_COV, dc) for c, dc in _azimuth_offset_frames(b, v)]
    assert all(r.ok for r in rs)
    return (np.mean([r.v - v for r in rs], axis=0), np.mean([np.sqrt(np.diag(r.cov)) for r in rs], axis=0))


def test_azimuth_phase_slope_yaws_forward_motion_and_sigma_y_carries_it():
    """An azimuth sine offset b (one per radar) moves the forward answer's v_y by ≈ b·v_x·⟨u_y²/u_x⟩/⟨u_y²⟩, and a
    lateral answer's v_x by ≈ −b·v_y, not its v_y; the refined σ_y carries σ_baz·|J_y| (``azimuth_phase_sigma_deg``):
    it grows with v_x and is unchanged in pure lateral motion, where σ_x grows instead."""
    b = 0.01
    fwd = np.array([1.2, 0.05, 0.0])
    e0, s_on = _unfused(0.0, fwd)
    eb, _ = _unfused(b, fwd)
    assert 0.8 * b * fwd[0] < eb[1] - e0[1] < 1.8 * b * fwd[0]                   # the yaw: v_y follows b·v_x
    _, s_off = _unfused(0.0, fwd, azimuth_phase_sigma_deg=0.0)
    extra = np.sqrt(s_on ** 2 - s_off ** 2)                                       # what the azimuth term adds
    sb = refiner().azimuth_offset_sigma
    assert 0.005 < sb < 0.007                                                     # 7° over the 12 cells' columns
    assert 0.8 * sb * fwd[0] < extra[1] < 1.8 * sb * fwd[0]
    # the shift b ≈ 1.8 σ_baz lies within 2.5σ with the term, many σ without it
    assert (eb[1] - e0[1]) / s_on[1] < 2.5 < (eb[1] - e0[1]) / s_off[1]
    _, s_half = _unfused(0.0, [0.6, 0.05, 0.0])
    _, s_half_off = _unfused(0.0, [0.6, 0.05, 0.0], azimuth_phase_sigma_deg=0.0)
    assert 0.35 < np.sqrt(s_half[1] ** 2 - s_half_off[1] ** 2) / extra[1] < 0.65   # ∝ v_x
    lat = np.array([0.0, 0.8, 0.0])
    l0, l_on = _unfused(0.0, lat)
    lb, _ = _unfused(b, lat)
    _, l_off = _unfused(0.0, lat, azimuth_phase_sigma_deg=0.0)
    assert abs(lb[1] - l0[1]) < 0.2 * b * lat[1] and -1.5 * b * lat[1] < lb[0] - l0[0] < -0.7 * b * lat[1]
    assert abs(l_on[1] - l_off[1]) < 0.1 * sb * lat[1]                            # no σ_y in lateral motion
    assert l_on[0] ** 2 - l_off[0] ** 2 > (0.5 * sb * lat[1]) ** 2                # σ_x ∝ v_y instead


def test_azimuth_offset_covariance_matches_a_finite_difference_of_the_wls_answer():
    """The azimuth term of ``_offset_covariance`` is σ_baz²·J·Jᵀ with J the WLS answer's shift per unit azimuth sine
    offset: every cell's u_y + b (u_x recomputed from the unit norm), solved again with the same weights. Checked
    by a finite difference in forward, lateral and mixed motion (the mixed one checks the off-diagonal x–y terms
    and the signs: g = v_y − v_x·u_y/u_x, a sign slip in either part changes the off-diagonal)."""
    rng = np.random.default_rng(0)
    n = 200
    uy, uz = rng.uniform(-0.8, 0.8, n), rng.uniform(-0.3, 0.3, n)
    w = rng.uniform(0.5, 2.0, n)
    ref = refiner(monopulse_phase_sigma_deg=0.0)          # the azimuth term alone
    sb = ref.azimuth_offset_sigma

    def unit(uy_):
        return np.stack([np.sqrt(1 - uy_ ** 2 - uz ** 2), uy_, uz], -1)

    def wls(u, d):
        wu = u * w[:, None]
        return np.linalg.solve(wu.T @ u, wu.T @ (-d))

    u, b = unit(uy), 1e-6
    for v in (np.array([1.2, 0.05, 0.0]), np.array([0.0, 0.8, 0.0]), np.array([0.7, -0.4, 0.1])):
        d = -(u @ v)                                       # the static cells' Doppler at the truth
        J_fd = (wls(unit(uy + b), d) - v) / b
        cov = ref._offset_covariance(u, w, v)
        np.testing.assert_allclose(cov, sb ** 2 * np.outer(J_fd, J_fd), rtol=0, atol=1e-4 * np.abs(cov).max())
    assert abs(cov[0, 1]) > 0.3 * np.sqrt(cov[0, 0] * cov[1, 1])   # mixed motion: x and y errors correlated
    assert np.all(refiner(monopulse_phase_sigma_deg=0.0, azimuth_phase_sigma_deg=0.0)._offset_covariance(u, w, v) == 0)


@pytest.mark.parametrize("field,value", [("support_power", 0.0), ("support_power", -0.5),
                                         ("support_power", float("nan")), ("azimuth_phase_sigma_deg", -7.0),
                                         ("azimuth_phase_sigma_deg", float("nan")),
                                         ("monopulse_phase_sigma_deg", -5.0),
                                         ("monopulse_phase_sigma_deg", float("nan")),
                                         ("elevation_shrink", 0.0), ("elevation_shrink", 1.2),
                                         ("elevation_shrink", float("nan")), ("elevation_spread_sine", -0.05),
                                         ("elevation_spread_sine", 0.6), ("elevation_spread_sine", float("nan"))])
def test_refine_settings_refuse_support_power_and_phase_sigmas_out_of_range(field, value):
    """support_power ≤ 0 makes every beam's support 1 or inverts it (the weakest start wins), NaN makes every start's
    support NaN; a negative or NaN phase σ is no σ (a NaN compares False: the term silently off): ConfigError naming
    the field, not an answer."""
    with pytest.raises(ConfigError, match=f"'{field}'"):
        RefineSettings(**{field: value})


def _mirrored_frames(v, e_deg: float, n_frames: int = 4):
    """Closed-form static frames in which every scatterer has a twin at the mirrored elevation (floor and ceiling at
    one range and azimuth, ±``e_deg``): each cell's monopulse sine reads the centroid ≈ 0 while both scatterers' Doppler
    is ``−v·u`` at ``|u_z| = sin e``."""
    for seed in range(n_frames):
        t = []
        for s in static_scene_targets(60, seed, v, el_deg=0.0):
            for el in (np.radians(e_deg), -np.radians(e_deg)):
                u = np.array([np.cos(el) * np.cos(s["azimuth_rad"]), np.cos(el) * np.sin(s["azimuth_rad"]), np.sin(el)])
                t.append(dict(s, elevation_rad=float(el), velocity_mps=float(-(u @ v))))
        iq = point_targets_iq(CFG, t, noise_std=0.05, seed=seed)
        yield spectrum_cube(iq, CFG, SPEC), dc_of(iq)


def test_mixed_elevation_cells_bias_the_speed_low_and_the_spread_model_removes_it():
    """A cell that mixes elevations ±e has its monopulse centroid at 0 and ``u_x`` = 1 from it, while its Doppler is
    that of ``u_x = cos e``: the refined speed comes out low by ≈ ``sin²e / 2`` and more (2 % at ±10°). With the spread
    known (``elevation_spread_sine`` = sin e) the fit uses the conditional mean of ``u_x`` and the speed is unbiased
    (val indoor forward, the same effect: −0.24 … −0.58 % per trace, benchmarks/RESULTS_refine.md H23)."""
    v = np.array([1.5, 0.1, 0.0])

    def speed_error(**kw) -> float:
        ref = refiner(fuse_prior=False, z_sigma_floor_mps=0.0, **kw)
        rs = [ref.refine(c, v + [0.05, 0.05, 0.0], PRIOR_COV, dc) for c, dc in _mirrored_frames(v, 10.0)]
        assert all(r.ok and r.reason == "refined" for r in rs)
        return float(np.mean([(r.v - v) @ v / (v @ v) for r in rs]))

    assert speed_error() < -0.015                                            # −2 % without the model
    assert abs(speed_error(elevation_spread_sine=float(np.sin(np.radians(10.0))))) < 0.003
    # the shrinkage alone (k < 1) lengthens u_x of off-centre cells only: at centroid 0 it changes nothing here
    assert abs(speed_error(elevation_shrink=0.8) - speed_error()) < 0.002


def shipped_refine_field(tmp_path, field: str, presets=("iq1m-indoor", "iq1m-outdoor", "coloradar")) -> dict:
    """``{(preset, branch): RefineSettings.<field>}`` of the default refined read-out of a (random-weight) estimator
    per radar preset and branch (velocity, doppler): what the shipped tables give each read-out."""
    from unrio.velocity import network

    got = {}
    for name in presets:
        for branch in ("velocity", "doppler"):
            est = network.NetworkVelocityEstimator(
                branch, network.random_checkpoint(branch, preset(name), directory=tmp_path / name / branch), preset(name))
            got[name, branch] = getattr(est.refiner("default").settings, field)
    return got


def test_shipped_indoor_velocity_read_out_uses_the_cell_direction_model_and_doppler_does_not(tmp_path):
    """H23: the iq1m-indoor velocity read-out fits with the measured elevation spread (0.07, decided with the pitch
    calibration on 48 val traces); the Doppler read-outs and the other presets keep the centroid directions."""
    from unrio.velocity import network

    got = shipped_refine_field(tmp_path, "elevation_spread_sine")
    assert got.pop(("iq1m-indoor", "velocity")) == network.INDOOR_ELEVATION_SPREAD_SINE == 0.07
    assert set(got.values()) == {0.0}
    assert network.pitch_calib_default("iq1m-indoor")   # the pair: the spread model was decided with the calibration on


def test_cell_direction_model_reaches_every_refined_read_out_of_its_preset(tmp_path, monkeypatch):
    """network.CELL_DIRECTION_MODEL is per radar preset, for the velocity and the Doppler read-outs alike (the cells are
    the spectrum's); a read-out's own REFINE_SETTINGS entry overrides it; other presets keep the centroid directions."""
    from unrio.velocity import network

    monkeypatch.setitem(network.CELL_DIRECTION_MODEL, "iq1m-indoor", {"elevation_spread_sine": 0.07})
    monkeypatch.setitem(network.REFINE_SETTINGS, "iq1m-indoor",
                        {("doppler", "default"): {"elevation_spread_sine": 0.05}})
    got = shipped_refine_field(tmp_path, "elevation_spread_sine", ("iq1m-indoor", "iq1m-outdoor"))
    assert got == {("iq1m-indoor", "velocity"): 0.07, ("iq1m-indoor", "doppler"): 0.05,
                   ("iq1m-outdoor", "velocity"): 0.0, ("iq1m-outdoor", "doppler"): 0.0}
    # the Doppler-unc read-out has its own key (doppler-unc): the preset's value
    assert network.refine_settings("doppler", "unc", "iq1m-indoor") == {"elevation_spread_sine": 0.07}


#: the residual model with the σ measured on val (the Gaussian-ML σ_uz; network.RESIDUAL_MODEL, on for iq1m-outdoor,
#: takes the robust core's 0.06)
AT_SPEED = dict(azimuth_sigma_sine=0.01, elevation_sigma_sine=0.13)
FLAT = dict(azimuth_sigma_sine=0.0, elevation_sigma_sine=0.0)


def test_cell_tolerance_follows_the_elevation_error_at_speed():
    """A cell's monopulse sine errs by σ_uz ≈ 0.13 (mixed-elevation cells, val): at 6 m/s that moves its residual
    by ≈ v_x·u_z·δu_z/u_x, so one fixed 0.03 m/s tolerance counts most cells out at the TRUE velocity; the
    residual model keeps more of them and weights each by its σ, and at walking speed it changes (almost) nothing."""
    rng = np.random.default_rng(0)
    n = 400
    uy = rng.uniform(-0.6, 0.6, n)
    uz = rng.uniform(-0.25, 0.25, n)
    u_true = np.stack([np.sqrt(1 - uy ** 2 - uz ** 2), uy, uz], -1)
    uz_m = uz + rng.normal(0.0, 0.13, n)                                 # the monopulse's error
    u_m = np.stack([np.sqrt(np.clip(1 - uy ** 2 - uz_m ** 2, 0, None)), uy, uz_m], -1)
    ref, flat = refiner(**AT_SPEED), refiner(**FLAT)    # the residual model on / off
    for v, lo, hi in ((np.array([6.0, 0.1, 0.0]), 0.0, 0.45), (np.array([0.3, 0.1, 0.0]), 0.8, 1.0)):
        d = -(u_true @ v) + rng.normal(0.0, 0.01, n)
        fixed = float(np.mean(np.abs(d + u_m @ v) < 0.03))
        model = float(np.mean(ref._inliers(u_m, d, v)))
        assert float(np.mean(flat._inliers(u_m, d, v))) == fixed          # σ_uy = σ_uz = 0: the fixed tolerance
        assert lo <= fixed <= hi
        if v[0] > 1:   # at speed: more cells count (the tolerance is capped at one Doppler bin, 0.038 m/s here)
            assert model > fixed + 0.04
            # and the IRLS weight (σ_d/σ_i)² of a cell at |u_z| > 0.3 is a tenth of a horizontal one's or less
            w = 1.0 / ref.cell_scale(u_m, v) ** 2
            assert np.median(w[np.abs(uz_m) > 0.3]) < 0.1 * np.median(w[np.abs(uz_m) < 0.03])
        else:
            assert abs(model - fixed) < 0.05                              # walking speed: as before
    np.testing.assert_array_equal(flat.cell_scale(u_m, np.array([6.0, 0.0, 0.0])), 1.0)


def bounce_frame(v, seed=4, n=80, el_deg=25.0, image=1.0):
    """A static world with a ground-bounce image of every scatterer (same range and Doppler, mirrored
    elevation): the two rows see a mixture, the monopulse sines of those cells are off."""
    t = static_scene_targets(n, seed, v, el_deg=el_deg)
    t = t + [dict(s, elevation_rad=-s["elevation_rad"], amplitude=image * s["amplitude"]) for s in t]
    iq = point_targets_iq(CFG, t, noise_std=0.05, seed=seed)
    return spectrum_cube(iq, CFG, SPEC), dc_of(iq)


def test_interval_test_resolves_an_aliased_frame_without_a_track():
    """3.5·v_max, elevated scatterers and their ground-bounce images, the network prior one interval low with a
    σ_x that does not let the search reach the truth: the interval hypotheses (one cells_many pass) find it
    per frame, no track; without them the prior's interval is kept."""
    step = 2 * CFG.max_velocity_mps
    v = np.array([3.5 * CFG.max_velocity_mps, 0.1, 0.0])
    prior, cov = v + [0.1 - step, 0.05, 0.0], np.diag([0.5, 0.3, 0.05]) ** 2
    cube, dc = bounce_frame(v, seed=5)
    # an outdoor-like reach (iq1m-indoor's is 2·v_max), the residual model in the starts' support too (off by default)
    ref = refiner(interval_top_speed_vmax=4.0, support_residual_model=True, **AT_SPEED)
    r = ref.refine(cube, prior, cov, dc)
    assert r.ok and r.reason == "refined" and r.prior == "interval"
    assert abs(r.v[0] - v[0]) < 0.06 and abs(r.v[1] - v[1]) < 0.2   # the mixed elevations cost some v_y
    assert ref.prior_counts["interval"] == 1
    old = refiner(support_residual_model=True, **AT_SPEED).refine(cube, prior, cov, dc)   # no interval hypotheses
    assert abs(old.v[0] - v[0]) > 1.0
    old = refiner().refine(cube, prior, cov, dc)                            # the shipped defaults
    assert abs(old.v[0] - v[0]) > 1.0


def test_interval_hypotheses_only_where_the_prior_allows_them():
    """A confident prior gets no interval hypothesis (no extra cost); a wide one gets the intervals its σ does
    not rule out, along the boresight and its own direction, never above the preset's plausible top speed."""
    ref = refiner(interval_top_speed_vmax=None)                          # the preset's top speed
    step, top = 2 * CFG.max_velocity_mps, 2.0 * CFG.max_velocity_mps   # iq1m-indoor: 2·v_max
    v0 = np.array([0.8, 0.6, 0.0])
    assert ref.intervals(v0, np.diag([0.1, 0.1, 0.05]) ** 2) == []
    hyp = ref.intervals(v0, np.diag([1.5, 1.5, 0.05]) ** 2)
    assert hyp and all(name == "interval" and np.linalg.norm(v) <= top + 1e-9 for name, v, _ in hyp)
    shifts = [v - v0 for _, v, _ in hyp]
    assert any(np.allclose(s, [-step, 0.0, 0.0]) for s in shifts)      # along the boresight
    assert any(np.allclose(s, -step * v0 / np.linalg.norm(v0)) for s in shifts)  # along the prior's direction
    assert refiner().intervals(v0, np.diag([1.5, 1.5, 0.05]) ** 2) == []    # off by default


def test_a_gated_interval_winner_keeps_the_network_prior():
    """An interval hypothesis is no measurement: when the frame ends in the gate, the network prior is kept."""
    rng = np.random.default_rng(1)
    iq = (rng.normal(size=CFG.iq_shape) + 1j * rng.normal(size=CFG.iq_shape)).astype(np.complex64)
    cube = spectrum_cube(iq, CFG, SPEC)
    v0, cov = np.array([1.0, 0.2, 0.0]), np.diag([1.5, 1.5, 0.05]) ** 2
    ref = refiner(interval_top_speed_vmax=None, **AT_SPEED)
    r = ref.refine(cube, v0, cov, dc_of(iq))
    assert ref.prior_counts["interval"] == 1 and not r.ok                 # a shifted start won, then the gate
    np.testing.assert_array_equal(r.v, v0)
    assert r.prior == "network" and ref.counts[r.reason] == 1


def _walker(ranges=(1.8, 2.4), seed=7, amplitude=5.0):
    """A walker 2 m in front of the radar: torso and limbs near boresight, receding at 0.6–1.4 m/s, each point
    as strong as a static one at 0.6 m (in a room of 600 static points: ≈ 44 % of the frame's energy)."""
    rng = np.random.default_rng(seed)
    return [dict(range_m=float(rng.uniform(*ranges)), velocity_mps=float(rng.uniform(0.6, 1.4)),
                 azimuth_rad=float(np.radians(rng.normal(0, 3))), elevation_rad=float(np.radians(rng.normal(0, 8))),
                 amplitude=amplitude) for _ in range(10)]


def test_radar_at_rest_with_a_walker_in_front_answers_zero_velocity():
    """The walker outweighs the static world's zero-Doppler energy (the energy test fails); the cells it does not
    dominate still peak at zero Doppler, so the frame is at rest — not the walker's velocity."""
    iq = point_targets_iq(CFG, static_scene_targets(600, 1, np.zeros(3)) + _walker(), noise_std=0.05, seed=1)
    cube, dc = spectrum_cube(iq, CFG, SPEC), dc_of(iq)
    wide = np.diag([0.6, 0.6, 0.3]) ** 2               # the network's σ at rest is wide
    energy_only = refiner(rest_cell_share=2.0)           # > 1: the per-cell test off
    assert energy_only.dc_ratio(dc, energy_only.virtual_array(cube)) < energy_only.settings.rest_ratio
    assert energy_only.refine(cube, np.array([0.05, 0.0, 0.0]), wide, dc).reason != "at_rest"
    r = refiner().refine(cube, np.array([0.05, 0.0, 0.0]), wide, dc)
    assert r.ok and r.reason == "at_rest" and np.abs(r.v).max() < 0.01


def test_moving_radar_with_a_walker_is_not_at_rest():
    v = np.array([0.8, 0.1, 0.0])
    iq = point_targets_iq(CFG, static_scene_targets(600, 1, v) + _walker(), noise_std=0.05, seed=1)
    cube, dc = spectrum_cube(iq, CFG, SPEC), dc_of(iq)
    ref = refiner()
    assert ref.rest_cell_share(dc, ref.virtual_array(cube)) < ref.settings.rest_cell_share
    r = ref.refine(cube, v + [0.05, 0.05, 0.0], PRIOR_COV, dc)
    assert r.reason != "at_rest" and np.abs(r.v[:2] - v[:2]).max() < 0.05


def _cells_two_hypotheses(v, v_mover, seed=5):
    """Hand-made cells: a static world of 80 weak cells (SNR 20 dB) spread over |u_y| ≤ 0.8, consistent with ``v``,
    and a compact mover of 40 strong cells (SNR 30 dB) within 0.1 of u_y = 0.45, consistent with ``v_mover`` (a
    walker within a few metres: its strong cells in one patch)."""
    rng = np.random.default_rng(seed)
    uy = np.concatenate([rng.uniform(-0.8, 0.8, 80), rng.uniform(0.4, 0.5, 40)])
    uz = rng.uniform(-0.3, 0.3, 120)                        # elevation spread: v_z observable
    u = np.stack([np.sqrt(1 - uy ** 2 - uz ** 2), uy, uz], -1)
    d = np.concatenate([-(u[:80] @ v), -(u[80:] @ v_mover)]) + rng.normal(0, 0.005, 120)
    snr = np.concatenate([np.full(80, 100.0), np.full(40, 1e3)])
    return u, d, snr


def test_azimuth_extent_support_prefers_the_static_world_over_a_compact_strong_mover():
    """Raw inlier weight (support_power 1): the mover's 40 cells (40 × 31.6) outweigh the static world's 80
    (80 × 10), so its hypothesis wins the starts. Σ over azimuth beams of √(inlier weight) counts the static world's
    seven beams, not the mover's one: the static world wins."""
    v, vm = np.array([0.8, 0.0, 0.0]), np.array([0.5, 0.35, 0.0])
    u, d, snr = _cells_two_hypotheses(v, vm)
    starts = np.stack([v, vm])
    raw = refiner()._support([(u, d, snr)] * 2, starts)
    assert raw[1][0] > raw[0][0]
    ext = refiner(support_power=0.5)._support([(u, d, snr)] * 2, starts)
    assert ext[0][0] > ext[1][0]
    assert np.abs(ext[0][2][:2] - v[:2]).max() < 0.05     # (2 IRLS iterations: the strong mover still pulls a little)
    assert [s[1] for s in ext] == [s[1] for s in raw]    # the "clearly consistent" rule is the same


def test_range_windowed_cells_drop_a_strong_near_targets_range_sidelobes():
    """A strong target 0.8 m away: unwindowed, its range sidelobes are local maxima at its azimuth and Doppler in
    range bins all the way out (cells that fit any hypothesis through that azimuth); windowed (Hann in fast time),
    far fewer remain."""
    az = np.radians(10.0)
    iq = point_targets_iq(CFG, [dict(range_m=0.8, velocity_mps=0.6, azimuth_rad=az, amplitude=30.0)],
                          noise_std=0.05, seed=1)
    ref = refiner()
    x = ref.virtual_array(spectrum_cube(iq, CFG, SPEC))
    V = (-0.6 * np.array([np.cos(az), np.sin(az), 0.0]))[None]
    far = []
    for w in (False, True):
        rb = ref.cells_many(x, V, 3, {}, with_range=True, windowed=w)[0][3]
        far.append(int(np.sum(rb > 25)))                    # the target sits at range bin 19
    assert far[0] >= 30 and far[1] < far[0] / 2
    # the windowed power is what range_window uses for every pass; the unwindowed answer stays the default
    n_def = len(refiner().cells_many(x, V, 3, {})[0][1])
    assert len(refiner(range_window=True).cells_many(x, V, 3, {})[0][1]) < n_def


def test_pooled_scale_fit_pools_refined_frames_per_preset_and_over_the_run():
    """eval_velocity's refit of REFINE_COV_SCALE: median(e²/σ²)/median(χ²₁) over x, y of the frames answered
    'refined' only, pooled per radar preset and over all traces; the proposed scale is the table's × the factor."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    import eval_velocity as ev

    from unrio.velocity.network import refine_cov_scale

    rng = np.random.default_rng(0)

    def trace(radar: str, k: float, n: int = 400) -> dict:   # errors k× the claimed σ = 0.01 on refined frames
        gt = np.zeros((n, 3))
        v = gt + rng.normal(0, k * 0.01, (n, 3))
        reasons = ["refined"] * n
        v[:40] += 5.0                                                   # kept-prior frames: left out of the fit
        reasons[:40] = ["weak_support"] * 40
        cov = np.broadcast_to(0.01 ** 2 * np.eye(3), (n, 3, 3)).tolist()
        return {"radar": radar, "v_gt": gt.tolist(),
                "methods": {ev.SHIPPED: {"v": v.tolist(), "cov": cov, "reasons": reasons}}}

    fit = ev.pooled_scale_fit([trace("iq1m-indoor", 1.0), trace("coloradar", 2.0)])[ev.SHIPPED]
    assert 0.85 < fit["iq1m-indoor"]["factor"] < 1.15 and 3.4 < fit["coloradar"]["factor"] < 4.6
    assert fit["iq1m-indoor"]["factor"] < fit["all"]["factor"] < fit["coloradar"]["factor"]
    assert fit["coloradar"]["n"] == 2 * 360 and fit["all"]["n"] == 4 * 360
    used = refine_cov_scale("velocity", "default", "coloradar")
    assert fit["coloradar"]["scale_used"] == [used]
    assert fit["coloradar"]["scale"] == [round(used * fit["coloradar"]["factor"], 2)]
    assert fit["coloradar"]["scale_from_table"] and fit["all"]["scale_from_table"]   # records without cov_scale


def test_pooled_scale_fit_proposes_from_the_scale_the_results_were_made_with(monkeypatch):
    """The refit multiplies the factor into the scale that made the (possibly cached) answers, stored in each
    refined record as ``cov_scale``, not into whatever the table holds now: after the table is edited to the
    proposal, the same cached results still propose the same scale. A record without ``cov_scale`` (older raw
    results) falls back to the table, and the fit says so (``scale_from_table``)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    import eval_velocity as ev

    from unrio.velocity import network

    rng = np.random.default_rng(0)
    n = 400
    gt = np.zeros((n, 3))
    rec = {"v": rng.normal(0, 0.02, (n, 3)).tolist(), "cov": np.broadcast_to(1e-4 * np.eye(3), (n, 3, 3)).tolist(),
           "reasons": ["refined"] * n, "cov_scale": 5.0}
    res = [{"radar": "iq1m-indoor", "v_gt": gt.tolist(), "methods": {ev.SHIPPED: rec}}]
    fit = ev.pooled_scale_fit(res)[ev.SHIPPED]["all"]
    assert fit["scale_used"] == [5.0] and not fit["scale_from_table"]
    assert fit["scale"] == [round(5.0 * fit["factor"], 2)] and 3.4 < fit["factor"] < 4.6   # errors 2× the σ
    table = network.REFINE_COV_SCALE["default"]
    monkeypatch.setitem(table, ("velocity", "default"), fit["scale"][0])   # the proposal applied, OUT/raw reused
    assert ev.pooled_scale_fit(res)[ev.SHIPPED]["all"]["scale"] == fit["scale"]
    old = {**rec}
    del old["cov_scale"]
    res_old = [{"radar": "iq1m-indoor", "v_gt": gt.tolist(), "methods": {ev.SHIPPED: old}}]
    fit_old = ev.pooled_scale_fit(res_old)[ev.SHIPPED]["all"]
    assert fit_old["scale_from_table"] and fit_old["scale_used"] == [fit["scale"][0]]


def test_doppler_unc_readout_and_doppler_unc_branch_share_one_scale_entry(monkeypatch):
    """The Doppler branch's ``unc`` read-out and the Doppler-unc branch's default read-out are one read-out (the same
    pass and WLS weighting): one table entry, so a refit of it reaches both."""
    from unrio.velocity import network

    for p in ("default", "iq1m-indoor", "coloradar"):
        assert network.refine_cov_scale("doppler", "unc", p) == network.refine_cov_scale("doppler-unc", "default", p)
    assert network.refine_cov_scale("doppler", "unc") == network.REFINE_COV_SCALE["default"][("doppler-unc", "default")]
    monkeypatch.setitem(network.REFINE_COV_SCALE["default"], ("doppler-unc", "default"), 11.0)
    assert network.refine_cov_scale("doppler", "unc") == 11.0


def _picked_refine(ref: SpectralRefiner, v, prior, track_v, seed=3):
    """One frame at ``v`` with an anchored IMU track at ``track_v`` (σ 0.03) picking the interval; whether the grid
    search ran (spied on the instance) and the result."""
    cube, dc = frame(v, seed=seed)
    calls = []
    search = ref.search
    ref.search = lambda *a: (calls.append(1), search(*a))[1]
    try:
        r = ref.refine(cube, prior, np.diag([0.2, 0.2, 0.05]) ** 2, dc, track=(np.asarray(track_v, float),
                       0.03 ** 2 * np.eye(3)), track_source="imu-anchored")
    finally:
        del ref.search
    return r, bool(calls)


# accept_fraction above 1: no start is "clearly consistent" by its inlier share, as in forward motion, where even the
# truth's cells never reach 0.85 (val median 0.58 indoor-forward, 0.43 outdoor-fast; RESULTS_refine.md H13)
FORWARD_LIKE = dict(accept_fraction=1.01)


def test_agreeing_picked_starts_skip_the_search_and_give_the_searched_answer():
    step = 2 * CFG.max_velocity_mps
    v = np.array([2.8, 0.1, 0.0])                                      # aliased: the track picks the interval
    prior = v + [0.02, -0.01, 0.0] - [step, 0.0, 0.0]                   # the network prior one interval low
    ref, off = refiner(**FORWARD_LIKE), refiner(**FORWARD_LIKE, start_agree_mps=0.0)
    r, searched = _picked_refine(ref, v, prior, v + [-0.01, 0.01, 0.0])
    r_off, searched_off = _picked_refine(off, v, prior, v + [-0.01, 0.01, 0.0])
    assert searched_off and not searched and ref.prior_counts["starts_agreed"] == 1
    assert r.ok and r.picked and r.prior == "imu" and r.reason == r_off.reason == "refined"
    # the answer the search gives, to within the 1 cm/s that counts as moved (here a search candidate out-supports
    # the starts by a little and the passes land 4 mm away)
    assert np.abs(r.v - r_off.v).max() < 0.01 and np.abs(r.v[:2] - v[:2]).max() < 0.03


def test_disagreeing_picked_starts_search():
    """The network prior moved into the picked interval is 0.3 m/s off laterally (a wrong network answer in the
    right interval): the two starts disagree, the search runs, and the answer is the truth."""
    step = 2 * CFG.max_velocity_mps
    v = np.array([2.8, 0.1, 0.0])
    ref = refiner(**FORWARD_LIKE)
    r, searched = _picked_refine(ref, v, v + [0.0, 0.3, 0.0] - [step, 0.0, 0.0], v + [0.01, -0.01, 0.0])
    assert searched and ref.prior_counts["starts_agreed"] == 0
    assert r.ok and np.abs(r.v[:2] - v[:2]).max() < 0.03


def test_clearly_moving_track_skips_the_per_cell_at_rest_test_with_the_same_answer(monkeypatch):
    """An anchored IMU track that is clearly moving overrules the at-rest tests, so the per-cell one (a fifth of a
    moving frame's refine) is not run; the answer is bit-identical to running it."""
    step = 2 * CFG.max_velocity_mps
    v = np.array([2.8, 0.1, 0.0])
    cube, dc = frame(v, seed=3)
    kw = dict(track=(v + [0.01, 0.0, 0.0], 0.03 ** 2 * np.eye(3)), track_source="imu-anchored")
    prior, pcov = v - [step, 0.0, 0.0], np.diag([0.2, 0.2, 0.05]) ** 2
    ref = refiner()
    calls = []
    share = ref.rest_cell_share
    monkeypatch.setattr(ref, "rest_cell_share", lambda *a: (calls.append(1), share(*a))[1])
    r = ref.refine(cube, prior, pcov, dc, **kw)
    assert not calls and r.ok and r.reason == "refined"
    r_not_moving = ref.refine(cube, prior, pcov, dc, track=kw["track"], track_source="imu")
    assert calls   # an unanchored track does not overrule it: the test runs
    full = refiner(track_moving_mps=1e9)                                   # never "clearly moving": the test runs
    r_full = full.refine(cube, prior, pcov, dc, **kw)
    assert r_not_moving.ok and np.array_equal(r.v, r_full.v) and np.array_equal(r.cov, r_full.cov)


def test_residual_model_is_on_for_the_outdoor_velocity_read_out_only(tmp_path):
    """network.RESIDUAL_MODEL (H21): the iq1m-outdoor velocity read-out weighs its cells by the residual model, the
    indoor one and the Doppler read-outs keep the fixed tolerance (the indoor trajectories got worse with it)."""
    from unrio.velocity.network import RESIDUAL_MODEL, NetworkVelocityEstimator, random_checkpoint

    got = {}
    for name in ("iq1m-indoor", "iq1m-outdoor"):
        radar = preset(name)
        for branch in ("velocity", "doppler"):
            est = NetworkVelocityEstimator(branch, random_checkpoint(branch, radar, directory=tmp_path / name / branch),
                                           radar)
            st = est.refiner("default").settings
            got[name, branch] = (st.azimuth_sigma_sine, st.elevation_sigma_sine)
    want = (RESIDUAL_MODEL["azimuth_sigma_sine"], RESIDUAL_MODEL["elevation_sigma_sine"])
    assert want[1] > 0 and got["iq1m-outdoor", "velocity"] == want
    assert got["iq1m-indoor", "velocity"] == got["iq1m-indoor", "doppler"] == got["iq1m-outdoor", "doppler"] == (0, 0)


def test_a_calibrated_row_offset_shrinks_sigma_z_and_its_floor_only_while_calibrated():
    """``refine(row_offset_scale=s)`` (the trace's pitch fit active, H24) on a read-out that opts in
    (``calibrated_z_floor_mps`` set): the row-offset term σ_b·|∂v/∂b| scales by s, so a forward frame's unfused σ_z
    shrinks toward the spectrum's own, and the floor is ``calibrated_z_floor_mps`` only then (s = 1 keeps
    ``z_sigma_floor_mps``); x, y and the answer itself stay; a read-out that does not opt in ignores s; s outside (0, 1]
    is refused."""
    v = np.array([1.1, 0.1, 0.0])
    prior = np.diag([0.15, 0.15, 0.05]) ** 2
    cube, dc = next(_offset_frames(0.0, v, 1))
    v0 = v + [0.05, 0.05, 0.0]
    ref = refiner(fuse_prior=False, z_sigma_floor_mps=0.0, calibrated_z_floor_mps=0.0)
    full = ref.refine(cube, v0, prior, dc)
    cal = ref.refine(cube, v0, prior, dc, row_offset_scale=0.1)
    none = refiner(fuse_prior=False, z_sigma_floor_mps=0.0, monopulse_phase_sigma_deg=0.0).refine(cube, v0, prior, dc)
    assert full.ok and cal.ok and none.ok
    sz = [np.sqrt(r.cov[2, 2]) for r in (full, cal, none)]
    assert sz[0] > 2.0 * sz[1] and sz[1] >= sz[2]               # σ_b·v_x/u_x ≈ 0.04 at 1.1 m/s dominated it
    np.testing.assert_allclose(cal.v, full.v, atol=1e-9)          # unfused: the answer does not depend on Σ
    np.testing.assert_allclose(np.sqrt(np.diag(cal.cov))[:2], np.sqrt(np.diag(full.cov))[:2], rtol=0.1)
    plain = refiner(fuse_prior=False, z_sigma_floor_mps=0.0)     # not opted in: s changes nothing
    np.testing.assert_array_equal(plain.refine(cube, v0, prior, dc, row_offset_scale=0.1).cov,
                                  plain.refine(cube, v0, prior, dc).cov)
    floored = refiner(fuse_prior=False, z_sigma_floor_mps=0.05, calibrated_z_floor_mps=0.01)
    assert np.sqrt(floored.refine(cube, v0, prior, dc).cov[2, 2]) >= 0.05 - 1e-9
    low = np.sqrt(floored.refine(cube, v0, prior, dc, row_offset_scale=0.1).cov[2, 2])
    assert 0.01 - 1e-9 <= low < 0.05
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="row_offset_scale"):
            ref.refine(cube, v, prior, dc, row_offset_scale=bad)
    with pytest.raises(ConfigError, match="calibrated_z_floor_mps"):
        RefineSettings(calibrated_z_floor_mps=-0.01)


def test_only_the_indoor_velocity_read_out_takes_the_row_calibration(tmp_path, monkeypatch):
    """H24 as shipped: the iq1m-indoor velocity read-out opts in (σ_z floor 0 while the pitch fit is active); its
    Doppler read-outs, iq1m-outdoor (its val trajectories got worse) and ColoRadar (no pitch fit) do not. The front end
    hands the refiner the fit's factor: 1 until the fit is active, then below 1 (a simulated forward trace)."""
    from unrio.datasets.registry import open_trace
    from unrio.datasets.sync import Synchronizer
    from unrio.sim.suites import simulate_trace
    from unrio.velocity import network
    from unrio.velocity.measurement import Frame

    got = shipped_refine_field(tmp_path, "calibrated_z_floor_mps")
    assert got.pop(("iq1m-indoor", "velocity")) == network.INDOOR_CALIBRATED_Z_FLOOR_MPS == 0.0
    assert set(got.values()) == {None} and network.PITCH_CALIB_ROWS
    seen = []
    real = SpectralRefiner.refine

    def spy(self, *a, row_offset_scale=1.0, **k):
        seen.append(row_offset_scale)
        return real(self, *a, row_offset_scale=row_offset_scale, **k)

    monkeypatch.setattr(SpectralRefiner, "refine", spy)
    trace = open_trace(simulate_trace(tmp_path / "sim", "indoor-forward", split="test", index=0, duration_s=6.0))
    est = network.NetworkVelocityEstimator("velocity", network.random_checkpoint("velocity", trace.radar,
                                                                                 directory=tmp_path / "r"), trace.radar)
    fe = network.NetworkFrontEnd(est, "refined", imu_track=True, imu_preset="gx5")
    ms = [fe(Frame(trace, b)) for b in Synchronizer(trace)]
    active = [m.info.get("pitch_active") for m in ms if hasattr(m, "info")]
    assert seen and seen[0] == 1.0
    assert any(active) and min(seen) < 1.0   # the refiner's own answers (the random network only seeds them) fit
    monkeypatch.setattr(network, "PITCH_CALIB_ROWS", False)
    seen.clear()
    fe2 = network.NetworkFrontEnd(est, "refined", imu_track=True, imu_preset="gx5")
    for b in Synchronizer(trace):
        fe2(Frame(trace, b))
    assert seen and set(seen) == {1.0}


def _three_walkers_at_rest():
    """A radar at rest with three strong walkers 1–5 m in front: they take enough beam cells that the share peaking
    at zero Doppler (≈ 0.54) is below the default threshold 0.6 — both at-rest tests fail (held-out test3
    dynamic-004, H25b)."""
    tg = static_scene_targets(600, 1, np.zeros(3))
    for k in range(3):
        tg += _walker(ranges=(1.0 + k, 3.0 + k), seed=7 + k, amplitude=20.0)
    iq = point_targets_iq(CFG, tg, noise_std=0.05, seed=1)
    return spectrum_cube(iq, CFG, SPEC), dc_of(iq)


def test_imu_stillness_lowers_the_per_cell_at_rest_threshold():
    cube, dc = _three_walkers_at_rest()
    wide = np.diag([0.6, 0.6, 0.3]) ** 2
    v0 = np.array([0.3, 0.1, 0.0])                       # the network drawn towards the walkers
    ref = refiner(rest_cell_share_still=0.35)
    assert 0.35 <= ref.rest_cell_share(dc, ref.virtual_array(cube)) < ref.settings.rest_cell_share
    assert ref.refine(cube, v0, wide, dc).reason != "at_rest"                  # the IMU not consulted
    r = ref.refine(cube, v0, wide, dc, imu_still=True)
    assert r.ok and r.reason == "at_rest" and np.abs(r.v).max() < 0.01       # v = 0 (fused with the wide prior)
    # the setting off (the default): the IMU's word changes nothing
    assert refiner().refine(cube, v0, wide, dc, imu_still=True).reason != "at_rest"


def test_imu_stillness_does_not_make_a_moving_frame_at_rest():
    """A smooth ride the IMU mistook for rest: the moving frame's cells do not peak at zero Doppler, so the lowered
    threshold is not met and the answer is the refined velocity."""
    v = np.array([0.8, 0.1, 0.0])
    iq = point_targets_iq(CFG, static_scene_targets(600, 1, v) + _walker(), noise_std=0.05, seed=1)
    cube, dc = spectrum_cube(iq, CFG, SPEC), dc_of(iq)
    r = refiner(rest_cell_share_still=0.35).refine(cube, v + [0.05, 0.05, 0.0], PRIOR_COV, dc, imu_still=True)
    assert r.reason != "at_rest" and np.abs(r.v[:2] - v[:2]).max() < 0.05


@pytest.mark.parametrize("bad", [0.0, -0.1, 1.5, float("nan")])
def test_rest_cell_share_still_out_of_range_is_refused(bad):
    with pytest.raises(ConfigError, match="rest_cell_share_still"):
        RefineSettings(rest_cell_share_still=bad)


def _walker_ride_frame():
    """A lateral ride at 0.4 m/s in a room of 600 static points with a walker 2 m ahead (:func:`_walker`)."""
    v = np.array([0.0, 0.4, 0.0])
    iq = point_targets_iq(CFG, static_scene_targets(600, 1, v) + _walker(), noise_std=0.05, seed=1)
    return v, spectrum_cube(iq, CFG, SPEC), dc_of(iq)


def _refine_with_track(cube, dc, prior, track_v, source="imu", **kw):
    ref = refiner(**kw)
    r = ref.refine(cube, np.asarray(prior, float), np.diag([0.08, 0.08, 0.05]) ** 2, dc,
                   track=(np.asarray(track_v, float), 0.03 ** 2 * np.eye(3)), track_source=source)
    return ref, r


@pytest.mark.parametrize("prior", [[-0.4, 0.0, 0.0], [-0.8, 0.3, 0.0]])
def test_an_unanchored_imu_track_start_frees_the_answer_from_a_walker(prior):
    """The network prior is off toward the walker (as on held-out test3 indoor-dynamic-001): the search around it
    locks onto the walker. With ``unanchored_track_start`` the IMU track's prediction is one more start, the static
    world's answer out-supports the walker's, and the answer is the radar's own (not the track's 1 cm/s offset)."""
    v, cube, dc = _walker_ride_frame()
    track_v = v + [0.01, -0.01, 0.0]
    _, off = _refine_with_track(cube, dc, prior, track_v)
    ref, on = _refine_with_track(cube, dc, prior, track_v, unanchored_track_start=True)
    assert off.ok and np.abs(off.v[:2] - v[:2]).max() > 0.15                 # the walker's answer
    assert on.ok and on.reason == "refined" and np.abs(on.v[:2] - v[:2]).max() < 0.005
    assert ref.prior_counts["imu_track_start"] == 1 and on.prior == "network"  # the gate's prior stays the network's
    assert ref.prior_counts["track_gate"] == 1     # the network prior disagrees; the IMU track agrees: the answer stands


@pytest.mark.parametrize("track_v", [[-0.196, -0.016, 0.018], [-0.92, 0.49, 0.0]])
def test_an_imu_track_locked_on_the_walker_does_not_pull_a_right_prior_off(track_v):
    """The start only competes on support: a track that was reset onto the walker's answer leaves a right network
    prior's answer where it is (bit-identical to the setting off)."""
    v, cube, dc = _walker_ride_frame()
    _, off = _refine_with_track(cube, dc, [0.1, 0.3, 0.0], track_v)
    _, on = _refine_with_track(cube, dc, [0.1, 0.3, 0.0], track_v, unanchored_track_start=True)
    assert np.abs(on.v[:2] - v[:2]).max() < 0.005 and np.array_equal(on.v, off.v)


def test_the_unanchored_track_start_is_only_for_an_imu_track():
    """A last-answer track (``track_source="last"``) is no IMU measurement: it gets no start of its own."""
    v, cube, dc = _walker_ride_frame()
    _, off = _refine_with_track(cube, dc, [-0.4, 0.0, 0.0], v, source="last")
    ref, on = _refine_with_track(cube, dc, [-0.4, 0.0, 0.0], v, source="last", unanchored_track_start=True)
    assert np.array_equal(on.v, off.v) and ref.prior_counts["imu_track_start"] == 0


def test_the_runner_up_basin_term_is_r_cubed_d_d_transposed_and_only_for_a_distinct_well_supported_alternative():
    ref = refiner(ambiguity_power=3.0)
    v = np.array([0.0, 0.4, 0.0])
    alt = np.array([-0.2, 0.0, 0.3])                     # 0.2 / 0.4 m/s off in x / y; its v_z does not count
    term = ref.ambiguity_covariance(v, [(100.0, v + 0.01), (60.0, alt), (30.0, alt + 0.05)])
    d = np.array([-0.2, -0.4, 0.0])
    np.testing.assert_allclose(term, 0.6 ** 3 * np.outer(d, d))
    assert ref.prior_counts["ambiguous"] == 1
    assert not ref.ambiguity_covariance(v, [(100.0, v + 0.01), (60.0, v + [0.08, -0.09, 0.5])]).any()  # same basin
    assert not ref.ambiguity_covariance(v, [(100.0, v), (29.0, alt)]).any()                 # ratio below 0.3
    assert not ref.ambiguity_covariance(v, [(-1.0, v), (-1.0, alt)]).any()                  # no start had cells


def test_the_runner_up_basin_widens_a_refined_answer_along_the_alternative_only():
    """On the walker frame with the prior toward the walker the search weighs a second basin: with the term on the
    answer is the same and its covariance grows by exactly the term; a clean frame's answer and covariance with
    ``ambiguity_power`` 0 are the defaults'."""
    v, cube, dc = _walker_ride_frame()
    prior, pcov = np.array([-0.8, 0.3, 0.0]), np.diag([0.08, 0.08, 0.05]) ** 2
    off = refiner().refine(cube, prior, pcov, dc)
    ref = refiner(ambiguity_power=3.0)
    on = ref.refine(cube, prior, pcov, dc)
    assert ref.prior_counts["ambiguous"] == 1 and np.array_equal(on.v, off.v)
    grown = on.cov - off.cov
    assert np.sqrt(grown[0, 0] + grown[1, 1]) > 0.1 and np.allclose(grown[2], 0.0) and np.linalg.eigvalsh(grown)[1] < 1e-12
    assert np.array_equal(refiner(ambiguity_power=0.0).refine(cube, prior, pcov, dc).cov, off.cov)
