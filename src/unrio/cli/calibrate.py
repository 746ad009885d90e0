"""``unrio calibrate``: radar–IMU time offset and radar→IMU extrinsic from a trace with motion.

Library API: :func:`unrio.odometry.calibration.calibrate_trace` and :func:`write_calibration_yaml`; this
command opens the trace, calls them, prints the fit and writes the YAML that ``unrio run --calib`` and the
DCA1000 reader accept.
"""

from __future__ import annotations

from pathlib import Path

import typer

from unrio.cli import options


def open_user_trace(path: Path, *, kind: str | None = None, calib: Path | None = None, imu: Path | None = None,
                    board: str | None = None, radar_cfg: Path | None = None):
    """Open a trace for the CLI with :func:`unrio.datasets.registry.open_trace`. DCA1000 capture folders take
    ``imu``/``board``/``radar_cfg``/``calib`` (the reader applies the YAML's ``time_offset_s``); a roverd / IQ1M /
    simulated trace takes the YAML's extrinsic (``l_b_r_*``, ``q_b_r_*``, as ``unrio calibrate`` writes it) as its
    ``T_body_radar``; for the other kinds ``calib`` is the reader's calibration. A ``time_offset_s`` in a calibration
    YAML is applied with
    :class:`~unrio.odometry.calibration.TimeShiftedTrace`."""
    from unrio.datasets.registry import canonical_kind, guess_kind, open_trace
    from unrio.datasets.rosbag import read_calib_yaml
    from unrio.errors import ConfigError
    from unrio.odometry.calibration import TimeShiftedTrace, read_time_offset

    k = canonical_kind(kind or guess_kind(path)) or (kind or "")
    if k == "dca1000":
        return open_trace(path, kind="dca1000", config=radar_cfg, board=board, imu=imu, calib=calib)
    if imu is not None or board is not None or radar_cfg is not None:
        raise ConfigError(f"{path}: --imu/--board/--radar-cfg apply to DCA1000 capture folders only (this is a "
                          f"{k or 'unknown'} trace)")
    kw = {}
    if calib is not None:
        if k == "roverd":   # roverd/IQ1M/simulated: the YAML's extrinsic replaces the trace's own
            cal = read_calib_yaml(calib)
            if "T_body_radar" not in cal:
                raise ConfigError(f"{calib}: no radar→IMU extrinsic (l_b_r_x…, q_b_r_x…) to apply to the roverd trace "
                                  f"{path}")
            kw = {"T_body_radar": cal["T_body_radar"]}
        else:
            kw = {"calib_dir": calib} if k == "coloradar" else {"calib_yaml": calib}
    tr = open_trace(path, kind=kind, **kw)
    if calib is not None and calib.is_file() and calib.suffix in (".yaml", ".yml"):
        off = read_time_offset(calib)
        if off:
            tr = TimeShiftedTrace(tr, off)
    return tr


def register(app: typer.Typer) -> None:
    @app.command("calibrate")
    def calibrate_cmd(
        trace: Path = typer.Argument(..., help="Trace: DCA1000 capture folder, simulated/IQ1M folder, ROS bag, …"),
        out: Path = typer.Option(None, "--out", "-o", help="Calibration YAML to write (default: "
                                 "./<trace>.calibration.yaml; a capture folder's own calibration.yaml is read "
                                 "automatically)."),
        source: str = typer.Option("pc", "--source", help="Radar velocity: pc (CFAR/RANSAC) or gt (ground truth)."),
        max_offset: float = typer.Option(0.2, "--max-offset", help="Search the time offset over ±this (s)."),
        window: float = typer.Option(5.0, "--window", help="Window length (s) of the batch fit."),
        lever_arm: str = typer.Option("auto", "--lever-arm", help="auto | on | off: estimate the lever arm."),
        max_frames: int = typer.Option(None, "--max-frames", help="Use the first N frames."),
        kind: str = options.KIND,
        calib: Path = typer.Option(None, "--calib", help="Prior calibration (YAML / ColoRadar calib/)."),
        imu: Path = options.IMU,
        board: str = options.BOARD,
        radar_cfg: Path = options.RADAR_CFG,
        plot: Path = typer.Option(None, "--plot", help="Write the cost-vs-offset curve as a PNG."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
    ) -> None:
        """Estimate the radar–IMU time offset and rotation (and lever arm) of TRACE; write a calibration YAML."""
        import numpy as np
        from scipy.spatial.transform import Rotation

        from unrio.errors import ConfigError
        from unrio.odometry.calibration import calibrate_trace, write_calibration_yaml

        if lever_arm not in ("auto", "on", "off"):
            raise ConfigError(f"--lever-arm: expected auto, on or off, found {lever_arm!r}")
        tr = open_user_trace(trace, kind=kind, calib=calib, imu=imu, board=board, radar_cfg=radar_cfg)
        res = calibrate_trace(tr, source=source, max_frames=max_frames, progress=progress, max_offset_s=max_offset,
                              window_s=window, estimate_lever_arm=None if lever_arm == "auto" else lever_arm == "on")
        rpy = Rotation.from_matrix(res.R_body_radar).as_euler("xyz", degrees=True)
        d = np.degrees(Rotation.from_matrix(np.asarray(tr.T_body_radar)[:3, :3].T @ res.R_body_radar).magnitude())
        typer.echo(f"{tr}: {res.n_measurements} radar velocities ({source}), {res.n_windows} windows, residual "
                   f"{res.residual_rms_mps:.3f} m/s")
        typer.echo(f"  time offset t_imu − t_radar = {res.time_offset_s * 1e3:+.2f} ms (σ {res.time_offset_sigma_s * 1e3:.2f} ms)")
        typer.echo(f"  R_body_radar rpy = ({rpy[0]:+.2f}, {rpy[1]:+.2f}, {rpy[2]:+.2f})° (σ {res.rotation_sigma_deg:.2f}°), "
                   f"{d:.2f}° from the trace's extrinsic")
        typer.echo(f"  p_body_radar = {np.round(res.p_body_radar, 3).tolist()} m "
                   f"({'estimated' if res.lever_arm_estimated else 'held at the prior'})")
        for n in res.notes:
            typer.secho(f"  note: {n}", fg=typer.colors.YELLOW)
        if out is None:  # the working directory, never next to the (possibly read-only) recording
            out = Path(f"{Path(tr.path).stem or 'trace'}.calibration.yaml")
        try:
            write_calibration_yaml(out, res, tr)
        except OSError as exc:
            raise ConfigError(f"{out}: cannot write the calibration YAML ({exc.strerror}); pass -o PATH") from exc
        typer.echo(f"wrote {out}  (use: unrio run {trace} --calib {out})")
        if plot is not None:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            fig, ax = plt.subplots(figsize=(5, 3))
            ax.plot(res.cost_curve[0] * 1e3, res.cost_curve[1], lw=1.5)
            ax.axvline(res.time_offset_s * 1e3, color="k", ls="--", lw=1)
            ax.set_xlabel("time offset t_imu − t_radar (ms)")
            ax.set_ylabel("weighted residual cost")
            fig.tight_layout()
            fig.savefig(plot, dpi=120)
            typer.echo(f"wrote {plot}")
