"""roverd channel I/O: ``meta.json``, ``raw`` / ``lzmaf`` channels, the streaming :class:`SensorWriter`.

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

from unrio.errors import DatasetError, FormatError

META = "meta.json"


def read_json_object(path: Path, what: str) -> dict:
    """Read a JSON file that must hold an object; :class:`DatasetError` naming ``path`` and ``what`` otherwise."""
    if not path.is_file():
        raise DatasetError(f"{path}: {what} not found")
    try:
        data = json.loads(path.read_text())
    except (ValueError, OSError) as exc:  # JSONDecodeError, UnicodeDecodeError, unreadable
        raise DatasetError(f"{path}: expected JSON ({what}), found invalid content ({exc})") from exc
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a JSON object ({what}), found {type(data).__name__}")
    return data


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
    """Parse ``<sensor_dir>/meta.json``; raises :class:`DatasetError` naming the file and field on any problem."""
    path = Path(sensor_dir) / META
    if not path.is_file():
        raise DatasetError(f"{path}: sensor metadata not found (a roverd sensor folder holds meta.json)")
    raw = read_json_object(path, "sensor metadata {channel: {format, type, shape, desc}}")
    specs = {}
    for name, v in raw.items():
        if not isinstance(v, dict):
            raise DatasetError(f"{path}: channel '{name}': expected an object {{format, type, shape, desc}}, found "
                               f"{type(v).__name__}")
        try:
            spec = ChannelSpec(**v)
            spec.frame_bytes  # noqa: B018 - validates the numpy type code and the shape
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"{path}: channel '{name}': expected {{format, type (numpy code), shape (list of "
                               f"ints ≥ 0), desc}}, found {v} ({exc})") from exc
        if any(d < 0 for d in spec.shape):
            raise DatasetError(f"{path}: channel '{name}' field 'shape': expected sizes ≥ 0, found {list(spec.shape)}")
        if spec.format not in ("raw", "lzmaf"):
            raise DatasetError(f"{path}: channel '{name}' field 'format': expected raw or lzmaf, found {spec.format}")
        specs[name] = spec
    return specs


class RawChannel:
    """A memory-mapped ``raw`` channel: ``len()`` frames, ``ch[i]`` one frame, ``ch.array`` all (lazy).

    A file that ends inside a record (a copy or recording cut short) keeps its whole records;
    ``partial_tail_bytes`` says how many bytes of the cut record were ignored (readers count it as skipped).
    """

    def __init__(self, path: Path, spec: ChannelSpec):
        self.path, self.spec = path, spec
        if not path.is_file():
            raise DatasetError(f"{path}: channel file not found (listed in {path.parent / META})")
        size = path.stat().st_size
        fb = spec.frame_bytes
        n, rem = divmod(size, fb) if fb else (0, size)
        self.partial_tail_bytes = int(rem)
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
        idx_size = idx_path.stat().st_size
        self.offsets = np.fromfile(idx_path, dtype="<u8", count=idx_size // 8)
        if self.offsets.size < 1 or np.any(np.diff(self.offsets.astype(np.int64)) < 0):
            raise DatasetError(f"{idx_path}: expected non-decreasing uint64 frame offsets, found "
                               f"{self.offsets[:8].tolist()}…")
        size = path.stat().st_size
        # frames whose data (or index entry) was cut off are dropped, whole frames stay readable
        n = int(np.searchsorted(self.offsets, size, side="right")) - 1
        self.partial_tail_bytes = int(size - self.offsets[n]) + idx_size % 8 + 8 * (self.offsets.size - 1 - n)
        self._n = max(n, 0)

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
