"""Dynamic objects: :class:`Pedestrian` (oscillating walk along a segment; body cylinder for occlusion and
depth; torso, head, arm and leg scatterers with pendulum limb swing → micro-Doppler) and :class:`MovingCar`
(constant-velocity box with rigid scatterers). Their returns violate the static-world Doppler relation."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from unrio.sim.world.geometry import Primitives
from unrio.sim.world.scatterers import MATERIALS, Scatterers, box_scatterers, corner_scatterers


@dataclass
class Pedestrian:
    """A person walking back and forth along a segment: ground point ``c + d · L · sin(ω t + φ)``.

    Body cylinder (radius 0.22 m, ``height``) for occlusion and depth; scatterers on torso, head, two arms and
    two legs. Limbs swing as pendulums at the gait frequency with an amplitude ∝ walking speed (micro-Doppler).
    """

    center: np.ndarray
    direction: np.ndarray
    half_length_m: float
    peak_speed_mps: float
    phase: float
    gait_hz: float = 0.95
    height_m: float = 1.75
    radius_m: float = 0.22
    local: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # body-frame anchor points
    limb: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))  # 0 torso, 1/2 legs, 3/4 arms
    limb_len: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rcs_m2: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @staticmethod
    def make(rng: np.random.Generator, center, direction, half_length_m: float, speed: float) -> Pedestrian:
        d = np.asarray(direction, float)
        d = np.array([d[0], d[1], 0.0]) / np.linalg.norm(d[:2])
        h = rng.uniform(1.6, 1.9)
        pts, limb, ll = [], [], []
        for _ in range(14):  # torso surface (front/back/sides)
            a = rng.uniform(0, 2 * np.pi)
            pts.append((0.2 * np.cos(a), 0.18 * np.sin(a), rng.uniform(0.55 * h, 0.8 * h)))
            limb.append(0)
            ll.append(0.0)
        for _ in range(3):
            pts.append((rng.normal(0, 0.05), rng.normal(0, 0.05), rng.uniform(0.88 * h, 0.97 * h)))
            limb.append(0)
            ll.append(0.0)
        for side, lid_leg, lid_arm in ((1, 1, 3), (-1, 2, 4)):
            for frac in (0.25, 0.5, 0.75, 0.95):
                pts.append((0.0, side * 0.1, 0.52 * h))  # hip anchor
                limb.append(lid_leg)
                ll.append(frac * 0.5 * h)
            for frac in (0.4, 0.8, 1.0):
                pts.append((0.0, side * 0.22, 0.82 * h))  # shoulder anchor
                limb.append(lid_arm)
                ll.append(frac * 0.36 * h)
        n = len(pts)
        rcs = 10 ** (rng.normal(MATERIALS["person"][1], MATERIALS["person"][2], n) / 10)
        return Pedestrian(center=np.asarray(center, float), direction=d, half_length_m=half_length_m,
                          peak_speed_mps=speed, phase=rng.uniform(0, 2 * np.pi), gait_hz=rng.uniform(0.85, 1.05),
                          height_m=h, local=np.asarray(pts), limb=np.asarray(limb, np.int8),
                          limb_len=np.asarray(ll), rcs_m2=rcs)

    @property
    def omega(self) -> float:
        return self.peak_speed_mps / self.half_length_m

    def ground(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ground point ``(K,3)`` and velocity ``(K,3)`` at times ``t (K,)``."""
        t = np.atleast_1d(np.asarray(t, float))
        arg = self.omega * t + self.phase
        p = self.center[None] + self.direction[None] * (self.half_length_m * np.sin(arg))[:, None]
        v = self.direction[None] * (self.half_length_m * self.omega * np.cos(arg))[:, None]
        return p, v

    def scatterer_positions(self, t: np.ndarray) -> np.ndarray:
        """World positions ``(K, n, 3)`` of the body scatterers at times ``t (K,)``."""
        t = np.atleast_1d(np.asarray(t, float))
        g, v = self.ground(t)
        speed_frac = np.abs(np.cos(self.omega * t + self.phase))  # limbs swing less near turn-around
        fwd = self.direction
        left = np.array([-fwd[1], fwd[0], 0.0])
        amp = np.deg2rad(np.where(self.limb <= 2, 25.0, 30.0))
        sign = np.where((self.limb == 1) | (self.limb == 4), 1.0, -1.0)
        alpha = (sign[None] * amp[None] * speed_frac[:, None]
                 * np.sin(2 * np.pi * self.gait_hz * t[:, None] + 0.0))  # (K, n)
        loc = np.broadcast_to(self.local, (t.size,) + self.local.shape).copy()
        limb = self.limb[None] > 0
        loc[..., 0] = np.where(limb, self.limb_len[None] * np.sin(alpha), loc[..., 0])
        loc[..., 2] = np.where(limb, loc[..., 2] - self.limb_len[None] * np.cos(alpha), loc[..., 2])
        return (g[:, None, :] + loc[..., 0:1] * fwd + loc[..., 1:2] * left + loc[..., 2:3] * np.array([0, 0, 1.0]))

    def primitives(self, t: float) -> tuple[Primitives, np.ndarray]:
        g, v = self.ground(np.array([t]))
        p = Primitives()
        p.add_cylinder(g[0, :2], self.radius_m, 0.0, self.height_m, tag="person")
        return p, v


@dataclass
class MovingCar:
    """A car on a straight lane at constant velocity: centre ``p0 + v_dir · speed · t``."""

    p0: np.ndarray
    heading: float
    speed_mps: float
    half: np.ndarray
    local_pos: np.ndarray
    local_normal: np.ndarray
    rcs_m2: np.ndarray
    corner: np.ndarray

    @staticmethod
    def make(rng: np.random.Generator, p0, heading: float, speed: float) -> MovingCar:
        half = np.array([rng.uniform(2.0, 2.4), rng.uniform(0.85, 0.95), rng.uniform(0.7, 0.8)])
        sc = car_scatterers(rng, np.array([0.0, 0.0, half[2]]), half, 0.0)
        return MovingCar(np.asarray(p0, float), heading, speed, half, sc.pos, sc.normal, sc.rcs_m2, sc.corner)

    @property
    def velocity(self) -> np.ndarray:
        return self.speed_mps * np.array([np.cos(self.heading), np.sin(self.heading), 0.0])

    def _R(self) -> np.ndarray:
        c, s = np.cos(self.heading), np.sin(self.heading)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    def scatterer_positions(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        base = self.p0[None] + t[:, None] * self.velocity[None]
        return base[:, None, :] + (self.local_pos @ self._R().T)[None]

    def normals(self) -> np.ndarray:
        return self.local_normal @ self._R().T

    def primitives(self, t: float) -> tuple[Primitives, np.ndarray]:
        c = self.p0 + t * self.velocity
        p = Primitives()
        p.add_box(c + np.array([0, 0, self.half[2]]), self.half, self.heading, tag="car")
        return p, self.velocity[None]


def car_scatterers(rng: np.random.Generator, c, h, yaw: float) -> Scatterers:
    body = box_scatterers(rng, c, h, yaw, "car", n_corners=4)
    cz, sz = np.cos(yaw), np.sin(yaw)
    wheels = []
    for sx in (-0.7, 0.7):
        for sy in (-1.0, 1.0):
            lx, ly = sx * h[0], sy * h[1]
            wheels.append(((c[0] + cz * lx - sz * ly, c[1] + sz * lx + cz * ly, 0.3), (-sz * sy, cz * sy, 0.0)))
    wh = corner_scatterers(rng, [w[0] for w in wheels], [w[1] for w in wheels], mean_dbsm=0.0)
    return Scatterers.concat([body, wh])
