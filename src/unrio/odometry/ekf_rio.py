"""EKF-RIO baseline: error-state EKF fusing IMU strapdown with radar ego-velocity (Doer & Trommer, MFI 2020).

Implemented from the published description (rio-algorithms.md §1), in our frames: world z-up with gravity
``g = (0, 0, −GRAVITY_MPS2)``, body = IMU frame (FLU), radar pose in the body ``T_body_radar``.

Nominal state: ``p`` (m, world), ``v`` (m/s, world), ``R = R_world_body``, ``b_a`` (m/s²), ``b_g`` (rad/s),
optionally the extrinsic ``p_body_radar``, ``R_body_radar``. Error state (15, or 21 with extrinsics)
``δx = [δp, δv, δθ, δb_a, δb_g (, δp_br, δθ_br)]`` with ``R_true = R · Exp(δθ)`` (body-frame attitude error)
and additive errors elsewhere; after an update the error is injected and reset.

Propagation per IMU interval (bias-corrected, midpoint of consecutive samples):
``a_w = R (f − b_a) + g``, ``p += v Δt + ½ a_w Δt²``, ``v += a_w Δt``, ``R ← R Exp((ω − b_g) Δt)``;
error dynamics ``δṗ = δv``, ``δv̇ = −R [f − b_a]× δθ − R δb_a − R n_a``, ``δθ̇ = −[ω − b_g]× δθ − δb_g − n_g``,
``δḃ_a = n_ba``, ``δḃ_g = n_bg``; ``Φ = I + F Δt``, ``Q_d = G diag(σ_a², σ_g², σ_ba², σ_bg²) Gᵀ Δt``
from the continuous densities of :class:`unrio.odometry.imu.ImuParams`.

Radar update (measurement ``v_radar`` with covariance from the front end):
``h(x) = R_brᵀ (Rᵀ v + ω × p_br)``, ``ω = ω̄ − b_g`` (ω̄ the mean gyro since the previous frame),
``H_v = R_brᵀ Rᵀ``, ``H_θ = R_brᵀ [Rᵀ v]×``, ``H_bg = R_brᵀ [p_br]×``, ``H_pbr = R_brᵀ [ω]×``,
``H_θbr = [R_brᵀ (Rᵀ v + ω × p_br)]×``. Innovation ``r = z − h``, ``S = H P Hᵀ + R_z``, NIS ``rᵀ S⁻¹ r`` is
gated at the χ²(3) quantile ``gate_probability``; Joseph-form covariance update.

``mode='2d'`` holds z, v_z, roll and pitch (at their initial values) like the pose-graph back end's planar
mode: the nominal values are re-imposed after every propagation/update and their error states are
frozen (no process noise, no Kalman gain). Static initialisation (:func:`unrio.odometry.imu.static_init`):
roll, pitch, gyro bias and the gravity-axis accelerometer bias from the first ``init_duration_s`` of IMU at
rest; yaw and position start at 0. Or call :meth:`EkfRio.initialize` with a known state.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from unrio.constants import GRAVITY_MPS2
from unrio.errors import ConfigError, EstimationError
from unrio.geometry import skew, so3_exp
from unrio.odometry.imu import ImuParams, static_init
from unrio.odometry.imu import imu_params as _imu_preset
from unrio.odometry.state import BackendCounters, NisStats, State
from unrio.types import ImuSamples
from unrio.velocity.measurement import Rejection, VelocityMeasurement

_G_W = np.array([0.0, 0.0, -GRAVITY_MPS2])
# error-state slices
P_, V_, TH, BA, BG, PBR, THBR = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15),
                                 slice(15, 18), slice(18, 21))


def ekf_rio_imu_params() -> ImuParams:
    """The IMU noise EKF-RIO ships for its real handheld data (rio-algorithms.md §1.5): acc 0.03 m/s²/√Hz,
    gyro 0.2 °/s/√Hz — an order of magnitude above datasheet densities, absorbing vibration, timing and
    scale errors. Bias random walks 1e-3 m/s³/√Hz and 1e-4 °/s²/√Hz (between the cfg and yaml values)."""
    return _imu_preset("rio-handheld")


class EkfRioConfig(BaseModel):
    """Filter settings beyond the IMU noise model (defaults: EKF-RIO values, rio-algorithms.md §1.5)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["2d", "3d"] = "3d"  #: 2d holds z, v_z, roll and pitch (planar evaluation, paper §V)
    imu_preset: str = "mti3"  #: IMU noise preset when no ImuParams are passed
    init_duration_s: float = Field(1.0, gt=0)  #: static window for roll/pitch/gyro-bias initialisation
    gate_probability: float = Field(0.99, gt=0, lt=1)  #: χ²(3) gate quantile (EKF-RIO yaml: 0.95)
    use_gate: bool = True
    #: after this many consecutive χ² rejections the next measurement is applied anyway (counted as
    #: 'gate_override'), so a filter that drifted during a gap cannot lock itself out; None disables
    max_consecutive_gated: int | None = Field(10, ge=1)
    use_omega: bool = True  #: lever-arm term ω × p_body_radar in the measurement model
    estimate_extrinsics: bool = False
    sigma_p0_m: float = 1e-3
    sigma_v0_mps: float = 0.05
    sigma_roll_pitch0_rad: float = math.radians(1.0)
    sigma_yaw0_rad: float = math.radians(0.01)  #: yaw is gauge-fixed at 0
    sigma_acc_bias0: float | None = None  #: None → ImuParams.acc_bias_initial_sigma
    sigma_gyro_bias0: float | None = None  #: None → ImuParams.gyro_bias_initial_sigma (σ_g/√T after static init)
    sigma_p_br0_m: float = 0.01
    sigma_theta_br0_rad: float = math.radians(0.25)
    diagonal_measurement_cov: bool = False  #: EKF-RIO drops the LSQ off-diagonals; we keep them by default
    max_imu_gap_s: float = 0.5  #: larger gaps between IMU samples are propagated but counted


#: NIS values kept for inspection (the running statistics cover every update)
NIS_HISTORY = 1024


class EkfRio:
    """Error-state EKF radar-inertial odometry. One :meth:`step` per radar frame.

    ``step(imu, measurement, t_s)`` propagates through the IMU samples with ``t ≤ t_s`` received since the
    previous call, applies the radar update (if any) at ``t_s`` and returns the body :class:`State`.
    Counters: ``n_rejected`` (invalid measurements: non-finite, wrong shape, covariance not positive
    definite), ``n_gated`` (χ² outliers), ``n_updates``; ``nis`` holds the NIS of the last
    :data:`NIS_HISTORY` gate-tested measurements, ``nis_accepted`` of the accepted ones (bounded: a long run
    keeps flat memory); ``nis_stats`` (:class:`~unrio.odometry.state.NisStats`) the running statistics of every
    accepted update's NIS with the update's ``S = H P Hᵀ + R_z``, reported in :attr:`counters`;
    ``rejections`` counts reasons.
    """

    def __init__(self, config: EkfRioConfig | None = None, T_body_radar: np.ndarray | None = None,
                 imu_params: ImuParams | None = None) -> None:
        self.cfg = config or EkfRioConfig()
        mode = self.cfg.mode
        params = imu_params or _imu_preset(self.cfg.imu_preset)
        T = np.eye(4) if T_body_radar is None else np.asarray(T_body_radar, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ConfigError(f"EkfRio T_body_radar: expected a finite 4×4 transform, found shape {T.shape}")
        self.params = params
        self.mode = mode
        self.n = 21 if self.cfg.estimate_extrinsics else 15
        self.p_br = T[:3, 3].copy()
        self.R_br = T[:3, :3].copy()
        self.gate = float(chi2.ppf(self.cfg.gate_probability, 3))
        self.initialized = False
        self._init_buf: list[ImuSamples] = []
        self.t_s: float | None = None
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.R = np.eye(3)
        self.ba = np.zeros(3)
        self.bg = np.zeros(3)
        self.P = np.eye(self.n) * 1e-6
        self._last_acc: np.ndarray | None = None
        self._last_gyro: np.ndarray | None = None
        self._held_z = 0.0
        self._held_rp = (0.0, 0.0)
        self.n_steps = 0
        self.n_init_frames = 0
        self.n_rejected = 0
        self.n_gated = 0
        self._consecutive_gated = 0
        self.n_updates = 0
        self.n_imu = 0
        self.nis: deque[float] = deque(maxlen=NIS_HISTORY)
        self.nis_accepted: deque[float] = deque(maxlen=NIS_HISTORY)
        self.nis_stats = NisStats()
        self.rejections: Counter[str] = Counter()
        q = np.ones(self.n, dtype=bool)
        if mode == "2d":
            q[[2, 5, 6, 7]] = False  # z, v_z, roll/pitch errors (body-frame x/y error ≈ roll/pitch for small tilt)
        self._free = q
        self._frozen = np.nonzero(~q)[0]
        self._F = np.eye(self.n)
        self._diag = np.arange(15)
        ip = params
        self._q_rate = np.concatenate([np.zeros(3), np.full(3, ip.acc_noise_density**2),
                                       np.full(3, ip.gyro_noise_density**2), np.full(3, ip.acc_bias_random_walk**2),
                                       np.full(3, ip.gyro_bias_random_walk**2)])
        self._R_tilt = np.eye(3)

    @property
    def counters(self) -> BackendCounters:
        """Snapshot of the step / update / rejection / gate counters."""
        return BackendCounters(n_steps=self.n_steps, n_measurements=self.n_updates,
                               n_rejected=self.n_rejected + self.n_gated,  # refused: invalid or gated (the contract)
                               n_gated=self.n_gated, n_init_frames=self.n_init_frames,
                               rejections=dict(self.rejections), **BackendCounters.nis_fields(self.nis_stats))

    # ---- initialisation ------------------------------------------------------------------------------
    def initialize(self, t_s: float, R_world_body: np.ndarray | None = None, v_world: np.ndarray | None = None,
                   p_world_body: np.ndarray | None = None, acc_bias: np.ndarray | None = None,
                   gyro_bias: np.ndarray | None = None) -> None:
        """Start the filter from a known state (defaults: level, at rest, at the origin, zero biases)."""
        self.t_s = float(t_s)
        self.R = np.eye(3) if R_world_body is None else np.asarray(R_world_body, float).copy()
        self.v = np.zeros(3) if v_world is None else np.asarray(v_world, float).copy()
        self.p = np.zeros(3) if p_world_body is None else np.asarray(p_world_body, float).copy()
        self.ba = np.zeros(3) if acc_bias is None else np.asarray(acc_bias, float).copy()
        self.bg = np.zeros(3) if gyro_bias is None else np.asarray(gyro_bias, float).copy()
        c, ip = self.cfg, self.params
        sd = np.zeros(self.n)
        sd[P_] = c.sigma_p0_m
        sd[V_] = c.sigma_v0_mps
        sd[TH] = (c.sigma_roll_pitch0_rad, c.sigma_roll_pitch0_rad, c.sigma_yaw0_rad)
        sd[BA] = ip.acc_bias_initial_sigma if c.sigma_acc_bias0 is None else c.sigma_acc_bias0
        sd[BG] = ip.gyro_bias_initial_sigma if c.sigma_gyro_bias0 is None else c.sigma_gyro_bias0
        if self.n == 21:
            sd[PBR] = c.sigma_p_br0_m
            sd[THBR] = c.sigma_theta_br0_rad
        self.P = np.diag(sd**2)
        yaw, pitch, roll = Rotation.from_matrix(self.R).as_euler("ZYX")
        self._held_z = float(self.p[2])
        self._held_rp = (float(pitch), float(roll))
        self._R_tilt = Rotation.from_euler("ZYX", [0.0, pitch, roll]).as_matrix()
        self._hold()
        self.initialized = True

    def _try_static_init(self, imu: ImuSamples, t_s: float) -> bool:
        if len(imu):
            self._init_buf.append(imu)
        if not self._init_buf:
            return False
        t = np.concatenate([b.t_s for b in self._init_buf])
        if t[-1] - t[0] < self.cfg.init_duration_s:
            return False
        allimu = ImuSamples(t, np.concatenate([b.acc for b in self._init_buf]),
                            np.concatenate([b.gyro for b in self._init_buf]))
        R, bg, ba = static_init(allimu, self.cfg.init_duration_s)
        self.initialize(float(t[-1]), R_world_body=R, gyro_bias=bg, acc_bias=ba)
        if self.cfg.sigma_gyro_bias0 is None:
            # the static mean knows the gyro bias to σ_g/√T (plus the random walk over the window)
            T0 = float(t[-1] - t[0])
            sg = math.hypot(self.params.gyro_noise_density / math.sqrt(T0),
                            self.params.gyro_bias_random_walk * math.sqrt(T0))
            self.P[BG, :] = 0.0
            self.P[:, BG] = 0.0
            self.P[BG, BG] = np.eye(3) * sg**2
            self._hold()
        self._last_acc, self._last_gyro = allimu.acc[-1].astype(float), allimu.gyro[-1].astype(float)
        # samples after the static window still need propagating
        rest = allimu.slice(t[-1], math.inf)
        self._init_buf = []
        if len(rest):
            self._propagate(rest)
        return True

    # ---- public step --------------------------------------------------------------------------------
    def step(self, imu: ImuSamples, measurement: VelocityMeasurement | Rejection | None, t_s: float) -> State:
        """Propagate through ``imu`` (samples since the previous frame) to ``t_s``, update, return the state."""
        self.n_steps += 1
        if not self.initialized:
            self.n_init_frames += 1
            if not self._try_static_init(imu, t_s):
                return self.state(t_s)
        else:
            self._propagate(imu)
        if t_s > self.t_s:
            self._propagate_to(t_s)
        if isinstance(measurement, VelocityMeasurement):
            w_mean = None
            if len(imu):
                g = np.asarray(imu.gyro, float)
                g = g[np.isfinite(g).all(axis=1)]
                w_mean = g.mean(axis=0) if len(g) else None
            self.update(measurement, w_mean)
        return self.state(self.t_s)

    def state(self, t_s: float | None = None) -> State:
        t = self.t_s if self.t_s is not None else t_s
        return State(t_s=float(t if t is not None else math.nan), p_world_body=self.p.copy(),
                     R_world_body=self.R.copy(), v_world=self.v.copy(), acc_bias=self.ba.copy(),
                     gyro_bias=self.bg.copy(), cov=self.P[:15, :15].copy())

    # ---- propagation --------------------------------------------------------------------------------
    def _propagate(self, imu: ImuSamples) -> None:
        t = np.asarray(imu.t_s, float)
        acc = np.asarray(imu.acc, float)
        gyro = np.asarray(imu.gyro, float)
        ok = np.isfinite(t) & np.isfinite(acc).all(axis=1) & np.isfinite(gyro).all(axis=1)
        if not ok.all():
            self.rejections["imu_nan"] += int((~ok).sum())
        for k in np.nonzero(ok)[0]:
            if t[k] <= self.t_s:
                continue
            a0 = acc[k] if self._last_acc is None else self._last_acc
            g0 = gyro[k] if self._last_gyro is None else self._last_gyro
            dt = t[k] - self.t_s
            if dt > self.cfg.max_imu_gap_s:
                self.rejections["imu_gap"] += 1
            self._integrate(0.5 * (a0 + acc[k]), 0.5 * (g0 + gyro[k]), dt)
            self.t_s = float(t[k])
            self._last_acc, self._last_gyro = acc[k], gyro[k]
            self.n_imu += 1

    def _propagate_to(self, t_s: float) -> None:
        if self._last_acc is None:
            self.t_s = float(t_s)
            return
        self._integrate(self._last_acc, self._last_gyro, t_s - self.t_s)
        self.t_s = float(t_s)

    def _integrate(self, f: np.ndarray, w: np.ndarray, dt: float) -> None:
        if dt <= 0:
            return
        fb = f - self.ba
        wb = w - self.bg
        R = self.R
        a_w = R @ fb + _G_W
        self.p = self.p + self.v * dt + 0.5 * a_w * dt * dt
        self.v = self.v + a_w * dt
        self.R = R @ so3_exp(wb * dt)
        F = self._F  # identity + the blocks set below (reused buffer)
        F[0, 3] = F[1, 4] = F[2, 5] = dt
        F[V_, TH] = -(R @ skew(fb)) * dt
        F[V_, BA] = -R * dt
        F[TH, TH] = so3_exp(-wb * dt)
        F[6, 12] = F[7, 13] = F[8, 14] = -dt
        P = F @ self.P @ F.T
        P[self._diag, self._diag] += self._q_rate * dt  # Q_d = diag(σ_a², σ_g², σ_ba², σ_bg²) Δt
        self.P = P
        self._hold()

    def _hold(self) -> None:
        """2-D mode: re-impose z, v_z, roll, pitch and freeze their error states."""
        if self.mode != "2d":
            return
        self.p[2] = self._held_z
        self.v[2] = 0.0
        yaw = math.atan2(self.R[1, 0], self.R[0, 0])  # ZYX Euler yaw
        c, s = math.cos(yaw), math.sin(yaw)
        self.R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ self._R_tilt
        fz = self._frozen
        self.P[fz, :] = 0.0
        self.P[:, fz] = 0.0
        self.P[fz, fz] = 1e-12

    # ---- radar update -------------------------------------------------------------------------------
    def _reject(self, reason: str) -> None:
        self.n_rejected += 1
        self.rejections[reason] += 1

    def update(self, m: VelocityMeasurement, w_mean: np.ndarray | None = None) -> bool:
        """Radar ego-velocity update at the current time. Returns True if applied."""
        if not self.initialized:
            self.rejections["not_initialized"] += 1
            return False
        try:
            m.validate()
        except EstimationError:
            self._reject("invalid_measurement")
            return False
        z = np.asarray(m.v_radar, float)
        Rz = np.asarray(m.cov, float)
        if self.cfg.diagonal_measurement_cov:
            Rz = np.diag(np.diag(Rz))
        if self.cfg.use_omega and w_mean is not None and np.isfinite(w_mean).all():
            w = np.asarray(w_mean, float) - self.bg
        else:
            w = np.zeros(3)
        R, Rbr, pbr = self.R, self.R_br, self.p_br
        v_b = R.T @ self.v
        x_b = v_b + np.cross(w, pbr)
        h = Rbr.T @ x_b
        H = np.zeros((3, self.n))
        H[:, V_] = Rbr.T @ R.T
        H[:, TH] = Rbr.T @ skew(v_b)
        if self.cfg.use_omega:
            H[:, BG] = Rbr.T @ skew(pbr)
        if self.n == 21:
            H[:, PBR] = Rbr.T @ skew(w)
            H[:, THBR] = skew(h)
        H[:, ~self._free] = 0.0
        r = z - h
        S = H @ self.P @ H.T + Rz
        S = 0.5 * (S + S.T)
        try:
            L = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            self._reject("innovation_not_pd")
            return False
        y = np.linalg.solve(L, r)
        nis = float(y @ y)
        if not math.isfinite(nis):
            self._reject("nan_innovation")
            return False
        self.nis.append(nis)
        if self.cfg.use_gate and nis > self.gate:
            lim = self.cfg.max_consecutive_gated
            if lim is None or self._consecutive_gated < lim:
                self.n_gated += 1
                self._consecutive_gated += 1
                self.rejections["chi2_gate"] += 1
                return False
            self.rejections["gate_override"] += 1
        self._consecutive_gated = 0
        K = np.linalg.solve(S, H @ self.P).T  # P Hᵀ S⁻¹ (S symmetric)
        K[~self._free, :] = 0.0
        dx = K @ r
        IKH = np.eye(self.n) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ Rz @ K.T
        self.P = 0.5 * (self.P + self.P.T)
        self._inject(dx)
        self.nis_accepted.append(nis)
        self.nis_stats.add(nis)
        self.n_updates += 1
        return True

    def _inject(self, dx: np.ndarray) -> None:
        self.p = self.p + dx[P_]
        self.v = self.v + dx[V_]
        self.R = self.R @ so3_exp(dx[TH])
        self.ba = self.ba + dx[BA]
        self.bg = self.bg + dx[BG]
        if self.n == 21:
            self.p_br = self.p_br + dx[PBR]
            self.R_br = self.R_br @ so3_exp(dx[THBR])
        self._hold()

    @property
    def T_body_radar(self) -> np.ndarray:
        """Current (possibly estimated) extrinsic."""
        T = np.eye(4)
        T[:3, :3] = self.R_br
        T[:3, 3] = self.p_br
        return T
