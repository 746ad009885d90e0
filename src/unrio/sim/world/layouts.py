"""Procedural, seeded layouts: indoor room / corridor / hall (walls are thin boxes on the boundary of a union of
walkable rectangles, with doorway gaps backed by recesses so a ray through a door hits something) and an
outdoor street; :func:`scene_from_primitives` for hand-made test scenes."""

from __future__ import annotations

import numpy as np

from unrio.errors import ConfigError
from unrio.sim.world.actors import car_scatterers
from unrio.sim.world.geometry import Primitives
from unrio.sim.world.scatterers import (
    MATERIALS,
    Scatterers,
    _rcs,
    _surface,
    _tag_id,
    box_faces,
    box_scatterers,
    corner_scatterers,
    cylinder_scatterers,
)
from unrio.sim.world.scene import Scene

SCENE_KINDS = ("indoor", "outdoor")


def seed_entropy(seed: int, *tags: int) -> list[int]:
    """RNG entropy of a (possibly 64-bit) seed: ``[low 32 bits, *tags]`` plus the high bits when there are any.

    All the bits count, so scene seeds that differ only above bit 31 (the train / val / test offsets of
    :func:`unrio.sim.suites.scene_seed` and of the training stream) give different scenes; seeds below 2³² keep
    the entropy they always had."""
    seed = int(seed)
    high = seed >> 32
    return [seed & 0xFFFFFFFF, *tags] + ([high] if high else [])
INDOOR_LAYOUTS = ("room", "corridor", "hall")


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
    _neighbour_rooms(b, rng, rects, H)
    info = {"height_m": H, "rects": rects, "start": start}
    return b, rects, info


def _neighbour_rooms(b: _Builder, rng: np.random.Generator, rects: list, H: float) -> None:
    """The rooms behind the walls: per side of each walkable rectangle (probability 0.8) a parallel back wall
    3.3–6 m beyond it and a little furniture in between. Walls pass part of the power, so the radar sees
    them attenuated (through-wall returns) — they never intrude into the walkable area."""
    def free_of_rects(c, h):
        x0, x1, y0, y1 = c[0] - h[0], c[0] + h[0], c[1] - h[1], c[1] + h[1]
        return all(x1 < rx0 - 0.3 or x0 > rx1 + 0.3 or y1 < ry0 - 0.3 or y0 > ry1 + 0.3
                   for rx0, ry0, rx1, ry1 in rects)

    for x0, y0, x1, y1 in rects:
        for side in ("S", "N", "W", "E"):
            if rng.random() > 0.8:
                continue
            depth = rng.uniform(3.3, 6.0)
            if side in ("S", "N"):
                fixed = y0 - depth if side == "S" else y1 + depth
                c, h = ((x0 + x1) / 2, fixed, H / 2), ((x1 - x0) / 2 + 1.0, 0.06, H / 2)
                mid = (fixed + (y0 if side == "S" else y1)) / 2
                boxes = [(rng.uniform(x0 + 0.5, x1 - 0.5), mid + rng.uniform(-1.0, 1.0)) for _ in range(int(rng.integers(1, 4)))]
            else:
                fixed = x0 - depth if side == "W" else x1 + depth
                c, h = (fixed, (y0 + y1) / 2, H / 2), (0.06, (y1 - y0) / 2 + 1.0, H / 2)
                mid = (fixed + (x0 if side == "W" else x1)) / 2
                boxes = [(mid + rng.uniform(-1.0, 1.0), rng.uniform(y0 + 0.5, y1 - 0.5)) for _ in range(int(rng.integers(1, 4)))]
            if free_of_rects(c, h):
                b.box(c, h, 0.0, "wall")
            for bx, by in boxes:
                hb = (rng.uniform(0.2, 0.7), rng.uniform(0.2, 0.5), rng.uniform(0.3, 0.9))
                if free_of_rects((bx, by), hb):
                    b.box((bx, by, hb[2]), hb, rng.uniform(-np.pi, np.pi), "furniture", corners=int(rng.integers(0, 2)))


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
    rng = np.random.default_rng(seed_entropy(seed, 4241))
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
            for o, e1, e2, n in box_faces(c, h, y):
                parts.append(_surface(rng, tag, o, e1, e2, n, density=MATERIALS[tag][0] * density_scale))
        for xy, r, z, tag in zip(prims.cyl_xy, prims.cyl_r, prims.cyl_z, prims.cyl_tag, strict=True):
            parts.append(cylinder_scatterers(rng, xy, r, z[0], z[1], tag))
        scatterers = Scatterers.concat(parts)
    walkable = walkable or [(-50.0, -50.0, 50.0, 50.0)]
    return Scene(kind="custom", seed=seed, layout="custom", prims=prims, scatterers=scatterers, walkable=walkable)
