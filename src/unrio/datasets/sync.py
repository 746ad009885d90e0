"""Radar–IMU–ground-truth synchronisation (radar is the reference clock; radar and IMU stay independent).

For radar frame ``i`` at ``t_i`` a :class:`FrameBundle` holds

* ``imu``: the IMU samples on ``[t_prev, t_i]`` where ``t_prev`` is the previous yielded frame's time (for
  the first frame, one radar period before it). Both ends are samples *interpolated* linearly at
  ``t_prev`` and ``t_i``; the recorded samples strictly inside follow. Consecutive bundles therefore tile
  time exactly: bundle ``i`` ends with the same (interpolated) sample that bundle ``i+1`` starts with.
  Where the IMU does not cover the interval it is clipped to what exists (never extrapolated) and
  ``imu_complete`` is False.
* ``gt``: the ground truth at ``t_i`` — the stored row when the trace has one for this frame
  (``gt_status='exact'``), else linearly interpolated position/velocity and SLERP-interpolated rotation
  between the neighbouring rows (``'interpolated'``) when ``t_i`` lies inside the ground-truth span; outside
  it ``gt`` is None and ``gt_status='outside_span'`` (flagged, not extrapolated); ``'none'`` when the trace
  has no ground truth.
* ``imu_gap_s``: the longest spacing between consecutive IMU samples of the bundle. Across an IMU dropout the
  interval is bridged by linear interpolation between the samples either side; a bundle whose gap exceeds
  ``Synchronizer.imu_gap_threshold_s`` (``IMU_GAP_FACTOR`` IMU periods, at least ``IMU_GAP_MIN_S``) is
  counted in ``n_imu_gaps`` so the caller can reject or down-weight it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from unrio.datasets.trace import IMU_GAP_FACTOR, IMU_GAP_MIN_S, Trace, increasing_keep, log
from unrio.types import GroundTruth, ImuSamples


@dataclass(frozen=True)
class FrameBundle:
    """One radar frame with its IMU interval and ground truth. ``gt`` keys: ``t_s``, ``p_world_radar (3,)``,
    ``R_world_radar (3, 3)``, ``v_radar (3,)`` (radar frame, m/s), ``w_radar (3,)`` (rad/s, may be NaN)."""

    index: int
    t_s: float
    valid: bool
    imu: ImuSamples
    gt: dict | None
    gt_status: str = "none"
    t_prev_s: float = float("nan")
    imu_complete: bool = True
    imu_gap_s: float = 0.0


def imu_between(imu: ImuSamples, t0: float, t1: float) -> tuple[ImuSamples, bool]:
    """IMU samples on ``[t0, t1]`` with linearly interpolated boundary samples at both ends.

    Returns ``(samples, complete)``; ``complete`` is False when the IMU does not cover ``[t0, t1]`` (the
    interval is then clipped to the IMU span; empty if they do not overlap).
    """
    t = imu.t_s
    if len(imu) == 0 or t1 < t0:
        return ImuSamples(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))), False
    a, b = max(t0, t[0]), min(t1, t[-1])
    complete = (a == t0) and (b == t1)
    if b < a:
        return ImuSamples(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))), False
    lo = np.searchsorted(t, a, side="right")
    hi = np.searchsorted(t, b, side="left")
    ends = np.array([a, b]) if b > a else np.array([a])
    tt = np.concatenate([ends[:1], t[lo:hi], ends[1:]])

    def interp(x: np.ndarray) -> np.ndarray:
        e = np.stack([np.interp(ends, t, x[:, k]) for k in range(3)], axis=1)
        return np.concatenate([e[:1], x[lo:hi], e[1:]], axis=0)

    return ImuSamples(tt, interp(imu.acc), interp(imu.gyro)), complete


def interpolate_poses(t_src: np.ndarray, p: np.ndarray, R: np.ndarray, t_query: np.ndarray,
                      **linear: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Interpolate poses at ``t_query``: positions (and every extra ``linear`` array) linearly, rotations by
    SLERP. Returns ``(values, inside)``; ``inside (M,)`` marks queries within ``[t_src[0], t_src[-1]]`` —
    values outside are NaN (never extrapolated)."""
    t_src = np.asarray(t_src, dtype=np.float64)
    keep = increasing_keep(t_src)  # SLERP needs strictly increasing times: duplicates / NaN rows are left out
    if keep.size < t_src.size:
        t_src, p, R = t_src[keep], np.asarray(p)[keep], np.asarray(R)[keep]
        linear = {k: np.asarray(v)[keep] for k, v in linear.items()}
    tq = np.atleast_1d(np.asarray(t_query, dtype=np.float64))
    m = tq.shape[0]
    inside = (tq >= t_src[0]) & (tq <= t_src[-1]) if t_src.size else np.zeros(m, bool)
    out = {"p_world_radar": np.full((m, 3), np.nan), "R_world_radar": np.full((m, 3, 3), np.nan)}
    for k, v in linear.items():
        out[k] = np.full((m, *np.asarray(v).shape[1:]), np.nan)
    if not inside.any():
        return out, inside
    q = tq[inside]
    if t_src.size == 1:
        out["p_world_radar"][inside] = p[0]
        out["R_world_radar"][inside] = R[0]
        for k, v in linear.items():
            out[k][inside] = v[0]
        return out, inside
    out["p_world_radar"][inside] = np.stack([np.interp(q, t_src, p[:, j]) for j in range(3)], axis=1)
    out["R_world_radar"][inside] = Slerp(t_src, Rotation.from_matrix(R))(q).as_matrix()
    for k, v in linear.items():
        v = np.asarray(v, dtype=np.float64).reshape(t_src.shape[0], -1)
        vals = np.stack([np.interp(q, t_src, v[:, j]) for j in range(v.shape[1])], axis=1)
        out[k][inside] = vals.reshape((q.shape[0], *out[k].shape[1:]))
    return out, inside


def rotation_rates(t_s: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Body-frame angular velocity ``(N, 3)`` from rotations ``R_world_x (N, 3, 3)`` by central differences
    of ``log(R_kᵀ R_{k+1})``; NaN if fewer than 2 rows."""
    n = t_s.shape[0]
    if n < 2:
        return np.full((n, 3), np.nan)
    rot = Rotation.from_matrix(R)
    dt = np.diff(t_s)
    w_fwd = (rot[:-1].inv() * rot[1:]).as_rotvec() / dt[:, None]  # rate over each interval, x frame
    w = np.empty((n, 3))
    w[0], w[-1] = w_fwd[0], w_fwd[-1]
    if n > 2:
        w[1:-1] = 0.5 * (w_fwd[:-1] + w_fwd[1:])
    return w


class Synchronizer:
    """Iterate a trace frame by frame as :class:`FrameBundle` s (see the module docstring).

    ``skip_invalid=True`` yields only frames with ``valid`` set; the IMU interval of a yielded frame then
    starts at the previous *yielded* frame, so the IMU still tiles time. Counts: ``n_invalid`` (frames with
    valid=0), ``n_outside_gt`` (frames outside the ground-truth span), ``n_imu_incomplete``, ``n_imu_gaps``.
    Iteration reads no radar data; get it with ``trace.iq(bundle.index)``.
    """

    def __init__(self, trace: Trace, *, skip_invalid: bool = False, first_interval_s: float | None = None):
        self.trace = trace
        self.skip_invalid = skip_invalid
        self.t = np.asarray(trace.radar_t_s, dtype=np.float64)
        self.valid_mask = np.asarray(trace.valid, dtype=bool)
        self.imu = trace.imu()
        if first_interval_s is None:
            if self.t.size > 1:
                first_interval_s = float(np.median(np.diff(self.t)))
            elif trace.radar is not None:
                first_interval_s = trace.radar.frame_period_s
            else:
                first_interval_s = 0.1
        self.first_interval_s = float(first_interval_s)
        self.gt: GroundTruth | None = trace.ground_truth()
        n = self.t.shape[0]
        self._gt_row = np.full(n, -1, dtype=np.int64)
        if self.gt is not None and len(self.gt):
            fi = np.asarray(self.gt.frame_index, dtype=np.int64)
            ok = (fi >= 0) & (fi < n)
            self._gt_row[fi[ok]] = np.flatnonzero(ok)
            self._gt_span = (float(self.gt.t_s[0]), float(self.gt.t_s[-1]))
            outside = (self.t < self._gt_span[0]) | (self.t > self._gt_span[1])
        else:
            self._gt_span = None
            outside = np.ones(n, bool) if self.gt is not None else np.zeros(n, bool)
        self.n_invalid = int((~self.valid_mask).sum())
        self.n_outside_gt = int(outside.sum())
        self.n_imu_incomplete = 0
        self.n_imu_gaps = 0
        med = float(np.median(np.diff(self.imu.t_s))) if len(self.imu) > 1 else 0.0
        self.imu_gap_threshold_s = max(IMU_GAP_FACTOR * med, IMU_GAP_MIN_S)
        if self.n_outside_gt:
            log.info("%s: %d of %d radar frames lie outside the ground-truth span (flagged)", trace.path,
                     self.n_outside_gt, n)

    def __len__(self) -> int:
        return int(self.valid_mask.sum()) if self.skip_invalid else int(self.t.shape[0])

    def gt_at(self, i: int) -> tuple[dict | None, str]:
        """Ground truth at radar frame ``i`` and its status (exact | interpolated | outside_span | none)."""
        if self.gt is None:
            return None, "none"
        t = float(self.t[i])
        r = int(self._gt_row[i])
        if r >= 0:
            g = self.gt
            return {"t_s": t, "p_world_radar": g.p_world_radar[r], "R_world_radar": g.R_world_radar[r],
                    "v_radar": g.v_radar[r], "w_radar": g.w_radar[r]}, "exact"
        if self._gt_span is None or not (self._gt_span[0] <= t <= self._gt_span[1]):
            return None, "outside_span"
        g = self.gt
        k = int(np.clip(np.searchsorted(g.t_s, t), 1, len(g) - 1)) if len(g) > 1 else 1
        sl = slice(k - 1, k + 1)  # the two bracketing rows: O(log N) per frame
        vals, inside = interpolate_poses(g.t_s[sl], g.p_world_radar[sl], g.R_world_radar[sl], np.array([t]),
                                         v_radar=g.v_radar[sl], w_radar=g.w_radar[sl])
        return {"t_s": t, **{k: v[0] for k, v in vals.items()}}, "interpolated"

    def bundle(self, i: int, t_prev: float) -> FrameBundle:
        t = float(self.t[i])
        imu, complete = imu_between(self.imu, t_prev, t)
        gt, status = self.gt_at(i)
        ti = self.imu.t_s  # the recorded samples that bracket [t_prev, t]: their largest spacing is the gap bridged
        lo = max(int(np.searchsorted(ti, t_prev, side="right")) - 1, 0)
        hi = min(int(np.searchsorted(ti, t, side="left")), ti.size - 1)
        gap = float(np.diff(ti[lo:hi + 1]).max()) if hi > lo else (t - float(t_prev) if ti.size == 0 else 0.0)
        return FrameBundle(index=int(i), t_s=t, valid=bool(self.valid_mask[i]), imu=imu, gt=gt, gt_status=status,
                           t_prev_s=float(t_prev), imu_complete=complete, imu_gap_s=gap)

    def __iter__(self) -> Iterator[FrameBundle]:
        self.n_imu_incomplete = 0
        self.n_imu_gaps = 0
        t_prev = float(self.t[0]) - self.first_interval_s if self.t.size else 0.0
        for i in range(self.t.shape[0]):
            if self.skip_invalid and not self.valid_mask[i]:
                continue
            b = self.bundle(i, t_prev)
            self.n_imu_incomplete += int(not b.imu_complete)
            self.n_imu_gaps += int(b.imu_gap_s > self.imu_gap_threshold_s)
            t_prev = b.t_s
            yield b

    def __getitem__(self, i: int) -> FrameBundle:
        """Random access (``skip_invalid`` ignored): the IMU interval starts at frame ``i − 1``."""
        n = self.t.shape[0]
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range ({n} frames)")
        i %= n
        t_prev = float(self.t[i - 1]) if i > 0 else float(self.t[0]) - self.first_interval_s
        return self.bundle(i, t_prev)
