"""``unrio doctor``: the checklist for "works on the demo, fails on my data" (:mod:`unrio.eval.doctor`)."""

from __future__ import annotations

from pathlib import Path

import typer

from unrio.cli import options


def register(app: typer.Typer) -> None:
    @app.command("doctor")
    def doctor_cmd(
        trace: Path = typer.Argument(..., help="Trace: DCA1000 capture folder, simulated/IQ1M folder, ROS bag, …"),
        max_frames: int = typer.Option(300, "--max-frames", help="Radar frames (evenly spaced) to run CFAR/RANSAC on."),
        calibrate: bool = typer.Option(True, "--calibrate/--no-calibrate",
                                       help="Fit the time offset and extrinsic (Doppler sign and extrinsic checks)."),
        json_out: Path = typer.Option(None, "--json", help="Also write the report as JSON."),
        kind: str = options.KIND,
        calib: Path = typer.Option(None, "--calib", help="Calibration (YAML / ColoRadar calib/)."),
        imu: Path = options.IMU,
        board: str = options.BOARD,
        radar_cfg: Path = options.RADAR_CFG,
        progress: bool = typer.Option(True, "--progress/--no-progress"),
    ) -> None:
        """Check TRACE: rates, timestamps, gaps, invalid frames, gravity, static start, Doppler sign, extrinsic
        and time offset, aliasing, CFAR points, expected methods. Exit code 1 if any check fails."""
        import json

        from unrio.cli.calibrate import open_user_trace
        from unrio.eval.doctor import run_doctor

        tr = open_user_trace(trace, kind=kind, calib=calib, imu=imu, board=board, radar_cfg=radar_cfg)
        rep = run_doctor(tr, max_frames=max_frames, calibrate_fit=calibrate, progress=progress)
        colors = {"pass": typer.colors.GREEN, "warn": typer.colors.YELLOW, "fail": typer.colors.RED}
        typer.echo(rep.text().splitlines()[0])
        for c in rep.checks:
            typer.secho(c.line(), fg=colors[c.status])
        if json_out is not None:
            json_out.write_text(json.dumps(rep.to_dict(), indent=2, default=float))
            typer.echo(f"wrote {json_out}")
        if rep.worst == "fail":
            raise typer.Exit(1)
