"""The one Trace interface every reader implements and everything downstream uses.

Frames and names (DESIGN.md): ``body`` is the IMU frame, all frames FLU, world z-up.
``T_body_radar`` is the pose of the radar in the body (IMU) frame (the radar→IMU extrinsic: it maps radar
coordinates to body coordinates). Ground truth is the *radar* pose in the world at radar timestamps.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from unrio.errors import DatasetError
from unrio.radar.config import RadarConfig
from unrio.types import GroundTruth, ImuSamples, RadarPoints

log = logging.getLogger("unrio.datasets")


@dataclass
class TraceMeta:
    """Free-form description: dataset kind, name, split, motion kind, simulator seed, …"""

    kind: str
    name: str
    extra: dict = field(default_factory=dict)


class Trace(ABC):
    """A recorded (or simulated) sequence. Radar frames are read lazily by index.

    Subclasses set ``path``, ``radar`` (None for point-cloud-only traces), ``meta``, ``T_body_radar``
    (4×4), ``T_radar_lidar`` (4×4 or None) and implement the abstract methods.
    """

    path: Path
    radar: RadarConfig | None
    meta: TraceMeta
    T_body_radar: np.ndarray
    T_radar_lidar: np.ndarray | None = None

    @property
    def has_iq(self) -> bool:
        return self.radar is not None

    @property
    def skipped(self) -> dict[str, int]:
        """Counts of records dropped while reading (e.g. ``radar_ts_nonmonotonic``, ``imu_nan``), by reason."""
        return self.__dict__.setdefault("_skipped", {})

    def _count_skipped(self, reason: str, n: int, where: object = None) -> None:
        """Record ``n`` dropped records under ``reason`` and log one warning naming ``where``."""
        if n <= 0:
            return
        self.skipped[reason] = self.skipped.get(reason, 0) + int(n)
        log.warning("%s: dropped %d record(s): %s", where if where is not None else self.path, n, reason)

    @property
    @abstractmethod
    def radar_t_s(self) -> np.ndarray:
        """``(n_frames,)`` radar frame timestamps (s), strictly increasing."""

    @property
    def n_frames(self) -> int:
        return int(self.radar_t_s.shape[0])

    @property
    def valid(self) -> np.ndarray:
        """``(n_frames,)`` bool: False for frames with dropped packets (to be skipped and counted)."""
        return np.ones(self.n_frames, dtype=bool)

    def iq(self, i: int) -> np.ndarray:
        """Complex64 IQ ``(chirp, tx, rx, sample)`` of frame ``i``."""
        raise DatasetError(f"{self.path}: trace kind '{self.meta.kind}' has no raw IQ")

    def points(self, i: int) -> RadarPoints:
        """The radar point cloud of frame ``i`` (point-cloud traces)."""
        raise DatasetError(f"{self.path}: trace kind '{self.meta.kind}' has no radar point clouds")

    @abstractmethod
    def imu(self) -> ImuSamples:
        """All IMU samples of the trace (cleaned: sorted, de-duplicated, finite)."""

    def ground_truth(self) -> GroundTruth | None:
        """Ground truth at radar timestamps, or None if the trace has none."""
        return None

    def depth(self, i: int, elevation_size: int, azimuth_size: int) -> np.ndarray | None:
        """Depth image (m) on the (elevation, azimuth) output grid of :func:`unrio.geometry.bin_directions`,
        NaN where invalid (no return / beyond max range); None if the trace has no depth."""
        return None

    def __len__(self) -> int:
        return self.n_frames

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.path}, {self.n_frames} frames, kind={self.meta.kind})"


# ---- cleaning helpers shared by the readers -----------------------------------------------------------
def increasing_keep(t_s: np.ndarray) -> np.ndarray:
    """Indices of the samples to keep so that timestamps are finite and strictly increasing.

    A sample is kept when it is later than every sample kept before it; duplicates and backward jumps
    are dropped (the earlier sample wins). Returns an int64 index array into ``t_s``.
    """
    t = np.asarray(t_s, dtype=np.float64)
    fin = np.isfinite(t)
    if t.size == 0:
        return np.zeros(0, dtype=np.int64)
    tt = np.where(fin, t, -np.inf)
    prev_max = np.maximum.accumulate(np.concatenate([[-np.inf], tt[:-1]]))
    keep = fin & (tt > prev_max)
    return np.flatnonzero(keep).astype(np.int64)


def clean_imu(t_s: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> tuple[ImuSamples, dict[str, int]]:
    """Drop non-finite rows, then non-increasing timestamps. Returns the samples and counts by reason
    (``imu_nan``, ``imu_ts_nonmonotonic``)."""
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    acc = np.asarray(acc, dtype=np.float64).reshape(-1, 3)
    gyro = np.asarray(gyro, dtype=np.float64).reshape(-1, 3)
    if not (t.shape[0] == acc.shape[0] == gyro.shape[0]):
        raise DatasetError(f"IMU: expected equal sample counts for t/acc/gyro, found "
                           f"{t.shape[0]}/{acc.shape[0]}/{gyro.shape[0]}")
    fin = np.isfinite(t) & np.isfinite(acc).all(1) & np.isfinite(gyro).all(1)
    counts = {"imu_nan": int((~fin).sum())}
    t, acc, gyro = t[fin], acc[fin], gyro[fin]
    keep = increasing_keep(t)
    counts["imu_ts_nonmonotonic"] = int(t.shape[0] - keep.shape[0])
    return ImuSamples(t[keep], acc[keep], gyro[keep]), counts
