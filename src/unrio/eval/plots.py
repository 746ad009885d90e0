"""Figures (matplotlib, Agg backend): trajectories vs ground truth, velocity error with ±σ bands, calibration.

Method colours come from :data:`unrio.runner.methods.METHODS` so a method looks the same in every
figure. Functions take plain arrays / :class:`EstimatedTrajectory` and a PNG path, and return the path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from unrio.odometry.state import EstimatedTrajectory
from unrio.runner.methods import color, label, sort_methods

AXES = ("x", "y", "z")


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: str | Path, dpi: int) -> Path:
    """Write ``fig`` to ``path`` (parents created), close it, return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


@dataclass
class TrajectoryPanel:
    """One trace: ground truth and the *aligned* estimates (``failed``: method → reason, drawn in the legend)."""

    title: str
    gt: EstimatedTrajectory
    estimates: dict[str, EstimatedTrajectory] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)


def plot_trajectories(panels: list[TrajectoryPanel], path: str | Path, *, cols: int | None = None,
                      panel_size: float = 3.6, dpi: int = 110) -> Path:
    """Top view (x–y, m) of each trace: ground truth dashed black, each method a solid line in its colour."""
    plt = _plt()
    n = max(len(panels), 1)
    cols = cols or min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(panel_size * cols, panel_size * rows + 0.6), squeeze=False)
    methods = sort_methods({m for p in panels for m in (*p.estimates, *p.failed)})
    for ax, panel in zip(axes.ravel(), panels, strict=False):
        ax.plot(panel.gt.p[:, 0], panel.gt.p[:, 1], "k--", lw=1.4, label="ground truth", zorder=5)
        for m in methods:
            if m in panel.estimates:
                e = panel.estimates[m]
                ax.plot(e.p[:, 0], e.p[:, 1], "-", color=color(m), lw=1.1, label=label(m))
        ax.plot(panel.gt.p[:1, 0], panel.gt.p[:1, 1], "ko", ms=4)
        span = np.ptp(panel.gt.p[:, :2], axis=0).max() if len(panel.gt.p) else 1.0
        c = 0.5 * (panel.gt.p[:, :2].min(0) + panel.gt.p[:, :2].max(0)) if len(panel.gt.p) else np.zeros(2)
        half = 0.5 * max(span, 1.0) * 1.35
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
        ax.set_aspect("equal")
        title = panel.title if not panel.failed else panel.title + "\nfailed: " + ", ".join(
            label(m) for m in sort_methods(panel.failed))
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    handles = [plt.Line2D([], [], color="k", ls="--", label="ground truth")]
    handles += [plt.Line2D([], [], color=color(m), label=label(m)) for m in methods]
    ncol = max(1, min(len(handles), 2 * cols))
    leg_rows = math.ceil(len(handles) / ncol)
    fig_h = panel_size * rows + 0.6
    fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, min(0.4, (0.22 * leg_rows + 0.1) / fig_h), 1, 1))
    return _save(plt, fig, path, dpi)


@dataclass
class VelocitySeries:
    """A method's per-frame velocity error ``err (N, 3)`` (estimate − truth, m/s) and ``sigma (N, 3)`` or None."""

    t_s: np.ndarray
    err: np.ndarray
    sigma: np.ndarray | None = None


def plot_velocity_errors(series: dict[str, VelocitySeries], path: str | Path, *, title: str = "",
                         axes_shown: tuple[int, ...] = (0, 1, 2), dpi: int = 110) -> Path:
    """One row per axis: error over time (line) with its ±σ band (shaded) per method."""
    plt = _plt()
    fig, axes = plt.subplots(len(axes_shown), 1, figsize=(9, 2.0 * len(axes_shown) + 0.5), sharex=True,
                             squeeze=False)
    for row, k in zip(axes[:, 0], axes_shown, strict=True):
        for m in sort_methods(series):
            s = series[m]
            t = s.t_s - (min(v.t_s[0] for v in series.values() if len(v.t_s)) if len(s.t_s) else 0)
            row.plot(t, s.err[:, k], color=color(m), lw=0.8, label=label(m))
            if s.sigma is not None:
                row.fill_between(t, -s.sigma[:, k], s.sigma[:, k], color=color(m), alpha=0.15, lw=0)
        row.axhline(0, color="k", lw=0.5)
        row.set_ylabel(f"v_{AXES[k]} error (m/s)", fontsize=8)
        lim = np.nanpercentile(np.abs(np.concatenate([s.err[:, k] for s in series.values()])), 99) \
            if series else 1.0
        if np.isfinite(lim) and lim > 0:
            row.set_ylim(-1.5 * lim, 1.5 * lim)
        row.grid(alpha=0.3)
        row.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, ncol=4, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)", fontsize=8)
    if title:
        axes[0, 0].set_title(title + " — error with ±1σ bands", fontsize=9)
    fig.tight_layout()
    return _save(plt, fig, path, dpi)


def plot_calibration(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: str | Path, *, title: str = "",
                     dpi: int = 110) -> Path:
    """Reliability diagram: observed share of errors inside the nominal two-sided interval vs its level
    (``curves``: method → ``(levels, observed)`` from :func:`unrio.eval.metrics.reliability_curve`)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.2, 4.2))
    ax.plot([0, 1], [0, 1], "k--", lw=1, label="ideal")
    for m in sort_methods(curves):
        lv, obs = curves[m]
        ax.plot(lv, obs, "o-", ms=3, color=color(m), label=label(m))
    ax.set_xlabel("nominal confidence level", fontsize=8)
    ax.set_ylabel("observed share within interval", fontsize=8)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title or "Velocity uncertainty calibration", fontsize=9)
    fig.tight_layout()
    return _save(plt, fig, path, dpi)
