"""Radar ego-velocity from a Doppler point cloud: RANSAC + least squares (REVE-style, Doer & Trommer 2020).

Model: a static point in unit direction ``u_i`` (radar frame) has Doppler ``d_i = −u_i · v_radar``, so with
``H = −U`` (N × 3) the measurement is ``d = H v``. Steps of :meth:`PointCloudVelocityEstimator.estimate`:

1. reject non-finite points, gate by range, |azimuth|, |elevation| and SNR; fewer than ``min_points`` left →
   ``Rejection('too_few_points')`` (an empty or all-NaN cloud → ``'nan_input'`` / ``'empty'``);
2. zero-velocity test: if the ⌊N·(1 − p_out,zero)⌋-th order statistic of |d| is below ``zero_velocity_mps``
   the radar is at rest: ``v = 0`` with covariance ``σ_zero² I``;
3. RANSAC over 3-point minimal sets, ``n = ⌈ln(1 − p_success) / ln(1 − (1 − p_outlier)³)⌉`` iterations
   (seeded generator, all hypotheses solved at once), inliers ``|d_i − H_i v| < inlier_threshold``;
4. least-squares refit on the best inlier set (one re-selection of inliers with the refit, then refit);
   ``cond(HᵀH) ≥ max_condition`` → ``'ill_conditioned'``;
5. covariance ``P = σ̂² (HᵀH)⁻¹ + diag(σ_offset²)`` with ``σ̂² = eᵀe / (N − 3)``; any ``√P_ii`` (before the
   offset) above its gate → ``'sigma_gate'``.

:class:`CfarVelocityEstimator` (IQ → :class:`unrio.radar.cfar.PointCloudExtractor` → the above) adds one rule:
DC removal empties the cloud of a radar at rest, so fewer than ``min_points`` moving points together with
≥ ``min_points`` peaks in the chirp-mean (zero-Doppler) range profile, 10× stronger than any moving detection,
is reported as zero velocity (σ covering the dropped zero-Doppler bins) instead of ``'too_few_points'``.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from unrio.errors import ConfigError
from unrio.radar.cfar import CfarConfig, PointCloudExtractor
from unrio.radar.config import RadarConfig
from unrio.types import RadarPoints
from unrio.velocity.measurement import Frame, Measurement, Rejection, VelocityMeasurement


class RansacConfig(BaseModel):
    """Settings of :class:`PointCloudVelocityEstimator` (defaults: REVE/EKF-RIO values, rio-algorithms.md §1.5,
    retuned on simulated IQ where noted)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    min_range_m: float = 0.25
    max_range_m: float = 100.0
    min_snr_db: float | None = None  #: points below are dropped (driver intensity for ROS clouds); None = no gate
    max_azimuth_deg: float = 60.0
    max_elevation_deg: float = 60.0
    min_points: int = Field(5, ge=3)  #: fewer valid points → 'too_few_points'
    outlier_probability: float = Field(0.4, gt=0.0, lt=1.0)
    success_probability: float = Field(0.9999, gt=0.0, lt=1.0)
    inlier_threshold_mps: float = Field(0.15, gt=0.0)
    min_inliers: int = Field(5, ge=3)
    zero_velocity_mps: float = 0.05  #: order-statistic |doppler| below this → at rest
    zero_velocity_outlier_share: float = Field(0.25, ge=0.0, lt=1.0)
    sigma_zero_velocity_mps: float = 0.025
    max_condition: float = 1e3  #: cond(HᵀH) limit
    sigma_offset_mps: tuple[float, float, float] = (0.025, 0.05, 0.05)  #: EKF-RIO yaml, REVE x-right/y-fwd → FLU
    max_sigma_mps: tuple[float, float, float] = (0.2, 0.2, 0.2)  #: per-axis gates on √P_ii (x, y, z)
    seed: int = 0

    @property
    def n_iterations(self) -> int:
        good = (1.0 - self.outlier_probability) ** 3
        return max(1, math.ceil(math.log(1.0 - self.success_probability) / math.log(1.0 - good)))


class PointCloudVelocityEstimator:
    """Stateless math + a seeded RNG and rejection counters. ``estimate(points)`` → measurement or rejection."""

    name = "pc"

    def __init__(self, config: RansacConfig | None = None) -> None:
        self.cfg = config or RansacConfig()
        self.rng = np.random.default_rng(self.cfg.seed)
        self.rejections: Counter[str] = Counter()
        self.n_accepted = 0

    @property
    def config(self) -> RansacConfig:
        return self.cfg

    def _reject(self, t_s: float, reason: str) -> Rejection:
        self.rejections[reason] += 1
        return Rejection(t_s=float(t_s), reason=reason, source=self.name)

    def select(self, points: RadarPoints) -> tuple[np.ndarray, np.ndarray, str | None]:
        """Gate points; returns ``(H (N, 3) = −u, d (N,), reason or None)``."""
        cfg = self.cfg
        xyz = np.asarray(points.xyz, dtype=np.float64).reshape(-1, 3)
        dop = np.asarray(points.doppler, dtype=np.float64).reshape(-1)
        snr = np.asarray(points.snr, dtype=np.float64).reshape(-1)
        if xyz.shape[0] == 0:
            return np.zeros((0, 3)), np.zeros(0), "too_few_points"
        if dop.shape[0] != xyz.shape[0]:
            return np.zeros((0, 3)), np.zeros(0), "nan_input"
        if snr.shape[0] != xyz.shape[0]:
            snr = np.full(xyz.shape[0], np.inf)
        finite = np.isfinite(xyz).all(axis=1) & np.isfinite(dop)
        if not finite.any():
            return np.zeros((0, 3)), np.zeros(0), "nan_input"
        r = np.linalg.norm(xyz, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = xyz / r[:, None]
            az = np.degrees(np.arctan2(u[:, 1], u[:, 0]))
            el = np.degrees(np.arcsin(np.clip(u[:, 2], -1.0, 1.0)))
        keep = (finite & (r > cfg.min_range_m) & (r < cfg.max_range_m) & (np.abs(az) < cfg.max_azimuth_deg)
                & (np.abs(el) < cfg.max_elevation_deg) & ~(snr < (-math.inf if cfg.min_snr_db is None else cfg.min_snr_db)))
        if keep.sum() < cfg.min_points:
            return np.zeros((0, 3)), np.zeros(0), "too_few_points"
        return -u[keep], dop[keep], None

    def estimate(self, points: RadarPoints) -> VelocityMeasurement | Rejection:
        cfg = self.cfg
        t_s = float(points.t_s)
        if not math.isfinite(t_s):
            return self._reject(t_s, "nan_input")
        H, d, reason = self.select(points)
        if reason is not None:
            return self._reject(t_s, reason)
        n = d.size
        # zero-velocity test on an order statistic of |d| (robust to movers)
        k = min(n - 1, int(math.floor(n * (1.0 - cfg.zero_velocity_outlier_share))))
        if np.partition(np.abs(d), k)[k] < cfg.zero_velocity_mps:
            self.n_accepted += 1
            return VelocityMeasurement(t_s, np.zeros(3), np.eye(3) * cfg.sigma_zero_velocity_mps**2,
                                       source=self.name, info={"n_points": n, "n_inliers": n, "zero_velocity": True})
        inliers = self._ransac(H, d)
        if inliers.sum() < cfg.min_inliers:
            return self._reject(t_s, "too_few_inliers")
        for _ in range(2):  # refit, re-select once, refit
            v, HtH = _lsq(H[inliers], d[inliers])
            if v is None:
                return self._reject(t_s, "ill_conditioned")
            new = np.abs(d - H @ v) < cfg.inlier_threshold_mps
            if new.sum() < cfg.min_inliers or np.array_equal(new, inliers):
                break
            inliers = new
        Hi, di = H[inliers], d[inliers]
        v, HtH = _lsq(Hi, di)
        if v is None:
            return self._reject(t_s, "ill_conditioned")
        ev = np.linalg.eigvalsh(HtH)
        if ev[0] <= 0 or ev[-1] / ev[0] >= cfg.max_condition:
            return self._reject(t_s, "ill_conditioned")
        m = int(inliers.sum())
        e = di - Hi @ v
        sigma2 = float(e @ e) / max(m - 3, 1)
        P = sigma2 * np.linalg.inv(HtH)
        P = 0.5 * (P + P.T)
        if np.any(np.sqrt(np.clip(np.diag(P), 0.0, None)) > np.asarray(cfg.max_sigma_mps)):
            return self._reject(t_s, "sigma_gate")
        P_lsq = P
        P = P + np.diag(np.square(cfg.sigma_offset_mps))
        meas = VelocityMeasurement(t_s, v, P, source=self.name,
                                   info={"n_points": n, "n_inliers": m, "sigma_doppler_mps": math.sqrt(sigma2),
                                         "zero_velocity": False, "cov_lsq": P_lsq})
        if not meas.is_valid():
            return self._reject(t_s, "invalid_covariance")
        self.n_accepted += 1
        return meas

    def _ransac(self, H: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Best inlier mask over all 3-point hypotheses (solved in one batch)."""
        n = d.size
        n_it = self.cfg.n_iterations
        idx = np.argsort(self.rng.random((n_it, n)), axis=1)[:, :3] if n > 3 else np.tile(np.arange(n), (n_it, 1))
        A = H[idx]  # (n_it, 3, 3)
        b = d[idx]
        det = np.linalg.det(A)
        ok = np.abs(det) > 1e-6
        if not ok.any():
            return np.zeros(n, dtype=bool)
        v = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]  # (k, 3)
        inl = np.abs(d[None, :] - v @ H.T) < self.cfg.inlier_threshold_mps  # (k, n)
        best = int(np.argmax(inl.sum(axis=1)))
        return inl[best]


def _lsq(H: np.ndarray, d: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    HtH = H.T @ H
    try:
        v = np.linalg.solve(HtH, H.T @ d)
    except np.linalg.LinAlgError:
        return None, HtH
    if not np.isfinite(v).all():
        return None, HtH
    return v, HtH


class CfarVelocityEstimator:
    """Classical front end: IQ → CFAR point cloud (:class:`PointCloudExtractor`) → RANSAC/LSQ velocity.

    ``rejections`` counts the reasons of frames without a measurement; ``last_points`` keeps the last cloud.
    """

    name = "pc"

    def __init__(self, radar_cfg: RadarConfig | None, cfar_cfg: CfarConfig | None = None,
                 ransac_cfg: RansacConfig | None = None, zero_velocity_from_static: bool = True) -> None:
        # radar_cfg None: point-cloud-only traces (ROS bags), only :meth:`from_points` works
        self.extractor = PointCloudExtractor(radar_cfg, cfar_cfg) if radar_cfg is not None else None
        self.velocity = PointCloudVelocityEstimator(ransac_cfg)
        self.last_points: RadarPoints | None = None
        self.zero_velocity_from_static = zero_velocity_from_static
        self._radar = radar_cfg

    @property
    def rejections(self) -> Counter[str]:
        return self.velocity.rejections

    def __call__(self, t_s: float, iq: np.ndarray) -> VelocityMeasurement | Rejection:
        if self.extractor is None:
            raise ConfigError("CfarVelocityEstimator: field 'radar_cfg': expected a RadarConfig to process IQ, "
                              "found None (point-cloud-only estimator; use from_points)")
        iq = np.asarray(iq)
        if not np.isfinite(iq).all():
            return self.velocity._reject(t_s, "nan_input")
        pts = self.last_points = self.extractor(t_s, iq)
        st = self.extractor.last
        cfg = self.velocity.cfg
        if (self.zero_velocity_from_static and len(pts.doppler) < cfg.min_points
                and st.n_static >= cfg.min_points and st.static_power > 10.0 * st.moving_power):
            # At rest every static return sits in the zero-Doppler bins that DC removal empties: no moving
            # points but a strong static range profile → zero velocity, σ covering the excluded bins.
            dv = self._radar.velocity_resolution_mps * (self.extractor.cfg.exclude_zero_doppler_bins + 0.5)
            sig = max(cfg.sigma_zero_velocity_mps, dv / math.sqrt(3.0))
            self.velocity.n_accepted += 1
            return VelocityMeasurement(float(t_s), np.zeros(3), np.eye(3) * sig**2, source=self.name,
                                       info={"n_points": int(len(pts.doppler)), "n_inliers": 0,
                                             "zero_velocity": True, "n_static": st.n_static})
        return self.velocity.estimate(pts)

    def from_points(self, t_s: float, points: RadarPoints) -> VelocityMeasurement | Rejection:
        """For point-cloud-only traces (ROS bags): skip CFAR, estimate from the given cloud."""
        self.last_points = points
        pts = points if points.t_s == t_s else RadarPoints(t_s, points.xyz, points.doppler, points.snr)
        return self.velocity.estimate(pts)


class CfarFrontEnd:
    """The ``pc`` front end (:class:`FrontEnd`): IQ frames through :class:`CfarVelocityEstimator`, point-cloud
    traces (no IQ) straight to its RANSAC/LSQ stage (:meth:`CfarVelocityEstimator.from_points`)."""

    name = "cfar"

    def __init__(self, radar_cfg: RadarConfig | None, cfar_cfg: CfarConfig | None = None,
                 ransac_cfg: RansacConfig | None = None) -> None:
        self.estimator = CfarVelocityEstimator(radar_cfg, cfar_cfg, ransac_cfg)

    def __call__(self, frame: Frame) -> Measurement:
        if self.estimator.extractor is not None:
            return self.estimator(frame.t_s, frame.iq())
        return self.estimator.velocity.estimate(frame.points())

    def describe(self) -> dict:
        d: dict = {"name": self.name, "velocity": self.estimator.velocity.config.model_dump(mode="json")}
        if self.estimator.extractor is not None:
            d["extractor"] = self.estimator.extractor.config.model_dump(mode="json")
        return d
