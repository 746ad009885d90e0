"""A tiny in-memory trace of static point scatterers (closed-form IQ) for the model tests.

Its own module (not ``conftest``): test files import it by name, and pytest can load several directories'
``conftest`` modules in one session, where ``from conftest import …`` would find another directory's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from unrio.datasets.trace import Trace, TraceMeta
from unrio.geometry import direction_to_bin
from unrio.radar.config import RadarConfig
from unrio.radar.synth import point_targets_iq
from unrio.types import GroundTruth, ImuSamples


class PointTrace(Trace):
    """``n`` frames, each a few static scatterers seen from a radar moving with a per-frame velocity.

    Labels as the simulator writes them: depth (m) and true radial velocity (m/s) on the (8, 32) grid at the
    scatterers' bins, NaN elsewhere.
    """

    def __init__(self, path: Path, radar: RadarConfig, n: int = 6, seed: int = 0, n_targets: int = 5):
        self.path = Path(path)
        self.radar = radar
        self.meta = TraceMeta(kind="sim", name=self.path.name, extra={"sim": {"suite": "unit", "split": "train",
                                                                              "seed": seed}})
        self.T_body_radar = np.eye(4)
        rng = np.random.default_rng(seed)
        vmax = radar.max_velocity_mps
        self._v = rng.uniform(-0.6 * vmax, 0.6 * vmax, size=(n, 3)) * np.array([1.0, 1.0, 0.2])
        self._t = np.arange(n) * radar.frame_period_s
        r_hi = 0.1 * radar.max_range_m
        self._targets = []
        for i in range(n):
            tg = []
            for _ in range(n_targets):
                az, el = rng.uniform(-0.8, 0.8), rng.uniform(-0.3, 0.3)
                u = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
                tg.append({"range_m": float(rng.uniform(0.3, r_hi)), "azimuth_rad": az, "elevation_rad": el,
                           "velocity_mps": float(-self._v[i] @ u), "amplitude": 100.0, "_u": u})
            self._targets.append(tg)

    @property
    def radar_t_s(self) -> np.ndarray:
        return self._t

    def iq(self, i: int) -> np.ndarray:
        tg = [{k: v for k, v in t.items() if not k.startswith("_")} for t in self._targets[i]]
        return point_targets_iq(self.radar, tg, noise_std=0.5, seed=i)

    def imu(self) -> ImuSamples:
        return ImuSamples(self._t, np.zeros((len(self._t), 3)), np.zeros((len(self._t), 3)))

    def ground_truth(self) -> GroundTruth:
        n = len(self._t)
        return GroundTruth(self._t, np.arange(n), np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), self._v,
                           np.zeros((n, 3)))

    def sim_labels(self, i: int) -> dict:
        depth = np.full((8, 32), np.nan, np.float32)
        dop = np.full((8, 32), np.nan, np.float32)
        for t in self._targets[i]:
            e, a = direction_to_bin(t["_u"], 8, 32)
            e, a = int(np.clip(np.round(e), 0, 7)), int(np.clip(np.round(a), 0, 31))
            depth[e, a] = t["range_m"]
            dop[e, a] = t["velocity_mps"]
        return {"depth": depth, "doppler": dop}
