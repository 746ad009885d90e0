"""The Ouster LiDAR model of IQ1M (SensorInfo JSON, destaggering, range image → points) and the depth
labels on the radar's output angle grid (points → depth image, nearest-bin resampling)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from unrio.datasets.roverd.channels import read_json_object
from unrio.errors import DatasetError
from unrio.geometry import bin_directions, direction_to_bin


def _find_key(d: Any, key: str) -> Any:
    """Depth-first lookup of ``key`` in nested dicts (Ouster SensorInfo JSON differs between firmwares:
    top-level ``beam_altitude_angles`` / ``data_format.pixel_shift_by_row`` vs ``beam_intrinsics.*`` /
    ``lidar_data_format.*``)."""
    if isinstance(d, dict):
        if key in d:
            return d[key]
        for v in d.values():
            r = _find_key(v, key)
            if r is not None:
                return r
    return None


class OusterInfo:
    """The part of an Ouster SensorInfo JSON (``lidar/lidar.json``) needed to turn range images into points.

    ``altitude_deg (H,)``, ``azimuth_deg (H,)`` beam angles, ``pixel_shift_by_row (H,)``, ``columns`` W,
    ``beam_origin_m`` (lidar_origin_to_beam_origin, m).
    """

    def __init__(self, altitude_deg, azimuth_deg, pixel_shift_by_row, columns: int, beam_origin_m: float = 0.0,
                 where: object = "lidar.json"):
        self.altitude_deg = np.asarray(altitude_deg, dtype=np.float64)
        self.azimuth_deg = np.asarray(azimuth_deg, dtype=np.float64)
        self.pixel_shift_by_row = np.asarray(pixel_shift_by_row, dtype=np.int64)
        self.columns = int(columns)
        self.beam_origin_m = float(beam_origin_m)
        h = self.altitude_deg.shape[0]
        if not (self.azimuth_deg.shape[0] == self.pixel_shift_by_row.shape[0] == h) or h == 0:
            raise DatasetError(f"{where}: expected equal-length beam_altitude_angles, beam_azimuth_angles, "
                               f"pixel_shift_by_row; found {h}, {self.azimuth_deg.shape[0]}, "
                               f"{self.pixel_shift_by_row.shape[0]}")

    @property
    def rows(self) -> int:
        return int(self.altitude_deg.shape[0])

    @classmethod
    def from_json(cls, path: str | Path) -> OusterInfo:
        path = Path(path)
        d = read_json_object(path, "Ouster SensorInfo JSON (beam_altitude_angles, beam_azimuth_angles, "
                             "pixel_shift_by_row)")
        alt, az = _find_key(d, "beam_altitude_angles"), _find_key(d, "beam_azimuth_angles")
        shift = _find_key(d, "pixel_shift_by_row")
        if alt is None or az is None or shift is None:
            raise DatasetError(f"{path}: expected keys beam_altitude_angles, beam_azimuth_angles, "
                               f"pixel_shift_by_row; found top-level {sorted(d)}")
        cols = _find_key(d, "columns_per_frame")
        if cols is None:
            mode = _find_key(d, "lidar_mode") or "2048x10"
            try:
                cols = int(str(mode).split("x")[0])
            except ValueError as exc:
                raise DatasetError(f"{path}: field 'lidar_mode': expected '<cols>x<rate>', found {mode!r}") from exc
        n_mm = _find_key(d, "lidar_origin_to_beam_origin_mm") or 0.0
        return cls(alt, az, shift, int(cols), float(n_mm) * 1e-3, where=path)

    def to_json(self) -> dict:
        """SensorInfo-style JSON (legacy top-level layout) — used by fixture writers."""
        return {"beam_altitude_angles": self.altitude_deg.tolist(), "beam_azimuth_angles": self.azimuth_deg.tolist(),
                "lidar_origin_to_beam_origin_mm": self.beam_origin_m * 1e3, "lidar_mode": f"{self.columns}x10",
                "data_format": {"pixel_shift_by_row": self.pixel_shift_by_row.tolist(),
                                "columns_per_frame": self.columns, "pixels_per_column": self.rows}}


def destagger(image: np.ndarray, pixel_shift_by_row: np.ndarray, inverse: bool = False) -> np.ndarray:
    """Ouster destaggering: row ``u`` is rolled right by ``pixel_shift_by_row[u]`` (``inverse`` rolls back).

    ``destaggered[u, j] = staggered[u, (j − shift[u]) mod W]``.
    """
    image = np.asarray(image)
    out = np.empty_like(image)
    for u, s in enumerate(np.asarray(pixel_shift_by_row, dtype=np.int64)):
        out[u] = np.roll(image[u], -s if inverse else s)
    return out


def ouster_points(range_m: np.ndarray, info: OusterInfo, destaggered: bool = True) -> np.ndarray:
    """Range image (m, ``(H, W)``; 0 or NaN = no return) → points ``(H, W, 3)`` in the Ouster LiDAR frame.

    Ouster's model: measurement column ``m`` has encoder angle ``θ_e = 2π(1 − m/W)``; beam ``u`` adds the
    azimuth offset ``θ_a = −2π·azimuth_deg/360`` and has altitude ``φ = 2π·altitude_deg/360``;
    ``x = (r − n)cos(θ_e+θ_a)cos φ + n cos θ_e``, ``y = (r − n)sin(θ_e+θ_a)cos φ + n sin θ_e``,
    ``z = (r − n) sin φ`` with ``n`` the beam-origin offset. For a destaggered image, column ``j`` of row
    ``u`` holds measurement ``m = (j − shift[u]) mod W``. Points without a return are NaN.
    """
    r = np.asarray(range_m, dtype=np.float64)
    h, w = r.shape
    if h != info.rows or w != info.columns:
        raise DatasetError(f"lidar range image: expected shape [{info.rows}, {info.columns}] (lidar.json), "
                           f"found {list(r.shape)}")
    j = np.arange(w)[None, :]
    m = (j - info.pixel_shift_by_row[:, None]) % w if destaggered else np.broadcast_to(j, (h, w))
    th_e = 2 * np.pi * (1.0 - m / w)
    th = th_e + (-np.deg2rad(info.azimuth_deg))[:, None]
    phi = np.deg2rad(info.altitude_deg)[:, None]
    n = info.beam_origin_m
    rr = r - n
    pts = np.stack([rr * np.cos(th) * np.cos(phi) + n * np.cos(th_e),
                    rr * np.sin(th) * np.cos(phi) + n * np.sin(th_e),
                    np.broadcast_to(rr * np.sin(phi), (h, w))], axis=-1)
    pts[~(np.isfinite(r) & (r > 0))] = np.nan
    return pts


def points_to_depth_image(points_radar: np.ndarray, elevation_size: int, azimuth_size: int,
                          max_range_m: float) -> np.ndarray:
    """Points ``(…, 3)`` in the radar frame → depth image ``(E, A)`` (m): the minimum range of the points
    falling in each bin of :func:`unrio.geometry.bin_directions` (nearest bin in sine space, front
    hemisphere only); NaN where no point or beyond ``max_range_m``, and on invisible bins."""
    p = np.asarray(points_radar, dtype=np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(1)]
    r = np.linalg.norm(p, axis=1)
    ok = (r > 1e-6) & (r <= max_range_m) & (p[:, 0] > 0)
    p, r = p[ok], r[ok]
    depth = np.full(elevation_size * azimuth_size, np.inf)
    if r.size:
        e, a = direction_to_bin(p / r[:, None], elevation_size, azimuth_size)
        ei = np.rint(e).astype(np.int64) if elevation_size > 1 else np.zeros(r.size, np.int64)
        ai = np.rint(a).astype(np.int64) if azimuth_size > 1 else np.zeros(r.size, np.int64)
        inside = (ei >= 0) & (ei < elevation_size) & (ai >= 0) & (ai < azimuth_size)
        np.minimum.at(depth, ei[inside] * azimuth_size + ai[inside], r[inside])
    depth = depth.reshape(elevation_size, azimuth_size)
    _, valid = bin_directions(elevation_size, azimuth_size)
    depth[~np.isfinite(depth) | ~valid] = np.nan
    return depth.astype(np.float32)


def resample_angle_image(img: np.ndarray, elevation_size: int, azimuth_size: int) -> np.ndarray:
    """Nearest-bin resampling of an ``(E0, A0)`` image on the bin_directions grid to ``(E, A)``."""
    e0, a0 = img.shape
    dirs, valid = bin_directions(elevation_size, azimuth_size)
    e, a = direction_to_bin(dirs, e0, a0)
    ei = np.clip(np.rint(e).astype(int), 0, e0 - 1) if e0 > 1 else np.zeros(dirs.shape[:2], int)
    ai = np.clip(np.rint(a).astype(int), 0, a0 - 1) if a0 > 1 else np.zeros(dirs.shape[:2], int)
    out = np.asarray(img)[ei, ai].astype(np.float32)
    out[~valid] = np.nan
    return out
