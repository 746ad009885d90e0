"""Ground-truth front end: the trace's radar velocity plus isotropic Gaussian noise (the upper bound)."""

from __future__ import annotations

import numpy as np

from unrio.velocity.measurement import Frame, Measurement, Rejection, VelocityMeasurement


class GroundTruthFrontEnd:
    """``v_radar`` from the frame's ground truth + ``N(0, σ² I)`` noise, reported with covariance ``σ² I``.

    ``sigma_mps`` σ (m/s); ``seed`` seeds the noise generator (one draw of 3 per frame with ground truth).
    Frames without ground truth give ``Rejection('no_ground_truth:<status>')``.
    """

    name = "gt"

    def __init__(self, sigma_mps: float = 0.05, seed: int = 0) -> None:
        self.sigma_mps = float(sigma_mps)
        self.rng = np.random.default_rng(seed)

    def __call__(self, frame: Frame) -> Measurement:
        g = frame.bundle.gt
        if g is None or not np.isfinite(g["v_radar"]).all():
            return Rejection(frame.t_s, f"no_ground_truth:{frame.bundle.gt_status}", self.name)
        v = np.asarray(g["v_radar"], dtype=float) + self.rng.normal(0.0, self.sigma_mps, 3)
        return VelocityMeasurement(frame.t_s, v, self.sigma_mps**2 * np.eye(3), self.name)

    def describe(self) -> dict:
        return {"name": self.name, "sigma_mps": self.sigma_mps}
