"""Fixed-lag pose graph: accuracy on simulated traces, gaps, rejections, Huber, recovery, long-run bounds.

Measurements are the simulator's ground-truth radar velocity plus Gaussian noise; the IMU is the simulated
MTi-3-class IMU (``unrio.sim.imu``). RPE is computed here with a small numpy function (evo is only used
in ``unrio.eval``): non-overlapping 10 m segments by ground-truth path length, translation error of the
relative pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from unrio.datasets.sync import imu_between
from unrio.odometry.smoother import Odometry, PoseGraphConfig
from unrio.odometry.state import State
from unrio.sim.imu import IMU_PRESETS, simulate_imu
from unrio.sim.trajectory import make_trajectory
from unrio.types import ImuSamples
from unrio.velocity.measurement import VelocityMeasurement

FRAME_S = 0.05
T_BR = np.eye(4)
T_BR[:3, :3] = Rotation.from_euler("z", 0.1).as_matrix()
T_BR[:3, 3] = [0.10, -0.02, 0.05]


@dataclass
class Sim:
    t: np.ndarray  # radar frame times (N,)
    p: np.ndarray  # body position (N, 3)
    R: np.ndarray  # R_world_body (N, 3, 3)
    v: np.ndarray  # v_world (N, 3)
    v_radar: np.ndarray  # true radar velocity, radar frame (N, 3)
    imu: ImuSamples
    bias_a: np.ndarray
    bias_g: np.ndarray


def simulate(kind: str, duration_s: float, seed: int, t0: float = 2.0, imu_preset: str = "mti3") -> Sim:
    traj = make_trajectory(kind, duration_s=duration_s, seed=seed, scene=None, planar=True)
    imu, truth = simulate_imu(traj, rate_hz=100, noise=IMU_PRESETS[imu_preset], seed=seed)
    t = t0 + FRAME_S * np.arange(int((duration_s - t0) / FRAME_S))
    R = traj.rotation(t)
    v = traj.velocity(t)
    w = traj.angular_velocity(t)
    v_body = np.einsum("nji,nj->ni", R, v) + np.cross(w, T_BR[:3, 3])
    k = np.searchsorted(truth["t_true"], t0)
    return Sim(t, traj.position(t), R, v, v_body @ T_BR[:3, :3], imu, truth["acc_bias"][k], truth["gyro_bias"][k])


def run(sim: Sim, config: PoseGraphConfig, sigmas: np.ndarray | None = None, cov_sigmas: np.ndarray | None = None,
        seed: int = 0, edit=None, n: int | None = None) -> tuple[Odometry, list[State]]:
    """Run the odometry from the true state at ``sim.t[0]``; ``sigmas (N,)`` noise per frame, ``cov_sigmas``
    the σ the measurement claims (default = sigmas); ``edit(k, imu, meas, t) -> (imu, meas, t)`` alters frames."""
    rng = np.random.default_rng(seed)
    N = len(sim.t) if n is None else n
    sig = np.full(N, 0.05) if sigmas is None else sigmas
    csig = sig if cov_sigmas is None else cov_sigmas
    odo = Odometry(config, T_BR)
    states = [odo.initialize(sim.t[0], sim.R[0], sim.v[0], sim.p[0], sim.bias_a, sim.bias_g, gyro_bias_sigma=1e-4)]
    t_prev = sim.t[0]
    for k in range(1, N):
        imu = sim.imu.slice(t_prev, sim.t[k])
        m = VelocityMeasurement(sim.t[k], sim.v_radar[k] + rng.normal(0, sig[k], 3), np.eye(3) * csig[k] ** 2)
        t = sim.t[k]
        if edit is not None:
            imu, m, t = edit(k, imu, m, t)
        t_prev = sim.t[k]
        states.append(odo.step(imu, m, t))
    return odo, states


def rpe_translation(p_gt, R_gt, p_est, R_est, delta_m: float = 10.0) -> tuple[float, int]:
    """RMSE of the relative-pose translation error over non-overlapping ``delta_m`` segments (GT path)."""
    d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p_gt, axis=0), axis=1))]
    i, errs = 0, []
    while True:
        j = int(np.searchsorted(d, d[i] + delta_m))
        if j >= len(d):
            break
        rel_gt = R_gt[i].T @ (p_gt[j] - p_gt[i])
        rel_est = R_est[i].T @ (p_est[j] - p_est[i])
        errs.append(np.linalg.norm((R_gt[i].T @ R_gt[j]).T @ (rel_est - rel_gt)))
        i = j
    return float(np.sqrt(np.mean(np.square(errs)))), len(errs)


def _arrays(states):
    return np.array([s.p_world_body for s in states]), np.array([s.R_world_body for s in states])


@pytest.fixture(scope="module")
def sim100():
    return simulate("mixed", duration_s=95.0, seed=1)


# ---- accuracy ------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["2d", "3d"])
def test_rpe_10m_with_005_noise(sim100, mode):
    path = np.linalg.norm(np.diff(sim100.p, axis=0), axis=1).sum()
    assert path >= 100.0
    odo, states = run(sim100, PoseGraphConfig(mode=mode))
    p, R = _arrays(states)
    rpe, n_seg = rpe_translation(sim100.p, sim100.R, p, R)
    assert n_seg >= 9
    assert rpe <= 0.10, f"RPE@10m {rpe:.3f} m"
    assert odo.n_recovered == 0 and odo.n_rejected == 0
    if mode == "2d":
        assert np.abs(p[:, 2] - sim100.p[0, 2]).max() < 0.01


def test_per_frame_covariance_beats_constant_mean_covariance(sim100):
    rng = np.random.default_rng(7)
    n = 1200  # the first 60 s (~70 m) of the trace
    sig = np.where(rng.random(n) < 0.2, 0.5, 0.05)  # a fifth of the frames 10× noisier, and they say so
    const = np.full(n, np.sqrt(np.mean(sig**2)))  # the same noise, claimed as its mean covariance
    cfg = PoseGraphConfig(mode="2d")
    p_w, R_w = _arrays(run(sim100, cfg, sig, seed=1, n=n)[1])
    p_c, R_c = _arrays(run(sim100, cfg, sig, cov_sigmas=const, seed=1, n=n)[1])
    rpe_w = rpe_translation(sim100.p[:n], sim100.R[:n], p_w, R_w)[0]
    rpe_c = rpe_translation(sim100.p[:n], sim100.R[:n], p_c, R_c)[0]
    assert rpe_w < 0.8 * rpe_c, (rpe_w, rpe_c)


# ---- robustness ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim20():
    return simulate("mixed", duration_s=22.0, seed=5)


@pytest.fixture(scope="module")
def ref20(sim20):
    return run(sim20, PoseGraphConfig(mode="2d"))


def _final_err(sim, states):
    return float(np.linalg.norm(states[-1].p_world_body - sim.p[len(states) - 1]))


def test_rejects_nan_and_non_pd_measurements(sim20, ref20):
    def edit(k, imu, m, t):
        if k == 50:
            m = VelocityMeasurement(t, np.array([np.nan, 0, 0]), np.eye(3))
        if k == 60:
            m = VelocityMeasurement(t, m.v_radar, np.diag([1.0, 1.0, -1.0]))
        if k == 70:
            m = VelocityMeasurement(t + 0.5, m.v_radar, m.cov)  # stamped half a second away
        return imu, m, t

    odo, states = run(sim20, PoseGraphConfig(mode="2d"), edit=edit)
    assert odo.n_rejected == 3
    reasons = " | ".join(r.reason for r in odo.rejections)
    assert "finite" in reasons and "positive definite" in reasons and "differs from frame time" in reasons
    assert odo.n_recovered == 0
    assert _final_err(sim20, states) < 0.2


def test_rejects_non_monotonic_and_stray_future_times(sim20):
    held = {}

    def edit(k, imu, m, t):
        if k == 100:
            return imu, None, sim20.t[k - 1]  # not after the last frame
        if k == 101:
            return imu, None, t + 1e4  # a stray future timestamp
        if k == 102:
            held["keys"] = odo_ref[0].n_window_keys
        return imu, m, t

    odo_ref = []
    cfg = PoseGraphConfig(mode="2d")
    orig_init = Odometry.__init__

    def capture(self, *a, **kw):
        orig_init(self, *a, **kw)
        odo_ref.append(self)

    Odometry.__init__ = capture
    try:
        odo, states = run(sim20, cfg, edit=edit)
    finally:
        Odometry.__init__ = orig_init
    assert odo.n_rejected == 2
    assert states[100].t_s == states[99].t_s and states[101].t_s == states[99].t_s
    assert held["keys"] > 100  # the window was not marginalised away by the stray time
    assert "not after" in odo.rejections[0].reason and "jumps" in odo.rejections[1].reason
    assert _final_err(sim20, states) < 0.2


def test_missing_radar_frames_and_frames_without_measurement(sim20, ref20):
    keep = np.ones(len(sim20.t), bool)
    keep[100:130] = False  # 1.5 s without radar frames at all
    odo = Odometry(PoseGraphConfig(mode="2d"), T_BR)
    s = sim20
    odo.initialize(s.t[0], s.R[0], s.v[0], s.p[0], s.bias_a, s.bias_g, gyro_bias_sigma=1e-4)
    rng = np.random.default_rng(0)
    t_prev = s.t[0]
    for k in range(1, len(s.t)):
        if not keep[k]:
            continue
        meas = None if 200 <= k < 240 else VelocityMeasurement(s.t[k], s.v_radar[k] + rng.normal(0, 0.05, 3),
                                                                 np.eye(3) * 0.05**2)
        st = odo.step(s.imu.slice(t_prev, s.t[k]), meas, s.t[k])
        t_prev = s.t[k]
        if k == 239:  # 2 s on the IMU alone: still close
            assert np.linalg.norm(st.p_world_body - s.p[k]) < 0.2
    assert odo.n_measurements == keep.sum() - 1 - 40
    assert np.linalg.norm(st.p_world_body - s.p[-1]) < 0.25
    assert odo.n_recovered == 0 and odo.n_rejected == 0


def test_imu_dropout_half_a_second(sim20, ref20):
    def edit(k, imu, m, t):
        if 150 <= k < 160:  # no IMU samples for 0.5 s
            return ImuSamples(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))), m, t
        return imu, m, t

    odo, states = run(sim20, PoseGraphConfig(mode="2d"), edit=edit)
    assert odo.n_recovered == 0
    assert _final_err(sim20, states) < 0.25
    assert _final_err(sim20, states) < _final_err(sim20, ref20[1]) + 0.15


def test_huber_down_weights_a_wild_measurement(sim20):
    def edit(k, imu, m, t):
        if k == 120:
            m = VelocityMeasurement(t, m.v_radar + np.array([8.0, -6.0, 0.0]), m.cov)
        return imu, m, t

    def dev(huber_k):
        cfg = PoseGraphConfig(mode="2d", huber_k=huber_k)
        _, clean = run(sim20, cfg, n=141)
        _, bad = run(sim20, cfg, edit=edit, n=141)
        return max(np.linalg.norm(a.p_world_body - b.p_world_body) for a, b in zip(clean, bad, strict=True))

    d_huber, d_l2 = dev(2.5), dev(None)
    assert d_l2 > 0.05
    assert d_huber < 0.1 * d_l2, (d_huber, d_l2)


def run_with_a_failure(sim: Sim, config: PoseGraphConfig, at: int, before=None, **kw):
    """``run`` with the smoother's update at frame ``at`` throwing like GTSAM would (everything else goes to the real
    smoother); ``before(odo)`` is called just before."""
    class Boom:
        def __init__(self, inner):
            self.inner = inner

        def update(self, *a, **k):
            raise RuntimeError(f"Indeterminant linear system detected while working near variable x{at}")

        def __getattr__(self, name):
            return getattr(self.inner, name)

    def edit(k, imu, m, t):
        if k == at:
            if before is not None:
                before(box[0])
            box[0]._smoother = Boom(box[0]._smoother)
        return imu, m, t

    box = []
    orig_init = Odometry.__init__

    def capture(self, *a, **k):
        orig_init(self, *a, **k)
        box.append(self)

    Odometry.__init__ = capture
    try:
        return run(sim, config, edit=edit, **kw)
    finally:
        Odometry.__init__ = orig_init


def test_recovers_from_a_smoother_exception(sim20):
    odo, states = run_with_a_failure(sim20, PoseGraphConfig(mode="2d"), 80)
    assert odo.n_recovered == 1 and "Indeterminant" in odo.recoveries[0][1]
    assert _final_err(sim20, states) < 0.25


def test_synchronizer_bundles_give_the_same_result_as_raw_slices(sim20):
    """FrameBundle IMU (interpolated boundary samples at both ends) integrates to the same states."""
    s = sim20
    a = Odometry(PoseGraphConfig(mode="3d"), T_BR)
    b = Odometry(PoseGraphConfig(mode="3d"), T_BR)
    for o in (a, b):
        o.initialize(s.t[0], s.R[0], s.v[0], s.p[0], s.bias_a, s.bias_g, gyro_bias_sigma=1e-4)
    for k in range(1, 60):
        m = VelocityMeasurement(s.t[k], s.v_radar[k], np.eye(3) * 0.05**2)
        sa = a.step(s.imu.slice(s.t[k - 1], s.t[k]), m, s.t[k])
        sb = b.step(imu_between(s.imu, s.t[k - 1], s.t[k])[0], m, s.t[k])
    # raw slices hold the last sample before t_k; bundles interpolate it: tiny difference only
    assert np.linalg.norm(sa.p_world_body - sb.p_world_body) < 2e-3
    assert np.linalg.norm(sa.v_world - sb.v_world) < 2e-3


def test_static_initialisation_from_the_first_seconds():
    traj = make_trajectory("forward", duration_s=12.0, seed=11, scene=None, planar=True)
    imu, truth = simulate_imu(traj, rate_hz=100, noise=IMU_PRESETS["mti3"], seed=11)
    t = FRAME_S * np.arange(1, int(12.0 / FRAME_S))
    odo = Odometry(PoseGraphConfig(mode="2d"), T_BR)
    R, v, w = traj.rotation(t), traj.velocity(t), traj.angular_velocity(t)
    vr = (np.einsum("nji,nj->ni", R, v) + np.cross(w, T_BR[:3, 3])) @ T_BR[:3, :3]
    rng = np.random.default_rng(0)
    t_prev = 0.0 - 1e-9
    for k in range(len(t)):
        st = odo.step(imu.slice(t_prev, t[k]), VelocityMeasurement(t[k], vr[k] + rng.normal(0, 0.05, 3),
                                                                   np.eye(3) * 0.05**2), t[k])
        t_prev = t[k]
        if t[k] < 2.0 - 1e-6:
            assert not odo.initialized
    assert odo.initialized and odo.n_init_frames == 40
    np.testing.assert_allclose(st.gyro_bias, truth["gyro_bias"][-1], atol=5e-4)
    # heading is arbitrary after static init (yaw = 0): compare speed and travelled distance
    assert abs(np.linalg.norm(st.v_world) - np.linalg.norm(v[-1])) < 0.05
    p0 = traj.position(np.array([2.0]))[0]
    assert abs(np.linalg.norm(st.p_world_body[:2]) - np.linalg.norm(traj.position(t[-1:])[0, :2] - p0[:2])) < 0.2


@pytest.mark.slow
def test_long_trace_runs_to_the_end_with_bounded_window():
    """20 minutes at 20 Hz (24 000 frames): no exception escapes, window and factor counts stay bounded."""
    sim = simulate("mixed", duration_s=1202.0, seed=21)
    cfg = PoseGraphConfig(mode="2d", window_s=1.0, velocity_factor="world")
    odo = Odometry(cfg, T_BR)
    s = sim
    odo.initialize(s.t[0], s.R[0], s.v[0], s.p[0], s.bias_a, s.bias_g, gyro_bias_sigma=1e-4)
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 0.05, s.v_radar.shape)
    eye = np.eye(3) * 0.05**2
    keys, factors = [], []
    edges = np.searchsorted(s.imu.t_s, s.t, side="right")  # fast slicing of the 120 000 IMU samples
    for k in range(1, len(s.t)):
        a, b = edges[k - 1], edges[k]
        imu = ImuSamples(s.imu.t_s[a:b], s.imu.acc[a:b], s.imu.gyro[a:b])
        st = odo.step(imu, VelocityMeasurement(s.t[k], s.v_radar[k] + noise[k], eye), s.t[k])
        if k % 2000 == 0:
            keys.append(odo.n_window_keys)
            factors.append(odo.n_factors)
    assert len(s.t) >= 24000 - 40 and odo.n_steps == len(s.t) - 1
    assert st.t_s == pytest.approx(s.t[-1])
    assert max(keys) <= 3 * (int(cfg.window_s / FRAME_S) + 3)
    assert max(factors) <= 12 * (int(cfg.window_s / FRAME_S) + 3)
    assert max(keys) - min(keys) <= 6 and max(factors) - min(factors) <= 20
    assert odo.n_recovered <= 2
    assert np.isfinite(st.p_world_body).all()
    speed_err = abs(np.linalg.norm(st.v_world) - np.linalg.norm(s.v[-1]))
    assert speed_err < 0.1


def test_imu_factor_with_bias_between_and_covariance_output(sim20):
    odo, states = run(sim20, PoseGraphConfig(mode="3d", combined_imu=False, compute_covariance=True), n=60)
    assert odo.n_recovered == 0
    assert _final_err(sim20, states) < 0.1
    cov = states[-1].cov
    assert cov is not None and cov.shape == (15, 15)
    assert np.allclose(cov, cov.T) and np.linalg.eigvalsh(cov).min() > 0


@pytest.mark.parametrize("window_s", [0.04, 1.0])
def test_marginalisation_edge_cases_window_shorter_than_a_frame_or_gap(sim20, window_s):
    """A window shorter than the frame period marginalises every previous state at once; a 1.5 s radar gap
    with a 1 s window marginalises the whole window in one update."""
    s = sim20
    odo = Odometry(PoseGraphConfig(mode="2d", window_s=window_s), T_BR)
    odo.initialize(s.t[0], s.R[0], s.v[0], s.p[0], s.bias_a, s.bias_g, gyro_bias_sigma=1e-4)
    rng = np.random.default_rng(0)
    t_prev = s.t[0]
    for k in range(1, 260):
        if 100 <= k < 130:
            continue
        m = VelocityMeasurement(s.t[k], s.v_radar[k] + rng.normal(0, 0.05, 3), np.eye(3) * 0.05**2)
        st = odo.step(s.imu.slice(t_prev, s.t[k]), m, s.t[k])
        t_prev = s.t[k]
    assert odo.n_recovered == 0 and odo.n_rejected == 0
    assert odo.n_window_keys <= 3 * (int(window_s / FRAME_S) + 2)
    assert np.linalg.norm(st.p_world_body - s.p[259]) < 0.3


def test_no_imu_at_all_coasts_at_constant_velocity():
    odo = Odometry(PoseGraphConfig(mode="3d"), T_BR)
    v = np.array([1.0, 0.0, 0.0])
    odo.initialize(0.0, np.eye(3), v, np.zeros(3), gyro_bias_sigma=1e-4)
    for k in range(1, 21):
        st = odo.step(None, None, 0.05 * k)
    assert odo.n_imu_missing == 20 and odo.n_recovered == 0
    np.testing.assert_allclose(st.p_world_body, [1.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(st.v_world, v, atol=1e-6)


# ---- the array yaw as a variable ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim60():
    return simulate("mixed", duration_s=60.0, seed=3)


def test_array_yaw_is_estimated_and_removes_the_drift_it_causes(sim60):
    """A radar whose array reads every velocity turned by −0.009 rad (the channels' phase slope) drifts sideways by
    ~9 cm per 10 m; with ``estimate_radar_yaw`` the graph finds δ from the IMU (to a few 1e-3 rad) and halves RPE."""
    from unrio.odometry.factors import yaw_rotation
    from unrio.odometry.smoother import YAW_KEY

    delta = 0.009
    turned = Sim(sim60.t, sim60.p, sim60.R, sim60.v, sim60.v_radar @ yaw_rotation(-delta).T, sim60.imu,
                 sim60.bias_a, sim60.bias_g)
    sig = np.full(len(sim60.t), 0.01)
    rpe = {}
    for est in (False, True):
        odo, states = run(turned, PoseGraphConfig(mode="2d", estimate_radar_yaw=est), sigmas=sig)
        p, R = _arrays(states)
        rpe[est] = rpe_translation(sim60.p, sim60.R, p, R)[0]
        assert odo.n_recovered == 0
        if est:
            assert abs(odo.radar_yaw_rad - delta) < 0.003, odo.radar_yaw_rad
            assert YAW_KEY in odo._smoother.timestamps()  # re-stamped: never marginalised
        else:
            assert odo.radar_yaw_rad == 0.0
    assert rpe[False] > 0.06 and rpe[True] < 0.6 * rpe[False], rpe


def test_array_yaw_needs_the_exact_velocity_factor():
    with pytest.raises(ValueError, match="estimate_radar_yaw needs velocity_factor='exact'"):
        PoseGraphConfig(estimate_radar_yaw=True, velocity_factor="world")


def test_array_yaw_survives_a_window_rebuild(sim60):
    """A rebuild (GTSAM threw) re-adds δ at its estimate with the σ it had, not the prior's: the estimate goes on."""
    from unrio.odometry.factors import yaw_rotation

    delta = 0.009
    turned = Sim(sim60.t, sim60.p, sim60.R, sim60.v, sim60.v_radar @ yaw_rotation(-delta).T, sim60.imu,
                 sim60.bias_a, sim60.bias_g)
    seen = {}
    odo, _ = run_with_a_failure(turned, PoseGraphConfig(mode="2d", estimate_radar_yaw=True), 600,
                                before=lambda o: seen.update(before=o.radar_yaw_rad),
                                sigmas=np.full(len(sim60.t), 0.01))
    assert odo.n_recovered == 1
    assert abs(seen["before"] - delta) < 0.004
    assert odo._yaw_sigma < 0.5 * odo.config.radar_yaw_sigma_rad  # the evidence so far, kept
    assert abs(odo.radar_yaw_rad - delta) < 0.003
