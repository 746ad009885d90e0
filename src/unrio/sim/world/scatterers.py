"""Point scatterers on primitive surfaces: per-material density and log-normal RCS, surface normals
(grazing surfaces return less, :func:`reflectivity`) and strong corner-like reflectors with a wide cone."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# material: (scatterers per m², RCS mean dBsm, RCS std dB)
MATERIALS: dict[str, tuple[float, float, float]] = {
    "wall": (16.0, -27.0, 5.0), "floor": (6.0, -33.0, 5.0), "ceiling": (4.0, -30.0, 5.0),
    "furniture": (30.0, -22.0, 6.0), "shelf": (50.0, -18.0, 6.0), "pillar": (30.0, -17.0, 4.0),
    "door": (12.0, -25.0, 5.0), "facade": (3.0, -20.0, 6.0), "ground": (1.0, -30.0, 5.0),
    "car": (25.0, -10.0, 6.0), "pole": (40.0, -8.0, 4.0), "trunk": (20.0, -14.0, 4.0),
    "canopy": (0.0, -24.0, 6.0), "person": (0.0, -14.0, 4.0),
}


#: RF material properties: (power reflection coefficient |Γ|² at normal incidence, rms surface roughness in
#: metres, one-way power transmission through the primitive). Smooth building materials reflect 2–11 % of
#: the power at 60–77 GHz (plaster 0.059, concrete 0.11, wood 0.046, metal 1.0; Acconeer radar handbook);
#: surfaces smoother than λ/(8 cos θ) ≈ 0.5 mm are mirrors (Rayleigh criterion); drywall and plaster walls
#: pass a good part of the power (the rooms behind them return), furniture and people are treated as opaque.
MATERIAL_RF: dict[str, tuple[float, float, float]] = {
    "wall": (0.08, 0.15e-3, 0.35), "floor": (0.10, 1.0e-3, 0.0), "ceiling": (0.06, 1.5e-3, 0.0),
    "furniture": (0.05, 0.5e-3, 0.0), "shelf": (0.5, 0.2e-3, 0.0), "pillar": (0.11, 0.5e-3, 0.0),
    "door": (0.046, 0.2e-3, 0.5), "facade": (0.11, 1.0e-3, 0.0), "ground": (0.08, 3.0e-3, 0.0),
    "car": (1.0, 0.05e-3, 0.0), "pole": (1.0, 0.1e-3, 0.0), "trunk": (0.1, 5.0e-3, 0.0),
    "canopy": (0.0, 5.0e-3, 0.0), "person": (0.0, 5.0e-3, 0.0),
}


def specular_amplitude(reflection_power: np.ndarray, roughness_m: np.ndarray, cos_inc: np.ndarray,
                       wavelength_m: float) -> np.ndarray:
    """Coherent (specular) amplitude reflection factor ``|Γ| · exp(−8 (π h cos θ / λ)²)`` (Ament's rough-surface
    factor: the specular share of the power is ``exp(−16 (π h cos θ / λ)²)``; the rest is diffuse)."""
    g = np.sqrt(np.clip(reflection_power, 0.0, 1.0))
    return g * np.exp(-8.0 * (np.pi * roughness_m * np.clip(cos_inc, 0.0, 1.0) / wavelength_m) ** 2)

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


def box_faces(c, h, yaw) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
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
    for o, e1, e2, n in box_faces(c, np.asarray(h, float), yaw):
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
