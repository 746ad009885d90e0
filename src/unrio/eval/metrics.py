"""Trajectory and velocity metrics. The only module in unrio that imports evo (DESIGN.md).

Trajectory metrics follow the paper (Sec. Quantitative Evaluation) through evo 1.38.1's own API:

* association: :func:`evo.core.sync.associate_trajectories` (nearest time, ``max_diff`` s); the number of
  matched poses is reported with every result;
* APE: translation-part RMSE after Umeyama SE(3) alignment of the estimate onto the reference, no scale
  (a deep copy is aligned: ``align`` mutates); the alignment ``(R, t)`` is reported;
* RPE: translation-part RMSE over consecutive, non-overlapping 10 m segments cut on the *reference* path
  (``pairs_from_reference=True``, ``all_pairs=False``), so every method is cut on the same segments; the
  pair count is reported. RPE is invariant to a global rigid transform, so it uses the unaligned estimate.

``mode='2d'`` is the paper's planar evaluation: both trajectories are first projected onto the world x–y
plane (z = 0, orientation reduced to yaw about z; evo's ``PosePath3D.project(Plane.XY)``), and the
alignment is then a proper rotation about z plus an x–y translation. (A 3-D Umeyama fit of two planar point
sets may return a rotation by π about an in-plane axis — a 2-D *reflection* — when the estimate is poor;
planar alignment excludes that.) ``mode='3d'`` uses the full poses and full SE(3) Umeyama.

Velocity metrics (pure numpy): per-axis RMSE and, for estimators that give a covariance, per-axis 1σ/2σ
coverage (share of ``|e_i| ≤ kσ_i``, ideal 68.3 % / 95.4 %), the mean Gaussian negative log-likelihood of
the 3-D error under the full covariance, and reliability-curve data.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np
from scipy.stats import norm

from unrio.errors import EstimationError
from unrio.odometry.state import EstimatedTrajectory

Mode = Literal["2d", "3d"]

#: default RPE segment length (m), as in the paper
RPE_DELTA_M = 10.0
#: default association tolerance (s); radar frames are 50–100 ms apart and both sides use radar stamps
MAX_DIFF_S = 0.01


def to_evo(traj: EstimatedTrajectory, name: str | None = None):
    """:class:`evo.core.trajectory.PoseTrajectory3D` with the same stamps, positions and wxyz quaternions."""
    from evo.core.trajectory import PoseTrajectory3D

    return PoseTrajectory3D(positions_xyz=np.asarray(traj.p, dtype=float),
                            orientations_quat_wxyz=np.asarray(traj.q_wxyz, dtype=float),
                            timestamps=np.asarray(traj.t_s, dtype=float), meta={"name": name or traj.frame})


def _finite_rows(traj: EstimatedTrajectory) -> EstimatedTrajectory:
    ok = np.isfinite(traj.t_s) & np.isfinite(traj.p).all(axis=1) & np.isfinite(traj.q_wxyz).all(axis=1)
    if ok.all():
        return traj
    return EstimatedTrajectory(traj.t_s[ok], traj.p[ok], traj.q_wxyz[ok], traj.frame)


def planar_umeyama(src_xy: np.ndarray, dst_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares proper 2-D rigid transform (Umeyama, no scale) mapping ``src (N, 2)`` onto ``dst (N, 2)``.

    Returns ``(R (3, 3) rotation about z, t (3,) with t_z = 0)``.
    """
    mu_s, mu_d = src_xy.mean(axis=0), dst_xy.mean(axis=0)
    C = (dst_xy - mu_d).T @ (src_xy - mu_s) / len(src_xy)
    U, _, Vt = np.linalg.svd(C)
    S = np.diag([1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R2 = U @ S @ Vt
    R = np.eye(3)
    R[:2, :2] = R2
    t = np.zeros(3)
    t[:2] = mu_d - R2 @ mu_s
    return R, t


def _umeyama_degenerate(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Umeyama without evo's rank check: for a collinear path the SVD still yields one (non-unique)
    least-squares rotation, which is all APE needs."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    C = (dst - mu_d).T @ (src - mu_s) / len(src)
    U, _, Vt = np.linalg.svd(C)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    return R, mu_d - R @ mu_s


@dataclass
class TrajectoryMetrics:
    """Result of :func:`evaluate_trajectory`. Errors in m; ``rpe_rmse_m`` is NaN when the reference path is
    shorter than one segment (``n_rpe_pairs == 0``)."""

    mode: str
    n_est: int
    n_ref: int
    n_matched: int
    ape_rmse_m: float
    ape_mean_m: float
    ape_median_m: float
    ape_max_m: float
    rpe_rmse_m: float
    rpe_mean_m: float
    n_rpe_pairs: int
    rpe_delta_m: float
    ref_length_m: float
    est_length_m: float
    align_R: list = field(default_factory=lambda: np.eye(3).tolist())
    align_t: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    max_diff_s: float = MAX_DIFF_S

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrajectoryMetrics:
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})

    def summary(self) -> str:
        return (f"{self.mode}: {self.n_matched} poses matched (est {self.n_est}, ref {self.n_ref}), "
                f"APE {self.ape_rmse_m:.3f} m, RPE@{self.rpe_delta_m:g}m {self.rpe_rmse_m:.3f} m "
                f"over {self.n_rpe_pairs} pairs, ref path {self.ref_length_m:.1f} m")


def associate(est: EstimatedTrajectory, ref: EstimatedTrajectory, max_diff_s: float = MAX_DIFF_S):
    """evo ``(ref, est)`` PoseTrajectory3D pair matched by nearest stamp within ``max_diff_s``.

    Raises :class:`EstimationError` naming both time spans when fewer than 2 poses match."""
    from evo.core import sync
    from evo.core.sync import SyncException
    from evo.core.trajectory import TrajectoryException

    est, ref = _finite_rows(est), _finite_rows(ref)
    if len(est.t_s) < 2 or len(ref.t_s) < 2:
        raise EstimationError(f"evaluate_trajectory: expected ≥ 2 finite poses in estimate and reference, "
                              f"found {len(est.t_s)} and {len(ref.t_s)}")
    try:
        r, e = sync.associate_trajectories(to_evo(ref, "reference"), to_evo(est, "estimate"),
                                           max_diff=max_diff_s)
    except (SyncException, TrajectoryException) as exc:
        raise EstimationError(
            f"evaluate_trajectory: field 't_s': expected stamps matching within {max_diff_s} s, found none "
            f"(estimate {est.t_s[0]:.3f}–{est.t_s[-1]:.3f} s, reference {ref.t_s[0]:.3f}–{ref.t_s[-1]:.3f} s): "
            f"{exc}") from exc
    if r.num_poses < 2:
        raise EstimationError(f"evaluate_trajectory: expected ≥ 2 matched poses, found {r.num_poses}")
    return r, e


def evaluate_trajectory(est: EstimatedTrajectory, ref: EstimatedTrajectory, *, mode: Mode = "2d",
                        rpe_delta_m: float = RPE_DELTA_M, max_diff_s: float = MAX_DIFF_S) -> TrajectoryMetrics:
    """APE (aligned) and RPE at ``rpe_delta_m`` (reference-cut segments) of ``est`` against ``ref``.

    Both trajectories must be of the same body (e.g. both radar poses) in their own world frames; the
    world frames may differ by a rigid transform (removed by the alignment).
    """
    from evo.core import metrics
    from evo.core.filters import FilterException
    from evo.core.trajectory import Plane
    from evo.core.units import Unit

    if mode not in ("2d", "3d"):
        raise EstimationError(f"evaluate_trajectory: field 'mode': expected '2d' or '3d', found {mode!r}")
    n_est, n_ref = len(est.t_s), len(ref.t_s)
    r, e = associate(est, ref, max_diff_s)
    if mode == "2d":
        r.project(Plane.XY)
        e.project(Plane.XY)
        R, t = planar_umeyama(e.positions_xyz[:, :2], r.positions_xyz[:, :2])
    else:
        from evo.core import geometry

        try:
            R, t, _ = geometry.umeyama_alignment(e.positions_xyz.T, r.positions_xyz.T, False)
        except geometry.GeometryException:  # collinear path (rank < 2): rotation about the line is free
            R, t = _umeyama_degenerate(e.positions_xyz, r.positions_xyz)
    e_al = copy.deepcopy(e)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    e_al.transform(T)

    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((r, e_al))
    st = ape.get_all_statistics()

    rpe_rmse, rpe_mean, n_pairs = math.nan, math.nan, 0
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=rpe_delta_m, delta_unit=Unit.meters,
                      rel_delta_tol=0.1, all_pairs=False, pairs_from_reference=True)
    try:
        rpe.process_data((r, e))
        rpe_rmse = float(rpe.get_statistic(metrics.StatisticsType.rmse))
        rpe_mean = float(rpe.get_statistic(metrics.StatisticsType.mean))
        n_pairs = int(len(rpe.error))
    except (metrics.MetricsException, FilterException):
        pass  # reference path shorter than one segment: no pairs
    return TrajectoryMetrics(
        mode=mode, n_est=n_est, n_ref=n_ref, n_matched=int(r.num_poses),
        ape_rmse_m=float(st["rmse"]), ape_mean_m=float(st["mean"]), ape_median_m=float(st["median"]),
        ape_max_m=float(st["max"]), rpe_rmse_m=rpe_rmse, rpe_mean_m=rpe_mean, n_rpe_pairs=n_pairs,
        rpe_delta_m=float(rpe_delta_m), ref_length_m=float(r.path_length), est_length_m=float(e.path_length),
        align_R=np.asarray(R).tolist(), align_t=np.asarray(t).tolist(), max_diff_s=float(max_diff_s))


def aligned_trajectory(est: EstimatedTrajectory, m: TrajectoryMetrics) -> EstimatedTrajectory:
    """``est`` mapped by the alignment of ``m`` (for plots); in 2-D also projected to z = 0, yaw only."""
    e = to_evo(_finite_rows(est))
    if m.mode == "2d":
        from evo.core.trajectory import Plane

        e.project(Plane.XY)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.asarray(m.align_R), np.asarray(m.align_t)
    e.transform(T)
    return EstimatedTrajectory(np.asarray(e.timestamps), np.asarray(e.positions_xyz),
                               np.asarray(e.orientations_quat_wxyz), est.frame)


def path_length_m(p: np.ndarray) -> float:
    """Arc length (m) of positions ``p (N, 3)``, NaN rows skipped."""
    p = np.asarray(p, dtype=float)
    p = p[np.isfinite(p).all(axis=1)]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


# --------------------------------------------------------------------------------------------- velocity

#: two-sided Gaussian coverage of ±1σ and ±2σ
IDEAL_COVERAGE = {1: 0.6826894921370859, 2: 0.9544997361036416}


@dataclass
class VelocityMetrics:
    """Velocity-level metrics over the frames with both a measurement and ground truth (m/s, radar frame).

    ``coverage_1s/2s`` per axis (x, y, z) and ``nll`` (mean 3-D Gaussian NLL, nats) are None for
    estimators without a covariance. ``n_frames`` counts all frames, ``n_valid`` those evaluated."""

    n_frames: int
    n_valid: int
    rmse: list
    rmse_norm: float
    mae: list
    coverage_1s: list | None = None
    coverage_2s: list | None = None
    nll: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> VelocityMetrics:
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


def gaussian_nll(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Per-row NLL ``½(eᵀΣ⁻¹e + ln|Σ| + k ln 2π)`` of ``err (N, k)`` under ``cov (N, k, k)``."""
    k = err.shape[-1]
    L = np.linalg.cholesky(cov)
    z = np.linalg.solve(L, err[..., None])[..., 0]
    logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)
    return 0.5 * ((z ** 2).sum(-1) + logdet + k * math.log(2 * math.pi))


def evaluate_velocity(v_est: np.ndarray, v_gt: np.ndarray, cov: np.ndarray | None = None) -> VelocityMetrics:
    """Metrics of ``v_est (N, 3)`` against ``v_gt (N, 3)``; rows with NaN on either side are skipped.

    ``cov (N, 3, 3)`` or None. Rows whose covariance is not positive definite are excluded from coverage
    and NLL (they are counted in RMSE).
    """
    v_est = np.asarray(v_est, dtype=float).reshape(-1, 3)
    v_gt = np.asarray(v_gt, dtype=float).reshape(-1, 3)
    n = len(v_est)
    ok = np.isfinite(v_est).all(1) & np.isfinite(v_gt).all(1)
    if not ok.any():
        nan3 = [math.nan] * 3
        return VelocityMetrics(n, 0, nan3, math.nan, nan3)
    e = v_est[ok] - v_gt[ok]
    out = VelocityMetrics(n, int(ok.sum()), np.sqrt((e ** 2).mean(0)).tolist(),
                          float(np.sqrt((e ** 2).sum(1).mean())), np.abs(e).mean(0).tolist())
    if cov is not None:
        c = np.asarray(cov, dtype=float).reshape(-1, 3, 3)[ok]
        good = np.isfinite(c).all((1, 2))
        if good.any():
            ev = np.linalg.eigvalsh(0.5 * (c[good] + np.swapaxes(c[good], 1, 2)))
            idx = np.flatnonzero(good)[ev.min(1) > 0]
            if len(idx):
                s = np.sqrt(np.diagonal(c[idx], axis1=1, axis2=2))
                z = np.abs(e[idx]) / s
                out.coverage_1s = (z <= 1.0).mean(0).tolist()
                out.coverage_2s = (z <= 2.0).mean(0).tolist()
                out.nll = float(gaussian_nll(e[idx], c[idx]).mean())
    return out


def reliability_curve(err: np.ndarray, sigma: np.ndarray,
                      levels: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Calibration data: for each nominal two-sided confidence level ``p``, the observed share of
    ``|err| ≤ z_p σ`` (pooled over all entries). ``err``, ``sigma`` same shape. Returns ``(levels, observed)``."""
    levels = np.linspace(0.05, 0.95, 19) if levels is None else np.asarray(levels, dtype=float)
    err, sigma = np.asarray(err, dtype=float).ravel(), np.asarray(sigma, dtype=float).ravel()
    ok = np.isfinite(err) & np.isfinite(sigma) & (sigma > 0)
    if not ok.any():
        return levels, np.full_like(levels, np.nan)
    z = np.abs(err[ok]) / sigma[ok]
    thr = norm.ppf(0.5 + levels / 2.0)
    return levels, (z[None, :] <= thr[:, None]).mean(1)
