"""Sliding-window pose graph: IMU preintegration + uncertainty-weighted radar velocity factors (GTSAM).

One state ``(X_i: Pose3 T_world_body, V_i: Vector3 v_world, B_i: ConstantBias)`` per radar frame, linked by
``CombinedImuFactor`` (or ``ImuFactor`` + bias ``BetweenFactor``), with a radar velocity factor
(:mod:`unrio.odometry.factors`) on frames that carry a measurement, in a GTSAM
``IncrementalFixedLagSmoother`` over ``window_s`` seconds. States leaving the window are marginalised by the
smoother (their information becomes a linear prior on the oldest states, all six pose DOF included).
Priors on ``X_0, V_0, B_0`` fix the gauge at the start.

Gauge anchor: position and yaw are unobservable, so their marginal variance grows without bound while the
IMU links have information ~1e9; the window's Hessian becomes ill-conditioned (Cholesky throws
``IndeterminantLinearSystem`` after about a minute; QR survives but loses accuracy after a few minutes).
Each new pose therefore gets a weak prior at its IMU prediction (``anchor_rot_sigma_rad`` = 0.1 rad,
``anchor_pos_sigma_m`` = 1 m) — a fixed prior on all six pose DOF, in the spirit of the paper's — which bounds the
conditioning and costs nothing measurable in accuracy (RESULTS_backend.md).

``mode='2d'`` (paper §V, planar evaluation) adds per state: ``z = z_0`` (the start height: 0 after static
initialisation; a ``GPSFactor`` with only z constrained), ``v_z = 0`` (a ``PriorFactorVector`` with only z constrained) and roll/pitch at the gravity
alignment of the start (an ``AttitudeFactorPose3`` on the body's up direction; yaw stays free).

Failure handling (GTSAM fixed-lag pitfalls, ``shared/notes/rio-algorithms.md`` §3):

* every key of a step gets the same timestamp ``t_s``; a step whose ``t_s`` is not after the last one, or
  that jumps more than ``max_frame_gap_s`` beyond both the last frame and the IMU data, is rejected (it would
  marginalise the whole window) and its IMU samples are kept for the next step;
* measurements that are non-finite, not positive definite or time-stamped away from ``t_s`` are rejected
  and counted (``n_rejected``, ``rejections``);
* if ``update`` throws (``IndeterminantLinearSystemException``, ``out_of_range`` from marginalisation …) or
  returns a non-finite / runaway state, the window is rebuilt from the last good state propagated by the
  IMU to ``t_s`` with fresh priors, and counted (``n_recovered``).

Innovation consistency (:class:`~unrio.odometry.state.NisStats` in :attr:`Odometry.counters`): for every
velocity factor added, ``NIS = νᵀ R_z⁻¹ ν`` with ``ν`` the factor's unwhitened error at the IMU prediction
(the values the factor is inserted with, before the update) and ``R_z`` the measurement covariance, i.e. the
factor's squared whitened error at the time it is added (no Huber). The prediction's own covariance is not
added to ``S`` (ISAM2 forms marginals only at a cost), so this NIS is slightly above a filter's
``νᵀ (H P Hᵀ + R_z)⁻¹ ν`` for the same data; the runner's degraded thresholds are set on both.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from typing import Literal

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X
from pydantic import BaseModel, ConfigDict, Field, model_validator

from unrio.constants import GRAVITY_MPS2
from unrio.errors import EstimationError
from unrio.odometry.factors import (
    radar_velocity_factor,
    velocity_residual,
    world_velocity_prior,
    yaw_rotation,
)
from unrio.odometry.imu import ImuParams, preintegration_params, static_bias_sigmas, static_init
from unrio.odometry.imu import imu_params as _imu_preset
from unrio.odometry.state import BackendCounters, NisStats, State
from unrio.types import ImuSamples
from unrio.velocity.measurement import Rejection, VelocityMeasurement

log = logging.getLogger(__name__)


#: rejections and recoveries kept for inspection (:attr:`Odometry.rejections`); the counters cover all
REJECTIONS_KEPT = 256
#: the key of the array yaw δ (``PoseGraphConfig.estimate_radar_yaw``), one variable for the whole run
YAW_KEY = gtsam.symbol("d", 0)


class PoseGraphConfig(BaseModel):
    """Configuration of :class:`Odometry` (defaults in code; all fields overridable from YAML)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    window_s: float = Field(3.0, gt=0, description="fixed-lag window (s)")
    mode: Literal["2d", "3d"] = "3d"
    huber_k: float | None = Field(2.5, description="Huber threshold on the Mahalanobis norm; None = L2")
    imu_preset: str = "mti3"
    combined_imu: bool = Field(True, description="CombinedImuFactor; False = ImuFactor + bias BetweenFactor")
    velocity_factor: Literal["exact", "world"] = Field(
        "exact", description="exact CustomFactor on (pose, vel, bias) | C++ world-frame prior (approximate)")
    bias_in_velocity_factor: bool = True
    static_init_s: float = Field(2.0, gt=0)
    prior_rot_sigma_rad: float = Field(1e-3, gt=0)
    prior_pos_sigma_m: float = Field(1e-3, gt=0)
    prior_vel_sigma_mps: float = Field(0.05, gt=0)
    static_vel_sigma_mps: float = Field(0.01, gt=0, description="velocity prior after static init")
    prior_acc_bias_sigma: float | None = Field(None, description="default: the IMU preset's initial sigma")
    prior_gyro_bias_sigma: float | None = None
    planar_z_sigma_m: float = Field(1e-3, gt=0)
    planar_vz_sigma_mps: float = Field(1e-3, gt=0)
    planar_tilt_sigma_rad: float = Field(1e-3, gt=0)
    planar_free_sigma: float = Field(1e3, gt=0, description="sigma of the unconstrained components")
    relinearize_threshold: float = Field(0.1, gt=0)
    relinearize_skip: int = Field(1, ge=1)
    factorization: Literal["CHOLESKY", "QR"] = Field(
        "QR", description="ISAM2 factorisation; CHOLESKY threw IndeterminantLinearSystem every ~55 s without "
                          "the anchor and still sometimes with a 10 m one (RESULTS_backend.md)")
    anchor_rot_sigma_rad: float | None = Field(0.1, description="weak prior on each new pose at its IMU "
                                               "prediction: bounds the gauge (x, y, z, yaw) variance; None = off")
    anchor_pos_sigma_m: float = Field(1.0, gt=0)
    extra_iterations: int = Field(0, ge=0, description="additional update() calls per frame")
    max_frame_gap_s: float = Field(1.0, gt=0, description="reject steps jumping further past the data")
    measurement_time_tol_s: float = Field(0.026, gt=0)
    max_speed_mps: float = Field(50.0, gt=0)
    max_acc_bias: float = Field(3.0, gt=0)
    max_gyro_bias: float = Field(0.5, gt=0)
    compute_covariance: bool = Field(False, description="15×15 block-diagonal marginal cov in State.cov")
    estimate_radar_yaw: bool = Field(False, description="the array's yaw δ about the radar z axis as a variable of "
                                     "the graph (factors.yawed_velocity_factor); exact velocity factor only")
    radar_yaw_sigma_rad: float = Field(0.008, gt=0, description="prior σ of δ: the rms of the simulated traces' "
                                       "(96 indoor val, UNRIO and PC answers against the truth), 0.47°")

    @model_validator(mode="after")
    def _yaw_needs_exact(self) -> PoseGraphConfig:
        if self.estimate_radar_yaw and self.velocity_factor != "exact":
            raise ValueError("estimate_radar_yaw needs velocity_factor='exact' (the world-frame prior has no "
                             "radar-frame measurement to turn)")
        return self


class _Nav:
    """The last good estimate (gtsam objects)."""

    __slots__ = ("t_s", "pose", "vel", "bias")

    def __init__(self, t_s: float, pose: gtsam.Pose3, vel: np.ndarray, bias: gtsam.imuBias.ConstantBias):
        self.t_s, self.pose, self.vel, self.bias = float(t_s), pose, np.asarray(vel, float), bias


class Odometry:
    """Online radar-inertial odometry: ``step(imu, measurement, t_s) -> State`` once per radar frame.

    ``T_body_radar (4, 4)`` is the radar pose in the body (IMU) frame; ``imu_params`` defaults to the preset
    ``config.imu_preset``. The first steps buffer IMU until ``static_init_s`` seconds are available and then
    initialise from gravity (:func:`unrio.odometry.imu.static_init`, body assumed at rest, p = 0, v = 0);
    call :meth:`initialize` instead to start from a known state.
    Counters: ``n_steps``, ``n_rejected`` (with ``rejections``), ``n_recovered``, ``n_init_frames``.
    """

    def __init__(self, config: PoseGraphConfig | None = None, T_body_radar: np.ndarray | None = None,
                 imu_params: ImuParams | None = None):
        self.config = config or PoseGraphConfig()
        self.T_body_radar = np.eye(4) if T_body_radar is None else np.asarray(T_body_radar, dtype=float)
        if self.T_body_radar.shape != (4, 4):
            raise EstimationError(f"Odometry: field 'T_body_radar': expected (4, 4), found "
                                  f"{self.T_body_radar.shape}")
        self.imu_params = imu_params or _imu_preset(self.config.imu_preset)
        c = self.config
        self._pim_params = preintegration_params(self.imu_params, combined=c.combined_imu)
        sa = c.prior_acc_bias_sigma or self.imu_params.acc_bias_initial_sigma
        sg = c.prior_gyro_bias_sigma or self.imu_params.gyro_bias_initial_sigma
        self._bias_sigmas = (sa, sg)
        self._bias_prior_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, sa), np.full(3, sg)])
        self._pose_prior_noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.r_[np.full(3, c.prior_rot_sigma_rad), np.full(3, c.prior_pos_sigma_m)])
        f = c.planar_free_sigma
        self._z_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([f, f, c.planar_z_sigma_m]))
        self._vz_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([f, f, c.planar_vz_sigma_mps]))
        self._tilt_noise = gtsam.noiseModel.Isotropic.Sigma(2, c.planar_tilt_sigma_rad)
        self._anchor_noise = None if c.anchor_rot_sigma_rad is None else gtsam.noiseModel.Diagonal.Sigmas(
            np.r_[np.full(3, c.anchor_rot_sigma_rad), np.full(3, c.anchor_pos_sigma_m)])
        self._world_up = gtsam.Unit3(np.array([0.0, 0.0, 1.0]))
        self._body_up: gtsam.Unit3 | None = None
        self._z0 = 0.0
        # counters and diagnostics
        self.n_steps = 0
        self.n_rejected = 0
        self.n_recovered = 0
        self.n_init_frames = 0
        self.n_measurements = 0
        self.n_imu_missing = 0
        #: the last REJECTIONS_KEPT rejections and recoveries (bounded; the counts cover all)
        self.rejections: deque[Rejection] = deque(maxlen=REJECTIONS_KEPT)
        self.recoveries: deque[tuple[float, str]] = deque(maxlen=REJECTIONS_KEPT)
        self._rejection_counts: Counter[str] = Counter()
        self.nis_stats = NisStats()
        # IMU buffer: samples not yet integrated (t > self._t_int); held = last integrated sample
        self._buf_t = np.zeros(0)
        self._buf_a = np.zeros((0, 3))
        self._buf_g = np.zeros((0, 3))
        self._held: tuple[float, np.ndarray, np.ndarray] | None = None
        self._init_t: list[np.ndarray] = []
        self._smoother: gtsam.IncrementalFixedLagSmoother | None = None
        self._last: _Nav | None = None
        self._last_state: State | None = None
        self._i = 0
        #: the array yaw estimate δ (rad) and the σ its prior gets when a window is (re)built
        self.radar_yaw_rad = 0.0
        self._yaw_sigma = self.config.radar_yaw_sigma_rad

    # ---- public ------------------------------------------------------------------------------------
    @property
    def counters(self) -> BackendCounters:
        """Snapshot of the step / measurement / rejection / recovery counters."""
        return BackendCounters(n_steps=self.n_steps, n_measurements=self.n_measurements,
                               n_rejected=self.n_rejected, n_recovered=self.n_recovered,
                               n_init_frames=self.n_init_frames, rejections=dict(self._rejection_counts),
                               radar_yaw_rad=self.radar_yaw_rad if self.config.estimate_radar_yaw else None,
                               **BackendCounters.nis_fields(self.nis_stats))

    @property
    def initialized(self) -> bool:
        return self._last is not None

    @property
    def n_window_keys(self) -> int:
        """Number of variables currently in the smoother's window."""
        return 0 if self._smoother is None else len(self._smoother.timestamps())

    @property
    def n_factors(self) -> int:
        """Number of (non-null) factors in the smoother (window + marginal priors)."""
        return 0 if self._smoother is None else int(self._smoother.getFactors().nrFactors())

    def initialize(self, t_s: float, R_world_body: np.ndarray, v_world: np.ndarray | None = None,
                   p_world_body: np.ndarray | None = None, acc_bias: np.ndarray | None = None,
                   gyro_bias: np.ndarray | None = None, vel_sigma_mps: float | None = None,
                   acc_bias_sigma: float | None = None, gyro_bias_sigma: float | None = None) -> State:
        """Start the window at ``t_s`` from a known state.

        Priors: pose with ``prior_rot_sigma_rad``/``prior_pos_sigma_m`` (the gauge), velocity with
        ``vel_sigma_mps`` (default ``prior_vel_sigma_mps``), biases with the given sigmas (default: the
        config's, else the IMU preset's turn-on sigmas). The gyro-bias sigma matters: yaw is unobservable in
        RIO, so an over-wide gyro-z prior lets noisy velocities rotate the heading (see RESULTS_backend.md).
        """
        R = np.asarray(R_world_body, dtype=float)
        if R.shape != (3, 3) or not np.isfinite(R).all():
            raise EstimationError(f"Odometry.initialize: field 'R_world_body': expected finite (3, 3), found "
                                  f"{R.shape}")
        z3 = np.zeros(3)
        v = z3 if v_world is None else np.asarray(v_world, float)
        p = z3 if p_world_body is None else np.asarray(p_world_body, float)
        ba = z3 if acc_bias is None else np.asarray(acc_bias, float)
        bg = z3 if gyro_bias is None else np.asarray(gyro_bias, float)
        rot = gtsam.Rot3(R)
        if self.config.mode == "2d":
            self._z0 = float(p[2])
            v = np.array([v[0], v[1], 0.0])
            self._body_up = gtsam.Unit3(R.T @ np.array([0.0, 0.0, 1.0]))
        nav = _Nav(t_s, gtsam.Pose3(rot, p), v, gtsam.imuBias.ConstantBias(ba, bg))
        if acc_bias_sigma is not None or gyro_bias_sigma is not None:
            sa = acc_bias_sigma or self._bias_sigmas[0]
            sg = gyro_bias_sigma or self._bias_sigmas[1]
            self._bias_prior_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, sa), np.full(3, sg)])
        self._start_window(nav, vel_sigma_mps or self.config.prior_vel_sigma_mps, None)
        # IMU samples up to t_s are history: keep the latest as the held value
        self._consume_until(float(t_s))
        self._last_state = self._to_state(nav)
        return self._last_state

    def step(self, imu: ImuSamples | None, measurement: VelocityMeasurement | None, t_s: float) -> State:
        """Advance to radar time ``t_s`` with the IMU samples since the previous frame and an optional
        measurement. Returns the current (filtered) state at ``t_s``."""
        self.n_steps += 1
        t_s = float(t_s)
        self._push_imu(imu)
        if not self.initialized:
            return self._try_static_init(t_s)
        assert self._last is not None and self._last_state is not None
        c = self.config
        if not np.isfinite(t_s) or t_s <= self._last.t_s:
            self._reject(t_s, f"frame time {t_s} not after the last frame {self._last.t_s}")
            return self._last_state
        imu_end = self._buf_t[-1] if self._buf_t.size else (self._held[0] if self._held else -np.inf)
        if t_s - max(self._last.t_s, imu_end) > c.max_frame_gap_s:
            self._reject(t_s, f"frame time {t_s} jumps {t_s - self._last.t_s:.3f} s past the last frame and "
                              f"the IMU data (max_frame_gap_s={c.max_frame_gap_s})")
            return self._last_state
        meas = self._check_measurement(measurement, t_s)
        pim, omega = self._integrate(self._last.t_s, t_s)
        pred = pim.predict(gtsam.NavState(self._last.pose, self._last.vel), self._last.bias)
        pred_nav = _Nav(t_s, pred.pose(), pred.velocity(), self._last.bias)
        i, j = self._i, self._i + 1
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        self._add_imu_factor(graph, i, j, pim)
        self._add_state(graph, values, j, pred_nav)
        if meas is not None:
            graph.add(self._velocity_factor(j, meas, omega, pred_nav))
            self.nis_stats.add(self._nis(values, j, meas, omega, pred_nav))
        if self._anchor_noise is not None:
            graph.add(gtsam.PriorFactorPose3(X(j), values.atPose3(X(j)), self._anchor_noise))
        stamps = {X(j): t_s, V(j): t_s, B(j): t_s}
        if c.estimate_radar_yaw:
            stamps[YAW_KEY] = t_s  # never leaves the window: re-stamped every step
        try:
            assert self._smoother is not None
            self._smoother.update(graph, values, stamps)
            for _ in range(c.extra_iterations):
                self._smoother.update()
            est = self._read(j, t_s)
            self._check_sane(est)
        except Exception as e:  # noqa: BLE001 — any GTSAM failure: rebuild the window, never die
            est = self._recover(pred_nav, j, meas, omega, f"{type(e).__name__}: {e}")
        self._i = j
        self._last = est
        self._last_state = self._to_state(est)
        return self._last_state

    # ---- IMU handling ------------------------------------------------------------------------------
    def _push_imu(self, imu: ImuSamples | None) -> None:
        if imu is None or len(imu) == 0:
            return
        t = np.asarray(imu.t_s, dtype=float)
        a = np.asarray(imu.acc, dtype=float).reshape(-1, 3)
        g = np.asarray(imu.gyro, dtype=float).reshape(-1, 3)
        ok = np.isfinite(t) & np.isfinite(a).all(axis=1) & np.isfinite(g).all(axis=1)
        t_min = self._buf_t[-1] if self._buf_t.size else (self._held[0] if self._held else -np.inf)
        ok &= t > t_min  # drop duplicates (e.g. the Synchronizer's shared boundary sample) and stale ones
        if not ok.any():
            return
        t, a, g = t[ok], a[ok], g[ok]
        order = np.argsort(t, kind="stable")
        keep = np.r_[True, np.diff(t[order]) > 0]
        self._buf_t = np.concatenate([self._buf_t, t[order][keep]])
        self._buf_a = np.concatenate([self._buf_a, a[order][keep]])
        self._buf_g = np.concatenate([self._buf_g, g[order][keep]])

    def _consume_until(self, t1: float) -> None:
        n = int(np.searchsorted(self._buf_t, t1, side="right"))
        if n:
            self._held = (float(self._buf_t[n - 1]), self._buf_a[n - 1].copy(), self._buf_g[n - 1].copy())
            self._buf_t, self._buf_a, self._buf_g = self._buf_t[n:], self._buf_a[n:], self._buf_g[n:]

    def _integrate(self, t0: float, t1: float):
        """Preintegrate the piecewise-linear IMU signal exactly over ``[t0, t1]`` (held value beyond the data).

        Returns ``(pim, ω)`` with ``ω`` the gyro sample nearest ``t1``.
        """
        assert self._last is not None
        n = int(np.searchsorted(self._buf_t, t1, side="right"))
        ts = self._buf_t[:n]
        # one sample after t1 (if present) makes the interpolation at t1 exact
        m = min(n + 1, self._buf_t.size)
        ts_i, acc_i, gyr_i = self._buf_t[:m], self._buf_a[:m], self._buf_g[:m]
        if self._held is not None:
            ts_i = np.r_[self._held[0], ts_i]
            acc_i = np.vstack([self._held[1], acc_i])
            gyr_i = np.vstack([self._held[2], gyr_i])
        pim = (gtsam.PreintegratedCombinedMeasurements(self._pim_params, self._last.bias)
               if self.config.combined_imu else gtsam.PreintegratedImuMeasurements(self._pim_params, self._last.bias))
        if ts_i.size == 0:  # no IMU at all yet: hold "no acceleration, no rotation" at the last state
            R_wb = self._last.pose.rotation().matrix()
            f = R_wb.T @ np.array([0.0, 0.0, GRAVITY_MPS2]) + self._last.bias.accelerometer()
            ts_i, acc_i, gyr_i = np.array([t0]), f[None], np.asarray(self._last.bias.gyroscope())[None]
            self.n_imu_missing += 1
        knots = np.unique(np.r_[t0, ts[(ts > t0) & (ts < t1)], t1])
        # linear interpolation of the 6 channels at the knots (clamped: held value beyond the data)
        AG = np.hstack([acc_i, gyr_i])
        if ts_i.size == 1:
            vals = np.repeat(AG, knots.size, axis=0)
        else:
            idx = np.clip(np.searchsorted(ts_i, knots, side="right") - 1, 0, ts_i.size - 2)
            w = np.clip((knots - ts_i[idx]) / (ts_i[idx + 1] - ts_i[idx]), 0.0, 1.0)[:, None]
            vals = AG[idx] * (1.0 - w) + AG[idx + 1] * w
        dts = np.diff(knots)
        mid = 0.5 * (vals[1:] + vals[:-1])
        for k in range(dts.size):
            if dts[k] > 1e-9:
                pim.integrateMeasurement(mid[k, :3], mid[k, 3:], float(dts[k]))
        k_near = int(np.argmin(np.abs(ts_i - t1)))
        omega = gyr_i[k_near].copy()
        self._consume_until(t1)
        return pim, omega

    # ---- graph pieces ------------------------------------------------------------------------------
    def _add_imu_factor(self, graph: gtsam.NonlinearFactorGraph, i: int, j: int, pim) -> None:
        if self.config.combined_imu:
            graph.add(gtsam.CombinedImuFactor(X(i), V(i), X(j), V(j), B(i), B(j), pim))
            return
        graph.add(gtsam.ImuFactor(X(i), V(i), X(j), V(j), B(i), pim))
        dt = max(pim.deltaTij(), 1e-6)
        p = self.imu_params
        s = np.sqrt(dt) * np.r_[np.full(3, p.acc_bias_random_walk), np.full(3, p.gyro_bias_random_walk)]
        graph.add(gtsam.BetweenFactorConstantBias(B(i), B(j), gtsam.imuBias.ConstantBias(),
                                                  gtsam.noiseModel.Diagonal.Sigmas(s)))

    def _add_state(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, j: int, nav: _Nav) -> None:
        pose = nav.pose
        vel = nav.vel
        if self.config.mode == "2d":
            t = pose.translation()
            pose = gtsam.Pose3(pose.rotation(), np.array([t[0], t[1], self._z0]))
            vel = np.array([vel[0], vel[1], 0.0])
            graph.add(gtsam.GPSFactor(X(j), np.array([t[0], t[1], self._z0]), self._z_noise))
            graph.add(gtsam.PriorFactorVector(V(j), vel, self._vz_noise))
            assert self._body_up is not None
            graph.add(gtsam.AttitudeFactorPose3(X(j), self._world_up, self._tilt_noise, self._body_up))
        values.insert(X(j), pose)
        values.insert(V(j), vel)
        values.insert(B(j), nav.bias)

    def _velocity_factor(self, j: int, meas: VelocityMeasurement, omega: np.ndarray, pred: _Nav):
        c = self.config
        v = np.asarray(meas.v_radar, float)
        cov = np.asarray(meas.cov, float)
        if c.velocity_factor == "world":
            return world_velocity_prior(V(j), v, cov, omega, pred.bias.gyroscope(), pred.pose.rotation().matrix(),
                                        self.T_body_radar, c.huber_k, checked=True)
        bias_key = B(j) if c.bias_in_velocity_factor else None
        return radar_velocity_factor(X(j), V(j), bias_key, v, cov, omega, self.T_body_radar, c.huber_k,
                                     gyro_bias_fixed=pred.bias.gyroscope(), checked=True,
                                     yaw_key=YAW_KEY if c.estimate_radar_yaw else None)

    def _nis(self, values: gtsam.Values, j: int, meas: VelocityMeasurement, omega: np.ndarray, pred: _Nav) -> float:
        """``νᵀ R_z⁻¹ ν`` of the velocity factor at the values it is inserted with (module docstring)."""
        R_wb = values.atPose3(X(j)).rotation().matrix()
        z = np.asarray(meas.v_radar, float)
        if self.config.estimate_radar_yaw:
            z = yaw_rotation(self.radar_yaw_rad) @ z
        e = velocity_residual(R_wb, np.asarray(values.atVector(V(j)), float), np.asarray(pred.bias.gyroscope()),
                              np.asarray(omega, float), self.T_body_radar, z)
        try:
            return float(e @ np.linalg.solve(np.asarray(meas.cov, float), e))
        except np.linalg.LinAlgError:
            return float("nan")

    def _check_measurement(self, m: VelocityMeasurement | None, t_s: float) -> VelocityMeasurement | None:
        if m is None:
            return None
        try:
            m.validate()
        except EstimationError as e:
            self._reject(t_s, f"measurement rejected: {e}", m.source)
            return None
        if abs(float(m.t_s) - t_s) > self.config.measurement_time_tol_s:
            self._reject(t_s, f"measurement time {m.t_s} differs from frame time {t_s} by more than "
                              f"{self.config.measurement_time_tol_s} s", m.source)
            return None
        self.n_measurements += 1
        return m

    def _reject(self, t_s: float, reason: str, source: str = "") -> None:
        self.n_rejected += 1
        self.rejections.append(Rejection(t_s=t_s, reason=reason, source=source or "odometry"))
        self._rejection_counts[str(reason)[:60]] += 1
        log.debug("t=%.3f: %s", t_s, reason)

    # ---- window management -------------------------------------------------------------------------
    def _new_smoother(self) -> gtsam.IncrementalFixedLagSmoother:
        p = gtsam.ISAM2Params()
        p.setRelinearizeThreshold(self.config.relinearize_threshold)
        p.relinearizeSkip = self.config.relinearize_skip
        p.findUnusedFactorSlots = True  # reuse slots of marginalised factors: bounded memory
        p.setFactorization(self.config.factorization)
        return gtsam.IncrementalFixedLagSmoother(self.config.window_s, p)

    def _start_window(self, nav: _Nav, vel_sigma: float, extra: list | None) -> None:
        """A fresh smoother holding only ``nav`` (key index ``self._i``) with priors, plus ``extra`` factors."""
        i = self._i
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        graph.add(gtsam.PriorFactorPose3(X(i), nav.pose, self._pose_prior_noise))
        graph.add(gtsam.PriorFactorVector(V(i), nav.vel, gtsam.noiseModel.Isotropic.Sigma(3, vel_sigma)))
        graph.add(gtsam.PriorFactorConstantBias(B(i), nav.bias, self._bias_prior_noise))
        self._add_state(graph, values, i, nav)
        stamps = {X(i): nav.t_s, V(i): nav.t_s, B(i): nav.t_s}
        if self.config.estimate_radar_yaw:  # δ carries over a rebuild: its estimate, with the σ it had
            d = np.array([self.radar_yaw_rad])
            values.insert(YAW_KEY, d)
            graph.add(gtsam.PriorFactorVector(YAW_KEY, d, gtsam.noiseModel.Isotropic.Sigma(1, self._yaw_sigma)))
            stamps[YAW_KEY] = nav.t_s
        for f in extra or []:
            graph.add(f)
        self._smoother = self._new_smoother()
        self._smoother.update(graph, values, stamps)
        self._last = nav

    def _recover(self, pred: _Nav, j: int, meas: VelocityMeasurement | None, omega: np.ndarray,
                 reason: str) -> _Nav:
        """Rebuild the window at state ``j`` from the IMU prediction of the last good state."""
        self.n_recovered += 1
        self.recoveries.append((pred.t_s, reason))
        log.warning("t=%.3f: smoother failed (%s); re-initialising the window from the last good state",
                    pred.t_s, reason)
        self._i = j
        if self.config.estimate_radar_yaw:
            try:  # the σ δ had in the failed window (its evidence so far), else the prior's
                assert self._smoother is not None
                self._yaw_sigma = float(np.sqrt(self._smoother.marginalCovariance(YAW_KEY)[0, 0]))
            except Exception:  # noqa: BLE001 — a broken window may not give marginals
                self._yaw_sigma = self.config.radar_yaw_sigma_rad
            if not (np.isfinite(self._yaw_sigma) and 0 < self._yaw_sigma <= self.config.radar_yaw_sigma_rad):
                self._yaw_sigma = self.config.radar_yaw_sigma_rad
        extra = [] if meas is None else [self._velocity_factor(j, meas, omega, pred)]
        try:
            self._start_window(pred, self.config.prior_vel_sigma_mps, extra)
            est = self._read(j, pred.t_s)
            self._check_sane(est)
            return est
        except Exception as e:  # noqa: BLE001 — keep the prediction; the next step starts a new window
            log.warning("t=%.3f: re-initialisation failed too (%s); continuing on the IMU", pred.t_s, e)
            self._start_window(pred, self.config.prior_vel_sigma_mps, None)
            return pred

    def _read(self, j: int, t_s: float) -> _Nav:
        assert self._smoother is not None
        pose = self._smoother.calculateEstimatePose3(X(j))
        vel = self._smoother.calculateEstimateVector(V(j))
        bias = self._smoother.calculateEstimateConstantBias(B(j))
        if self.config.estimate_radar_yaw:
            d = float(self._smoother.calculateEstimateVector(YAW_KEY)[0])
            if not np.isfinite(d) or abs(d) > 10 * self.config.radar_yaw_sigma_rad:
                raise EstimationError(f"array yaw estimate {d} rad beyond 10 σ of its prior")
            self.radar_yaw_rad = d
        return _Nav(t_s, pose, vel, bias)

    def _check_sane(self, est: _Nav) -> None:
        c = self.config
        p = est.pose.translation()
        if not (np.isfinite(p).all() and np.isfinite(est.vel).all() and np.isfinite(est.pose.rotation().matrix()).all()):
            raise EstimationError("non-finite state estimate")
        if np.linalg.norm(est.vel) > c.max_speed_mps:
            raise EstimationError(f"speed {np.linalg.norm(est.vel):.1f} m/s above max_speed_mps")
        if (np.abs(est.bias.accelerometer()).max() > c.max_acc_bias
                or np.abs(est.bias.gyroscope()).max() > c.max_gyro_bias):
            raise EstimationError("IMU bias estimate out of range")

    def _try_static_init(self, t_s: float) -> State:
        self.n_init_frames += 1
        c = self.config
        have = self._buf_t.size > 0
        if have and t_s - self._buf_t[0] >= c.static_init_s - 1e-9:
            n = int(np.searchsorted(self._buf_t, t_s, side="right"))
            R, bg, ba = static_init(ImuSamples(self._buf_t[:n], self._buf_a[:n], self._buf_g[:n]),
                                    t_static_s=c.static_init_s)
            sa, sg = static_bias_sigmas(self.imu_params, c.static_init_s)
            return self.initialize(t_s, R, acc_bias=ba, gyro_bias=bg, vel_sigma_mps=c.static_vel_sigma_mps,
                                   acc_bias_sigma=c.prior_acc_bias_sigma or sa,
                                   gyro_bias_sigma=c.prior_gyro_bias_sigma or sg)
        R = np.eye(3)
        if have and self._buf_t.size >= 3:
            try:
                R, _, _ = static_init(ImuSamples(self._buf_t, self._buf_a, self._buf_g), min_samples=3)
            except EstimationError:
                pass
        z = np.zeros(3)
        return State(t_s=t_s, p_world_body=z, R_world_body=R, v_world=z.copy(), acc_bias=z.copy(),
                     gyro_bias=z.copy(), cov=None)

    def _to_state(self, nav: _Nav) -> State:
        cov = None
        if self.config.compute_covariance and self._smoother is not None:
            try:
                cov = np.zeros((15, 15))
                cov[:6, :6] = self._smoother.marginalCovariance(X(self._i))
                cov[6:9, 6:9] = self._smoother.marginalCovariance(V(self._i))
                cov[9:, 9:] = self._smoother.marginalCovariance(B(self._i))
            except Exception:  # noqa: BLE001 — covariance is optional
                cov = None
        return State(t_s=nav.t_s, p_world_body=np.asarray(nav.pose.translation(), float).copy(),
                     R_world_body=nav.pose.rotation().matrix().copy(), v_world=np.asarray(nav.vel, float).copy(),
                     acc_bias=np.asarray(nav.bias.accelerometer(), float).copy(),
                     gyro_bias=np.asarray(nav.bias.gyroscope(), float).copy(), cov=cov)
