"""Smooth, analytic sensor-rig trajectories for the simulator.

A :class:`Trajectory` is the pose of the *body* (= IMU) frame in the world: position ``p(t)`` and
``R_world_body(t) = Rz(yaw) · Ry(pitch) · Rx(roll)``. Every channel (x, y, z, yaw, pitch, roll) is a sum of
C² (or smoother) primitives with analytic first and second derivatives:

* quintic interpolating B-splines through waypoints planned at a fixed time step, clamped to zero velocity
  and acceleration at the end of the stationary start (so the whole channel is C² across the junction);
* sums of sinusoids multiplied by a quintic smooth-step envelope (handheld sway, vertical bob).

Frames (DESIGN.md): body FLU, world z-up. Angular velocity is returned in the BODY frame:
``ω_body = [φ̇ − ψ̇ sinθ,  θ̇ cosφ + ψ̇ cosθ sinφ,  −θ̇ sinφ + ψ̇ cosθ cosφ]`` for roll φ, pitch θ, yaw ψ.

Kinds (:func:`make_trajectory`): ``forward`` (0.3–1.8 m/s, radar looks along travel), ``lateral`` (radar looks
80–100° off travel: the body moves sideways), ``mixed`` (0.3–1.8 m/s; turns, forward and lateral segments), ``handheld``
(0.6–2.0 m/s, walking with pitch/roll sway and vertical bob; always 3-D), ``fast`` (3–8 m/s). All start with a stationary
period (default 2 s) so an IMU can initialise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from unrio.errors import ConfigError
from unrio.sim.world.layouts import seed_entropy

KINDS = ("forward", "lateral", "mixed", "handheld", "fast")

#: (value, first derivative, second derivative) of one scalar channel at times ``t``
Channel = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


class FreeSpace(Protocol):
    """What a scene must offer for collision-free planning (see :mod:`unrio.sim.world`)."""

    def is_free(self, xy: np.ndarray, clearance_m: float) -> np.ndarray: ...  # (N, 2) → (N,) bool

    def start_pose(self, rng: np.random.Generator, clearance_m: float) -> tuple[float, float, float]: ...


# ---- primitives --------------------------------------------------------------------------------------
def smoothstep5(t: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smooth step 0→1 on [t0, t1] (C², zero 1st/2nd derivative at both ends) and its derivatives."""
    w = max(t1 - t0, 1e-9)
    s = np.clip((t - t0) / w, 0.0, 1.0)
    inside = (t > t0) & (t < t1)
    f = s**3 * (10 - 15 * s + 6 * s**2)
    d1 = np.where(inside, 30 * s**2 * (1 - s) ** 2 / w, 0.0)
    d2 = np.where(inside, 60 * s * (1 - s) * (1 - 2 * s) / w**2, 0.0)
    return f, d1, d2


class _Spline:
    """Quintic interpolating spline through ``(t_k, y_k)``, constant before ``t_k[0]`` (C² junction)."""

    def __init__(self, t_knots: np.ndarray, values: np.ndarray):
        t_knots = np.asarray(t_knots, float)
        values = np.asarray(values, float)
        self.t0, self.t1 = float(t_knots[0]), float(t_knots[-1])
        self.y0 = float(values[0])
        if t_knots.size < 2:
            self.spl: BSpline | None = None
            return
        bc = ([(1, 0.0), (2, 0.0)], [(3, 0.0), (4, 0.0)])
        self.spl = make_interp_spline(t_knots, values, k=5, bc_type=bc)
        self._d1 = self.spl.derivative(1)
        self._d2 = self.spl.derivative(2)

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        if self.spl is None:
            z = np.zeros_like(t)
            return z + self.y0, z, z.copy()
        before = t <= self.t0
        tc = np.clip(t, self.t0, None)
        f = np.where(before, self.y0, self.spl(tc))
        d1 = np.where(before, 0.0, self._d1(tc))
        d2 = np.where(before, 0.0, self._d2(tc))
        return f, d1, d2


@dataclass(frozen=True)
class _Sines:
    """``env(t) · Σ a_i sin(2π f_i t + φ_i)`` with a smooth-step envelope rising on ``[t_on, t_on + rise]``."""

    amp: tuple[float, ...]
    freq_hz: tuple[float, ...]
    phase: tuple[float, ...]
    t_on: float
    rise_s: float = 1.0

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        g = np.zeros_like(t)
        g1 = np.zeros_like(t)
        g2 = np.zeros_like(t)
        for a, f, ph in zip(self.amp, self.freq_hz, self.phase, strict=True):
            w = 2 * np.pi * f
            arg = w * t + ph
            g += a * np.sin(arg)
            g1 += a * w * np.cos(arg)
            g2 -= a * w * w * np.sin(arg)
        e, e1, e2 = smoothstep5(t, self.t_on, self.t_on + self.rise_s)
        return e * g, e1 * g + e * g1, e2 * g + 2 * e1 * g1 + e * g2


def _const(c: float) -> Channel:
    def f(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.zeros_like(np.asarray(t, float))
        return z + c, z, z.copy()
    return f


def _sum(*chs: Channel) -> Channel:
    def f(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        outs = [c(t) for c in chs]
        return tuple(sum(o[i] for o in outs) for i in range(3))  # type: ignore[return-value]
    return f


def euler_zyx_to_matrix(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` as ``(N, 3, 3)``."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty(np.shape(yaw) + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


# ---- the trajectory ----------------------------------------------------------------------------------
@dataclass
class Trajectory:
    """Body (IMU) pose in the world as analytic functions of time ``t`` (s, array ``(N,)``).

    ``position`` (N, 3) m world; ``rotation`` (N, 3, 3) ``R_world_body``; ``velocity``/``acceleration`` (N, 3)
    world; ``angular_velocity`` (N, 3) rad/s in the BODY frame; ``angular_acceleration`` (N, 3) body frame
    (central difference of the analytic rate, h = 1e-4 s). Defined for all t (constant before motion starts).
    """

    kind: str
    duration_s: float
    planar: bool
    x: Channel
    y: Channel
    z: Channel
    yaw: Channel
    pitch: Channel
    roll: Channel
    stationary_s: float = 2.0
    info: dict[str, Any] = field(default_factory=dict)

    def _pos(self, t: np.ndarray, k: int) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        return np.stack([self.x(t)[k], self.y(t)[k], self.z(t)[k]], axis=-1)

    def position(self, t: np.ndarray) -> np.ndarray:
        return self._pos(t, 0)

    def velocity(self, t: np.ndarray) -> np.ndarray:
        return self._pos(t, 1)

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        return self._pos(t, 2)

    def euler(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(yaw, pitch, roll, yaw_dot, pitch_dot, roll_dot)`` (rad, rad/s)."""
        t = np.atleast_1d(np.asarray(t, float))
        y, p, r = self.yaw(t), self.pitch(t), self.roll(t)
        return y[0], p[0], r[0], y[1], p[1], r[1]

    def rotation(self, t: np.ndarray) -> np.ndarray:
        y, p, r, *_ = self.euler(t)
        return euler_zyx_to_matrix(y, p, r)

    def angular_velocity(self, t: np.ndarray) -> np.ndarray:
        _, th, ph, yd, pd, rd = self.euler(t)
        wx = rd - yd * np.sin(th)
        wy = pd * np.cos(ph) + yd * np.cos(th) * np.sin(ph)
        wz = -pd * np.sin(ph) + yd * np.cos(th) * np.cos(ph)
        return np.stack([wx, wy, wz], axis=-1)

    def angular_acceleration(self, t: np.ndarray, h: float = 1e-4) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        return (self.angular_velocity(t + h) - self.angular_velocity(t - h)) / (2 * h)

    def speed(self, t: np.ndarray) -> np.ndarray:
        return np.linalg.norm(self.velocity(t), axis=-1)


# ---- planning ----------------------------------------------------------------------------------------
_SPEED = {"forward": (0.3, 1.8), "lateral": (0.3, 1.2), "mixed": (0.3, 1.8), "handheld": (0.6, 2.0),
          "fast": (3.0, 8.0)}


def _plan(kind: str, rng: np.random.Generator, n: int, dt: float, scene: FreeSpace | None,
          clearance_m: float, speed_scale: float, speed_mps: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints ``(n, 2)`` and planned headings ``(n,)`` at spacing ``dt`` (index 0 = motion start)."""
    lo, hi = _SPEED[kind]
    v_cruise = rng.uniform(lo, hi) * speed_scale
    if speed_mps is not None:  # fixed cruise speed (the draw above still happens: same RNG stream)
        v_cruise = float(speed_mps) * speed_scale
    if scene is None:
        x, y, psi = 0.0, 0.0, rng.uniform(-np.pi, np.pi)
    else:
        x, y, psi = scene.start_pose(rng, clearance_m)
    ramp_s = max(1.0, v_cruise / 2.0)
    pts = [(x, y)]
    heads = [psi]
    v_prev = 0.0
    turn_rate = 0.0
    for k in range(1, n):
        tk = k * dt
        v = v_cruise * float(smoothstep5(np.array([tk]), 0.0, ramp_s)[0][0])
        if kind == "forward" or kind == "fast" or kind == "handheld":
            turn_rate = 0.8 * turn_rate + rng.normal(0, 0.08 if kind != "fast" else 0.03)
        elif kind == "lateral":
            turn_rate = 0.8 * turn_rate + rng.normal(0, 0.06)
        else:  # mixed: occasional deliberate turns
            if rng.random() < 0.12 * dt:
                turn_rate = rng.choice([-1, 1]) * rng.uniform(0.5, 1.0)
            else:
                turn_rate = 0.85 * turn_rate + rng.normal(0, 0.05)
        step = 0.5 * (v + v_prev) * dt
        psi_new = psi + turn_rate * dt
        if scene is not None and step > 1e-6:
            psi_new, ok = _steer(scene, x, y, psi_new, step, clearance_m)
            if not ok:  # boxed in: stop here and turn on the spot
                step, v = 0.0, 0.0
        x, y = x + step * np.cos(0.5 * (psi + psi_new)), y + step * np.sin(0.5 * (psi + psi_new))
        psi = psi_new
        v_prev = v
        pts.append((x, y))
        heads.append(psi)
    return np.asarray(pts), np.unwrap(np.asarray(heads))


def _steer(scene: FreeSpace, x: float, y: float, psi: float, step: float, clearance_m: float
           ) -> tuple[float, bool]:
    """Heading for the next step: among small to large heading changes, the one whose ray stays free
    longest (up to a look-ahead that grows with speed), penalising large changes — keeps the rig centred
    in corridors and turns it early before walls. ``ok = False`` when every direction is blocked."""
    look = max(2.0, 3.0 * step)
    d = np.concatenate([np.linspace(-0.6, 0.6, 13), [-0.9, 0.9, -1.3, 1.3, -1.8, 1.8, -2.4, 2.4, np.pi]])
    frac = np.linspace(0.1, 1.0, 12)
    h = psi + d
    px = x + frac[None, :] * look * np.cos(h)[:, None]
    py = y + frac[None, :] * look * np.sin(h)[:, None]
    free = np.asarray(scene.is_free(np.stack([px.ravel(), py.ravel()], axis=-1), clearance_m)).reshape(px.shape)
    blocked = ~free
    first = np.where(blocked.any(axis=1), np.argmax(blocked, axis=1), frac.size)
    run = np.where(first > 0, frac[np.maximum(first - 1, 0)], 0.0) * look
    run = np.where(first == frac.size, look, run)
    step_ok = run >= min(step, look) * 0.999
    if not step_ok.any():
        return psi + np.pi / 2, False
    score = np.where(step_ok, run - 0.35 * look * np.abs(d), -np.inf)
    return float(h[int(np.argmax(score))]), True


def make_trajectory(kind: str, *, duration_s: float, seed: int, scene: FreeSpace | None = None,
                    planar: bool = True, radar_yaw_rad: float = 0.0, stationary_s: float = 2.0,
                    height_m: float | None = None, clearance_m: float = 0.5, speed_scale: float = 1.0,
                    speed_mps: float | None = None, max_tries: int = 12, vibration_mps: float = 0.0) -> Trajectory:
    """Build a seeded trajectory of ``kind`` (one of :data:`KINDS`).

    ``radar_yaw_rad`` is the radar boresight's yaw in the body frame; body yaw is chosen so that the
    *radar* looks along travel (``forward``/``fast``/``handheld``), 80–100° off travel (``lateral``) or
    alternates (``mixed``). ``scene=None`` is free space (no collision check); with a scene, waypoints
    steer around obstacles keeping ``clearance_m`` and the dense path is verified, retrying on failure.
    ``planar=False`` adds slow height and tilt changes (``handheld`` is always 3-D). The cruise speed is
    drawn from the kind's range (times ``speed_scale``) unless ``speed_mps`` fixes it — e.g. a guaranteed
    path length ``≈ speed_mps · (duration_s − stationary_s)`` in free space. ``vibration_mps`` adds rig
    vibration once moving (:func:`_vibration`: 3–12 Hz, that RMS velocity per horizontal axis, and vertical
    when not planar) — what a cart or a hand adds on top of the planned motion; the IMU sees it too.
    """
    if kind not in KINDS:
        raise ConfigError(f"trajectory kind: expected one of {KINDS}, found {kind!r}")
    if duration_s <= 0:
        raise ConfigError(f"trajectory duration_s: expected > 0, found {duration_s}")
    best: Trajectory | None = None
    for attempt in range(max_tries):
        rng = np.random.default_rng(seed_entropy(seed, 7919, attempt))
        scale = speed_scale * (0.8 ** max(0, attempt - max_tries // 2))
        traj = _build(kind, rng, duration_s, scene, planar, radar_yaw_rad, stationary_s, height_m,
                      clearance_m, scale, speed_mps)
        if vibration_mps > 0:
            traj = _vibration(traj, np.random.default_rng(seed_entropy(seed, 7920, attempt)), vibration_mps)
        if scene is None:
            return traj
        tt = np.arange(0.0, duration_s + 1e-9, 0.05)
        free = scene.is_free(traj.position(tt)[:, :2], 0.6 * clearance_m)
        traj.info["free_fraction"] = float(np.mean(free))
        if bool(np.all(free)):
            traj.info["attempt"] = attempt
            return traj
        if best is None or traj.info["free_fraction"] > best.info["free_fraction"]:
            best = traj
    assert best is not None
    best.info["collision_warning"] = True
    return best


def _vibration(traj: Trajectory, rng: np.random.Generator, rms_mps: float) -> Trajectory:
    """Add rig vibration to the position channels: per axis three sines at 3–12 Hz whose velocities sum to
    ``rms_mps`` RMS, switched on smoothly at the end of the stationary start (millimetre displacements)."""
    a_v = rms_mps / np.sqrt(1.5)  # three sines of velocity amplitude a_v: RMS = a_v·√(3/2)

    def shake() -> _Sines:
        f = rng.uniform(3.0, 12.0, 3)
        return _Sines(tuple(a_v / (2 * np.pi * f)), tuple(f), tuple(rng.uniform(0, 2 * np.pi, 3)), traj.stationary_s)

    upd = {"x": _sum(traj.x, shake()), "y": _sum(traj.y, shake())}
    if not traj.planar:
        upd["z"] = _sum(traj.z, shake())
    out = replace(traj, info=dict(traj.info), **upd)
    out.info["vibration_mps"] = float(rms_mps)
    return out


def _build(kind: str, rng: np.random.Generator, duration_s: float, scene: FreeSpace | None, planar: bool,
           radar_yaw_rad: float, stationary_s: float, height_m: float | None, clearance_m: float,
           speed_scale: float, speed_mps: float | None = None) -> Trajectory:
    t0 = float(stationary_s)
    dt = 0.5 if kind != "fast" else 0.4
    n = max(2, int(np.ceil(max(duration_s - t0, 0.0) / dt)) + 2)
    tk = t0 + dt * np.arange(n)
    pts, heads = _plan(kind, rng, n, dt, scene, clearance_m, speed_scale, speed_mps)
    sx, sy = _Spline(tk, pts[:, 0]), _Spline(tk, pts[:, 1])

    # motion heading from the spline itself (what the body really does), planned heading where ~stopped
    vx, vy = sx(tk)[1], sy(tk)[1]
    sp = np.hypot(vx, vy)
    mh = np.where(sp > 0.05, np.arctan2(vy, vx), heads)
    mh = heads + np.angle(np.exp(1j * (mh - heads)))  # stay on the planned branch
    mh[0] = heads[0]

    # radar look direction relative to travel
    side = rng.choice([-1.0, 1.0])
    if kind == "lateral":
        offset = np.full(n, side * np.deg2rad(rng.uniform(80.0, 100.0)))
        offset += np.deg2rad(rng.normal(0, 3.0, n)).cumsum().clip(-np.deg2rad(8), np.deg2rad(8))
        offset = np.clip(offset, -np.deg2rad(100), np.deg2rad(100))
        offset = np.where(np.abs(offset) < np.deg2rad(80), np.sign(offset) * np.deg2rad(80), offset)
    elif kind == "mixed":
        seg = np.zeros(n)
        mode, k = 0, 0
        while k < n:
            length = int(rng.integers(8, 20))  # 4–10 s per segment
            seg[k:k + length] = mode
            mode = 0 if mode else int(rng.choice([-1, 1]))
            k += length
        # switch between forward and lateral looks smoothly: ramps of ~3.5 s (7 knots) between segments
        ker = np.ones(7) / 7
        smooth = np.convolve(np.pad(seg, (3, 3), mode="edge"), ker, mode="valid")
        smooth[0] = seg[0]
        offset = smooth * np.deg2rad(rng.uniform(80.0, 100.0))
    else:
        offset = np.zeros(n)
    yaw_k = mh + offset - radar_yaw_rad
    yaw = _Spline(tk, yaw_k)

    z0 = height_m if height_m is not None else (1.3 if kind == "handheld" else 0.8)
    chans: dict[str, Channel] = {"z": _const(z0), "pitch": _const(0.0), "roll": _const(0.0)}
    if kind == "handheld":
        f_step = rng.uniform(1.6, 2.0)
        chans["z"] = _sum(_const(z0), _Sines((0.015, 0.003), (f_step, 2 * f_step),
                                             tuple(rng.uniform(0, 2 * np.pi, 2)), t0))
        chans["pitch"] = _Sines((np.deg2rad(2.5), np.deg2rad(1.0), np.deg2rad(1.5)),
                                (f_step, 2 * f_step, rng.uniform(0.1, 0.3)), tuple(rng.uniform(0, 2 * np.pi, 3)), t0)
        chans["roll"] = _Sines((np.deg2rad(3.0), np.deg2rad(1.0)), (f_step / 2, rng.uniform(0.15, 0.4)),
                               tuple(rng.uniform(0, 2 * np.pi, 2)), t0)
        yaw = _sum(yaw, _Sines((np.deg2rad(2.0),), (f_step / 2,), (rng.uniform(0, 2 * np.pi),), t0))
    elif not planar:
        # slow height changes (ramps, stairs-free floors, carried rigs): ±0.1–0.3 m over 5–15 s periods
        chans["z"] = _sum(_const(z0), _Sines((rng.uniform(0.1, 0.3), rng.uniform(0.03, 0.1)),
                                             (rng.uniform(1 / 15, 1 / 5), rng.uniform(0.2, 0.4)),
                                             tuple(rng.uniform(0, 2 * np.pi, 2)), t0, 2.0))
        chans["pitch"] = _Sines((np.deg2rad(3.0),), (rng.uniform(0.05, 0.15),), (rng.uniform(0, 2 * np.pi),), t0, 2.0)
        chans["roll"] = _Sines((np.deg2rad(2.0),), (rng.uniform(0.05, 0.15),), (rng.uniform(0, 2 * np.pi),), t0, 2.0)
    return Trajectory(kind=kind, duration_s=float(duration_s), planar=planar and kind != "handheld",
                      x=sx, y=sy, z=chans["z"], yaw=yaw, pitch=chans["pitch"], roll=chans["roll"],
                      stationary_s=t0, info={"start_xy": pts[0].tolist(), "radar_yaw_rad": radar_yaw_rad})


def constant_velocity_trajectory(v_world, *, start=(0.0, 0.0, 0.8), yaw_rad: float = 0.0,
                                 duration_s: float = 3.0, yaw_rate_rps: float = 0.0) -> Trajectory:
    """Straight-line motion at constant world velocity (and optional constant yaw rate) from ``t = 0``
    with no stationary start — a clean fixture for physics tests (not C² at t = 0; it has no start)."""
    v = np.asarray(v_world, float)
    p0 = np.asarray(start, float)

    def lin(i: int) -> Channel:
        def f(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            t = np.asarray(t, float)
            z = np.zeros_like(t)
            return p0[i] + v[i] * t, z + v[i], z.copy()
        return f

    def yaw(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        z = np.zeros_like(t)
        return yaw_rad + yaw_rate_rps * t, z + yaw_rate_rps, z.copy()

    return Trajectory(kind="constant", duration_s=float(duration_s), planar=bool(v[2] == 0), x=lin(0), y=lin(1),
                      z=lin(2), yaw=yaw, pitch=_const(0.0), roll=_const(0.0), stationary_s=0.0)
