"""The seam between front ends and back ends: one radar ego-velocity measurement per frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from unrio.errors import EstimationError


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
    """A frame for which an estimator produced no measurement, and why (counted by the pipelines)."""

    t_s: float
    reason: str
    source: str = ""


class VelocityEstimator:
    """Interface of a per-frame ego-velocity front end: ``estimator(t_s, iq) -> VelocityMeasurement | Rejection``.

    ``iq`` is one complex64 frame ``(chirp, tx, rx, sample)``. Estimators are stateful objects with no I/O;
    pipelines own the loop. Subclasses set ``name``.
    """

    name: str = "estimator"

    def __call__(self, t_s: float, iq: np.ndarray) -> VelocityMeasurement | Rejection:  # pragma: no cover
        raise NotImplementedError
