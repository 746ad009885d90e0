"""The :class:`Scene`: static primitives + scatterers, dynamic objects, walkable area (planning interface)
and the time-dependent primitive / scatterer views the radar and LiDAR models use."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from unrio.sim.world.actors import MovingCar, Pedestrian
from unrio.sim.world.geometry import Primitives
from unrio.sim.world.scatterers import Scatterers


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
    def add_pedestrians(self, rng: np.random.Generator, n: int, anchors: np.ndarray, look: np.ndarray) -> int:
        """Place ``n`` walkers near ``anchors (K,2)`` (rig positions) ahead along ``look (K,2)`` (unit); a walker with
        no free path after 60 tries is dropped. Returns how many were placed."""
        before = len(self.pedestrians)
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
        return len(self.pedestrians) - before

    def add_car(self, rng: np.random.Generator, lane_y: float, x_meet: float, t_meet: float) -> None:
        speed = rng.uniform(5.0, 12.0)
        heading = 0.0 if rng.random() < 0.5 else np.pi
        v = speed * np.cos(heading)
        self.cars.append(MovingCar.make(rng, (x_meet - v * t_meet, lane_y, 0.0), heading, speed))
