"""LiDAR-like labels on the model's output angle grid: depth and TRUE radial velocity per angle bin.

For each bin of :func:`unrio.geometry.bin_directions` ``(E, A)`` a ray is cast from the radar through
the scene at time ``t`` (dynamic objects at their pose at ``t``). ``depth`` is the hit distance (m) — NaN for
no hit, beyond ``max_range_m`` or an invalid bin. ``doppler`` is the radial velocity (m/s, positive = range
increasing) of the surface the bin sees: ``(v_object − v_radar) · u`` in the world, so it equals
``−v_radar · u`` on static geometry and differs exactly where a moving object is.
"""

from __future__ import annotations

import numpy as np

from unrio.geometry import bin_directions
from unrio.sim.world import Scene


def label_images(scene: Scene, t: float, p_world_radar: np.ndarray, R_world_radar: np.ndarray,
                 v_world_radar: np.ndarray, elevation_size: int, azimuth_size: int, max_range_m: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(depth (E, A) f4, doppler (E, A) f4, dynamic (E, A) bool)`` at time ``t``."""
    dirs, valid = bin_directions(elevation_size, azimuth_size)
    u_w = dirs.reshape(-1, 3) @ np.asarray(R_world_radar).T
    prims, dyn_mask, vel = scene.primitives_at(t)
    t_hit, idx = prims.raycast(np.asarray(p_world_radar, float), u_w, max_t=max_range_m)
    hit = np.isfinite(t_hit) & valid.reshape(-1)
    v_obj = np.where(hit[:, None], vel[np.clip(idx, 0, None)], 0.0)
    dop = np.einsum("ij,ij->i", v_obj - np.asarray(v_world_radar)[None], u_w)
    depth = np.where(hit, t_hit, np.nan).reshape(elevation_size, azimuth_size).astype(np.float32)
    doppler = np.where(hit, dop, np.nan).reshape(elevation_size, azimuth_size).astype(np.float32)
    dynamic = (hit & dyn_mask[np.clip(idx, 0, None)]).reshape(elevation_size, azimuth_size)
    return depth, doppler, dynamic
