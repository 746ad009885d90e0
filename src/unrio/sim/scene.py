"""Procedural, seeded scenes made of ray-castable primitives, with radar scatterers on their surfaces.

Geometry (world frame, z-up, metres): oriented boxes (yaw about z), vertical finite cylinders and
horizontal planes (floor, ceiling, ground). Walls are thin boxes on the boundary of a union of walkable
rectangles, with doorway gaps backed by recesses so a ray through a door hits something.

Scatterers (:class:`Scatterers`) are sampled on the primitives' surfaces with a per-material density and a
log-normal RCS; each carries its surface normal, so the radar model can make grazing surfaces return less
(:func:`reflectivity`). A few strong corner-like reflectors (dihedral/trihedral corners at furniture edges and
wall junctions, car wheels, poles) have a wide cone instead of a surface lobe.

Dynamic objects: :class:`Pedestrian` (oscillating walk along a segment; body cylinder for occlusion/depth;
torso, head, arm and leg scatterers with pendulum limb swing → micro-Doppler) and :class:`MovingCar`
(constant-velocity box with rigid scatterers). Their returns violate the static-world Doppler relation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from unrio.errors import ConfigError

SCENE_KINDS = ("indoor", "outdoor")
INDOOR_LAYOUTS = ("room", "corridor", "hall")

# material: (scatterers per m², RCS mean dBsm, RCS std dB)
MATERIALS: dict[str, tuple[float, float, float]] = {
    "wall": (8.0, -24.0, 5.0), "floor": (3.0, -30.0, 5.0), "ceiling": (2.0, -27.0, 5.0),
    "furniture": (15.0, -19.0, 6.0), "shelf": (25.0, -15.0, 6.0), "pillar": (15.0, -14.0, 4.0),
    "door": (6.0, -22.0, 5.0), "facade": (3.0, -20.0, 6.0), "ground": (1.0, -30.0, 5.0),
    "car": (25.0, -10.0, 6.0), "pole": (40.0, -8.0, 4.0), "trunk": (20.0, -14.0, 4.0),
    "canopy": (0.0, -24.0, 6.0), "person": (0.0, -14.0, 4.0),
}


# ---- primitives --------------------------------------------------------------------------------------
@dataclass
class Primitives:
    """Arrays of primitives. Boxes: ``box_c (B,3)`` centre, ``box_h (B,3)`` half sizes, ``box_yaw (B,)``.
    Cylinders (vertical): ``cyl_xy (C,2)``, ``cyl_r (C,)``, ``cyl_z (C,2)`` bottom/top. Planes (horizontal):
    ``plane_z (P,)``. ``*_tag`` is a free label (material) per primitive."""

    box_c: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    box_h: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    box_yaw: np.ndarray = field(default_factory=lambda: np.zeros(0))
    box_tag: list[str] = field(default_factory=list)
    cyl_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cyl_r: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cyl_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cyl_tag: list[str] = field(default_factory=list)
    plane_z: np.ndarray = field(default_factory=lambda: np.zeros(0))
    plane_tag: list[str] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.box_tag) + len(self.cyl_tag) + len(self.plane_tag)

    def add_box(self, center, half, yaw: float = 0.0, tag: str = "furniture") -> int:
        self.box_c = np.vstack([self.box_c, np.asarray(center, float)[None]])
        self.box_h = np.vstack([self.box_h, np.abs(np.asarray(half, float))[None]])
        self.box_yaw = np.append(self.box_yaw, float(yaw))
        self.box_tag.append(tag)
        return len(self.box_tag) - 1

    def add_cylinder(self, xy, radius: float, z0: float, z1: float, tag: str = "pillar") -> int:
        self.cyl_xy = np.vstack([self.cyl_xy, np.asarray(xy, float)[None]])
        self.cyl_r = np.append(self.cyl_r, float(radius))
        self.cyl_z = np.vstack([self.cyl_z, [[z0, z1]]])
        self.cyl_tag.append(tag)
        return len(self.cyl_tag) - 1

    def add_plane(self, z: float, tag: str = "floor") -> int:
        self.plane_z = np.append(self.plane_z, float(z))
        self.plane_tag.append(tag)
        return len(self.plane_tag) - 1

    @staticmethod
    def concat(parts: list[Primitives]) -> Primitives:
        out = Primitives()
        for p in parts:
            out.box_c = np.vstack([out.box_c, p.box_c])
            out.box_h = np.vstack([out.box_h, p.box_h])
            out.box_yaw = np.concatenate([out.box_yaw, p.box_yaw])
            out.box_tag += p.box_tag
            out.cyl_xy = np.vstack([out.cyl_xy, p.cyl_xy])
            out.cyl_r = np.concatenate([out.cyl_r, p.cyl_r])
            out.cyl_z = np.vstack([out.cyl_z, p.cyl_z])
            out.cyl_tag += p.cyl_tag
            out.plane_z = np.concatenate([out.plane_z, p.plane_z])
            out.plane_tag += p.plane_tag
        return out

    def near(self, origin: np.ndarray, radius: float) -> tuple[Primitives, np.ndarray]:
        """The primitives whose bounding sphere / cylinder comes within ``radius`` of ``origin`` (planes
        always), and the map from their raycast index to this set's raycast index."""
        o = np.asarray(origin, float)
        kb = np.linalg.norm(self.box_c - o, axis=1) - np.linalg.norm(self.box_h, axis=1) < radius
        kc = np.hypot(*(self.cyl_xy - o[:2]).T) - self.cyl_r < radius if len(self.cyl_tag) else np.zeros(0, bool)
        sub = Primitives(self.box_c[kb], self.box_h[kb], self.box_yaw[kb], [t for t, k in zip(self.box_tag, kb, strict=True) if k],
                         self.cyl_xy[kc], self.cyl_r[kc], self.cyl_z[kc], [t for t, k in zip(self.cyl_tag, kc, strict=True) if k],
                         self.plane_z.copy(), list(self.plane_tag))
        nb = len(self.box_tag)
        nc = len(self.cyl_tag)
        idx = np.concatenate([np.flatnonzero(kb), nb + np.flatnonzero(kc), nb + nc + np.arange(len(self.plane_tag))])
        return sub, idx.astype(np.int64)

    def raycast(self, origin: np.ndarray, dirs: np.ndarray, max_t: float = np.inf
                ) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit of rays ``origin (3,) or (R,3)`` + t · ``dirs (R,3)`` (unit): ``(t (R,), prim (R,))``.

        ``prim`` indexes boxes, then cylinders, then planes (−1 and ``t = inf`` for no hit within ``max_t``).
        Hits closer than 1 mm are ignored (a ray that starts inside a box sees its far face).
        """
        dirs = np.asarray(dirs, float)
        if np.ndim(origin) == 1 and np.isfinite(max_t) and self.n > 16:
            sub, idx = self.near(origin, max_t)
            if sub.n < self.n:
                t, i = sub._raycast(origin, dirs, max_t)
                return t, np.where(i >= 0, idx[np.clip(i, 0, None)], -1)
        return self._raycast(origin, dirs, max_t)

    def _raycast(self, origin: np.ndarray, dirs: np.ndarray, max_t: float) -> tuple[np.ndarray, np.ndarray]:
        o = np.broadcast_to(np.asarray(origin, float), dirs.shape)
        n_r = dirs.shape[0]
        best_t = np.full(n_r, np.inf)
        best_i = np.full(n_r, -1, dtype=np.int64)
        eps = 1e-3
        nb = len(self.box_tag)
        if nb:
            c, s = np.cos(self.box_yaw), np.sin(self.box_yaw)
            rel = o[None, :, :] - self.box_c[:, None, :]  # (B,R,3)
            ox = c[:, None] * rel[..., 0] + s[:, None] * rel[..., 1]
            oy = -s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]
            dx = c[:, None] * dirs[None, :, 0] + s[:, None] * dirs[None, :, 1]
            dy = -s[:, None] * dirs[None, :, 0] + c[:, None] * dirs[None, :, 1]
            dz = np.broadcast_to(dirs[None, :, 2], dx.shape)
            oz = rel[..., 2]
            tmin = np.full(dx.shape, -np.inf)
            tmax = np.full(dx.shape, np.inf)
            with np.errstate(divide="ignore", invalid="ignore"):
                for oo, dd, hh in ((ox, dx, self.box_h[:, 0:1]), (oy, dy, self.box_h[:, 1:2]),
                                   (oz, dz, self.box_h[:, 2:3])):
                    inv = 1.0 / dd
                    t1 = (-hh - oo) * inv
                    t2 = (hh - oo) * inv
                    par = np.abs(dd) < 1e-12
                    lo = np.where(par, np.where(np.abs(oo) <= hh, -np.inf, np.inf), np.minimum(t1, t2))
                    hi = np.where(par, np.where(np.abs(oo) <= hh, np.inf, -np.inf), np.maximum(t1, t2))
                    tmin = np.maximum(tmin, lo)
                    tmax = np.minimum(tmax, hi)
            th = np.where(tmin > eps, tmin, tmax)
            hit = (tmax >= tmin) & (th > eps) & (th <= max_t)
            th = np.where(hit, th, np.inf)
            k = np.argmin(th, axis=0)
            tk = th[k, np.arange(n_r)]
            upd = tk < best_t
            best_t[upd], best_i[upd] = tk[upd], k[upd]
        nc = len(self.cyl_tag)
        if nc:
            rx = o[None, :, 0] - self.cyl_xy[:, None, 0]
            ry = o[None, :, 1] - self.cyl_xy[:, None, 1]
            a = dirs[None, :, 0] ** 2 + dirs[None, :, 1] ** 2
            b = 2 * (rx * dirs[None, :, 0] + ry * dirs[None, :, 1])
            cc = rx**2 + ry**2 - self.cyl_r[:, None] ** 2
            disc = b * b - 4 * a * cc
            ok = (disc >= 0) & (a > 1e-12)
            sq = np.sqrt(np.where(ok, disc, 0.0))
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (-b - sq) / (2 * a)
                t2 = (-b + sq) / (2 * a)
            th = np.where(t1 > eps, t1, t2)
            z = o[None, :, 2] + th * dirs[None, :, 2]
            hit = ok & (th > eps) & (th <= max_t) & (z >= self.cyl_z[:, None, 0]) & (z <= self.cyl_z[:, None, 1])
            th = np.where(hit, th, np.inf)
            k = np.argmin(th, axis=0)
            tk = th[k, np.arange(n_r)]
            upd = tk < best_t
            best_t[upd], best_i[upd] = tk[upd], nb + k[upd]
        npl = len(self.plane_tag)
        if npl:
            with np.errstate(divide="ignore", invalid="ignore"):
                th = (self.plane_z[:, None] - o[None, :, 2]) / dirs[None, :, 2]
            hit = np.isfinite(th) & (th > eps) & (th <= max_t)
            th = np.where(hit, th, np.inf)
            k = np.argmin(th, axis=0)
            tk = th[k, np.arange(n_r)]
            upd = tk < best_t
            best_t[upd], best_i[upd] = tk[upd], nb + nc + k[upd]
        return best_t, best_i

    def footprint_distance(self, xy: np.ndarray, z_range: tuple[float, float] = (0.05, 2.2)) -> np.ndarray:
        """Horizontal distance (m) from points ``xy (N,2)`` to the nearest box/cylinder footprint that overlaps
        the height band ``z_range`` (0 inside); inf when there is none."""
        xy = np.atleast_2d(np.asarray(xy, float))
        d = np.full(xy.shape[0], np.inf)
        if len(self.box_tag):
            zlo = self.box_c[:, 2] - self.box_h[:, 2]
            zhi = self.box_c[:, 2] + self.box_h[:, 2]
            m = (zhi > z_range[0]) & (zlo < z_range[1])
            if m.any():
                c, s = np.cos(self.box_yaw[m]), np.sin(self.box_yaw[m])
                rx = xy[None, :, 0] - self.box_c[m, None, 0]
                ry = xy[None, :, 1] - self.box_c[m, None, 1]
                lx = np.abs(c[:, None] * rx + s[:, None] * ry) - self.box_h[m, None, 0]
                ly = np.abs(-s[:, None] * rx + c[:, None] * ry) - self.box_h[m, None, 1]
                dd = np.hypot(np.clip(lx, 0, None), np.clip(ly, 0, None))
                d = np.minimum(d, dd.min(axis=0))
        if len(self.cyl_tag):
            m = (self.cyl_z[:, 1] > z_range[0]) & (self.cyl_z[:, 0] < z_range[1])
            if m.any():
                dd = np.hypot(xy[None, :, 0] - self.cyl_xy[m, None, 0], xy[None, :, 1] - self.cyl_xy[m, None, 1])
                d = np.minimum(d, np.clip(dd - self.cyl_r[m, None], 0, None).min(axis=0))
        return d


# ---- scatterers --------------------------------------------------------------------------------------
@dataclass
class Scatterers:
    """Point scatterers: ``pos (N,3)`` m, ``normal (N,3)`` unit surface normal (zeros = isotropic),
    ``rcs_m2 (N,)``, ``corner (N,) bool`` (wide-cone strong reflector), ``tag`` index into ``tags``."""

    pos: np.ndarray
    normal: np.ndarray
    rcs_m2: np.ndarray
    corner: np.ndarray
    tag: np.ndarray
    tags: tuple[str, ...] = tuple(MATERIALS)

    @property
    def n(self) -> int:
        return int(self.pos.shape[0])

    @staticmethod
    def empty() -> Scatterers:
        return Scatterers(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool), np.zeros(0, np.int16))

    @staticmethod
    def concat(parts: list[Scatterers]) -> Scatterers:
        parts = [p for p in parts if p.n] or [Scatterers.empty()]
        return Scatterers(np.concatenate([p.pos for p in parts]), np.concatenate([p.normal for p in parts]),
                          np.concatenate([p.rcs_m2 for p in parts]), np.concatenate([p.corner for p in parts]),
                          np.concatenate([p.tag for p in parts]))


def _rcs(rng: np.random.Generator, tag: str, n: int) -> np.ndarray:
    _, mu, sd = MATERIALS[tag]
    return 10 ** (rng.normal(mu, sd, n) / 10)


def _tag_id(tag: str) -> int:
    return list(MATERIALS).index(tag)


def _surface(rng: np.random.Generator, tag: str, origin, e1, e2, normal, density: float | None = None,
             clip_box: tuple[np.ndarray, np.ndarray] | None = None) -> Scatterers:
    """Poisson-sample a parallelogram ``origin + a·e1 + b·e2`` (a, b ∈ [0,1]) with outward ``normal``."""
    e1, e2 = np.asarray(e1, float), np.asarray(e2, float)
    area = float(np.linalg.norm(np.cross(e1, e2)))
    dens = MATERIALS[tag][0] if density is None else density
    n = int(rng.poisson(dens * area))
    if n == 0:
        return Scatterers.empty()
    ab = rng.random((n, 2))
    pos = np.asarray(origin, float) + ab[:, :1] * e1 + ab[:, 1:] * e2
    if clip_box is not None:
        lo, hi = clip_box
        pos = pos[np.all((pos[:, :2] >= lo) & (pos[:, :2] <= hi), axis=1)]
        n = pos.shape[0]
    nrm = np.tile(np.asarray(normal, float) / np.linalg.norm(normal), (n, 1))
    return Scatterers(pos, nrm, _rcs(rng, tag, n), np.zeros(n, bool), np.full(n, _tag_id(tag), np.int16))


def _box_faces(c, h, yaw) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """The 6 faces of an oriented box as (origin, e1, e2, outward normal), world frame."""
    cz, sz = np.cos(yaw), np.sin(yaw)
    ax = np.array([[cz, sz, 0.0], [-sz, cz, 0.0], [0.0, 0.0, 1.0]])  # rows: box axes in world
    c = np.asarray(c, float)
    faces = []
    for k in range(3):
        i, j = [m for m in range(3) if m != k]
        for sgn in (-1.0, 1.0):
            n = sgn * ax[k]
            o = c + sgn * h[k] * ax[k] - h[i] * ax[i] - h[j] * ax[j]
            faces.append((o, 2 * h[i] * ax[i], 2 * h[j] * ax[j], n))
    return faces


def box_scatterers(rng: np.random.Generator, c, h, yaw: float, tag: str, skip_bottom: bool = True,
                   n_corners: int = 0) -> Scatterers:
    parts = []
    for o, e1, e2, n in _box_faces(c, np.asarray(h, float), yaw):
        if skip_bottom and n[2] < -0.5:
            continue
        parts.append(_surface(rng, tag, o, e1, e2, n))
    if n_corners:
        cz, sz = np.cos(yaw), np.sin(yaw)
        corners = []
        for _ in range(n_corners):
            sx, sy = rng.choice([-1, 1], 2)
            z = c[2] + rng.choice([-1.0, 1.0]) * h[2] if rng.random() < 0.6 else c[2] + rng.uniform(-h[2], h[2])
            lx, ly = sx * h[0], sy * h[1]
            p = np.array([c[0] + cz * lx - sz * ly, c[1] + sz * lx + cz * ly, z])
            nrm = np.array([cz * sx - sz * sy, sz * sx + cz * sy, 0.0])
            corners.append((p, nrm / np.linalg.norm(nrm)))
        parts.append(corner_scatterers(rng, [p for p, _ in corners], [n for _, n in corners]))
    return Scatterers.concat(parts)


def corner_scatterers(rng: np.random.Generator, pos, axis, mean_dbsm: float = 3.0) -> Scatterers:
    pos = np.atleast_2d(np.asarray(pos, float))
    n = pos.shape[0]
    axis = np.atleast_2d(np.asarray(axis, float))
    rcs = 10 ** (rng.normal(mean_dbsm, 4.0, n) / 10)
    return Scatterers(pos, axis, rcs, np.ones(n, bool), np.full(n, _tag_id("furniture"), np.int16))


def cylinder_scatterers(rng: np.random.Generator, xy, r: float, z0: float, z1: float, tag: str) -> Scatterers:
    area = 2 * np.pi * r * (z1 - z0)
    n = int(rng.poisson(MATERIALS[tag][0] * area))
    if n == 0:
        return Scatterers.empty()
    phi = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(z0, z1, n)
    nrm = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=-1)
    pos = np.stack([xy[0] + r * nrm[:, 0], xy[1] + r * nrm[:, 1], z], axis=-1)
    return Scatterers(pos, nrm, _rcs(rng, tag, n), np.zeros(n, bool), np.full(n, _tag_id(tag), np.int16))


def reflectivity(cos_inc: np.ndarray, corner: np.ndarray) -> np.ndarray:
    """Angle-dependent reflectivity factor: diffuse ``cos²`` plus a narrow specular lobe (normal incidence
    ×5 total), so grazing surfaces return little; corner reflectors: flat over a ±60° cone, then falling."""
    c = np.clip(cos_inc, 0.0, 1.0)
    surf = c**2 + 4.0 * c**60
    corn = np.clip((c - 0.2) / 0.3, 0.0, 1.0)
    return np.where(corner, corn, surf)


# ---- dynamic objects ---------------------------------------------------------------------------------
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


# ---- the scene ---------------------------------------------------------------------------------------
@dataclass
class Scene:
    """A static scene plus dynamic objects. ``walkable`` rectangles ``(x0, y0, x1, y1)`` bound where the rig
    may go (obstacles are subtracted by :meth:`is_free`)."""

    kind: str
    seed: int
    layout: str
    prims: Primitives
    scatterers: Scatterers
    walkable: list[tuple[float, float, float, float]]
    sensor_height_m: float = 0.8
    pedestrians: list[Pedestrian] = field(default_factory=list)
    cars: list[MovingCar] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def dynamic(self) -> bool:
        return bool(self.pedestrians or self.cars)

    # planning interface (unrio.sim.trajectory.FreeSpace)
    def is_free(self, xy: np.ndarray, clearance_m: float) -> np.ndarray:
        xy = np.atleast_2d(np.asarray(xy, float))
        inside = np.zeros(xy.shape[0], bool)
        for x0, y0, x1, y1 in self.walkable:
            inside |= (xy[:, 0] > x0 + 0.05) & (xy[:, 0] < x1 - 0.05) & (xy[:, 1] > y0 + 0.05) & (xy[:, 1] < y1 - 0.05)
        return inside & (self.prims.footprint_distance(xy) > clearance_m)

    def start_pose(self, rng: np.random.Generator, clearance_m: float) -> tuple[float, float, float]:
        """A free start point and the heading with the longest free run (tries the layout's preferred start)."""
        pref = self.info.get("start")
        cands = []
        if pref is not None:
            cands.append(np.asarray(pref[:2], float) + rng.normal(0, 0.2, 2))
        x0, y0, x1, y1 = self.walkable[0]
        cands += list(np.stack([rng.uniform(x0, x1, 200), rng.uniform(y0, y1, 200)], axis=-1))
        cands = np.asarray(cands)
        ok = self.is_free(cands, clearance_m + 0.3)
        p = cands[np.argmax(ok)] if ok.any() else np.asarray(pref[:2] if pref is not None else cands[0])
        heads = np.linspace(-np.pi, np.pi, 24, endpoint=False)
        if pref is not None and len(pref) > 2:
            heads = np.concatenate([[pref[2]], heads])
        best, best_len = heads[0], -1.0
        for h in heads:
            r = np.arange(0.2, 15.0, 0.2)
            pts = p[None] + r[:, None] * np.array([np.cos(h), np.sin(h)])[None]
            free = self.is_free(pts, clearance_m)
            ln = r[np.argmin(free)] if not free.all() else r[-1]
            if ln > best_len + 0.5:
                best, best_len = h, ln
        return float(p[0]), float(p[1]), float(best)

    # radar/lidar interface
    def dynamic_primitives(self, t: float) -> tuple[Primitives, np.ndarray]:
        """Dynamic primitives at time ``t`` and their velocities ``(n_dyn, 3)`` (world)."""
        parts, vels = [], []
        for obj in [*self.pedestrians, *self.cars]:
            p, v = obj.primitives(t)
            parts.append(p)
            vels.append(v)
        if not parts:
            return Primitives(), np.zeros((0, 3))
        return Primitives.concat(parts), np.concatenate(vels)

    def primitives_at(self, t: float) -> tuple[Primitives, np.ndarray, np.ndarray]:
        """All primitives at ``t`` (static + dynamic) and, per raycast index (boxes, cylinders, planes),
        ``dynamic (n,) bool`` and world ``velocity (n, 3)`` (zero for static primitives)."""
        dyn, dv = self.dynamic_primitives(t)
        st = self.prims
        allp = Primitives.concat([st, dyn])
        nb_s, nc_s = len(st.box_tag), len(st.cyl_tag)
        nb_d, nc_d = len(dyn.box_tag), len(dyn.cyl_tag)
        vel = np.zeros((allp.n, 3))
        bi = ci = 0  # dyn primitives: pedestrians are cylinders, cars are boxes (concat keeps their order)
        for obj, v in zip([*self.pedestrians, *self.cars], dv, strict=True):
            if isinstance(obj, Pedestrian):
                vel[nb_s + nb_d + nc_s + ci] = v
                ci += 1
            else:
                vel[nb_s + bi] = v
                bi += 1
        dyn_mask = np.zeros(allp.n, bool)
        dyn_mask[nb_s:nb_s + nb_d] = True
        dyn_mask[nb_s + nb_d + nc_s:nb_s + nb_d + nc_s + nc_d] = True
        return allp, dyn_mask, vel

    def dynamic_scatterers(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Dynamic scatterers at times ``(K,)``: ``pos (K, n, 3)``, ``normal (n, 3)``, ``rcs (n,)``, ``corner (n,)``."""
        times = np.atleast_1d(times)
        pos, nrm, rcs, cor = [], [], [], []
        for p in self.pedestrians:
            pos.append(p.scatterer_positions(times))
            nrm.append(np.zeros((p.rcs_m2.size, 3)))
            rcs.append(p.rcs_m2)
            cor.append(np.zeros(p.rcs_m2.size, bool))
        for c in self.cars:
            pos.append(c.scatterer_positions(times))
            nrm.append(c.normals())
            rcs.append(c.rcs_m2)
            cor.append(c.corner)
        if not pos:
            return np.zeros((times.size, 0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool)
        return (np.concatenate(pos, axis=1), np.concatenate(nrm), np.concatenate(rcs), np.concatenate(cor))

    # dynamic placement
    def add_pedestrians(self, rng: np.random.Generator, n: int, anchors: np.ndarray, look: np.ndarray) -> None:
        """Place ``n`` walkers near ``anchors (K,2)`` (rig positions) ahead along ``look (K,2)`` (unit)."""
        for _ in range(n):
            for _try in range(60):
                k = int(rng.integers(0, len(anchors)))
                c = anchors[k] + look[k] * rng.uniform(1.5, 5.0) + rng.normal(0, 0.7, 2)
                ang = rng.uniform(-np.pi, np.pi)
                d = np.array([np.cos(ang), np.sin(ang)])
                half = rng.uniform(1.2, 3.0)
                seg = c[None] + np.linspace(-half, half, 9)[:, None] * d[None]
                if np.all(self.is_free(seg, 0.3)):
                    self.pedestrians.append(Pedestrian.make(rng, (c[0], c[1], 0.0), d, half, rng.uniform(1.0, 1.6)))
                    break

    def add_car(self, rng: np.random.Generator, lane_y: float, x_meet: float, t_meet: float) -> None:
        speed = rng.uniform(5.0, 12.0)
        heading = 0.0 if rng.random() < 0.5 else np.pi
        v = speed * np.cos(heading)
        self.cars.append(MovingCar.make(rng, (x_meet - v * t_meet, lane_y, 0.0), heading, speed))


# ---- generators --------------------------------------------------------------------------------------
def _wall_segments(rect, rects, doors, axis_side):
    """Intervals of one rectangle side not covered by other rectangles or doors."""
    x0, y0, x1, y1 = rect
    side = axis_side
    if side in ("S", "N"):
        fixed = y0 if side == "S" else y1
        lo, hi = x0, x1
    else:
        fixed = x0 if side == "W" else x1
        lo, hi = y0, y1
    cuts = []
    for r in rects:
        if r is rect:
            continue
        rx0, ry0, rx1, ry1 = r
        if side in ("S", "N") and ry0 + 1e-6 < fixed < ry1 - 1e-6:
            cuts.append((rx0, rx1))
        if side in ("W", "E") and rx0 + 1e-6 < fixed < rx1 - 1e-6:
            cuts.append((ry0, ry1))
    cuts += [(p - w / 2, p + w / 2) for s, p, w in doors if s == side]
    segs = [(lo, hi)]
    for a, b in cuts:
        nxt = []
        for s0, s1 in segs:
            if b <= s0 or a >= s1:
                nxt.append((s0, s1))
                continue
            if a > s0:
                nxt.append((s0, a))
            if b < s1:
                nxt.append((b, s1))
        segs = nxt
    return fixed, [(a, b) for a, b in segs if b - a > 0.05]


class _Builder:
    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.prims = Primitives()
        self.parts: list[Scatterers] = []

    def box(self, c, h, yaw=0.0, tag="furniture", corners=0, scatter=True):
        self.prims.add_box(c, h, yaw, tag)
        if scatter:
            self.parts.append(box_scatterers(self.rng, np.asarray(c, float), np.asarray(h, float), yaw, tag,
                                             n_corners=corners))

    def cyl(self, xy, r, z0, z1, tag="pillar"):
        self.prims.add_cylinder(xy, r, z0, z1, tag)
        self.parts.append(cylinder_scatterers(self.rng, np.asarray(xy, float), r, z0, z1, tag))

    def plane(self, z, tag, lo, hi):
        self.prims.add_plane(z, tag)
        n = np.array([0, 0, 1.0]) if tag in ("floor", "ground") else np.array([0, 0, -1.0])
        self.parts.append(_surface(self.rng, tag, (lo[0], lo[1], z), (hi[0] - lo[0], 0, 0), (0, hi[1] - lo[1], 0), n))

    def wall(self, fixed, a, b, along_x, height, t=0.12, tag="wall"):
        if along_x:
            self.box(((a + b) / 2, fixed, height / 2), ((b - a) / 2, t / 2, height / 2), 0.0, tag)
        else:
            self.box((fixed, (a + b) / 2, height / 2), (t / 2, (b - a) / 2, height / 2), 0.0, tag)

    def scatterers(self) -> Scatterers:
        return Scatterers.concat(self.parts)


def _indoor(rng: np.random.Generator, layout: str, extent_m: float | None) -> tuple[_Builder, list, dict]:
    b = _Builder(rng)
    H = rng.uniform(2.6, 3.4)
    if layout == "room":
        W, L = rng.uniform(6, 12), rng.uniform(7, 14)
        rects = [(0.0, 0.0, L, W)]
        start = (1.2, W / 2, 0.0)
    elif layout == "corridor":
        W = rng.uniform(2.4, 3.5)
        L = max(rng.uniform(25, 45), extent_m or 0.0)
        rects = [(0.0, 0.0, L, W)]
        start = (1.0, W / 2, 0.0)
    else:  # hall: corridor opening into a room
        Wc = rng.uniform(2.4, 3.4)
        Lc = max(rng.uniform(12, 22), (extent_m or 0.0) * 0.5)
        Wr, Lr = rng.uniform(8, 12), rng.uniform(8, 14)
        yc = rng.uniform(1.0, Wr - Wc - 1.0)
        rects = [(0.0, yc, Lc + 0.5, yc + Wc), (Lc, 0.0, Lc + Lr, Wr)]
        start = (1.0, yc + Wc / 2, 0.0)
    doors = {i: [] for i in range(len(rects))}
    for i, (x0, y0, x1, y1) in enumerate(rects):
        per = 2 * (x1 - x0) + 2 * (y1 - y0)
        nd = int(rng.integers(1, 3 + int(per // 15)))
        for _ in range(nd):
            side = rng.choice(["S", "N"] if (x1 - x0) > (y1 - y0) * 1.5 else ["S", "N", "W", "E"])
            span = (x0, x1) if side in ("S", "N") else (y0, y1)
            w = rng.uniform(0.9, 1.8)
            if span[1] - span[0] < w + 2:
                continue
            p = rng.uniform(span[0] + w / 2 + 0.8, span[1] - w / 2 - 0.8)
            doors[i].append((side, p, w))
    for i, rect in enumerate(rects):
        x0, y0, x1, y1 = rect
        for side in ("S", "N", "W", "E"):
            fixed, segs = _wall_segments(rect, rects, doors[i], side)
            along_x = side in ("S", "N")
            out = -1.0 if side in ("S", "W") else 1.0
            for a, c in segs:
                b.wall(fixed + out * 0.06, a, c, along_x, H)
            for s, p, w in doors[i]:
                if s != side:
                    continue
                depth = rng.uniform(1.0, 3.0)
                # recess behind the door: back wall + two side walls (what a ray through the door sees)
                back = fixed + out * (depth + 0.06)
                b.wall(back, p - w / 2 - 0.5, p + w / 2 + 0.5, along_x, H)
                for q in (p - w / 2 - 0.5, p + w / 2 + 0.5):
                    lo_, hi_ = sorted((fixed + out * 0.12, back))
                    b.wall(q, lo_, hi_, not along_x, H)
                if rng.random() < 0.5:  # an open door leaf
                    leaf_c = (p - w / 2 + 0.02, fixed + out * w / 2) if along_x else (fixed + out * w / 2, p - w / 2 + 0.02)
                    hx, hy = (0.02, w / 2) if along_x else (w / 2, 0.02)
                    b.box((leaf_c[0], leaf_c[1], 1.0), (hx, hy, 1.0), 0.0, "door")
    lo = np.min(np.asarray(rects)[:, :2], axis=0) - 3.0
    hi = np.max(np.asarray(rects)[:, 2:], axis=0) + 3.0
    b.plane(0.0, "floor", lo, hi)
    b.plane(H, "ceiling", lo, hi)
    # wall-floor / wall-wall corners of the main rectangles (dihedral/trihedral returns)
    cps, cns = [], []
    for x0, y0, x1, y1 in rects:
        for (cx, cy) in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
            for z in (0.02, H - 0.02, rng.uniform(0.3, H - 0.3)):
                cps.append((cx, cy, z))
                v = np.array([(x0 + x1) / 2 - cx, (y0 + y1) / 2 - cy, 0.0])
                cns.append(v / np.linalg.norm(v))
    b.parts.append(corner_scatterers(rng, cps, cns, mean_dbsm=-3.0))
    # furniture, shelving, pillars, clutter inside each rectangle
    for x0, y0, x1, y1 in rects:
        area = (x1 - x0) * (y1 - y0)
        w_, l_ = y1 - y0, x1 - x0
        n_shelf = int(rng.integers(0, 2 + int(area // 40)))
        for _ in range(n_shelf):
            ln, dp, ht = rng.uniform(1.5, 4.0), rng.uniform(0.35, 0.5), rng.uniform(1.6, 2.2)
            if rng.random() < 0.5 and l_ > ln + 1:
                cx = rng.uniform(x0 + ln / 2 + 0.3, x1 - ln / 2 - 0.3)
                cy = y0 + dp / 2 + 0.02 if rng.random() < 0.5 else y1 - dp / 2 - 0.02
                b.box((cx, cy, ht / 2), (ln / 2, dp / 2, ht / 2), 0.0, "shelf", corners=3)
            elif w_ > ln + 1:
                cy = rng.uniform(y0 + ln / 2 + 0.3, y1 - ln / 2 - 0.3)
                cx = x0 + dp / 2 + 0.02 if rng.random() < 0.5 else x1 - dp / 2 - 0.02
                b.box((cx, cy, ht / 2), (dp / 2, ln / 2, ht / 2), 0.0, "shelf", corners=3)
        corridor_like = min(w_, l_) < 4.0
        n_pil = int(rng.integers(0, 3 + int(area // 30))) if not corridor_like else int(rng.integers(0, 2 + int(l_ // 10)))
        for _ in range(n_pil):
            if corridor_like:  # pillars against the walls
                cx = rng.uniform(x0 + 1, x1 - 1) if l_ > w_ else rng.choice([x0 + 0.25, x1 - 0.25])
                cy = rng.choice([y0 + 0.25, y1 - 0.25]) if l_ > w_ else rng.uniform(y0 + 1, y1 - 1)
            else:
                cx, cy = rng.uniform(x0 + 1.5, x1 - 1.5), rng.uniform(y0 + 1.5, y1 - 1.5)
            if rng.random() < 0.5:
                b.cyl((cx, cy), rng.uniform(0.12, 0.2) if corridor_like else rng.uniform(0.15, 0.3), 0.0, H)
            else:
                s = rng.uniform(0.15, 0.22) if corridor_like else rng.uniform(0.2, 0.35)
                b.box((cx, cy, H / 2), (s, s, H / 2), 0.0, "pillar", corners=2)
        n_box = int(rng.integers(1, 3 + int(area // 12))) if not corridor_like else int(rng.integers(0, 2 + int(l_ // 8)))
        for _ in range(n_box):
            hx, hy, hz = rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.6), rng.uniform(0.2, 0.6)
            if corridor_like:  # low, shallow objects along the walls (bins, benches, radiators)
                along = l_ > w_
                if along:
                    hy = min(hy, 0.3)
                else:
                    hx = min(hx, 0.3)
                cx = rng.uniform(x0 + 1, x1 - 1) if along else rng.choice([x0 + hx + 0.05, x1 - hx - 0.05])
                cy = rng.choice([y0 + hy + 0.05, y1 - hy - 0.05]) if along else rng.uniform(y0 + 1, y1 - 1)
                yaw = 0.0
            else:
                cx, cy = rng.uniform(x0 + 1, x1 - 1), rng.uniform(y0 + 1, y1 - 1)
                yaw = rng.uniform(-np.pi, np.pi)
            b.box((cx, cy, hz), (hx, hy, hz), yaw, "furniture", corners=int(rng.integers(0, 3)))
    info = {"height_m": H, "rects": rects, "start": start}
    return b, rects, info


def _outdoor(rng: np.random.Generator, extent_m: float | None) -> tuple[_Builder, list, dict]:
    b = _Builder(rng)
    road = rng.uniform(7.0, 12.0)
    walk = rng.uniform(2.0, 4.0)
    L = max(80.0, extent_m or 0.0)
    y_fac = road / 2 + walk
    lo, hi = np.array([-10.0, -y_fac - 8]), np.array([L + 10.0, y_fac + 8])
    b.plane(0.0, "ground", lo, hi)
    for side in (-1.0, 1.0):
        x = -10.0
        while x < L + 10.0:
            ln = rng.uniform(8.0, 25.0)
            setback = rng.uniform(0.0, 2.5) if rng.random() < 0.5 else 0.0
            ht = rng.uniform(5.0, 18.0)
            dp = 6.0
            cy = side * (y_fac + setback + dp / 2)
            b.prims.add_box((x + ln / 2, cy, ht / 2), (ln / 2, dp / 2, ht / 2), 0.0, "facade")
            face_y = side * (y_fac + setback)
            nrm = np.array([0.0, -side, 0.0])
            b.parts.append(_surface(rng, "facade", (x, face_y, 0.0), (ln, 0, 0), (0, 0, ht), nrm))
            # window frames / door frames: strong corner-like returns on a grid
            nx, nz = int(ln // 2.5), int(ht // 3.0)
            if nx and nz:
                gx = x + 1.25 + 2.5 * np.arange(nx)
                gz = 1.5 + 3.0 * np.arange(nz)
                P = np.array([(u, face_y, v) for u in gx for v in gz])
                keep = rng.random(len(P)) < 0.35
                if keep.any():
                    b.parts.append(corner_scatterers(rng, P[keep], np.tile(nrm, (int(keep.sum()), 1)), mean_dbsm=-8.0))
            x += ln
    # parked cars along both curbs
    for side in (-1.0, 1.0):
        x = rng.uniform(0, 8)
        while x < L:
            if rng.random() < 0.55:
                h = np.array([rng.uniform(2.0, 2.4), rng.uniform(0.85, 0.95), rng.uniform(0.7, 0.8)])
                c = np.array([x, side * (road / 2 - 1.1), h[2]])
                b.prims.add_box(c, h, rng.normal(0, 0.03), "car")
                b.parts.append(car_scatterers(rng, c, h, float(b.prims.box_yaw[-1])))
            x += rng.uniform(5.5, 9.0)
    # poles and trees along the sidewalk
    x = rng.uniform(0, 10)
    while x < L:
        side = rng.choice([-1.0, 1.0])
        y = side * (road / 2 + 0.5)
        if rng.random() < 0.5:
            b.cyl((x, y), rng.uniform(0.06, 0.14), 0.0, rng.uniform(3.0, 8.0), "pole")
        else:
            r = rng.uniform(0.12, 0.3)
            th = rng.uniform(2.0, 3.5)
            b.cyl((x, y), r, 0.0, th, "trunk")
            n = int(rng.integers(60, 160))
            cr = rng.uniform(1.2, 2.5)
            v = rng.normal(0, 1, (n, 3))
            v /= np.linalg.norm(v, axis=1, keepdims=True)
            P = np.array([x, y, th + cr]) + v * cr * rng.random((n, 1)) ** 0.3
            b.parts.append(Scatterers(P, np.zeros((n, 3)), _rcs(rng, "canopy", n), np.zeros(n, bool),
                                      np.full(n, _tag_id("canopy"), np.int16)))
        x += rng.uniform(6.0, 15.0)
    rects = [(-8.0, -y_fac + 0.3, L + 8.0, y_fac - 0.3)]
    info = {"road_width_m": road, "length_m": L, "start": (0.0, rng.uniform(-road / 4, road / 4), 0.0),
            "lane_y": (-road / 4, road / 4)}
    return b, rects, info


def make_scene(kind: str, *, seed: int, layout: str | None = None, extent_m: float | None = None) -> Scene:
    """Seeded procedural scene. ``kind``: ``indoor`` (layout ``room`` | ``corridor`` | ``hall``, random by
    default) or ``outdoor`` (a street). ``extent_m`` is a length hint (long corridors / streets for long or
    fast traces). Dynamic objects are added afterwards with :meth:`Scene.add_pedestrians` / ``add_car``."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 4241])
    if kind == "indoor":
        layout = layout or str(rng.choice(list(INDOOR_LAYOUTS)))
        if layout not in INDOOR_LAYOUTS:
            raise ConfigError(f"indoor layout: expected one of {INDOOR_LAYOUTS}, found {layout!r}")
        b, rects, info = _indoor(rng, layout, extent_m)
        height = 0.8
    elif kind == "outdoor":
        layout = "street"
        b, rects, info = _outdoor(rng, extent_m)
        height = 1.0
    else:
        raise ConfigError(f"scene kind: expected one of {SCENE_KINDS}, found {kind!r}")
    return Scene(kind=kind, seed=int(seed), layout=layout, prims=b.prims, scatterers=b.scatterers(),
                 walkable=rects, sensor_height_m=height, info=info)


def scene_from_primitives(prims: Primitives, *, seed: int = 0, walkable=None, density_scale: float = 1.0,
                          scatterers: Scatterers | None = None) -> Scene:
    """A hand-made scene (tests): scatterers sampled on every box/cylinder/plane unless given."""
    rng = np.random.default_rng(seed)
    if scatterers is None:
        parts = []
        for c, h, y, tag in zip(prims.box_c, prims.box_h, prims.box_yaw, prims.box_tag, strict=True):
            for o, e1, e2, n in _box_faces(c, h, y):
                parts.append(_surface(rng, tag, o, e1, e2, n, density=MATERIALS[tag][0] * density_scale))
        for xy, r, z, tag in zip(prims.cyl_xy, prims.cyl_r, prims.cyl_z, prims.cyl_tag, strict=True):
            parts.append(cylinder_scatterers(rng, xy, r, z[0], z[1], tag))
        scatterers = Scatterers.concat(parts)
    walkable = walkable or [(-50.0, -50.0, 50.0, 50.0)]
    return Scene(kind="custom", seed=seed, layout="custom", prims=prims, scatterers=scatterers, walkable=walkable)
