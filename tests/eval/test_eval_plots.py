"""Figures render to PNG files without a display."""

from __future__ import annotations

import numpy as np

from unrio.eval.metrics import reliability_curve
from unrio.eval.plots import (
    TrajectoryPanel,
    VelocitySeries,
    plot_calibration,
    plot_trajectories,
    plot_velocity_errors,
)
from unrio.odometry.state import EstimatedTrajectory


def _tr(p):
    n = len(p)
    return EstimatedTrajectory(np.arange(n) * 0.05, p, np.tile([1.0, 0, 0, 0], (n, 1)))


def test_plots_write_pngs(tmp_path):
    t = np.linspace(0, 6, 120)
    gt = _tr(np.column_stack([np.cos(t), np.sin(t), 0 * t]))
    est = _tr(np.column_stack([1.1 * np.cos(t), np.sin(t), 0 * t]))
    p = plot_trajectories([TrajectoryPanel("a", gt, {"pc": est, "unrio-velocity": gt}, {"ekf-rio": "diverged"}),
                           TrajectoryPanel("b", gt, {"pc": est})], tmp_path / "traj.png")
    assert p.stat().st_size > 5000
    rng = np.random.default_rng(0)
    err = rng.normal(0, 0.1, (120, 3))
    s = {"unrio-velocity": VelocitySeries(t, err, np.full((120, 3), 0.1)), "pc": VelocitySeries(t, 2 * err)}
    assert plot_velocity_errors(s, tmp_path / "vel.png", title="x").stat().st_size > 5000
    curves = {"unrio-velocity": reliability_curve(err, np.full((120, 3), 0.1))}
    assert plot_calibration(curves, tmp_path / "cal.png").stat().st_size > 5000
