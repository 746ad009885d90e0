"""What every back end (pose graph, EKF-RIO) returns: per-frame states and an estimated trajectory."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from unrio.errors import EstimationError


@dataclass(frozen=True)
class State:
    """Estimated body (IMU) state at ``t_s``: ``p_world_body`` (m), ``R_world_body``, ``v_world`` (m/s),
    ``acc_bias`` (m/s²), ``gyro_bias`` (rad/s), optional 15×15 or smaller ``cov`` (None if not cheap)."""

    t_s: float
    p_world_body: np.ndarray
    R_world_body: np.ndarray
    v_world: np.ndarray
    acc_bias: np.ndarray
    gyro_bias: np.ndarray
    cov: np.ndarray | None = None


#: χ²(3) 99 % quantile: a consistent 3-D velocity innovation exceeds it on 1 % of the updates
NIS_BOUND_99 = 11.345


class NisStats:
    """Running statistics of the normalised innovation squared ``NIS = νᵀ S⁻¹ ν`` (3 dof) of the accepted
    velocity updates, in constant memory: ``n``, ``mean``, ``share_above`` (of :data:`NIS_BOUND_99`), ``max``.
    A consistent estimator has mean 3 and 1 % above the bound; an overconfident front end (Σ too small) has
    both far larger."""

    __slots__ = ("n", "total", "n_above", "max")

    def __init__(self) -> None:
        self.n, self.total, self.n_above, self.max = 0, 0.0, 0, 0.0

    def add(self, nis: float) -> None:
        if not np.isfinite(nis):
            return
        self.n += 1
        self.total += nis
        self.n_above += nis > NIS_BOUND_99
        self.max = max(self.max, nis)

    @property
    def mean(self) -> float | None:
        return self.total / self.n if self.n else None

    @property
    def share_above(self) -> float | None:
        return self.n_above / self.n if self.n else None


@dataclass(frozen=True)
class BackendCounters:
    """What every back end counts (a snapshot; :attr:`Backend.counters`): ``n_steps`` calls of ``step``,
    ``n_measurements`` velocity updates applied, ``n_rejected`` measurements refused (invalid, guard or gate),
    ``n_gated`` of those by a χ² gate, ``n_recovered`` recoveries from a numerical failure, ``n_init_frames``
    steps spent initialising; ``rejections`` counts refusals by reason. Innovation consistency of the
    accepted updates (:class:`NisStats`; None before the first): ``n_nis``, ``nis_mean``,
    ``nis_share_above_99`` (share above the χ²₃ 99 % bound 11.34), ``nis_max``. ``radar_yaw_rad``: the pose
    graph's array yaw estimate at the end (``PoseGraphConfig.estimate_radar_yaw``; None when not estimated)."""

    n_steps: int = 0
    n_measurements: int = 0
    n_rejected: int = 0
    n_gated: int = 0
    n_recovered: int = 0
    n_init_frames: int = 0
    rejections: dict[str, int] = field(default_factory=dict)
    n_nis: int = 0
    nis_mean: float | None = None
    nis_share_above_99: float | None = None
    nis_max: float | None = None
    radar_yaw_rad: float | None = None

    @staticmethod
    def nis_fields(stats: NisStats) -> dict:
        """The NIS fields of a snapshot from running statistics."""
        return {"n_nis": stats.n, "nis_mean": stats.mean, "nis_share_above_99": stats.share_above,
                "nis_max": stats.max if stats.n else None}

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class EstimatedTrajectory:
    """Timestamped poses ``t_s (N,)``, ``p (N, 3)``, ``q_wxyz (N, 4)`` of one frame (``frame``: body|radar)."""

    t_s: np.ndarray
    p: np.ndarray
    q_wxyz: np.ndarray
    frame: str = "body"

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if self.p.shape != (n, 3) or self.q_wxyz.shape != (n, 4):
            raise EstimationError(f"EstimatedTrajectory: expected p (N,3), q (N,4) with N={n}, found "
                                  f"{self.p.shape}, {self.q_wxyz.shape}")

    @classmethod
    def from_states(cls, states: list[State]) -> EstimatedTrajectory:
        t = np.array([s.t_s for s in states], dtype=float)
        p = np.array([s.p_world_body for s in states], dtype=float).reshape(-1, 3)
        q = Rotation.from_matrix(np.array([s.R_world_body for s in states]).reshape(-1, 3, 3)).as_quat()
        return cls(t, p, np.roll(q, 1, axis=1).reshape(-1, 4))

    @property
    def R(self) -> np.ndarray:
        return Rotation.from_quat(np.roll(self.q_wxyz, -1, axis=1)).as_matrix()

    def transformed(self, T_a_b: np.ndarray) -> EstimatedTrajectory:
        """Right-compose every pose with ``T_a_b`` (e.g. body poses × T_body_radar → radar poses)."""
        R = self.R
        p = self.p + R @ T_a_b[:3, 3]
        q = Rotation.from_matrix(R @ T_a_b[:3, :3]).as_quat()
        return EstimatedTrajectory(self.t_s.copy(), p, np.roll(q, 1, axis=1), self.frame)

    def to_tum(self, path: str | Path) -> None:
        """Write TUM format: ``t x y z qx qy qz qw`` per line."""
        q_xyzw = np.roll(self.q_wxyz, -1, axis=1)
        np.savetxt(path, np.column_stack([self.t_s, self.p, q_xyzw]), fmt="%.9f")

    @classmethod
    def from_tum(cls, path: str | Path, frame: str = "body") -> EstimatedTrajectory:
        d = np.loadtxt(path, ndmin=2)
        if d.shape[1] != 8:
            raise EstimationError(f"{path}: expected 8 TUM columns (t x y z qx qy qz qw), found {d.shape[1]}")
        return cls(d[:, 0], d[:, 1:4], np.roll(d[:, 4:8], 1, axis=1), frame)
