"""The back-end side of the seam: the :class:`Backend` Protocol and the one factory that builds back ends.

A back end turns IMU samples and radar velocity measurements into body states, one call per radar frame:
``step(imu, measurement | None, t_s) -> State``, and reports what it did through ``counters``
(:class:`~unrio.odometry.state.BackendCounters`). Both back ends share one constructor shape
``Backend(config, T_body_radar, imu_params)`` and keep their own divergence policy (the pose graph's guards
and counted recovery; the filter's χ² gate with its override).
"""

from __future__ import annotations

from typing import Literal, Protocol, runtime_checkable

import numpy as np

from unrio.errors import ConfigError
from unrio.odometry.ekf_rio import EkfRio, EkfRioConfig
from unrio.odometry.imu import ImuParams
from unrio.odometry.smoother import Odometry, PoseGraphConfig
from unrio.odometry.state import BackendCounters, State
from unrio.types import ImuSamples
from unrio.velocity.measurement import VelocityMeasurement

BackendKind = Literal["pgo", "ekf"]


@runtime_checkable
class Backend(Protocol):
    """Radar-inertial state estimator: one :meth:`step` per radar frame.

    ``imu``: the samples since the previous frame (IMU frame, boundary-interpolated); ``measurement``: the
    frame's radar velocity (None when the front end rejected the frame); ``t_s``: the frame time. Returns the
    body state at ``t_s`` (its ``t_s`` is NaN or not later than the previous one while initialising or when
    the step was refused).
    """

    @property
    def counters(self) -> BackendCounters: ...

    def step(self, imu: ImuSamples, measurement: VelocityMeasurement | None, t_s: float) -> State: ...


#: back-end kind → (class, its config class)
BACKENDS: dict[str, tuple[type, type]] = {"pgo": (Odometry, PoseGraphConfig), "ekf": (EkfRio, EkfRioConfig)}


def make_backend(kind: str, config: PoseGraphConfig | EkfRioConfig | None, T_body_radar: np.ndarray,
                 imu_params: ImuParams) -> Backend:
    """A fresh back end of ``kind`` (``pgo``: :class:`Odometry`, ``ekf``: :class:`EkfRio`); ``config`` None =
    that back end's defaults. :class:`ConfigError` names the field for an unknown kind or a config of the
    wrong type."""
    try:
        cls, cfg_cls = BACKENDS[kind]
    except KeyError:
        raise ConfigError(f"backend: field 'kind': expected one of {sorted(BACKENDS)}, found {kind!r}") from None
    if config is not None and not isinstance(config, cfg_cls):
        raise ConfigError(f"backend '{kind}': field 'config': expected {cfg_cls.__name__}, found "
                          f"{type(config).__name__}")
    return cls(config, np.asarray(T_body_radar, dtype=float), imu_params)
