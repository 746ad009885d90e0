"""Online pitch calibration of the refined read-outs against the IMU: the forward ``v_z`` bias (issue #12, H14).

The channels' fixed phase errors put one phase offset between the two antenna rows of a radar; monopulse then reads
every elevation sine as ``u_z + b`` and the refined answer comes out pitched, ``δv_z ≈ p·v_x`` with ``p`` fixed for
the radar (``refine._offset_covariance``; held-out val and test, per trace: ``benchmarks/zbias_diag.py``). One frame
cannot tell that pitch from a real ``v_z`` (a shifted elevation axis is a tilted radar), but a ride can: the IMU,
anchored at rest, propagates the body's velocity along the radar's z axis to a few mm/s–cm/s over seconds (its
accelerometer bias cancels in the at-rest gravity ``g_b = −f̄``; the gyro bias is the at-rest mean rate), so the
answers' ``v_z`` minus that reference, regressed on their ``v_x``, is the pitch.

:class:`PitchCalibration` is that regression, per trace: a Bayesian linear fit of ``δ = v_z − z_ref`` on
``[v_x, τ]`` (``τ`` the time since the anchor: the reference's drift, one slope per anchored segment, prior from
the IMU preset), with a prior ``N(0, prior_sigma²)`` on ``p``. It is a calibration of the radar's geometry, not a
velocity fusion: the IMU never enters an answer's value except through ``p̂``, one number per trace, and ``p̂``
multiplies the answer's own ``v_x``.

* **Bounded.** ``p̂`` is clamped to ±``max_pitch``; a correction is applied only after ``min_frames`` refined moving
  answers with ``Σ v_x² ≥ min_vx2`` (pure lateral motion or a ride at rest gives no evidence and no correction).
* **Robust.** An answer whose ``δ`` is more than ``gate_sigmas`` from the fit's prediction is not used (counted
  ``gated``): a wrong ambiguity interval, a mover.
* **Per trace.** A new trace key or time going backwards resets everything; an IMU gap or bad IMU ends the anchored
  segment (its evidence on ``p`` is kept) until the next rest.
* Only refined answers (``reason == "refined"``) are used and corrected: an at-rest answer is ``v = 0`` (no pitch)
  and a kept prior is the network's own answer.

The correction of a frame uses the fit of the frames before it (never its own ``δ``). ``v_z ← v_z − p̂·v_x``,
``Σ ← A Σ Aᵀ + var(p̂)·v_x²·e_z e_zᵀ`` with ``A = I − p̂·e_z e_xᵀ``; the refiner's ``σ_b`` term (the uncalibrated
offset) is left in ``Σ`` (conservative). Deterministic, numpy only.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from unrio.constants import ImuNoiseDensities
from unrio.errors import ConfigError
from unrio.types import ImuSamples
from unrio.velocity.imu_track import imu_arrays, imu_noise, imu_still
from unrio.velocity.measurement import VelocityMeasurement


@dataclass(frozen=True)
class PitchCalibSettings:
    """Settings of :class:`PitchCalibration` (benchmarks/RESULTS_refine.md, H14)."""

    #: σ of the pitch ``p`` (m/s of ``v_z`` per m/s of ``v_x``) before any evidence: the refiner's
    #: ``monopulse_phase_sigma_deg = 5`` → σ_b = 0.028 in sine, × ⟨1/u_x⟩ ≈ 1.2–1.4
    prior_sigma: float = 0.04
    max_pitch: float = 0.12                #: ``|p̂|`` clamped here (3σ of the prior)
    #: σ of one answer's ``δ`` about the fit at speeds up to 1 m/s, ∝ speed above (the cells' elevation errors enter
    #: ∝ |v|): held-out val, refined moving frames about each trace's own pitch, std 0.018 forward (≈ 1 m/s),
    #: 0.037 dynamic (walkers), 0.13 (MAD-σ 0.095) outdoor-fast at 3–7 m/s
    noise_mps: float = 0.02
    min_frames: int = 10                   #: refined moving answers used before a correction is applied …
    min_vx2: float = 4.0                   #: … and their ``Σ v_x²`` ((m/s)²)
    gate_sigmas: float = 4.0               #: ``|δ − fit|`` above this × its predicted σ → not used, counted
    min_rest_s: float = 0.2                #: at-rest IMU time needed to anchor the reference
    max_gap_s: float = 0.1                 #: IMU samples further apart (or missing) → the segment ends
    rest_gyro_rps: float = 0.05            #: at rest: |mean gyro| below (rad/s), as ImuTrackSettings
    rest_accel_spread_mps2: float = 0.3    #: … and each accelerometer axis' σ below hypot(this, 3·σ_white)
    #: extra drift of the reference (m/s² of its slope, 1σ) on top of what the preset implies (the at-rest mean's
    #: white noise and the accelerometer bias random walk over ``drift_horizon_s``)
    drift_sigma_mps2: float = 0.0
    drift_horizon_s: float = 15.0
    drift_scale: float = 1.0               #: × the drift slope's σ (0: no drift term, the reference taken as exact)

    def __post_init__(self) -> None:
        for name in ("prior_sigma", "max_pitch", "noise_mps", "min_vx2", "gate_sigmas", "min_rest_s", "max_gap_s",
                     "rest_gyro_rps", "rest_accel_spread_mps2", "drift_horizon_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"PitchCalibSettings: field '{name}': expected > 0, found {getattr(self, name)}")
        for name in ("drift_sigma_mps2", "drift_scale"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"PitchCalibSettings: field '{name}': expected ≥ 0, found {getattr(self, name)}")
        if self.min_frames < 1:
            raise ConfigError(f"PitchCalibSettings: field 'min_frames': expected ≥ 1, found {self.min_frames}")


class PitchCalibration:
    """The per-trace pitch of the refined answers against the IMU (see the module docstring).

    Calls per frame: :meth:`feed` (the frame's IMU samples), then :meth:`apply` (the answer; returns it corrected
    with the fit so far, then adds the frame to the fit). ``T_body_radar (4, 4)``: the radar in the body frame;
    ``imu_preset``: the trace's IMU noise (the reference's drift prior)."""

    def __init__(self, T_body_radar: np.ndarray | None = None, imu_preset: str | ImuNoiseDensities = "mti3",
                 settings: PitchCalibSettings | None = None) -> None:
        self.settings = settings or PitchCalibSettings()
        self.counts: Counter[str] = Counter()
        self.key: object = None
        self.bind(np.eye(4) if T_body_radar is None else T_body_radar, imu_preset)
        self._reset_trace()

    def bind(self, T_body_radar: np.ndarray, imu_preset: str | ImuNoiseDensities | None = None) -> None:
        """Use the extrinsic (and IMU noise) of the next trace."""
        T = np.asarray(T_body_radar, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ConfigError(f"PitchCalibration: field 'T_body_radar': expected a finite (4, 4) transform, found "
                              f"shape {T.shape}")
        self.R_br, self.p_br = T[:3, :3].copy(), T[:3, 3].copy()
        if imu_preset is not None:
            self.noise = imu_noise(imu_preset)

    # ---- state -----------------------------------------------------------------------------------------
    def _reset_trace(self) -> None:
        self.t_s: float | None = None
        self._buf = (np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
        self._v_b = np.zeros(3)                    # the last answer in the body frame (the ω × v term)
        self._I_p, self._b_p = 0.0, 0.0            # evidence on p from closed segments (drift marginalised)
        self.n_used, self.vx2 = 0, 0.0
        self._end_segment()
        self._rest_clear()

    def _rest_clear(self) -> None:
        self._rest_f, self._rest_w, self._rest_n, self._rest_s = np.zeros(3), np.zeros(3), 0, 0.0

    def _end_segment(self) -> None:
        """Close the anchored segment: its evidence on p, with its drift slope marginalised, is kept."""
        N = getattr(self, "_N", None)
        if N is not None and N[0, 0] > 0:
            Nc = N[1, 1] + 1.0 / self._drift_var
            self._I_p += N[0, 0] - N[0, 1] ** 2 / Nc
            self._b_p += self._bv[0] - N[0, 1] * self._bv[1] / Nc
        self._N, self._bv = np.zeros((2, 2)), np.zeros(2)
        self.anchored = False
        self._s = 0.0                               # the reference: body velocity along the radar's z axis
        self._g = None
        self._bg = np.zeros(3)
        self._t0 = None
        self._drift_var = 1.0
        self._z_ref = 0.0
        self._w_last = np.zeros(3)

    def _key(self, key: object) -> None:
        if key != self.key:
            if self.key is not None:
                self.counts["trace_change"] += 1
            self.key = key
            self._reset_trace()

    # ---- the fit -----------------------------------------------------------------------------------------
    def pitch(self) -> tuple[float, float]:
        """``(p̂, σ_p)``: the posterior pitch (unclamped) and its σ."""
        p, P = self._posterior()
        return float(p[0]), float(np.sqrt(P[0, 0]))

    def _posterior(self) -> tuple[np.ndarray, np.ndarray]:
        st = self.settings
        A = self._N.copy()
        A[0, 0] += self._I_p + 1.0 / st.prior_sigma ** 2
        A[1, 1] += 1.0 / self._drift_var
        b = self._bv + np.array([self._b_p, 0.0])
        P = np.linalg.inv(A)
        return P @ b, P

    @property
    def active(self) -> bool:
        """Whether the evidence is enough for a correction (``min_frames``, ``min_vx2``)."""
        st = self.settings
        return self.n_used >= st.min_frames and self.vx2 >= st.min_vx2

    # ---- IMU -------------------------------------------------------------------------------------------
    def feed(self, t_s: float, key: object = None, imu: ImuSamples | None = None) -> None:
        """Buffer the IMU samples of the frame at ``t_s`` of trace ``key`` (samples at or before the last buffered
        one are skipped; non-finite ones dropped, counted; not increasing → the segment ends, ``bad_imu``)."""
        self._key(key)
        if imu is None or len(imu) == 0:
            return
        arr = imu_arrays(imu, self.counts)
        if arr is None:
            raise ConfigError(f"PitchCalibration.feed: fields 'acc', 'gyro': expected ({np.size(imu.t_s)}, 3), found "
                              f"{np.shape(imu.acc)}, {np.shape(imu.gyro)}")
        t, acc, gyro = arr
        if len(t) > 1 and not (np.diff(t) > 0).all():
            self.counts["bad_imu"] += 1
            self._end_segment()
            self._rest_clear()
            return
        bt, ba, bw = self._buf
        new = t > bt[-1] if len(bt) else np.ones(len(t), bool)
        self._buf = (np.concatenate([bt, t[new]]), np.concatenate([ba, acc[new]]), np.concatenate([bw, gyro[new]]))

    def _interval(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The buffered samples covering ``[t0, t1]`` (the one at or before ``t0`` first), or None (a gap)."""
        t, acc, gyro = self._buf
        lo = int(np.searchsorted(t, t0, side="right")) - 1
        hi = int(np.searchsorted(t, t1, side="right"))
        if lo < 0 or hi <= lo:
            return None
        t, acc, gyro = t[lo:hi], acc[lo:hi], gyro[lo:hi]
        gap = self.settings.max_gap_s
        if t1 - t[-1] > gap or (len(t) > 1 and np.diff(t).max() > gap):
            return None
        return t, acc, gyro

    def _still(self, acc: np.ndarray, gyro: np.ndarray, dt_s: float) -> bool:
        st = self.settings
        return imu_still(acc, gyro, (len(acc) - 1) / max(dt_s, 1e-9), self.noise, st.rest_gyro_rps,
                         st.rest_accel_spread_mps2)

    def _propagate(self, t: np.ndarray, acc: np.ndarray, gyro: np.ndarray, t0: float, t1: float) -> None:
        """The reference ``s = e·v_b`` and gravity ``g_b`` from ``t0`` to ``t1`` (trapezoid per IMU segment):
        ``ṡ = e·(f + g_b − ω × v_b)`` with ``v_b`` the last answer's, ``ġ_b = −ω × g_b``; ``ω`` less the at-rest
        gyro bias."""
        e = self.R_br[:, 2]
        knots = np.concatenate([[t0], t[(t > t0) & (t < t1)], [t1]])
        f_k = np.stack([np.interp(knots, t, acc[:, i]) for i in range(3)], axis=1) if len(t) > 1 else \
            np.repeat(acc[:1], len(knots), axis=0)
        w_k = (np.stack([np.interp(knots, t, gyro[:, i]) for i in range(3)], axis=1) if len(t) > 1 else
               np.repeat(gyro[:1], len(knots), axis=0)) - self._bg
        g, s, v_b = self._g, self._s, self._v_b
        for k in range(len(knots) - 1):
            dt = float(knots[k + 1] - knots[k])
            if dt <= 0:
                continue
            f, w = 0.5 * (f_k[k] + f_k[k + 1]), 0.5 * (w_k[k] + w_k[k + 1])
            g_mid = g - 0.5 * dt * np.cross(w, g)
            s += dt * float(e @ (f + g_mid - np.cross(w, v_b)))
            g = g - dt * np.cross(w, g_mid)
        self._g, self._s = g, s
        self._w_last = w_k[-1]

    # ---- per frame ---------------------------------------------------------------------------------------
    def apply(self, t_s: float, key: object, v: np.ndarray, cov: np.ndarray, reason: str
              ) -> tuple[np.ndarray, np.ndarray]:
        """The answer ``(v (3,), cov (3, 3))`` (radar frame) of the frame at ``t_s`` of trace ``key``, with the
        refiner's ``reason``, corrected by the fit so far (refined answers, once :attr:`active`); then the frame
        goes into the fit (refined moving answers in an anchored segment) or anchors it (``at_rest`` with a still
        IMU)."""
        self._key(key)
        t_s = float(t_s)
        v = np.asarray(v, dtype=np.float64).reshape(3)
        cov = np.asarray(cov, dtype=np.float64).reshape(3, 3)
        if not np.isfinite(t_s) or (self.t_s is not None and t_s < self.t_s):
            self.counts["time_backwards" if np.isfinite(t_s) else "bad_time"] += 1
            self._reset_trace()
            self.key = key
            return v, cov
        out_v, out_c = v, cov
        if reason == "refined" and self.active and np.isfinite(v).all():
            p, P = self._posterior()
            ph = float(np.clip(p[0], -self.settings.max_pitch, self.settings.max_pitch))
            A = np.eye(3)
            A[2, 0] = -ph
            out_v = A @ v
            out_c = A @ cov @ A.T
            out_c[2, 2] += P[0, 0] * v[0] ** 2
            out_c = 0.5 * (out_c + out_c.T)
            self.counts["corrected"] += 1
        self._update(t_s, v, reason)
        return out_v, out_c

    def correct(self, key: object, m: VelocityMeasurement) -> VelocityMeasurement:
        """:meth:`apply` to a front end's measurement (its ``info['refine']`` the reason); the info gains ``pitch``
        (the fit's p̂ so far) and ``pitch_active``. The one call of the runner's front end and of eval_velocity."""
        v, cov = self.apply(m.t_s, key, m.v_radar, m.cov, str(m.info.get("refine")))
        return VelocityMeasurement(m.t_s, v, cov, m.source, {**m.info, "pitch": self.pitch()[0],
                                                             "pitch_active": self.active})

    def row_offset_scale(self, key: object = None) -> float:
        """The factor on the refiner's row-offset σ_b for the next answer of trace ``key``: ``σ_p / prior_sigma``
        (≤ 1) once the fit is :attr:`active` (its correction removes the offset σ_b stands for, leaving the fit's
        σ_p), else 1. The fit of the frames before it, like the correction (``SpectralRefiner.refine``)."""
        self._key(key)
        if not self.active:
            return 1.0
        return float(min(1.0, max(self.pitch()[1] / self.settings.prior_sigma, 1e-3)))

    @property
    def z_ref(self) -> float | None:
        """The IMU reference of the radar's ``v_z`` at the last frame (None outside an anchored segment)."""
        return self._z_ref if self.anchored else None

    def _update(self, t_s: float, v: np.ndarray, reason: str) -> None:
        st = self.settings
        t_prev, self.t_s = self.t_s, t_s
        got = self._interval(t_prev, t_s) if t_prev is not None else None
        if t_prev is not None and got is None:
            if self.anchored:
                self.counts["imu_gap"] += 1
            self._end_segment()
            self._rest_clear()
        rest = reason == "at_rest" and got is not None and self._still(got[1], got[2], t_s - t_prev)
        if rest:
            if self.anchored:                      # a new rest: the segment before it is done
                self._end_segment()
            t, acc, gyro = got
            m = t > t_prev
            self._rest_f += acc[m].sum(axis=0)
            self._rest_w += gyro[m].sum(axis=0)
            self._rest_n += int(m.sum())
            self._rest_s += t_s - t_prev
            self._v_b = np.zeros(3)
            self._trim(t_s)
            return
        if not self.anchored and self._rest_s >= st.min_rest_s and self._rest_n > 2 and got is not None:
            # the motion starts after the last at-rest frame: anchor there (s = 0), gravity and gyro bias from the rest
            n = self.noise
            self._g = -self._rest_f / self._rest_n
            self._bg = self._rest_w / self._rest_n
            self._drift_var = max(st.drift_scale ** 2 * (n.acc_noise_density ** 2 / self._rest_s
                                                         + n.acc_bias_random_walk ** 2 * st.drift_horizon_s
                                                         + st.drift_sigma_mps2 ** 2), 1e-12)
            self._t0, self._s, self.anchored = t_prev, 0.0, True
            self.counts["anchored"] += 1
        self._rest_clear()
        if self.anchored and got is not None:
            self._propagate(*got, t_prev, t_s)
            self._z_ref = z_ref = self._s + float(self.R_br[:, 2] @ np.cross(self._w_last, self.p_br))
            if reason == "refined" and np.isfinite(v).all():
                self._add(v, z_ref, t_s - self._t0)
        if np.isfinite(v).all() and reason in ("refined", "at_rest"):
            w = self._w_last if self.anchored and got is not None else np.zeros(3)
            self._v_b = self.R_br @ v - np.cross(w, self.p_br)
        self._trim(t_s)

    def _add(self, v: np.ndarray, z_ref: float, tau: float) -> None:
        st = self.settings
        x = np.array([v[0], tau])
        d = float(v[2] - z_ref)
        p, P = self._posterior()
        n2 = (st.noise_mps * max(1.0, float(np.linalg.norm(v)))) ** 2
        if abs(d - float(x @ p)) > st.gate_sigmas * np.sqrt(n2 + float(x @ P @ x)):
            self.counts["gated"] += 1
            return
        wgt = 1.0 / n2
        self._N += wgt * np.outer(x, x)
        self._bv += wgt * d * x
        self.n_used += 1
        self.vx2 += float(v[0] ** 2)
        self.counts["used"] += 1

    def _trim(self, t_s: float) -> None:
        """Drop buffered samples no later interval needs (keep the one at or before ``t_s``)."""
        t, acc, gyro = self._buf
        lo = max(int(np.searchsorted(t, t_s, side="right")) - 1, 0)
        self._buf = (t[lo:], acc[lo:], gyro[lo:])
