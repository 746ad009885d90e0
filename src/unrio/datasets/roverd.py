"""The roverd on-disk layout (IQ1M; also what the simulator writes): low-level channel I/O.

A *sensor* is a folder holding ``meta.json`` which maps each channel name to
``{format, type, shape, desc}``. A channel is one little-endian file with one fixed-shape record per
frame: ``raw`` is a headerless C-order array (memory-mapped on read); ``lzmaf`` compresses every frame
separately with LZMA and keeps a ``<name>_i`` uint64 file of frame start offsets plus the end offset.
``ts`` is ``raw`` float64 seconds.

Writing streams frame by frame (memory does not grow with trace length); reading memory-maps.
"""

from __future__ import annotations

import json
import lzma
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from unrio.datasets.trace import GroundTruth, ImuSamples, Trace, TraceMeta, clean_imu, increasing_keep
from unrio.errors import DatasetError, FormatError
from unrio.radar.config import PRESETS, RadarConfig

META = "meta.json"


class ChannelSpec(BaseModel):
    """One channel of a sensor: ``format`` (raw | lzmaf), numpy ``type`` code, per-frame ``shape``."""

    model_config = ConfigDict(frozen=True)

    format: str = "raw"
    type: str
    shape: tuple[int, ...] = ()
    desc: str = ""

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(self.type).newbyteorder("<")

    @property
    def frame_bytes(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) * self.dtype.itemsize


def read_meta(sensor_dir: str | Path) -> dict[str, ChannelSpec]:
    """Parse ``<sensor_dir>/meta.json``; raises :class:`DatasetError` naming the file on any problem."""
    path = Path(sensor_dir) / META
    if not path.is_file():
        raise DatasetError(f"{path}: sensor metadata not found (a roverd sensor folder holds meta.json)")
    try:
        raw = json.loads(path.read_text())
        specs = {k: ChannelSpec(**v) for k, v in raw.items()}
    except (json.JSONDecodeError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: expected {{channel: {{format, type, shape, desc}}}}, found invalid "
                           f"content ({exc})") from exc
    for name, s in specs.items():
        if s.format not in ("raw", "lzmaf"):
            raise DatasetError(f"{path}: channel '{name}' field 'format': expected raw or lzmaf, found {s.format}")
    return specs


class RawChannel:
    """A memory-mapped ``raw`` channel: ``len()`` frames, ``ch[i]`` one frame, ``ch.array`` all (lazy)."""

    def __init__(self, path: Path, spec: ChannelSpec):
        self.path, self.spec = path, spec
        if not path.is_file():
            raise DatasetError(f"{path}: channel file not found (listed in {path.parent / META})")
        size = path.stat().st_size
        fb = spec.frame_bytes
        n, rem = divmod(size, fb) if fb else (0, 0)
        if rem:
            raise DatasetError(f"{path}: truncated frame {n}: file has {size} bytes, not a multiple of the "
                               f"{fb}-byte frame ({spec.type} {list(spec.shape)})")
        self._n = n
        self.array = (np.memmap(path, dtype=spec.dtype, mode="r", shape=(n, *spec.shape)) if n
                      else np.zeros((0, *spec.shape), dtype=spec.dtype))

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i: int) -> np.ndarray:
        if not -self._n <= i < self._n:
            raise DatasetError(f"{self.path}: frame {i} out of range (channel has {self._n} frames)")
        return np.asarray(self.array[i])

    def read_all(self) -> np.ndarray:
        return np.asarray(self.array)


class LzmafChannel:
    """An ``lzmaf`` channel: per-frame LZMA blobs indexed by ``<name>_i`` (uint64 offsets, N + 1 entries)."""

    def __init__(self, path: Path, spec: ChannelSpec):
        self.path, self.spec = path, spec
        idx_path = path.with_name(path.name + "_i")
        for p in (path, idx_path):
            if not p.is_file():
                raise DatasetError(f"{p}: lzmaf channel file not found (listed in {path.parent / META})")
        self.offsets = np.fromfile(idx_path, dtype="<u8")
        if self.offsets.size < 1 or np.any(np.diff(self.offsets.astype(np.int64)) < 0):
            raise DatasetError(f"{idx_path}: expected non-decreasing uint64 frame offsets, found "
                               f"{self.offsets[:8].tolist()}…")
        size = path.stat().st_size
        if int(self.offsets[-1]) > size:
            raise DatasetError(f"{path}: truncated: index says {int(self.offsets[-1])} bytes, file has {size}")
        self._n = self.offsets.size - 1

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i: int) -> np.ndarray:
        if not -self._n <= i < self._n:
            raise DatasetError(f"{self.path}: frame {i} out of range (channel has {self._n} frames)")
        i %= self._n
        a, b = int(self.offsets[i]), int(self.offsets[i + 1])
        with open(self.path, "rb") as f:
            f.seek(a)
            blob = f.read(b - a)
        try:
            data = lzma.decompress(blob)
        except lzma.LZMAError as exc:
            raise DatasetError(f"{self.path}: frame {i}: corrupt LZMA data ({exc})") from exc
        if len(data) != self.spec.frame_bytes:
            raise DatasetError(f"{self.path}: frame {i}: expected {self.spec.frame_bytes} bytes "
                               f"({self.spec.type} {list(self.spec.shape)}), found {len(data)}")
        return np.frombuffer(data, dtype=self.spec.dtype).reshape(self.spec.shape)

    def read_all(self) -> np.ndarray:
        return np.stack([self[i] for i in range(self._n)]) if self._n else np.zeros((0, *self.spec.shape))


Channel = RawChannel | LzmafChannel


def open_channel(sensor_dir: str | Path, name: str, meta: dict[str, ChannelSpec] | None = None) -> Channel:
    """Open one channel of a sensor folder for reading."""
    sensor_dir = Path(sensor_dir)
    meta = read_meta(sensor_dir) if meta is None else meta
    if name not in meta:
        raise DatasetError(f"{sensor_dir / META}: channel '{name}' not listed (has {sorted(meta)})")
    spec = meta[name]
    cls = RawChannel if spec.format == "raw" else LzmafChannel
    return cls(sensor_dir / name, spec)


class SensorWriter:
    """Stream frames of several channels into a new sensor folder.

    >>> w = SensorWriter(root / "radar", {"iq": ChannelSpec(type="i2", shape=(64, 3, 4, 512)),
    ...                                   "ts": ChannelSpec(type="f8")})
    >>> w.write(iq=frame, ts=t); w.close()
    """

    def __init__(self, sensor_dir: str | Path, channels: dict[str, ChannelSpec]):
        self.dir = Path(sensor_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.specs = dict(channels)
        (self.dir / META).write_text(json.dumps({k: v.model_dump() for k, v in self.specs.items()}, indent=2))
        self._files: dict[str, Any] = {}
        self._index: dict[str, Any] = {}
        self._offset: dict[str, int] = {}
        for name, spec in self.specs.items():
            self._files[name] = open(self.dir / name, "wb")
            if spec.format == "lzmaf":
                self._index[name] = open(self.dir / f"{name}_i", "wb")
                self._index[name].write(np.uint64(0).astype("<u8").tobytes())
                self._offset[name] = 0
        self.n_frames = 0

    def write(self, **frames: np.ndarray) -> None:
        """Append one frame to every channel (all channels must be given, in any order)."""
        if set(frames) != set(self.specs):
            raise FormatError(f"{self.dir}: expected one frame for each of {sorted(self.specs)}, found "
                              f"{sorted(frames)}")
        for name, value in frames.items():
            spec = self.specs[name]
            arr = np.asarray(value)
            if arr.shape != tuple(spec.shape):
                raise FormatError(f"{self.dir / name}: frame {self.n_frames}: expected shape {list(spec.shape)}, "
                                  f"found {list(arr.shape)}")
            data = np.ascontiguousarray(arr, dtype=spec.dtype).tobytes()
            if spec.format == "raw":
                self._files[name].write(data)
            else:
                blob = lzma.compress(data)
                self._files[name].write(blob)
                self._offset[name] += len(blob)
                self._index[name].write(np.uint64(self._offset[name]).astype("<u8").tobytes())
        self.n_frames += 1

    def close(self) -> None:
        for f in list(self._files.values()) + list(self._index.values()):
            f.close()

    def __enter__(self) -> SensorWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_pose_npz(path: str | Path, t: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray,
                   rot: np.ndarray, mask: np.ndarray, **extra: Any) -> None:
    """Write ``_radar/pose.npz`` (keys ``t, pos, vel, acc, rot, mask`` + extras) — map-frame pose rows at the
    sensor timestamps selected by ``mask``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, t=t, pos=pos, vel=vel, acc=acc, rot=rot, mask=mask, **extra)


# ======================================================================================================
# Trace reader: IQ1M (red-rover "roverd" layout) and the simulator's traces
# ======================================================================================================
#
# Conventions (DESIGN.md): radar, IMU (body) and LiDAR frames are FLU; ``T_a_b`` maps b-coordinates to a.

#: IQ1M default radar pose in the IMU (body) frame. red-rover.urdf gives all sensor rotations as identity
#: except the LiDAR (yaw π). The radar origin is listed as ``xyz="0.006 0 -0.011"`` while the comment beside
#: it says "60 mm in front, 110 mm below"; the two disagree by 10×, so the lever arm is UNCERTAIN. We take
#: the machine-readable URDF value; override with ``RoverdTrace(path, T_body_radar=...)`` if you know better.
IQ1M_T_BODY_RADAR = np.array([[1.0, 0, 0, 0.006], [0, 1.0, 0, 0.0], [0, 0, 1.0, -0.011], [0, 0, 0, 1.0]])

#: IQ1M default LiDAR pose in the radar frame: yaw π (URDF), zero translation (the LiDAR–radar offset is a
#: few cm and not confirmed from public files; it shifts depth labels by at most that much). Points are
#: computed in the Ouster *lidar* frame (encoder angle 2π(1 − m/W)), where the centre columns of the
#: destaggered image look along −x; with yaw π they become the radar's forward view, which matches nrdk
#: cropping the central half of the azimuth columns as the radar's field of view (inferred, not verified).
IQ1M_T_RADAR_LIDAR = np.array([[-1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])

#: IQ1M LiDAR maximum range used for depth labels when the trace has no radar range limit to apply.
_LIDAR_MAX_RANGE_M = 100.0


def _read_json(path: Path, what: str) -> dict:
    if not path.is_file():
        raise DatasetError(f"{path}: {what} not found")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: expected JSON ({what}), found invalid content ({exc})") from exc
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a JSON object ({what}), found {type(data).__name__}")
    return data


def radar_config_from_collect_yaml(path: str | Path) -> RadarConfig | None:
    """Build the radar config from a red-rover collection ``config.yaml`` (``radar.args.radar``: frequency GHz,
    idle/adc_start/ramp_end µs, freq_slope MHz/µs, adc_samples, sample_rate ksps, frame_length chirp loops,
    frame_period ms). Returns None if the file has no such section."""
    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise DatasetError(f"{path}: expected YAML (red-rover collection config), found invalid content "
                           f"({exc})") from exc
    try:
        r = doc["radar"]["args"]["radar"]
    except (KeyError, TypeError):
        return None
    try:
        cfg = RadarConfig(
            name="iq1m-config.yaml", start_frequency_hz=float(r["frequency"]) * 1e9,
            frequency_slope_hz_per_s=float(r["freq_slope"]) * 1e12,
            adc_sample_rate_hz=float(r["sample_rate"]) * 1e3, samples_per_chirp=int(r["adc_samples"]),
            chirp_loops=int(r["frame_length"]), tx_order=(0, 1, 2), rx_count=4,
            idle_time_s=float(r["idle_time"]) * 1e-6, ramp_end_time_s=float(r["ramp_end_time"]) * 1e-6,
            adc_start_time_s=float(r["adc_start_time"]) * 1e-6, frame_period_s=float(r["frame_period"]) * 1e-3)
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: section 'radar.args.radar': expected frequency, freq_slope, sample_rate, "
                           f"adc_samples, frame_length, idle_time, ramp_end_time, adc_start_time, "
                           f"frame_period; found {sorted(r) if isinstance(r, dict) else r} ({exc})") from exc
    # give it the preset's name when it is one of them
    for p in PRESETS.values():
        if all(np.isclose(getattr(p, f), getattr(cfg, f), rtol=1e-4) for f in
               ("frequency_slope_hz_per_s", "adc_sample_rate_hz", "idle_time_s", "ramp_end_time_s")) \
                and p.iq_shape == cfg.iq_shape:
            return p
    return cfg


def match_radar_preset(shape: list[int], range_resolution: float, doppler_resolution: float,
                       where: object = "radar.json", rtol: float = 0.02) -> RadarConfig:
    """Find the preset whose IQ shape, Δr and Δv match IQ1M ``radar.json`` intrinsics (``rtol`` relative)."""
    for p in PRESETS.values():
        if (tuple(int(s) for s in shape) == p.iq_shape
                and np.isclose(range_resolution, p.range_resolution_m, rtol=rtol)
                and np.isclose(doppler_resolution, p.velocity_resolution_mps, rtol=rtol)):
            return p
    known = {k: (list(p.iq_shape), round(p.range_resolution_m, 4), round(p.velocity_resolution_mps, 4))
             for k, p in PRESETS.items()}
    raise DatasetError(f"{where}: radar intrinsics shape={list(shape)}, range_resolution={range_resolution}, "
                       f"doppler_resolution={doppler_resolution} match no preset; expected one of {known} "
                       f"(or a 'config' key / a config.yaml with radar.args.radar)")


def load_radar_config(trace_dir: str | Path) -> RadarConfig:
    """The radar config of a roverd trace: ``radar/radar.json`` ``config`` key (simulated traces), else
    ``config.yaml`` ``radar.args.radar`` (red-rover collection config), else the preset matching the
    ``radar.json`` intrinsics ``shape / range_resolution / doppler_resolution``."""
    trace_dir = Path(trace_dir)
    rj_path = trace_dir / "radar" / "radar.json"
    rj = _read_json(rj_path, "radar intrinsics (keys shape, range_resolution, doppler_resolution)") \
        if rj_path.is_file() else None
    if rj is not None and "config" in rj:
        try:
            return RadarConfig(**rj["config"])
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"{rj_path}: field 'config': expected a RadarConfig, found invalid ({exc})") from exc
    yaml_path = trace_dir / "config.yaml"
    if yaml_path.is_file():
        cfg = radar_config_from_collect_yaml(yaml_path)
        if cfg is not None:
            if rj is not None and "shape" in rj and tuple(rj["shape"]) != cfg.iq_shape:
                raise DatasetError(f"{yaml_path}: radar shape {list(cfg.iq_shape)} disagrees with {rj_path} "
                                   f"shape {rj['shape']}")
            return cfg
    if rj is None:
        raise DatasetError(f"{rj_path}: radar intrinsics not found (expected radar/radar.json with keys shape, "
                           f"range_resolution, doppler_resolution[, config], or {yaml_path} with radar.args.radar)")
    try:
        return match_radar_preset(rj["shape"], float(rj["range_resolution"]), float(rj["doppler_resolution"]),
                                  where=rj_path)
    except KeyError as exc:
        raise DatasetError(f"{rj_path}: expected keys shape, range_resolution, doppler_resolution, found "
                           f"{sorted(rj)}") from exc


# ---- Ouster LiDAR -------------------------------------------------------------------------------------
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
        d = _read_json(path, "Ouster SensorInfo JSON (beam_altitude_angles, beam_azimuth_angles, "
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
    falling in each bin of :func:`unrio.radar.spectrum.bin_directions` (nearest bin in sine space, front
    hemisphere only); NaN where no point or beyond ``max_range_m``, and on invisible bins."""
    from unrio.radar.spectrum import bin_directions, direction_to_bin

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
    from unrio.radar.spectrum import bin_directions, direction_to_bin

    e0, a0 = img.shape
    dirs, valid = bin_directions(elevation_size, azimuth_size)
    e, a = direction_to_bin(dirs, e0, a0)
    ei = np.clip(np.rint(e).astype(int), 0, e0 - 1) if e0 > 1 else np.zeros(dirs.shape[:2], int)
    ai = np.clip(np.rint(a).astype(int), 0, a0 - 1) if a0 > 1 else np.zeros(dirs.shape[:2], int)
    out = np.asarray(img)[ei, ai].astype(np.float32)
    out[~valid] = np.nan
    return out


def _rotation_rates(t_s: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Body-frame angular velocity ``(N, 3)`` from rotations ``R_world_x (N, 3, 3)`` by central differences
    of ``log(R_kᵀ R_{k+1})``; NaN if fewer than 2 rows."""
    from scipy.spatial.transform import Rotation

    n = t_s.shape[0]
    if n < 2:
        return np.full((n, 3), np.nan)
    rot = Rotation.from_matrix(R)
    dt = np.diff(t_s)
    w_fwd = (rot[:-1].inv() * rot[1:]).as_rotvec() / dt[:, None]  # rate over each interval, x frame
    w = np.empty((n, 3))
    w[0], w[-1] = w_fwd[0], w_fwd[-1]
    if n > 2:
        w[1:-1] = 0.5 * (w_fwd[:-1] + w_fwd[1:])
    return w


class RoverdTrace(Trace):
    """A roverd trace folder: real IQ1M or a simulated trace (same layout; see the common brief / DESIGN.md).

    * radar: ``radar/{iq, ts, valid}`` memory-mapped; frames with non-increasing timestamps are dropped
      (``skipped['radar_ts_nonmonotonic']``); ``valid`` is exposed, not applied (users skip and count).
      Trace frame ``i`` is raw record ``raw_index[i]``.
    * config: see :func:`load_radar_config`.
    * IMU: ``imu/{acc, avel, rot, ts}``; rows with NaN dropped (``imu_nan``), non-increasing timestamps
      dropped (``imu_ts_nonmonotonic``). ``imu_orientation()`` gives the Xsens Euler angles.
    * ground truth: ``_radar/pose.npz`` rows at the radar frames selected by ``mask``;
      ``v_radar = R_world_radarᵀ · vel``; ``w_radar`` from ``_sim/w_radar`` else differentiated rotations.
    * extrinsics: ``_sim/sim.json`` ``T_body_radar`` (simulated) else :data:`IQ1M_T_BODY_RADAR` (uncertain
      lever arm); ``T_radar_lidar`` = :data:`IQ1M_T_RADAR_LIDAR` when a ``lidar`` sensor exists.
    * depth: ``_sim/depth`` (resampled nearest-bin if the grid differs), else from ``lidar/rng``.
    """

    def __init__(self, path: str | Path, *, radar: RadarConfig | None = None,
                 T_body_radar: np.ndarray | None = None, T_radar_lidar: np.ndarray | None = None):
        self.path = Path(path)
        if not self.path.is_dir():
            raise DatasetError(f"{self.path}: trace folder not found (expected a roverd trace folder holding "
                               f"radar/meta.json, imu/meta.json)")
        radar_dir = self.path / "radar"
        if not radar_dir.is_dir():
            raise DatasetError(f"{radar_dir}: radar sensor folder not found (expected radar/meta.json with "
                               f"channels iq, ts, valid)")
        rmeta = read_meta(radar_dir)
        for ch in ("iq", "ts"):
            if ch not in rmeta:
                raise DatasetError(f"{radar_dir / META}: expected channel '{ch}', found {sorted(rmeta)}")
        self.radar = radar if radar is not None else load_radar_config(self.path)
        iq_spec = rmeta["iq"]
        c, t, r, s = self.radar.iq_shape
        if tuple(iq_spec.shape) != (c, t, r, 2 * s) or np.dtype(iq_spec.type) != np.dtype("i2"):
            raise DatasetError(f"{radar_dir / META}: channel 'iq': expected i2 shape {[c, t, r, 2 * s]} for radar "
                               f"'{self.radar.name}', found {iq_spec.type} {list(iq_spec.shape)}")
        self._iq = open_channel(radar_dir, "iq", rmeta)
        ts = np.asarray(open_channel(radar_dir, "ts", rmeta).read_all(), dtype=np.float64).reshape(-1)
        valid = (np.asarray(open_channel(radar_dir, "valid", rmeta).read_all()).reshape(-1) != 0
                 if "valid" in rmeta else np.ones(ts.shape[0], dtype=bool))
        n = min(len(self._iq), ts.shape[0], valid.shape[0])
        self._count_skipped("radar_channel_length_mismatch",
                            max(len(self._iq), ts.shape[0], valid.shape[0]) - n, radar_dir)
        keep = increasing_keep(ts[:n])
        self._count_skipped("radar_ts_nonmonotonic", n - keep.shape[0], radar_dir / "ts")
        self.raw_index = keep
        self._t = ts[keep]
        self._valid = valid[keep]
        self._raw_to_frame = np.full(n, -1, dtype=np.int64)
        self._raw_to_frame[keep] = np.arange(keep.shape[0])

        sim_json = self.path / "_sim" / "sim.json"
        self.sim_info = _read_json(sim_json, "simulator metadata") if sim_json.is_file() else None
        if T_body_radar is not None:
            self.T_body_radar, ext_src = np.asarray(T_body_radar, dtype=np.float64), "argument"
        elif self.sim_info is not None and "T_body_radar" in self.sim_info:
            self.T_body_radar, ext_src = np.asarray(self.sim_info["T_body_radar"], dtype=np.float64), str(sim_json)
        else:
            self.T_body_radar, ext_src = IQ1M_T_BODY_RADAR.copy(), "IQ1M URDF default (lever arm uncertain)"
        if self.T_body_radar.shape != (4, 4):
            raise DatasetError(f"{ext_src}: field 'T_body_radar': expected 4×4, found {self.T_body_radar.shape}")
        has_lidar = (self.path / "lidar" / META).is_file()
        if T_radar_lidar is not None:
            self.T_radar_lidar = np.asarray(T_radar_lidar, dtype=np.float64)
        elif self.sim_info is not None and "T_radar_lidar" in self.sim_info:
            self.T_radar_lidar = np.asarray(self.sim_info["T_radar_lidar"], dtype=np.float64)
        else:
            self.T_radar_lidar = IQ1M_T_RADAR_LIDAR.copy() if has_lidar else None

        kind = "sim" if self.sim_info is not None else "iq1m"
        self.meta = TraceMeta(kind=kind, name=self.path.name, extra={
            "format": "roverd", "radar_preset": self.radar.name, "extrinsic_source": ext_src,
            "n_invalid_frames": int((~self._valid).sum()),
            **({"sim": self.sim_info} if self.sim_info is not None else {})})
        self._imu: ImuSamples | None = None
        self._gt: GroundTruth | None | bool = False
        self._lidar = None
        self._sim_channels: dict[str, Channel] | None = None

    # ---- radar ------------------------------------------------------------------------------------
    @property
    def radar_t_s(self) -> np.ndarray:
        return self._t

    @property
    def valid(self) -> np.ndarray:
        return self._valid

    def raw_iq(self, i: int) -> np.ndarray:
        """The stored int16 record ``[chirp, tx, rx, 2·sample]`` of frame ``i`` (a memmap view)."""
        if not 0 <= i < self.n_frames:
            raise DatasetError(f"{self.path / 'radar' / 'iq'}: frame {i} out of range ({self.n_frames} frames)")
        return self._iq[int(self.raw_index[i])]

    def iq(self, i: int) -> np.ndarray:
        from unrio.radar.iq import decode_iiqq

        return decode_iiqq(self.raw_iq(i), self.radar.iq_shape, what=f"{self.path / 'radar' / 'iq'} frame {i}")

    # ---- IMU --------------------------------------------------------------------------------------
    def _imu_channels(self) -> tuple[Path, dict[str, ChannelSpec]]:
        imu_dir = self.path / "imu"
        meta = read_meta(imu_dir)
        for ch in ("acc", "avel", "ts"):
            if ch not in meta:
                raise DatasetError(f"{imu_dir / META}: expected channels acc, avel, rot, ts; found {sorted(meta)}")
        return imu_dir, meta

    def imu(self) -> ImuSamples:
        if self._imu is None:
            imu_dir, meta = self._imu_channels()
            t = open_channel(imu_dir, "ts", meta).read_all()
            acc = open_channel(imu_dir, "acc", meta).read_all()
            gyro = open_channel(imu_dir, "avel", meta).read_all()
            n = min(t.shape[0], acc.shape[0], gyro.shape[0])
            self._count_skipped("imu_channel_length_mismatch", max(t.shape[0], acc.shape[0], gyro.shape[0]) - n,
                                imu_dir)
            imu, counts = clean_imu(t[:n], acc[:n], gyro[:n])
            for k, v in counts.items():
                self._count_skipped(k, v, imu_dir)
            self._imu = imu
        return self._imu

    def imu_orientation(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Xsens orientation: ``(t_s (N,), R_world_imu (N, 3, 3))`` from ``imu/rot`` Euler XYZ, or None."""
        from scipy.spatial.transform import Rotation

        imu_dir, meta = self._imu_channels()
        if "rot" not in meta:
            return None
        t = open_channel(imu_dir, "ts", meta).read_all().astype(np.float64)
        e = open_channel(imu_dir, "rot", meta).read_all().astype(np.float64)
        n = min(t.shape[0], e.shape[0])
        t, e = t[:n], e[:n]
        ok = np.isfinite(t) & np.isfinite(e).all(1)
        t, e = t[ok], e[ok]
        k = increasing_keep(t)
        return t[k], Rotation.from_euler("XYZ", e[k]).as_matrix()

    # ---- ground truth -----------------------------------------------------------------------------
    def _sim(self) -> dict[str, Channel] | None:
        if self._sim_channels is None:
            sim_dir = self.path / "_sim"
            if not (sim_dir / META).is_file():
                return None
            meta = read_meta(sim_dir)
            self._sim_channels = {k: open_channel(sim_dir, k, meta) for k in meta}
        return self._sim_channels

    def ground_truth(self) -> GroundTruth | None:
        if self._gt is not False:
            return self._gt  # type: ignore[return-value]
        path = self.path / "_radar" / "pose.npz"
        if not path.is_file():
            self._gt = None
            return None
        try:
            z = np.load(path)
            t, pos, vel, rot, mask = (np.asarray(z[k]) for k in ("t", "pos", "vel", "rot", "mask"))
        except (KeyError, ValueError, OSError) as exc:
            raise DatasetError(f"{path}: expected npz keys t, pos, vel, acc, rot, mask ({exc})") from exc
        mask = mask.astype(bool).reshape(-1)
        n_raw = self._raw_to_frame.shape[0]
        if mask.shape[0] < n_raw:
            mask = np.concatenate([mask, np.zeros(n_raw - mask.shape[0], bool)])
        raw_rows = np.flatnonzero(mask)
        if raw_rows.shape[0] != t.shape[0] or pos.shape != (t.shape[0], 3) or rot.shape != (t.shape[0], 3, 3) \
                or vel.shape != (t.shape[0], 3):
            raise DatasetError(f"{path}: expected mask.sum() == len(t) with pos/vel (N,3), rot (N,3,3); found "
                               f"mask.sum()={raw_rows.shape[0]}, t {t.shape}, pos {pos.shape}, vel {vel.shape}, "
                               f"rot {rot.shape}")
        in_range = raw_rows < n_raw
        frame = np.where(in_range, self._raw_to_frame[np.minimum(raw_rows, n_raw - 1)], -1)
        keep = frame >= 0  # rows whose radar frame was dropped (non-monotonic ts) go too
        self._count_skipped("gt_rows_of_dropped_frames", int((~keep).sum()), path)
        t, pos, vel, rot, frame, raw_rows = t[keep], pos[keep], vel[keep], rot[keep], frame[keep], raw_rows[keep]
        v_radar = np.einsum("nji,nj->ni", rot, vel)  # R_world_radarᵀ · v_world
        sim = self._sim()
        if sim is not None and "w_radar" in sim and len(sim["w_radar"]) >= n_raw:
            w = np.asarray(sim["w_radar"].read_all(), dtype=np.float64)[raw_rows]
        else:
            w = _rotation_rates(t.astype(np.float64), rot)
        self._gt = GroundTruth(t_s=t.astype(np.float64), frame_index=frame, p_world_radar=pos.astype(np.float64),
                               R_world_radar=rot.astype(np.float64), v_radar=v_radar, w_radar=w)
        return self._gt

    # ---- labels -----------------------------------------------------------------------------------
    def sim_labels(self, i: int) -> dict[str, np.ndarray] | None:
        """Simulator labels of frame ``i`` on the label grid: ``depth``, ``doppler`` (true radial velocity,
        m/s, NaN = no return) ``(E_out, A_out)`` float32, plus ``v_radar``/``w_radar`` (3,) if stored;
        None for real traces."""
        sim = self._sim()
        if sim is None:
            return None
        raw = int(self.raw_index[i])
        out = {}
        for k in ("depth", "doppler", "v_radar", "w_radar"):
            if k in sim:
                if raw >= len(sim[k]):
                    raise DatasetError(f"{sim[k].path}: frame {i} (raw {raw}) missing: channel has "
                                       f"{len(sim[k])} frames")
                out[k] = np.asarray(sim[k][raw])
        return out

    def _lidar_reader(self):
        if self._lidar is None:
            lidar_dir = self.path / "lidar"
            meta = read_meta(lidar_dir)
            if "rng" not in meta or "ts" not in meta:
                raise DatasetError(f"{lidar_dir / META}: expected channels rng, ts; found {sorted(meta)}")
            info = OusterInfo.from_json(lidar_dir / "lidar.json")
            rng = open_channel(lidar_dir, "rng", meta)
            ts = np.asarray(open_channel(lidar_dir, "ts", meta).read_all(), dtype=np.float64)
            n = min(len(rng), ts.shape[0])
            keep = increasing_keep(ts[:n])
            self._count_skipped("lidar_ts_nonmonotonic", n - keep.shape[0], lidar_dir / "ts")
            self._lidar = (info, rng, ts[keep], keep)
        return self._lidar

    def lidar_frame_for(self, i: int) -> int:
        """Raw LiDAR record nearest in time to radar frame ``i``."""
        _, _, ts, keep = self._lidar_reader()
        if ts.size == 0:
            raise DatasetError(f"{self.path / 'lidar'}: no LiDAR frames")
        t = self._t[i]
        k = int(np.clip(np.searchsorted(ts, t), 1, ts.size - 1)) if ts.size > 1 else 0
        if ts.size > 1 and abs(ts[k - 1] - t) <= abs(ts[k] - t):
            k -= 1
        return int(keep[k])

    def lidar_points_radar(self, i: int) -> np.ndarray:
        """Points ``(H·W, 3)`` of the LiDAR frame nearest to radar frame ``i``, in the radar frame (NaN rows =
        no return)."""
        info, rng, _, _ = self._lidar_reader()
        k = self.lidar_frame_for(i)
        rng_m = destagger(np.asarray(rng[k]), info.pixel_shift_by_row).astype(np.float64) * 1e-3
        p = ouster_points(rng_m, info, destaggered=True).reshape(-1, 3)
        T = self.T_radar_lidar if self.T_radar_lidar is not None else IQ1M_T_RADAR_LIDAR
        return p @ T[:3, :3].T + T[:3, 3]

    def depth(self, i: int, elevation_size: int, azimuth_size: int) -> np.ndarray | None:
        labels = self.sim_labels(i)
        if labels is not None and "depth" in labels:
            d = labels["depth"].astype(np.float32)
            if d.shape == (elevation_size, azimuth_size):
                return d
            if not (self.path / "lidar" / META).is_file():
                return resample_angle_image(d, elevation_size, azimuth_size)
        if (self.path / "lidar" / META).is_file():
            return points_to_depth_image(self.lidar_points_radar(i), elevation_size, azimuth_size,
                                         self.radar.max_range_m)
        return None


# ---- discovery and splits -----------------------------------------------------------------------------
def discover_traces(root: str | Path) -> list[Path]:
    """All trace folders under ``root`` (a folder holding ``radar/meta.json``): IQ1M's
    ``indoor/<building>/<trace>``, ``outdoor/<trace>``, ``bike/<trace>`` and any other depth. Sorted; a trace
    folder is not searched further; folders starting with ``_`` or ``.`` are skipped."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset root not found (expected a folder of traces, e.g. "
                           f"indoor/<building>/<trace>/radar/meta.json)")
    found: list[Path] = []

    def walk(d: Path) -> None:
        if (d / "radar" / META).is_file():
            found.append(d)
            return
        for c in sorted(d.iterdir()):
            if c.is_dir() and not c.name.startswith(("_", ".")):
                walk(c)

    walk(root)
    return found


def _split_leaves(node: Any, prefix: tuple[str, ...]) -> list[str]:
    if isinstance(node, str):
        return ["/".join((*prefix, node))]
    if isinstance(node, list):
        return [x for v in node for x in _split_leaves(v, prefix)]
    if isinstance(node, dict):
        return [x for k, v in node.items() for x in _split_leaves(v, (*prefix, str(k)))]
    return []


def load_split(yaml_path: str | Path, root: str | Path | None = None,
               splits: tuple[str, ...] = ("train", "val", "test")) -> dict[str, list[Path]]:
    """Read a train/val/test split file as in nrdk ``grt/config/traces/*.yaml``.

    The YAML may nest the split mapping under wrapper keys (``datamodule: traces: …``); under each split
    name, nested mappings give the path (``indoor: baker: [baker.1.fwd, …]`` → ``indoor/baker/baker.1.fwd``).
    Plain lists of names or relative paths work too. With ``root`` the names are resolved against the
    discovered traces (by relative path, else by unique folder name) and a missing trace raises
    :class:`DatasetError`; without it, relative paths are returned.
    """
    import yaml

    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise DatasetError(f"{yaml_path}: split file not found (expected YAML with train/val/test lists)")
    try:
        doc = yaml.safe_load(yaml_path.read_text())
    except yaml.YAMLError as exc:
        raise DatasetError(f"{yaml_path}: expected YAML, found invalid content ({exc})") from exc

    def find(node: Any) -> dict | None:
        if isinstance(node, dict):
            if any(k in node for k in splits):
                return node
            for v in node.values():
                r = find(v)
                if r is not None:
                    return r
        return None

    node = find(doc)
    if node is None:
        if isinstance(doc, list):
            node = {"all": doc}
        else:
            raise DatasetError(f"{yaml_path}: expected a mapping with keys {list(splits)} (or a list of traces), "
                               f"found {type(doc).__name__}")
    names = {k: _split_leaves(v, ()) for k, v in node.items() if k in splits or k == "all"}
    if root is None:
        return {k: [Path(n) for n in v] for k, v in names.items()}
    root = Path(root)
    traces = discover_traces(root)
    by_rel = {t.relative_to(root).as_posix(): t for t in traces}
    by_name: dict[str, list[Path]] = {}
    for t in traces:
        by_name.setdefault(t.name, []).append(t)
    out: dict[str, list[Path]] = {}
    for split, lst in names.items():
        res = []
        for n in lst:
            if n in by_rel:
                res.append(by_rel[n])
            elif len(by_name.get(Path(n).name, [])) == 1:
                res.append(by_name[Path(n).name][0])
            else:
                raise DatasetError(f"{yaml_path}: split '{split}': trace '{n}' not found under {root} "
                                   f"(expected a folder {root / n} holding radar/meta.json)")
        out[split] = res
    return out
