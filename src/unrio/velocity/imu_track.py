"""An IMU-propagated tracked prior for the refined read-outs: aliased frames at 3–4 v_max (issue #12, H10).

The refiner (:mod:`unrio.velocity.refine`) needs a prior in the right Doppler ambiguity interval; the network
prior on fast rides is often one or more intervals ``2·v_max`` off along the boresight, and the last accepted
answer (:class:`unrio.velocity.refine.PriorTrack`, σ grown by ``a_max·Δt``) loses that competition or ages out.
Between radar frames the IMU measures how the velocity changes, so a track that starts right stays in the right
interval. :class:`ImuTrack` is a self-contained linear Kalman filter in the body (IMU) frame, no back end:

* state ``x = [v_b (3), g_b (3)]``: the body's velocity and gravity, both in the body frame (FLU, DESIGN.md);
* propagation with the gyro ``ω`` and the accelerometer's specific force ``f`` (``f = R_wbᵀ (a_w − g_w)``):
  ``v̇_b = f + g_b − ω × v_b``, ``ġ_b = −ω × g_b`` — linear, time-varying; per IMU segment the trapezoidal mean of
  its two samples, ``Φ = I + AΔt + (AΔt)²/2``;
* process noise: the trace's IMU preset (:data:`unrio.constants.IMU_NOISE`, the table behind
  ``unrio.odometry.imu``: accelerometer white noise, the gyro's through ``ω × v`` and ``ω × g``) plus what the
  6-state model leaves out (accelerometer bias, rig vibration, the gravity state absorbing the bias):
  :attr:`ImuTrackSettings.accel_sigma` and :attr:`ImuTrackSettings.gravity_walk`;
* measurement: an accepted refined radar velocity ``v_r = R_rb (v_b + ω × p_br)`` (``T_body_radar = [R_br | p_br]``
  from the trace, as the back ends get it), ``H = [R_rb, 0]``, gated by the innovation's Mahalanobis²;
* gravity is initialised from the accelerometer when the first answer is fused: ``g_b = −f̄·g/|f̄|`` over the last
  IMU interval (the ``|g_b| = 9.81`` constraint fixes its length; at rest ``f̄ = −g_b`` up to the bias), σ
  :attr:`ImuTrackSettings.gravity_sigma_rest` when that answer is "at rest", else
  :attr:`ImuTrackSettings.gravity_sigma_moving` (``f̄`` then carries the linear acceleration);
* **anchoring**: only an "at rest" answer (``v = 0``: no ambiguity) anchors the track's interval. An anchored track
  whose boresight σ is small picks the interval outright (:meth:`unrio.velocity.refine.SpectralRefiner.refine`,
  ``track_source="imu-anchored"``); an unanchored one competes as the last-answer track does;
* **a wrong lock must not stay wrong**: answers whose innovation fails the gate are not fused and counted; after
  :attr:`ImuTrackSettings.reset_after` such answers in a row the velocity is reset onto the answer (gravity kept)
  and the track is unanchored until the next rest (a reset never anchors). **A wrong reset must not stay either**
  (:attr:`ImuTrackSettings.undo_reset`): the velocity before the reset is kept as a second hypothesis (an offset from
  the track's, turned with the body) until ``reset_after`` answers have fused on the new one; an answer the new track
  refuses and the old one would fuse undoes the reset. A walker that pulls a few frames' fit in a row gets the track
  reset onto it, and the static world's next answer is right where the track was. Optionally
  (:attr:`ImuTrackSettings.reset_needs_agreement`, off) only refused answers that agree with each other make the run.
  The refiner lets the network prior's own
  interval win against an anchored track only when it is the faster one and has clearly more spectral support
  (``RefineSettings.track_challenge_ratio``): an at-rest anchor can only make too-slow locks, and such an answer is
  exactly what fails this gate;
* bad input — non-increasing IMU samples, time going backwards, IMU missing, with a gap over
  :attr:`ImuTrackSettings.max_gap_s` or an interval never fed (:meth:`ImuTrack.feed`) — resets the track, counted in
  :attr:`ImuTrack.counts` (a non-finite sample is dropped, counted); never a silent wrong prior. After such a reset
  an at-rest answer anchors only if the IMU also says stationary (:attr:`ImuTrackSettings.rest_gyro_rps`).

Deterministic, numpy only, a few hundred µs per frame (6×6 matrices per IMU sample).
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass

import numpy as np

from unrio.constants import GRAVITY_MPS2, IMU_NOISE, ImuNoiseDensities
from unrio.errors import ConfigError
from unrio.geometry import skew
from unrio.types import ImuSamples

log = logging.getLogger(__name__)

#: the accelerometer samples (of those given to :meth:`ImuTrack.prior`) averaged for the gravity init: the last 0.25 s
GRAVITY_WINDOW_S = 0.25
#: the newest share of the gravity window whose accelerometer mean the onset guard compares with the older rest's
#: (:attr:`ImuTrack.settled`): the last 62.5 ms
ONSET_FRACTION = 0.25


@dataclass(frozen=True)
class ImuTrackSettings:
    """Settings of :class:`ImuTrack` (measured on the held-out val split, benchmarks/RESULTS_refine.md H10)."""

    #: unmodelled acceleration, white (m/s²/√Hz) on top of the preset's: the accelerometer bias the 6 states do not
    #: carry (the simulator draws ≈ 0.05 m/s²) and rig vibration
    accel_sigma: float = 0.1
    #: random walk of g_b (m/s²/√s): lets the gravity state absorb the accelerometer bias and a slow tilt error
    gravity_walk: float = 0.05
    gravity_sigma_rest: float = 0.2      #: σ per axis of the initial g_b from an at-rest interval (m/s²)
    gravity_sigma_moving: float = 2.0    #: … from a moving one (f̄ carries the linear acceleration)
    gate_chi2: float = 16.0              #: innovation Mahalanobis² (3 dof) above → the answer is not fused, counted
    reset_after: int = 3                 #: gated answers in a row → velocity reset onto the answer (unanchored)
    #: count only gated answers that agree with the one before in the run: their innovations ``y = v − v_track`` differ
    #: by a Mahalanobis² within ``gate_chi2`` under the two answers' Σ plus the track's growth between them. A track in
    #: the wrong interval sees one steady offset; a walker pulling some frames' fit, offsets that jump from frame to
    #: frame (held-out test indoor-dynamic-001: 29 resets in 600 frames, wrong answers then fused at σ 0.01 m/s and
    #: right ones refused). Off by default: a wrong track among scattered answers then waits for three that agree
    #: (val2 indoor-dynamic-007: 2.3 s, APE 1.28×; H28, benchmarks/RESULTS_refine.md)
    reset_needs_agreement: bool = False
    #: after a reset, an answer the new track refuses but the velocity before the reset would have fused undoes the
    #: reset (counted ``reset_undone``), until ``reset_after`` answers have fused on the new track. A walker's run of
    #: frames ends with the static world back, right where the track was (H28). False: a reset is final
    undo_reset: bool = True
    #: an undo also fuses the answer that triggered it (False: the old velocity comes back as it was; that answer
    #: passed the old hypothesis' gate but can still be well off it, e.g. 0.2 m/s on test2 indoor-dynamic-003)
    undo_fuses_answer: bool = True
    max_gap_s: float = 0.1               #: IMU samples further apart (or missing at either end) → reset (imu_gap)
    #: a re-initialisation after a reset anchors only when the IMU also says stationary over the gravity window:
    #: |mean gyro| below this (rad/s; 3°/s, a turn or a swaying rig is more) …
    rest_gyro_rps: float = 0.05
    #: … and every accelerometer axis' standard deviation below ``hypot(this, 3·σ_white)`` (m/s²; σ_white the preset's
    #: density times √rate): the simulator's rig vibration once moving is ≈ 1.8 m/s² RMS (0.04 m/s at 3–12 Hz)
    rest_accel_spread_mps2: float = 0.3
    #: onset guard of :attr:`ImuTrack.settled`: the newest :data:`ONSET_FRACTION` of the gravity window's accelerometer
    #: mean differs from the older samples' by less than ``max(this, 4·σ_diff)`` (m/s², norm; σ_diff the preset's
    #: white noise of that difference). A ramp into motion keeps the axes' spread under ``rest_accel_spread_mps2`` for
    #: its first frames (H25b: 12 first frames of motion in 48 val traces passed :attr:`ImuTrack.still`), while the
    #: newest samples' mean already leaves the older ones'
    onset_accel_mps2: float = 0.05
    #: … and, once the track has a state, the body's linear acceleration over the gravity window ``|f̄ + g_b|`` below
    #: ``max(this, 3·σ_g)`` (m/s²; σ_g the largest std of the track's g_b): a constant-acceleration onset keeps the
    #: window's spread and mean steady, only gravity tells it from rest (H26c, wait2-val-001 at 0.4–0.5 m/s²)
    rest_linear_accel_mps2: float = 0.1

    def __post_init__(self) -> None:
        for name in ("accel_sigma", "gravity_walk", "gravity_sigma_rest", "gravity_sigma_moving", "gate_chi2",
                     "max_gap_s", "rest_gyro_rps", "rest_accel_spread_mps2", "onset_accel_mps2",
                     "rest_linear_accel_mps2"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"ImuTrackSettings: field '{name}': expected > 0, found {getattr(self, name)}")
        if self.reset_after < 1:
            raise ConfigError(f"ImuTrackSettings: field 'reset_after': expected ≥ 1, found {self.reset_after}")


def _empty() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))


def imu_arrays(imu: ImuSamples, counts: Counter) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(t, acc, gyro)`` of ``imu`` as float64, non-finite samples dropped (counted ``imu_dropped`` in ``counts``); None
    when ``acc`` / ``gyro`` are not ``(n, 3)`` (the caller says what that means for it). The IMU intake of
    :class:`ImuTrack` and :class:`~unrio.velocity.pitch_calib.PitchCalibration`."""
    t = np.asarray(imu.t_s, dtype=np.float64).reshape(-1)
    acc = np.asarray(imu.acc, dtype=np.float64)
    gyro = np.asarray(imu.gyro, dtype=np.float64)
    if acc.shape != (len(t), 3) or gyro.shape != (len(t), 3):
        return None
    ok = np.isfinite(t) & np.isfinite(acc).all(axis=1) & np.isfinite(gyro).all(axis=1)
    if not ok.all():
        counts["imu_dropped"] += int((~ok).sum())
        t, acc, gyro = t[ok], acc[ok], gyro[ok]
    return t, acc, gyro


def imu_still(acc: np.ndarray, gyro: np.ndarray, rate_hz: float, noise: ImuNoiseDensities, gyro_rps: float,
              accel_spread_mps2: float) -> bool:
    """Whether IMU samples say stationary: more than 2 samples, ``|mean gyro| < gyro_rps`` and every accelerometer axis'
    standard deviation below ``hypot(accel_spread_mps2, 3·σ_white)`` (σ_white the preset's white noise at
    ``rate_hz``). The at-rest test of :class:`ImuTrack` and :class:`~unrio.velocity.pitch_calib.PitchCalibration`."""
    white = 3.0 * noise.acc_noise_density * np.sqrt(rate_hz)
    return bool(len(acc) > 2 and np.linalg.norm(gyro.mean(axis=0)) < gyro_rps
                and acc.std(axis=0).max() < np.hypot(accel_spread_mps2, white))


def imu_onset(t: np.ndarray, acc: np.ndarray, rate_hz: float, noise: ImuNoiseDensities, accel_mps2: float) -> bool:
    """Whether the accelerometer's mean over the newest :data:`ONSET_FRACTION` of the span of ``t`` differs from the
    older samples' mean by at least ``max(accel_mps2, 4·σ_diff)`` (norm; ``σ_diff = σ_white·√(1/n_new + 1/n_old)``,
    σ_white the preset's white noise at ``rate_hz``): a ramp into motion; False with fewer than 2 samples each side."""
    cut = t[-1] - ONSET_FRACTION * (t[-1] - t[0])
    new = t > cut
    n_new, n_old = int(new.sum()), int((~new).sum())
    if n_new < 2 or n_old < 2:
        return False
    white = noise.acc_noise_density * np.sqrt(rate_hz)
    tau = max(accel_mps2, 4.0 * white * np.sqrt(1.0 / n_new + 1.0 / n_old))
    return bool(np.linalg.norm(acc[new].mean(axis=0) - acc[~new].mean(axis=0)) >= tau)


def imu_noise(preset: str | ImuNoiseDensities) -> ImuNoiseDensities:
    """The noise densities of ``preset`` (a name of :data:`unrio.constants.IMU_NOISE`, or densities)."""
    if isinstance(preset, ImuNoiseDensities):
        return preset
    try:
        return IMU_NOISE[str(preset)]
    except KeyError:
        raise ConfigError(f"ImuTrack: field 'imu_preset': expected one of {sorted(IMU_NOISE)}, found {preset!r}"
                          ) from None


class ImuTrack:
    """The IMU-propagated velocity of one trace as a prior for the next radar frame (see the module docstring).

    Same calls as :class:`unrio.velocity.refine.PriorTrack`: :meth:`prior` (propagate to ``t_s`` with the IMU
    samples since the last call; the predicted radar-frame ``(v, Σ)`` or None) and :meth:`accept` (fuse an
    accepted answer). :attr:`anchored` says whether the track's interval is anchored by an at-rest answer.
    ``T_body_radar (4, 4)``: the radar's pose in the body frame (the trace's); ``imu_preset``: the trace's IMU noise
    preset. One instance per front end and trace.
    """

    def __init__(self, T_body_radar: np.ndarray | None = None, imu_preset: str | ImuNoiseDensities = "mti3",
                 settings: ImuTrackSettings | None = None) -> None:
        self.settings = settings or ImuTrackSettings()
        self.bind(np.eye(4) if T_body_radar is None else T_body_radar, "mti3" if imu_preset is None else imu_preset)
        self.key: object = None
        self.counts: Counter[str] = Counter()
        self._reinit = False                   # a reset within this trace: the next init anchors only if still
        self._clear()

    def bind(self, T_body_radar: np.ndarray, imu_preset: str | ImuNoiseDensities | None = None) -> None:
        """Use the extrinsic (and IMU noise preset) of the next trace; the state resets at its first :meth:`prior`
        (``trace_change``)."""
        T = np.asarray(T_body_radar, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():  # a bad extrinsic is refused, never a silent wrong prior
            raise ConfigError(f"ImuTrack: field 'T_body_radar': expected a finite (4, 4) transform, found shape "
                              f"{T.shape}")
        self.R_br, self.p_br = T[:3, :3].copy(), T[:3, 3].copy()
        if imu_preset is not None:
            self.noise = imu_noise(imu_preset)

    @property
    def still(self) -> bool:
        """Whether the IMU said stationary over the last :data:`GRAVITY_WINDOW_S` before the time of the last
        :meth:`prior` (:func:`imu_still` with :attr:`ImuTrackSettings.rest_gyro_rps` and
        :attr:`ImuTrackSettings.rest_accel_spread_mps2`; False before any IMU sample)."""
        return bool(self._still)

    @property
    def settled(self) -> bool:
        """:attr:`still`, and no motion onset at the window's end: the accelerometer mean over its newest
        :data:`ONSET_FRACTION` within ``max(onset_accel_mps2, 4·σ_diff)`` of the older samples', and, once the track
        has a state, the linear acceleration ``|f̄ + g_b|`` over the window within ``max(rest_linear_accel_mps2,
        3·σ_g)`` (the refiner's stillness cue, ``refine(imu_still=…)``; False before any IMU sample)."""
        return bool(self._settled)

    @property
    def source(self) -> str:
        """``track_source`` of :meth:`unrio.velocity.refine.SpectralRefiner.refine` for this track's last prior."""
        return "imu-anchored" if self.anchored else "imu"

    # ---- state -----------------------------------------------------------------------------------------
    def _clear(self, keep_buffer: bool = False) -> None:
        self.t_s: float | None = None          # time the state (or the IMU pointer) is at
        self.x: np.ndarray | None = None       # [v_b, g_b] once the first answer is fused
        self.P: np.ndarray | None = None
        self.anchored = False
        self.misses = 0
        self._gated: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None   # last gated (y, Σ, P_track) of the run
        #: after a reset, the velocity before it as the offset from the track's (body frame; it turns with the body
        #: like the track's: same gravity, linear propagation), its anchoring, and the answers still to fuse on the new
        #: velocity before the reset is final
        self._undo_dv: np.ndarray | None = None
        self._undo_anchored = False
        self._undo_left = 0
        self._w = np.zeros(3)                  # gyro at t_s (the lever-arm term)
        self._f_sum, self._f_n = np.zeros(3), 0  # accelerometer mean of the last interval (gravity init)
        self._still = False                    # the IMU over the gravity window says stationary
        self._settled = False                  # … and its newest samples do not say motion onset
        self._bad: str | None = None           # why the fed IMU cannot be used (bad_imu), reset at the next prior
        self._hole = False                     # the fed IMU does not reach back to the track's time (imu_gap)
        if not keep_buffer:
            #: the IMU samples fed (:meth:`feed`) and not yet consumed, with the last GRAVITY_WINDOW_S kept
            self._buf = _empty()

    def reset(self, reason: str | None = None) -> None:
        """Forget the track (``reason`` counted when given; the next answer re-initialises it, anchoring only if the
        IMU also says stationary). The IMU samples fed since are kept for the next interval."""
        if reason is not None:
            self.counts[reason] += 1
            if self.x is not None:
                log.debug("ImuTrack: reset (%s) at t = %s s", reason, self.t_s)
            if reason != "trace_change":
                self._reinit = True
        self._clear(keep_buffer=reason != "trace_change")

    def _radar(self, x: np.ndarray, P: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(v_r, Σ_r)`` of state ``(x, P)`` with gyro ``w``: ``R_rb (v_b + ω × p_br)``, ``R_rb P_vv R_rbᵀ``."""
        R_rb = self.R_br.T
        v = R_rb @ (x[:3] + np.cross(w, self.p_br))
        c = R_rb @ P[:3, :3] @ R_rb.T
        return v, 0.5 * (c + c.T)

    # ---- propagation -----------------------------------------------------------------------------------
    def _key(self, key: object) -> None:
        if key != self.key:
            self.reset("trace_change" if self.key is not None else None)
            self._clear()
            self._reinit = False
            self.key = key

    def feed(self, t_s: float, key: object = None, imu: ImuSamples | None = None) -> None:
        """Buffer ``imu`` (the IMU samples of the frame at ``t_s`` of trace ``key``) for the next :meth:`prior`.

        The front end calls this first, before anything can refuse the frame (the input gate, a WLS error), so a
        refused frame's interval still reaches the track (H11 finding 2). Samples at or before the last one buffered
        are skipped (the runner's tiled intervals share their end sample; a whole trace's IMU works too); a
        non-finite sample is dropped (counted ``imu_dropped``); samples not increasing or of the wrong shape are
        ``bad_imu``, and samples that start after the track's time with nothing buffered to bridge it are
        ``imu_gap`` — both reset at the next :meth:`prior`."""
        self._key(key)
        t_s = float(t_s)
        if np.isfinite(t_s) and self.t_s is not None and t_s < self.t_s:
            self.reset("time_backwards")
        if imu is None or len(imu) == 0:
            return
        arr = imu_arrays(imu, self.counts)
        if arr is None:
            self._bad = "bad_imu"
            return
        t, acc, gyro = arr
        if len(t) == 0:
            return
        if len(t) > 1 and not (np.diff(t) > 0).all():
            self._bad = "bad_imu"
            return
        bt, ba, bw = self._buf
        if len(bt) and t[0] > bt[-1] and self.t_s is not None and t[0] > self.t_s:
            self._hole = True                   # an interval never fed (a frame skipped by the caller)
            bt, ba, bw = _empty()
        new = t > bt[-1] if len(bt) else np.ones(len(t), bool)
        self._buf = (np.concatenate([bt, t[new]]), np.concatenate([ba, acc[new]]), np.concatenate([bw, gyro[new]]))

    def _check_imu(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | str:
        """The buffered samples on ``(self.t_s, t_s]`` with the one at or before ``self.t_s`` (``t, acc, gyro``), or
        why they cannot be used."""
        if self._bad is not None:
            return self._bad
        t, acc, gyro = self._buf
        if len(t) == 0:
            return "no_imu"
        if self._hole:
            return "imu_gap"
        t0 = t_s if self.t_s is None else self.t_s
        if self.t_s is not None and t[0] > t0:  # the samples start after the track's time: that time is missing
            return "imu_gap"
        lo = max(int(np.searchsorted(t, t0, side="right")) - 1, 0)
        hi = int(np.searchsorted(t, t_s, side="right"))
        t, acc, gyro = t[lo:hi], acc[lo:hi], gyro[lo:hi]
        gap = self.settings.max_gap_s
        if len(t) == 0 or t[0] - t0 > gap or t_s - t[-1] > gap or (len(t) > 1 and np.diff(t).max() > gap):
            return "imu_gap"
        return t, acc, gyro

    def _consume(self, t_s: float) -> None:
        """Drop buffered samples no later interval needs: keep the last GRAVITY_WINDOW_S and the one at or before
        ``t_s``."""
        t, acc, gyro = self._buf
        if len(t) == 0:
            return
        lo = min(int(np.searchsorted(t, t_s - GRAVITY_WINDOW_S, side="right")),
                 max(int(np.searchsorted(t, t_s, side="right")) - 1, 0))
        self._buf = (t[lo:], acc[lo:], gyro[lo:])

    def _window(self, t_s: float) -> None:
        """The accelerometer mean over the last GRAVITY_WINDOW_S (the gravity init) and whether the IMU says
        stationary there (:attr:`ImuTrackSettings.rest_gyro_rps`, :attr:`ImuTrackSettings.rest_accel_spread_mps2`)."""
        t, acc, gyro = self._buf
        win = (t > t_s - GRAVITY_WINDOW_S) & (t <= t_s)
        if not win.any():
            return
        a, w = acc[win], gyro[win]
        self._f_sum, self._f_n = a.sum(axis=0), int(win.sum())
        st = self.settings
        rate = (len(a) - 1) / max(float(t[win][-1] - t[win][0]), 1e-9) if len(a) > 1 else 0.0
        self._still = imu_still(a, w, rate, self.noise, st.rest_gyro_rps, st.rest_accel_spread_mps2)
        self._settled = self._still and not imu_onset(t[win], a, rate, self.noise, st.onset_accel_mps2)

    def _accelerating(self) -> bool:
        """The body's linear acceleration over the gravity window, ``|f̄ + g_b|`` (f̄ its accelerometer mean), at or
        above ``max(rest_linear_accel_mps2, 3·σ_g)`` (σ_g the largest std of the track's g_b)."""
        sigma_g = float(np.sqrt(np.linalg.eigvalsh(self.P[3:, 3:]).max()))
        lin = float(np.linalg.norm(self._f_sum / self._f_n + self.x[3:]))
        return not lin < max(self.settings.rest_linear_accel_mps2, 3.0 * sigma_g)   # NaN: accelerating

    def _propagate(self, t0: float, t1: float, t: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> None:
        """``x, P`` from ``t0`` to ``t1`` over the samples ``t`` (the first at or before ``t0``)."""
        n = self.noise
        st = self.settings
        x, P = self.x, self.P
        I3 = np.eye(3)
        # segment boundaries: t0, the samples inside (t0, t1), t1; each segment takes the mean of its end samples
        knots = np.concatenate([[t0], t[(t > t0) & (t < t1)], [t1]])

        def at(tq: float) -> tuple[np.ndarray, np.ndarray]:
            j = int(np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 1))
            if j + 1 < len(t) and t[j + 1] > t[j]:
                a = (tq - t[j]) / (t[j + 1] - t[j])
                a = float(np.clip(a, 0.0, 1.0))
                return (1 - a) * acc[j] + a * acc[j + 1], (1 - a) * gyro[j] + a * gyro[j + 1]
            return acc[j], gyro[j]

        fa, wa = at(knots[0])
        for k in range(len(knots) - 1):
            dt = float(knots[k + 1] - knots[k])
            fb, wb = at(knots[k + 1])
            if dt <= 0:
                fa, wa = fb, wb
                continue
            f, w = 0.5 * (fa + fb), 0.5 * (wa + wb)
            W = skew(w)
            A = np.zeros((6, 6))
            A[:3, :3], A[:3, 3:], A[3:, 3:] = -W, I3, -W
            Ad = A * dt
            Phi = np.eye(6) + Ad + 0.5 * Ad @ Ad
            u = np.concatenate([f * dt - 0.5 * dt * dt * (W @ f), np.zeros(3)])
            x = Phi @ x + u
            if self._undo_dv is not None:              # the difference of two velocities with one gravity: Φ_vv δ
                self._undo_dv = Phi[:3, :3] @ self._undo_dv
            sv = float(np.linalg.norm(x[:3]))
            q_v = n.acc_noise_density ** 2 + st.accel_sigma ** 2 + (n.gyro_noise_density * sv) ** 2
            q_g = st.gravity_walk ** 2 + (n.gyro_noise_density * GRAVITY_MPS2) ** 2
            P = Phi @ P @ Phi.T + np.diag([q_v] * 3 + [q_g] * 3) * dt
            fa, wa = fb, wb
        self.x, self.P = x, 0.5 * (P + P.T)
        self._w = wa

    def prior(self, t_s: float, key: object = None, imu: ImuSamples | None = None
              ) -> tuple[np.ndarray, np.ndarray] | None:
        """Propagate to ``t_s`` of trace ``key`` with the IMU fed (:meth:`feed`) and ``imu`` (fed here: the samples
        since the last call; samples already buffered are skipped, so the runner's tiled intervals and a whole
        trace's IMU both work) and return the predicted radar-frame ``(v (3,) m/s, cov (3, 3) (m/s)²)``, or None: no
        answer fused yet, a new trace, or a reset (counted: ``time_backwards``, ``bad_imu``, ``no_imu``, ``imu_gap``,
        ``bad_time``)."""
        t_s = float(t_s)
        self._key(key)
        if not np.isfinite(t_s):
            self.reset("bad_time")
            return None
        self.feed(t_s, key, imu)
        got = self._check_imu(t_s)
        if isinstance(got, str):
            if self.x is not None or got == "bad_imu":
                self.reset(got)
            self._bad, self._hole = None, False
            if got == "bad_imu":
                self._buf = _empty()
            self._window(t_s)
            self._consume(t_s)
            self.t_s = None
            return None
        t, acc, gyro = got
        self._window(t_s)
        if self.x is not None and self.t_s is not None:
            self._propagate(self.t_s, t_s, t, acc, gyro)
        else:
            self._w = gyro[-1]
        if self._settled and self.x is not None and self._f_n:
            self._settled = not self._accelerating()
        self._consume(t_s)
        self.t_s = t_s
        if self.x is None:
            return None
        self.counts["used"] += 1
        return self._radar(self.x, self.P, self._w)

    # ---- measurement -----------------------------------------------------------------------------------
    def _init(self, v_r: np.ndarray, cov_r: np.ndarray, at_rest: bool, keep_gravity: bool) -> None:
        """Velocity from the answer ``v_r``; gravity from the interval's accelerometer mean unless kept."""
        st = self.settings
        v_b = self.R_br @ v_r - np.cross(self._w, self.p_br)
        P = np.zeros((6, 6))
        P[:3, :3] = self.R_br @ cov_r @ self.R_br.T
        if keep_gravity and self.x is not None:
            g, P[3:, 3:] = self.x[3:].copy(), self.P[3:, 3:]
        else:
            f = self._f_sum / max(self._f_n, 1)
            nf = float(np.linalg.norm(f))
            if not nf > 0.5 * GRAVITY_MPS2:    # no usable accelerometer mean: level gravity, counted
                self.counts["gravity_level_fallback"] += 1
                g = np.array([0.0, 0.0, -GRAVITY_MPS2])
            elif at_rest:                       # at rest f̄ = −g_b − bias: −f̄ cancels the bias (no drift at rest)
                g = -f
            else:                               # moving: f̄ carries the acceleration, only its direction is used
                g = -f * GRAVITY_MPS2 / nf
            s = st.gravity_sigma_rest if at_rest else st.gravity_sigma_moving
            P[3:, 3:] = s ** 2 * np.eye(3)
        self.x, self.P = np.concatenate([v_b, g]), 0.5 * (P + P.T)
        self.anchored, self.misses, self._gated, self._undo_dv = bool(at_rest), 0, None, None

    def accept(self, t_s: float, v: np.ndarray, cov: np.ndarray, key: object = None, at_rest: bool = False) -> None:
        """Fuse an accepted answer ``v (3,)`` (radar frame) with ``cov (3, 3)`` at ``t_s`` (the time :meth:`prior`
        last propagated to; the trace ``key`` must be its). ``at_rest``: the refiner's at-rest answer, which
        anchors the interval. An answer the innovation gate refuses is counted (``gated``); ``reset_after`` in a row
        reset the velocity onto it (``reset_disagreement``)."""
        self._key(key)
        v = np.asarray(v, dtype=np.float64).reshape(3)
        cov = np.asarray(cov, dtype=np.float64).reshape(3, 3)
        if not (np.isfinite(v).all() and np.isfinite(cov).all()) or self.t_s is None or float(t_s) != self.t_s:
            self.counts["not_fused"] += 1       # no IMU up to this time (prior() not called or reset): not used
            return
        if self.x is None:
            # after a reset within the trace (bad input: imu_gap, bad_imu, time_backwards) an at-rest answer anchors
            # only if the IMU also says stationary: at a whole number of intervals a moving frame looks at rest
            # (held-out test outdoor-fast-001 at 7.05 m/s) and no moving track is left to overrule it (H11 finding 5)
            if at_rest and self._reinit and not self._still:
                self.counts["anchor_refused"] += 1
                at_rest = False
            self._init(v, cov, at_rest, keep_gravity=False)
            self.counts["initialised"] += 1
            return
        pv, pc = self._radar(self.x, self.P, self._w)
        H = np.zeros((3, 6))
        H[:, :3] = self.R_br.T
        S = pc + cov
        y = v - pv
        try:
            m2 = float(y @ np.linalg.solve(S, y))
            K = np.linalg.solve(S, H @ self.P).T                 # P Hᵀ S⁻¹ (S symmetric)
        except np.linalg.LinAlgError:
            self.counts["ill_conditioned"] += 1
            return
        if not m2 <= self.settings.gate_chi2 and self._undo_dv is not None:
            d_r = self.R_br.T @ self._undo_dv                      # the hypothesis before the last reset
            m2_alt = float((y - d_r) @ np.linalg.solve(S, y - d_r))
            if m2_alt <= self.settings.gate_chi2:                  # it agrees: undo the reset, fuse the answer there
                self.x = np.concatenate([self.x[:3] + self._undo_dv, self.x[3:]])
                self.anchored, self._undo_dv, self.misses, self._gated = self._undo_anchored, None, 0, None
                self.counts["reset_undone"] += 1
                if not self.settings.undo_fuses_answer:
                    return
                y, m2 = y - d_r, m2_alt
        if not m2 <= self.settings.gate_chi2:
            self.counts["gated"] += 1
            if not self.settings.reset_needs_agreement or self._agrees(y, cov, pc):
                self.misses += 1
            else:
                if self.misses:
                    self.counts["gated_run_restarted"] += 1
                self.misses = 1
            self._gated = (y, cov, pc)
            if self.misses >= self.settings.reset_after:
                self.counts["reset_disagreement"] += 1
                # never anchored by the reset: at-rest answers that disagree with a moving track are what a whole
                # number of intervals looks like (held-out test outdoor-fast-001 at 7.05 m/s)
                v_old, anchored = self.x[:3].copy(), self.anchored
                self._init(v, cov, False, keep_gravity=True)
                if self.settings.undo_reset:
                    self._undo_dv, self._undo_anchored = v_old - self.x[:3], anchored
                    self._undo_left = self.settings.reset_after
            return
        self.x = self.x + K @ y
        IKH = np.eye(6) - K @ H
        P = IKH @ self.P @ IKH.T + K @ cov @ K.T                   # Joseph form: stays PSD
        self.P = 0.5 * (P + P.T)
        self.misses, self._gated = 0, None
        self.anchored = self.anchored or bool(at_rest)
        self.counts["fused"] += 1
        if self._undo_dv is not None:
            self._undo_left -= 1
            if self._undo_left <= 0:                               # the reset is confirmed: forget the old velocity
                self._undo_dv = None

    def _agrees(self, y: np.ndarray, cov: np.ndarray, pc: np.ndarray) -> bool:
        """Whether a gated answer's innovation ``y`` (answer Σ ``cov``, track Σ ``pc``, radar frame) agrees with the
        run's last gated one: ``d = y − y₀``, Mahalanobis² ≤ ``gate_chi2`` under ``Σ + Σ₀ + Q``, ``Q`` the track's growth
        between them (``pc − pc₀``, no answer fused in between; negative eigenvalues clipped). False with no run."""
        if self._gated is None:
            return False
        y0, c0, p0 = self._gated
        q = 0.5 * ((pc - p0) + (pc - p0).T)
        w, U = np.linalg.eigh(q)
        d = y - y0
        try:
            m2 = float(d @ np.linalg.solve(cov + c0 + (U * np.clip(w, 0.0, None)) @ U.T, d))
        except np.linalg.LinAlgError:
            return False
        return m2 <= self.settings.gate_chi2
