"""The seam between front ends and back ends: one radar ego-velocity measurement per frame.

A **front end** is any object implementing :class:`FrontEnd`: ``front_end(frame) -> VelocityMeasurement |
Rejection`` for one :class:`Frame`, plus ``name`` and ``describe()``. Front ends are stateful objects with no
I/O; the runner owns the loop. Several front ends may share expensive per-frame work (one network pass
feeding several read-outs, one CFAR cloud feeding two back ends) through :meth:`Frame.memo`, which caches a
value for the lifetime of the frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Protocol, TypeVar, runtime_checkable

import numpy as np

from unrio.datasets.sync import FrameBundle
from unrio.datasets.trace import Trace
from unrio.errors import EstimationError
from unrio.types import RadarPoints

T = TypeVar("T")


@dataclass(frozen=True)
class VelocityMeasurement:
    """Radar ego-velocity ``v_radar`` (m/s, radar frame, FLU) at time ``t_s`` with its 3×3 covariance.

    ``source`` names the estimator; ``info`` carries estimator-specific diagnostics (inlier count, …).
    """

    t_s: float
    v_radar: np.ndarray
    cov: np.ndarray
    source: str = ""
    info: dict = field(default_factory=dict)

    def validate(self) -> None:
        """Raise :class:`EstimationError` unless finite, shaped (3,)/(3, 3) and positive definite."""
        v = np.asarray(self.v_radar, dtype=float)
        c = np.asarray(self.cov, dtype=float)
        if v.shape != (3,) or c.shape != (3, 3):
            raise EstimationError(f"VelocityMeasurement(t={self.t_s}): expected v (3,) and cov (3, 3), "
                                  f"found {v.shape} and {c.shape}")
        if not (np.isfinite(v).all() and np.isfinite(c).all() and np.isfinite(self.t_s)):
            raise EstimationError(f"VelocityMeasurement(t={self.t_s}): field 'v_radar/cov': expected finite "
                                  f"values, found v={v.tolist()}")
        sym = 0.5 * (c + c.T)
        if not np.allclose(c, c.T, rtol=1e-6, atol=1e-12) or np.linalg.eigvalsh(sym).min() <= 0:
            raise EstimationError(f"VelocityMeasurement(t={self.t_s}): field 'cov': expected symmetric positive "
                                  f"definite, found eigenvalues {np.linalg.eigvalsh(sym).tolist()}")

    def is_valid(self) -> bool:
        try:
            self.validate()
        except EstimationError:
            return False
        return True


@dataclass(frozen=True)
class Rejection:
    """A frame for which a front end produced no measurement, and why (counted by the runner)."""

    t_s: float
    reason: str
    source: str = ""


Measurement = VelocityMeasurement | Rejection


@dataclass
class Frame:
    """One radar frame as a front end sees it: the trace it comes from and its synchronised bundle.

    ``iq()`` reads and decodes the frame once (cached, its cost added to ``io_s``); ``points()`` is the
    point cloud of point-cloud traces; ``memo(key, fn)`` caches per-frame work shared by front ends.
    """

    trace: Trace
    bundle: FrameBundle
    io_s: float = 0.0
    _iq: np.ndarray | None = None
    _memo: dict[Hashable, object] = field(default_factory=dict)
    #: seconds each memoised value took to compute
    memo_s: dict[Hashable, float] = field(default_factory=dict)
    _used: set[Hashable] = field(default_factory=set)
    _fresh_s: float = 0.0
    _depth: int = 0

    @property
    def t_s(self) -> float:
        return float(self.bundle.t_s)

    @property
    def index(self) -> int:
        return int(self.bundle.index)

    def iq(self) -> np.ndarray:
        """Complex64 IQ ``(chirp, tx, rx, sample)`` of this frame (read on first use)."""
        if self._iq is None:
            t0 = time.perf_counter()
            self._iq = self.trace.iq(self.index)
            self.io_s += time.perf_counter() - t0
        return self._iq

    def points(self) -> RadarPoints:
        """The radar point cloud of this frame (point-cloud traces)."""
        return self.trace.points(self.index)

    def memo(self, key: Hashable, fn: Callable[[], T]) -> T:
        """``fn()`` once per frame and key; later calls with the same key return the cached value."""
        top = self._depth == 0
        if top:
            self._used.add(key)
        if key not in self._memo:
            self._depth += 1
            t0 = time.perf_counter()
            try:
                self._memo[key] = fn()
            finally:
                self._depth -= 1
            self.memo_s[key] = time.perf_counter() - t0
            if top:
                self._fresh_s += self.memo_s[key]
        return self._memo[key]  # type: ignore[return-value]

    def timed_call(self, front_end: FrontEnd) -> tuple[Measurement, float]:
        """``front_end(self)`` and its cost in seconds, charged the full compute time of every shared value it
        used directly (so two front ends sharing one network pass both report the pass)."""
        self._used, self._fresh_s = set(), 0.0
        t0 = time.perf_counter()
        out = front_end(self)
        dt = time.perf_counter() - t0
        shared = sum(self.memo_s.get(k, 0.0) for k in self._used)
        return out, dt - self._fresh_s + shared

    def timed_call_once(self, front_end: FrontEnd) -> tuple[Measurement, float]:
        """:meth:`timed_call` at most once per frame and front end, under the key a :class:`ConstantCovariance` arm
        over it reads (``("frontend", id(front_end))``): a front end with state (the refined read-outs' tracks) runs
        once per frame however many arms use it; a second call returns the first's answer and cost."""
        key = ("frontend", id(front_end))
        if key in self._memo:
            return self._memo[key], self.memo_s.get(key, 0.0)  # type: ignore[return-value]
        out, cost = self.timed_call(front_end)
        self._memo[key], self.memo_s[key] = out, cost
        return out, cost


@runtime_checkable
class FrontEnd(Protocol):
    """A per-frame ego-velocity source: ``front_end(frame) -> VelocityMeasurement | Rejection``.

    ``name`` identifies it in run directories; ``describe()`` returns its resolved settings (JSON-able).
    """

    name: str

    def __call__(self, frame: Frame) -> Measurement: ...

    def describe(self) -> dict: ...


class ConstantCovariance:
    """A front end that reports another front end's velocity with a fixed covariance ``cov (3, 3)`` (m/s)²
    (the ablations' Σ̄ arms). Shares the wrapped front end's per-frame result through :meth:`Frame.memo`."""

    def __init__(self, inner: FrontEnd, cov: np.ndarray, name: str) -> None:
        self.inner = inner
        self.cov = np.asarray(cov, dtype=float).reshape(3, 3)
        self.name = name

    def __call__(self, frame: Frame) -> Measurement:
        m = frame.memo(("frontend", id(self.inner)), lambda: self.inner(frame))
        if not isinstance(m, VelocityMeasurement):
            return m
        return VelocityMeasurement(m.t_s, m.v_radar, self.cov.copy(), m.source + "@const", m.info)

    def describe(self) -> dict:
        return {**self.inner.describe(), "name": self.name, "cov_override": self.cov.tolist()}
