"""Ray-castable primitives (world frame, z-up, metres): oriented boxes (yaw about z), vertical finite
cylinders and horizontal planes, with a vectorised nearest-hit ray cast and footprint distances."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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

    def _box_slabs(self, o: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slab entry / exit distances ``(B, R)`` of rays ``o (R,3) + t·dirs (R,3)`` for every box."""
        # float32: millimetre-level distances are plenty here and halve the memory traffic of (B, R) arrays
        c, s = np.cos(self.box_yaw).astype(np.float32), np.sin(self.box_yaw).astype(np.float32)
        o, dirs = o.astype(np.float32), np.asarray(dirs, np.float32)
        rel = o[None, :, :] - self.box_c.astype(np.float32)[:, None, :]  # (B,R,3)
        ox = c[:, None] * rel[..., 0] + s[:, None] * rel[..., 1]
        oy = -s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]
        dx = c[:, None] * dirs[None, :, 0] + s[:, None] * dirs[None, :, 1]
        dy = -s[:, None] * dirs[None, :, 0] + c[:, None] * dirs[None, :, 1]
        dz = np.broadcast_to(dirs[None, :, 2], dx.shape)
        oz = rel[..., 2]
        tmin = np.full(dx.shape, -np.inf, np.float32)
        tmax = np.full(dx.shape, np.inf, np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            h32 = self.box_h.astype(np.float32)
            for oo, dd, hh in ((ox, dx, h32[:, 0:1]), (oy, dy, h32[:, 1:2]), (oz, dz, h32[:, 2:3])):
                inv = np.float32(1.0) / dd
                t1 = (-hh - oo) * inv
                t2 = (hh - oo) * inv
                par = np.abs(dd) < 1e-12
                lo = np.where(par, np.where(np.abs(oo) <= hh, -np.inf, np.inf), np.minimum(t1, t2))
                hi = np.where(par, np.where(np.abs(oo) <= hh, np.inf, -np.inf), np.maximum(t1, t2))
                tmin = np.maximum(tmin, lo)
                tmax = np.minimum(tmax, hi)
        return tmin, tmax

    def path_transmission(self, origin: np.ndarray, dirs: np.ndarray, lengths: np.ndarray,
                          box_amplitude: np.ndarray, tol: np.ndarray | float = 0.03) -> np.ndarray:
        """Two-way amplitude factor ``(R,)`` of the segments ``origin (3,) → origin + lengths·dirs`` (unit dirs).

        Every box the segment enters before ``lengths − tol`` multiplies it by ``box_amplitude[b]`` (one
        entry per box; 0 = opaque, e.g. the one-way power transmission of a wall, which is the two-way
        amplitude); a cylinder or plane hit before ``lengths − tol`` blocks it (0).
        """
        dirs = np.asarray(dirs, float)
        lengths = np.asarray(lengths, float)
        lim = lengths - tol
        out = np.ones(dirs.shape[0])
        prims, idx = self, np.arange(self.n)
        if np.ndim(origin) == 1 and self.n > 16:
            prims, idx = self.near(origin, float(lengths.max(initial=0.0)))
        nb = len(prims.box_tag)
        o = np.broadcast_to(np.asarray(origin, float), dirs.shape)
        if nb:
            amp = np.asarray(box_amplitude, float)[idx[:nb]]
            tmin, tmax = prims._box_slabs(o, dirs)
            crossed = (tmax >= tmin) & (tmax > 1e-3) & (tmin < lim[None])
            with np.errstate(divide="ignore"):
                logf = np.where(crossed, np.log(amp)[:, None], 0.0).sum(axis=0)
            out = np.exp(logf)
        if len(prims.cyl_tag) or len(prims.plane_tag):
            rest = Primitives(cyl_xy=prims.cyl_xy, cyl_r=prims.cyl_r, cyl_z=prims.cyl_z, cyl_tag=prims.cyl_tag,
                              plane_z=prims.plane_z, plane_tag=prims.plane_tag)
            t_hit, _ = rest._raycast(origin, dirs, float(lengths.max(initial=0.0)))
            out = np.where(t_hit < lim, 0.0, out)
        return out

    def _raycast(self, origin: np.ndarray, dirs: np.ndarray, max_t: float) -> tuple[np.ndarray, np.ndarray]:
        o = np.broadcast_to(np.asarray(origin, float), dirs.shape)
        n_r = dirs.shape[0]
        best_t = np.full(n_r, np.inf)
        best_i = np.full(n_r, -1, dtype=np.int64)
        eps = 1e-3
        nb = len(self.box_tag)
        if nb:
            tmin, tmax = self._box_slabs(o, dirs)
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
