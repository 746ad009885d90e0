"""Shared value types of the floor: what readers, the simulator, front ends and back ends pass each other.

Frames and units (DESIGN.md): ``body`` is the IMU frame, all frames FLU, world z-up; SI units. These are plain
frozen dataclasses over numpy arrays with no behaviour beyond slicing, so every layer may import them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImuSamples:
    """IMU samples: ``t_s (N,)`` seconds, ``acc (N, 3)`` specific force (m/s², gravity included, IMU
    frame), ``gyro (N, 3)`` angular rate (rad/s, IMU frame). Timestamps strictly increasing."""

    t_s: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def slice(self, t0: float, t1: float) -> ImuSamples:
        """Samples with ``t0 < t ≤ t1`` (no interpolation; see :mod:`unrio.datasets.sync` for that)."""
        m = (self.t_s > t0) & (self.t_s <= t1)
        return ImuSamples(self.t_s[m], self.acc[m], self.gyro[m])


@dataclass(frozen=True)
class GroundTruth:
    """Radar ground truth at radar timestamps.

    ``frame_index (N,)`` maps each row to its radar frame (rows exist only inside the ground-truth span);
    ``p_world_radar (N, 3)`` m, ``R_world_radar (N, 3, 3)``, ``v_radar (N, 3)`` radar velocity in the radar
    frame (m/s), ``w_radar (N, 3)`` angular velocity in the radar frame (rad/s) or NaN if unknown.
    """

    t_s: np.ndarray
    frame_index: np.ndarray
    p_world_radar: np.ndarray
    R_world_radar: np.ndarray
    v_radar: np.ndarray
    w_radar: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass(frozen=True)
class RadarPoints:
    """A radar point cloud of one frame: ``t_s`` s, ``xyz (N, 3)`` m radar frame, ``doppler (N,)`` m/s
    (positive = range increasing), ``snr (N,)`` (dB or driver intensity)."""

    t_s: float
    xyz: np.ndarray
    doppler: np.ndarray
    snr: np.ndarray
