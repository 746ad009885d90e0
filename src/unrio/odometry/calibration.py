"""Radar–IMU time offset and extrinsic (rotation, lever arm) from a trace with motion.

**Model.** Radar ego-velocity ``v_r`` (radar frame) at radar time ``t``; the IMU clock reads ``t + δ`` at the
same instant (``δ = time_offset_s = t_imu − t_radar``). The body (IMU) velocity is
``v_b = R_br v_r − ω_b × p_br`` (``R_br`` = ``R_body_radar``, ``p_br`` = lever arm). Integrating the gyro
gives ``R_wb(t)`` in a gravity-aligned frame W (yaw drift cancels); the accelerometer gives
``V(t) = ∫ R_wb f dt`` and ``B(t) = ∫ R_wb dt``. Over windows of ``window_s`` (each with a free initial
world velocity ``v0_w`` at its start time ``τ_w``), every radar frame ``i`` gives

    r_i = R_wb(τ_i) v_b,i − v0_w − [V(τ_i) − V(τ_w)] + [B(τ_i) − B(τ_w)] b_a − g_W (τ_i − τ_w),
    τ = t + δ,

which is zero for the true ``(δ, R_br, p_br, b_a, g_W)``. For a fixed δ this is linear in ``p_br``, ``b_a``,
``g_W`` and, on SO(3), in a rotation increment (Gauss–Newton, ``R = R0·Exp(φ)``); δ is found by a grid
search over ``±max_offset_s`` refined on a fine grid and a parabola through the minimum. ``g_W`` has a soft
prior at ``(0, 0, −g)`` (σ ``gravity_prior_sigma``), ``b_a`` at 0; the gyro bias starts from the static start
(``static_init``) when there is one and is refined (a linearised correction, finite-difference Jacobian of the
strapdown; without it gyro-bias drift biased the rotation by up to 2° on 30 s simulated handheld traces). The lever arm is estimated only when the gyro excites it (RMS rate
≥ ``lever_arm_min_rate``), else held at the prior. Rotation needs velocity changes along at least two
radar axes (turns, lateral and forward segments); pure straight driving leaves roll unobservable, reported
in ``notes``. A Huber re-weighting in the final fit keeps outlier front-end frames from dominating.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation, Slerp
from tqdm import tqdm

from unrio.constants import GRAVITY_MPS2
from unrio.datasets.trace import Trace, TraceMeta
from unrio.errors import EstimationError
from unrio.files import read_yaml_mapping
from unrio.geometry import skew, so3_exp
from unrio.odometry.imu import rotation_from_gravity, static_init
from unrio.types import GroundTruth, ImuSamples, RadarPoints
from unrio.velocity.pointcloud import CfarVelocityEstimator

_R_Z90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class CalibrationResult:
    """The fit. ``R_body_radar``/``p_body_radar``: radar → body (IMU) extrinsic; ``time_offset_s`` =
    ``t_imu − t_radar``; ``*_sigma*``: 1σ from the normal equations scaled by the residual RMS (rotation) and
    from the cost curvature (offset); ``cost_curve``: ``(δ grid s, cost)``."""

    time_offset_s: float
    R_body_radar: np.ndarray
    p_body_radar: np.ndarray
    acc_bias: np.ndarray
    gravity_world: np.ndarray
    gyro_bias: np.ndarray
    lever_arm_estimated: bool
    n_measurements: int
    n_windows: int
    residual_rms_mps: float
    rotation_sigma_deg: float
    time_offset_sigma_s: float
    cost_curve: tuple[np.ndarray, np.ndarray]
    source: str = ""
    notes: list[str] = field(default_factory=list)
    t_s: np.ndarray | None = None  #: radar times of the frames used (radar clock)
    v_radar_imu: np.ndarray | None = None  #: (N, 3) the IMU-propagated radar velocity the fit predicts there

    @property
    def T_body_radar(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_body_radar
        T[:3, 3] = self.p_body_radar
        return T

    def rotation_error_deg(self, R_true: np.ndarray) -> float:
        """Angle (deg) of ``R_trueᵀ · R_body_radar``."""
        return float(np.degrees(Rotation.from_matrix(np.asarray(R_true).T @ self.R_body_radar).magnitude()))

    def summary(self) -> dict:
        rpy = Rotation.from_matrix(self.R_body_radar).as_euler("xyz", degrees=True)
        return {"time_offset_s": self.time_offset_s, "time_offset_sigma_s": self.time_offset_sigma_s,
                "rpy_body_radar_deg": rpy.tolist(), "rotation_sigma_deg": self.rotation_sigma_deg,
                "p_body_radar_m": self.p_body_radar.tolist(), "lever_arm_estimated": self.lever_arm_estimated,
                "acc_bias_mps2": self.acc_bias.tolist(), "gyro_bias_radps": self.gyro_bias.tolist(),
                "gravity_world_mps2": self.gravity_world.tolist(), "n_measurements": self.n_measurements,
                "n_windows": self.n_windows, "residual_rms_mps": self.residual_rms_mps, "source": self.source,
                "notes": list(self.notes)}


# ---- IMU integration ----------------------------------------------------------------------------------
@dataclass
class _Strapdown:
    t: np.ndarray
    rot: Slerp
    V: np.ndarray  # (N, 3) ∫ R f dt
    B: np.ndarray  # (N, 3, 3) ∫ R dt
    gyro: np.ndarray  # (N, 3) bias-corrected

    def at(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        R = self.rot(tq).as_matrix()
        V = np.stack([np.interp(tq, self.t, self.V[:, i]) for i in range(3)], axis=1)
        B = np.stack([np.interp(tq, self.t, self.B[:, i, j]) for i in range(3) for j in range(3)],
                     axis=1).reshape(-1, 3, 3)
        w = np.stack([np.interp(tq, self.t, self.gyro[:, i]) for i in range(3)], axis=1)
        return R, V, B, w


def static_start_s(imu: ImuSamples, gyro_thresh: float = 0.03, acc_thresh: float = 0.3) -> float:
    """Length (s) of the initial interval at rest: gyro norm < ``gyro_thresh`` rad/s and specific-force norm
    within ``acc_thresh`` m/s² of its initial median (a 0.2 s moving median rejects single spikes)."""
    if len(imu) < 5:
        return 0.0
    t = imu.t_s
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(0.2 / max(dt, 1e-6))))
    w = np.linalg.norm(imu.gyro, axis=1)
    a = np.linalg.norm(imu.acc, axis=1)
    a0 = float(np.median(a[: max(k, 5)]))
    moving = (w > gyro_thresh) | (np.abs(a - a0) > acc_thresh)
    if moving.size > k:  # require k consecutive moving samples
        c = np.convolve(moving.astype(float), np.ones(k), mode="valid") >= k
        idx = np.flatnonzero(c)
        return float(t[idx[0]] - t[0]) if idx.size else float(t[-1] - t[0])
    return 0.0


def _integrate(imu: ImuSamples, gyro_bias: np.ndarray, R0: np.ndarray) -> _Strapdown:
    t = np.asarray(imu.t_s, dtype=float)
    g = np.asarray(imu.gyro, dtype=float) - gyro_bias
    f = np.asarray(imu.acc, dtype=float)
    n = t.shape[0]
    Rs = np.empty((n, 3, 3))
    Rs[0] = R0
    dts = np.diff(t)
    for i in range(n - 1):
        Rs[i + 1] = Rs[i] @ so3_exp(0.5 * (g[i] + g[i + 1]) * dts[i])
    Rf = np.einsum("nij,nj->ni", Rs, f)
    V = np.zeros((n, 3))
    B = np.zeros((n, 3, 3))
    V[1:] = np.cumsum(0.5 * (Rf[1:] + Rf[:-1]) * dts[:, None], axis=0)
    B[1:] = np.cumsum(0.5 * (Rs[1:] + Rs[:-1]) * dts[:, None, None], axis=0)
    return _Strapdown(t, Slerp(t, Rotation.from_matrix(Rs)), V, B, g)


# ---- the fit ------------------------------------------------------------------------------------------
def _windows(t: np.ndarray, window_s: float) -> np.ndarray:
    """Window index of each radar frame: consecutive blocks of ``window_s`` seconds."""
    return np.floor((t - t[0]) / window_s).astype(np.int64)


_EPS_BG = 1e-3  #: gyro-bias step (rad/s) of the finite-difference Jacobian


def _solve(sds: list[_Strapdown], t_r: np.ndarray, v_r: np.ndarray, w_meas: np.ndarray, win: np.ndarray,
           delta: float, R0: np.ndarray, p0: np.ndarray, sig_p: float, sig_g: float, sig_ba: float,
           sig_bg: float, n_iter: int = 4, huber: float | None = None, sig_g_step: float = 0.005):
    """Gauss–Newton at a fixed δ over windows (each with a free initial world velocity and gravity vector).

    Residual of frame i in window w (start time τ_w):
    ``R_wb(τ_i) v_b,i − v0_w − [V(τ_i) − V(τ_w)] + [B(τ_i) − B(τ_w)] b_a − g_w (τ_i − τ_w)``, plus a gyro-bias
    correction ``δb_g`` entering through the strapdown (finite differences over ``sds[1:]``, the strapdowns
    integrated with the bias stepped by ``_EPS_BG`` along x, y, z). A gravity vector per window absorbs the
    strapdown's slow tilt drift (gyro-bias random walk), which otherwise leaks ``g·θ·t`` into the velocity and
    biased the rotation by up to ~1° on 60 s traces; consecutive windows' gravity vectors are tied by a
    random-walk prior (σ ``sig_g_step`` m/s² per window) so the drift model costs little information. Unknowns ``x = [φ, p, b_a, δb_g, (v0_w, g_w) per window]``.
    Returns ``(cost, R, p, b_a, g (W, 3), δb_g, residual (N, 3), J, weights)``.
    """
    tq = t_r + delta
    n_win = int(win.max()) + 1
    first = np.searchsorted(win, np.arange(n_win))  # frames are sorted by time
    dt = (t_r - t_r[first][win])[:, None]
    Q = []
    for sd in sds:
        R_w, V, B, w = sd.at(tq)
        Q.append((R_w, V - V[first][win], B - B[first][win], w))
    g0 = np.array([0.0, 0.0, -GRAVITY_MPS2])
    R, p = R0.copy(), p0.copy()
    ba, dbg = np.zeros(3), np.zeros(3)
    g = np.tile(g0, (n_win, 1))
    R_w, dV, dB, w = Q[0]

    def raw(q, R, p, ba, g, v0):
        R_w, dV, dB, w = q
        vb = np.einsum("ij,nj->ni", R, v_r) - np.cross(w, p)
        return np.einsum("nij,nj->ni", R_w, vb) - v0[win] - dV + np.einsum("nij,j->ni", dB, ba) - g[win] * dt

    v0 = np.zeros((n_win, 3))
    r00 = raw(Q[0], R, p, ba, g, v0)
    v0 = np.stack([r00[win == k].mean(0) for k in range(n_win)])
    N, n_x = t_r.shape[0], 12 + 6 * n_win
    wts = np.asarray(w_meas, dtype=float).copy()
    sk_v = np.stack([skew(x) for x in v_r])
    sk_w = np.stack([skew(x) for x in w])
    J = np.zeros((N, 3, n_x))
    for i in range(N):
        c = 12 + 6 * win[i]
        J[i, :, c: c + 3] = -np.eye(3)
        J[i, :, c + 3: c + 6] = -np.eye(3) * dt[i, 0]
    J[:, :, 6:9] = dB

    def residual():
        r0 = raw(Q[0], R, p, ba, g, v0)
        Jb = np.stack([(raw(q, R, p, ba, g, v0) - r0) / _EPS_BG for q in Q[1:]], axis=-1) if len(Q) == 4 else None
        return (r0 + Jb @ dbg if Jb is not None else r0), Jb

    gcols = np.concatenate([np.arange(15 + 6 * k, 18 + 6 * k) for k in range(n_win)])
    for _ in range(n_iter):
        r, Jb = residual()
        J[:, :, 0:3] = -np.einsum("nij,jk,nkl->nil", R_w, R, sk_v)  # d(R_w R Exp(φ) v)/dφ
        J[:, :, 3:6] = -np.einsum("nij,njk->nik", R_w, sk_w)  # d(−R_w (ω × p))/dp
        if Jb is not None:
            J[:, :, 9:12] = Jb
        if huber is not None:
            e = np.linalg.norm(r, axis=1) * np.sqrt(w_meas)
            wts = w_meas * np.where(e <= huber, 1.0, huber / np.maximum(e, 1e-12))
        sw = np.sqrt(wts)[:, None, None]
        A = (J * sw).reshape(-1, n_x)
        b = -(r * sw[:, :, 0]).reshape(-1)
        P = np.zeros((9 + 3 * n_win + 3 * (n_win - 1), n_x))
        P[0:3, 3:6] = np.eye(3) / sig_p
        P[3:6, 6:9] = np.eye(3) / sig_ba
        P[6:9, 9:12] = np.eye(3) / sig_bg
        P[np.arange(9, 9 + 3 * n_win), gcols] = 1.0 / sig_g
        rw = np.arange(9 + 3 * n_win, P.shape[0])  # g_{w+1} − g_w ~ N(0, sig_g_step²)
        P[rw, gcols[3:]] = 1.0 / sig_g_step
        P[rw, gcols[:-3]] = -1.0 / sig_g_step
        pb = -np.concatenate([(p - p0) / sig_p, ba / sig_ba, dbg / sig_bg, ((g - g0) / sig_g).reshape(-1),
                              (np.diff(g, axis=0) / sig_g_step).reshape(-1)])
        dx = np.linalg.lstsq(np.vstack([A, P]), np.concatenate([b, pb]), rcond=None)[0]
        R = R @ so3_exp(dx[0:3])
        p, ba, dbg = p + dx[3:6], ba + dx[6:9], dbg + dx[9:12]
        xw = dx[12:].reshape(n_win, 6)
        v0, g = v0 + xw[:, :3], g + xw[:, 3:]
    r, _ = residual()
    cost = float(np.sum(wts[:, None] * r**2))
    return cost, R, p, ba, g, dbg, r, J, wts


def calibrate(t_radar_s: np.ndarray, v_radar: np.ndarray, imu: ImuSamples, *,
              R_body_radar0: np.ndarray | None = None, p_body_radar0: np.ndarray | None = None,
              sigma_v_mps: np.ndarray | float = 0.05, max_offset_s: float = 0.2, window_s: float = 5.0,
              coarse_step_s: float = 0.004, fine_step_s: float = 0.0005, estimate_lever_arm: bool | None = None,
              lever_arm_min_rate: float = 0.3, gravity_prior_sigma: float = 0.3, acc_bias_prior_sigma: float = 0.3,
              gyro_bias_prior_sigma: float = 0.002,
              source: str = "") -> CalibrationResult:
    """Fit ``(δ, R_body_radar, p_body_radar)`` (module docstring) from radar velocities and the IMU.

    ``t_radar_s (N,)`` radar clock, ``v_radar (N, 3)`` m/s radar frame (rows with NaN are dropped),
    ``sigma_v_mps`` per-frame or scalar 1σ. ``R_body_radar0``/``p_body_radar0``: the prior extrinsic (GN
    start; identity / 0). Raises :class:`EstimationError` with too few usable pairs.
    """
    t = np.asarray(t_radar_s, dtype=float)
    v = np.asarray(v_radar, dtype=float).reshape(-1, 3)
    sig = np.broadcast_to(np.asarray(sigma_v_mps, dtype=float), t.shape).copy()
    ok = np.isfinite(t) & np.isfinite(v).all(1) & np.isfinite(sig) & (sig > 0)
    t, v, sig = t[ok], v[ok], sig[ok]
    o = np.argsort(t)
    t, v, sig = t[o], v[o], sig[o]
    if len(imu) < 10:
        raise EstimationError(f"calibrate: field 'imu': expected ≥ 10 IMU samples, found {len(imu)}")
    notes: list[str] = []
    # keep radar frames whose shifted time stays inside the IMU span for every δ on the grid
    inside = (t - max_offset_s - 0.01 > imu.t_s[0]) & (t + max_offset_s + 0.01 < imu.t_s[-1])
    t, v, sig = t[inside], v[inside], sig[inside]
    if t.shape[0] < 20:
        raise EstimationError(f"calibrate: expected ≥ 20 radar velocities inside the IMU span (±{max_offset_s} s), "
                              f"found {t.shape[0]}")
    win = _windows(t, window_s)
    w_meas = 1.0 / sig**2
    T_static = static_start_s(imu)
    if T_static >= 0.5:
        R0w, bg, _ = static_init(imu, t_static_s=min(T_static, 2.0))
    else:
        R0w, bg = rotation_from_gravity(np.asarray(imu.acc[: max(5, len(imu) // 100)]).mean(0)), np.zeros(3)
        notes.append(f"no static start ({T_static:.2f} s at rest): gyro bias taken as 0")
    sds = [_integrate(imu, bg + e, R0w) for e in np.vstack([np.zeros(3), _EPS_BG * np.eye(3)])]
    sig_bg = gyro_bias_prior_sigma if T_static >= 0.5 else 10 * gyro_bias_prior_sigma
    rate_rms = float(np.sqrt(np.mean(np.sum(sds[0].gyro**2, axis=1))))
    est_p = (rate_rms >= lever_arm_min_rate) if estimate_lever_arm is None else bool(estimate_lever_arm)
    if not est_p:
        notes.append(f"lever arm held at the prior (gyro RMS {rate_rms:.2f} rad/s < {lever_arm_min_rate})")
    R_prior = np.eye(3) if R_body_radar0 is None else np.asarray(R_body_radar0, dtype=float)
    p_prior = np.zeros(3) if p_body_radar0 is None else np.asarray(p_body_radar0, dtype=float)
    sig_p = 0.5 if est_p else 1e-4

    def cost_at(d: float) -> float:
        return _solve(sds, t, v, w_meas, win, d, R_prior, p_prior, sig_p, gravity_prior_sigma,
                      acc_bias_prior_sigma, sig_bg, n_iter=3)[0]

    grid = np.arange(-max_offset_s, max_offset_s + 1e-12, coarse_step_s)
    costs = np.array([cost_at(d) for d in grid])
    d0 = float(grid[int(np.argmin(costs))])
    fine = np.arange(d0 - 2 * coarse_step_s, d0 + 2 * coarse_step_s + 1e-12, fine_step_s)
    fcost = np.array([cost_at(d) for d in fine])
    i = int(np.argmin(fcost))
    d_hat = float(fine[i])
    curv = np.nan
    if 0 < i < len(fine) - 1:
        c0, c1, c2 = fcost[i - 1], fcost[i], fcost[i + 1]
        den = c0 - 2 * c1 + c2
        if den > 0:
            d_hat = float(fine[i] + 0.5 * fine_step_s * (c0 - c2) / den)
            curv = den / fine_step_s**2
    else:
        notes.append(f"time offset at the edge of the search range ±{max_offset_s} s: widen max_offset_s")
    cost, R, p, ba, g, dbg, r, J, wts = _solve(sds, t, v, w_meas, win, d_hat, R_prior, p_prior, sig_p,
                                               gravity_prior_sigma, acc_bias_prior_sigma, sig_bg, n_iter=6,
                                               huber=3.0)
    n_res = r.size
    chi2_per = cost / max(n_res - J.shape[2], 1)  # residual variance factor (≈1 when σ_v is right)
    A = (J * np.sqrt(wts)[:, None, None]).reshape(-1, J.shape[2])
    H = A.T @ A
    H[3:6, 3:6] += np.eye(3) / sig_p**2
    H[6:9, 6:9] += np.eye(3) / acc_bias_prior_sigma**2
    H[9:12, 9:12] += np.eye(3) / sig_bg**2
    for k in range(g.shape[0]):
        H[15 + 6 * k: 18 + 6 * k, 15 + 6 * k: 18 + 6 * k] += np.eye(3) / gravity_prior_sigma**2
    try:
        C = np.linalg.inv(H) * chi2_per
        rot_sigma = float(np.degrees(np.sqrt(np.max(np.linalg.eigvalsh(C[0:3, 0:3])))))
        ev = np.linalg.eigvalsh(H[0:3, 0:3])
        if ev.min() < 1e-3 * ev.max():
            notes.append("rotation weakly observable about one axis (velocity changes mostly along one radar axis)")
    except np.linalg.LinAlgError:
        rot_sigma = float("nan")
    off_sigma = float(np.sqrt(2.0 * chi2_per / curv)) if np.isfinite(curv) and curv > 0 else float("nan")
    rms = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    R_w = sds[0].at(t + d_hat)[0]
    v_pred = v - np.einsum("ji,nkj,nk->ni", R, R_w, r)  # v_r − Rᵀ R_wbᵀ r
    return CalibrationResult(time_offset_s=d_hat, R_body_radar=R, p_body_radar=p, acc_bias=ba, gravity_world=g.mean(axis=0),
                             gyro_bias=bg + dbg, lever_arm_estimated=est_p, n_measurements=int(t.shape[0]),
                             n_windows=int(win.max()) + 1, residual_rms_mps=rms, rotation_sigma_deg=rot_sigma,
                             time_offset_sigma_s=off_sigma, cost_curve=(grid, costs), source=source, notes=notes,
                             t_s=t, v_radar_imu=v_pred)


# ---- from a trace -------------------------------------------------------------------------------------
def measure_velocities(trace, source: str = "pc", max_frames: int | None = None, progress: bool = False
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radar ego-velocities of a trace: ``(t_s (N,), v_radar (N, 3), sigma (N,))``, NaN where rejected.

    ``source``: ``"pc"`` (CFAR/RANSAC on IQ, or RANSAC on the point clouds of a point-cloud trace) or
    ``"gt"`` (the trace's ground-truth radar velocity — for simulated traces and checks).
    """
    n = trace.n_frames if max_frames is None else min(trace.n_frames, int(max_frames))
    t = np.asarray(trace.radar_t_s[:n], dtype=float)
    v = np.full((n, 3), np.nan)
    s = np.full(n, np.nan)
    valid = np.asarray(trace.valid[:n], dtype=bool)
    if source == "gt":
        gt = trace.ground_truth()
        if gt is None:
            raise EstimationError(f"{trace.path}: field 'source': 'gt' needs ground truth, the trace has none")
        m = gt.frame_index < n
        v[gt.frame_index[m]] = gt.v_radar[m]
        s[:] = 0.05
        return t, v, s
    if source != "pc":
        raise EstimationError(f"measure_velocities: field 'source': expected 'pc' or 'gt', found {source!r}")

    est = CfarVelocityEstimator(trace.radar)
    it = range(n)
    if progress:

        it = tqdm(it, desc="radar velocity (pc)", unit="frame")
    for i in it:
        if not valid[i]:
            continue
        m = est(t[i], trace.iq(i)) if trace.has_iq else est.from_points(t[i], trace.points(i))
        if hasattr(m, "v_radar"):
            v[i] = m.v_radar
            s[i] = float(np.sqrt(max(np.trace(np.asarray(m.cov)) / 3.0, 1e-6)))
    return t, v, s


def calibrate_trace(trace, source: str = "pc", max_frames: int | None = None, progress: bool = False,
                    **kwargs) -> CalibrationResult:
    """:func:`measure_velocities` + :func:`calibrate` with the trace's ``T_body_radar`` as the prior. The
    returned ``time_offset_s`` is the total: the fit plus any offset the trace already applied (a calibration
    YAML read by the DCA1000 reader, or :class:`TimeShiftedTrace`), so re-calibrating refines it."""
    t, v, s = measure_velocities(trace, source, max_frames, progress)
    T = np.asarray(trace.T_body_radar, dtype=float)
    res = calibrate(t, v, trace.imu(), R_body_radar0=T[:3, :3], p_body_radar0=T[:3, 3],
                    sigma_v_mps=np.where(np.isfinite(s), np.maximum(s, 0.02), np.nan), source=source, **kwargs)
    applied = float(getattr(trace, "time_offset_s", 0.0) or 0.0)  # already added to the radar times
    if applied:
        res.time_offset_s += applied
        res.cost_curve = (res.cost_curve[0] + applied, res.cost_curve[1])
        res.notes.append(f"includes the {applied * 1e3:+.1f} ms the trace's calibration already applied")
    return res


def write_calibration_yaml(path: str | Path, result: CalibrationResult, trace=None) -> Path:
    """Write the calibration YAML that ``unrio run --calib`` and the DCA1000 reader accept.

    Keys: ``T_body_radar`` (4×4), ``time_offset_s``, ``l_b_r_*``/``q_b_r_*`` (RIO style; for ROS-bag traces in
    the RIO/REVE radar frame, i.e. ``R_yaml = R_body_radar · R_z(+90°)ᵀ``, plus the bag's topics, so the
    ROS-bag reader reads it back to the same extrinsic), and the fit's diagnostics under ``calibration``.
    """
    path = Path(path)
    R = result.R_body_radar
    kind = getattr(getattr(trace, "meta", None), "kind", None)
    R_yaml = R @ _R_Z90.T if kind == "rosbag" else R
    q = Rotation.from_matrix(R_yaml).as_quat()
    d: dict = {}
    if kind == "rosbag":
        ex = trace.meta.extra
        d.update({"topic_imu": ex.get("imu_topic"), "topic_radar_scan": ex.get("radar_topic"),
                  "topic_radar_trigger": ex.get("trigger_topic")})
    d.update({"l_b_r_x": float(result.p_body_radar[0]), "l_b_r_y": float(result.p_body_radar[1]),
              "l_b_r_z": float(result.p_body_radar[2]), "q_b_r_x": float(q[0]), "q_b_r_y": float(q[1]),
              "q_b_r_z": float(q[2]), "q_b_r_w": float(q[3]),
              "radar_frame": "reve" if kind == "rosbag" else "points",
              "T_body_radar": [[float(x) for x in row] for row in result.T_body_radar],
              "time_offset_s": float(result.time_offset_s)})
    if kind == "rosbag":
        d.pop("T_body_radar")  # the bag reader takes l/q in the REVE frame; one source of truth
        ex = trace.meta.extra
        for k in ("radar_frame_ms", "radar_rate_hz"):
            if ex.get(k) is not None:
                d["radar_frame_ms" if k == "radar_frame_ms" else "radar_rate"] = ex[k]
    d["calibration"] = {k: v for k, v in result.summary().items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(d, sort_keys=False, allow_unicode=True))
    return path


def read_time_offset(path: str | Path) -> float:
    """``time_offset_s`` of a calibration YAML (0 when absent)."""
    d = read_yaml_mapping(path, error=EstimationError, what="calibration YAML")
    try:
        return float(d.get("time_offset_s", 0.0))
    except (TypeError, ValueError) as exc:
        raise EstimationError(f"{path}: field 'time_offset_s': expected a number, found {d.get('time_offset_s')!r}") \
            from exc


class TimeShiftedTrace(Trace):
    """A view of ``trace`` with ``time_offset_s`` added to every radar time (radar → IMU clock); IMU, IQ and
    points are the original's. Use where a reader has no ``time_offset_s`` of its own (ROS bags, roverd)."""

    def __init__(self, trace: Trace, time_offset_s: float):
        self.inner = trace
        self.time_offset_s = float(time_offset_s)
        self.path, self.radar, self.T_body_radar = trace.path, trace.radar, trace.T_body_radar
        self.T_radar_lidar = trace.T_radar_lidar
        self.meta = TraceMeta(kind=trace.meta.kind, name=trace.meta.name,
                              extra={**trace.meta.extra, "time_offset_s": self.time_offset_s})
        self._t = np.asarray(trace.radar_t_s, dtype=float) + self.time_offset_s

    @property
    def radar_t_s(self) -> np.ndarray:
        return self._t

    @property
    def valid(self) -> np.ndarray:
        return self.inner.valid

    @property
    def skipped(self) -> dict[str, int]:
        return self.inner.skipped

    def iq(self, i: int) -> np.ndarray:
        return self.inner.iq(i)

    def points(self, i: int) -> RadarPoints:
        p = self.inner.points(i)
        return RadarPoints(t_s=float(self._t[i]), xyz=p.xyz, doppler=p.doppler, snr=p.snr)

    def imu(self) -> ImuSamples:
        return self.inner.imu()

    def depth(self, i: int, elevation_size: int, azimuth_size: int) -> np.ndarray | None:
        return self.inner.depth(i, elevation_size, azimuth_size)

    def ground_truth(self) -> GroundTruth | None:
        g = self.inner.ground_truth()
        if g is None:
            return None
        return GroundTruth(t_s=g.t_s + self.time_offset_s, frame_index=g.frame_index, p_world_radar=g.p_world_radar,
                           R_world_radar=g.R_world_radar, v_radar=g.v_radar, w_radar=g.w_radar)
