"""``unrio run``: run odometry methods on traces (one pass per trace for all methods), write run directories.

Library API: :func:`unrio.eval.runs.run_and_evaluate` over :func:`unrio.runner.loop.run_trace`; this command
loads the :class:`~unrio.runner.config.RunConfig` (``--config`` preset or YAML, then the options given on the
command line on top), calls it per trace and prints.
"""

from __future__ import annotations

from pathlib import Path

import typer

from unrio.cli import options

#: options shared by run / config / demo / ablate: name → (help)
_METHOD_HELP = ("Method (repeatable) or 'all': pc, ekf-rio, grt, unrio-doppler, unrio-doppler-unc, "
                "unrio-velocity, gt-velocity. Default: the config's (all).")
_WEIGHTS_HELP = ("Network weights: a checkpoint, BRANCH=PATH (repeatable), or 'random' (untrained; plumbing "
                 "checks). Default: the config's (shipped weights).")


def parse_weights(values: list[str] | None) -> str | dict[str, str] | None:
    """``--weights`` values → ``frontends.network.weights``: None, ``'random'``, one path, or ``{branch: path}``."""
    from unrio.errors import ConfigError

    if not values:
        return None
    if len(values) == 1 and "=" not in values[0]:
        return values[0]
    out = {}
    for v in values:
        if "=" not in v:
            raise ConfigError(f"--weights: expected BRANCH=PATH when given several times, found {v!r}")
        k, p = v.split("=", 1)
        out[k.strip()] = p.strip()
    return out


def cli_overrides(*, methods: list[str] | None = None, mode: str | None = None, weights: list[str] | None = None,
                  max_frames: int | None = None, seed: int | None = None, threads: int | None = None,
                  random_model: str | None = None) -> dict:
    """The options given on the command line as a nested override of the run config (unset ones omitted)."""
    over: dict = {}
    net: dict = {}
    if methods:
        over["methods"] = list(methods)
    if mode is not None:
        over["mode"] = mode
    w = parse_weights(weights)
    if w is not None:
        net["weights"] = w
    if threads is not None:
        net["num_threads"] = threads
    if random_model is not None:
        net["random_model"] = random_model
    if seed is not None:
        over["frontends"] = {"gt": {"seed": seed}}
        net["random_seed"] = seed
    if net:
        over.setdefault("frontends", {})["network"] = net
    if max_frames is not None:
        over["runner"] = {"max_frames": max_frames}
    return over


def register(app: typer.Typer) -> None:
    @app.command("run")
    def run_cmd(
        traces: list[Path] = typer.Argument(..., help="Trace folders/files (IQ1M/simulated, ColoRadar, ROS bag)."),
        config: str = typer.Option(None, "--config", "-c", help="Run config: a preset name (configs/run/) or a "
                                                                "YAML file; the options below override it."),
        method: list[str] = typer.Option(None, "--method", "-m", help=_METHOD_HELP),
        out: Path = typer.Option(Path("runs"), "--out", "-o", help="Output root: OUT/<trace>/<method>/<stamp>/."),
        mode: str = typer.Option(None, "--mode", help="Back end and evaluation: 2d (planar, as the paper) or 3d."),
        weights: list[str] = typer.Option(None, "--weights", help=_WEIGHTS_HELP),
        max_frames: int = typer.Option(None, "--max-frames", help="Stop after N frames per trace."),
        seed: int = typer.Option(None, "--seed", help="Seed of the gt-velocity noise and of random weights."),
        threads: int = typer.Option(None, "--threads", help="torch CPU threads."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
        kind: str = options.KIND,
        calib: Path = typer.Option(None, "--calib",
                                   help="Calibration: the YAML `unrio calibrate` writes (its extrinsic and "
                                        "time offset; any trace kind), a RIO-style YAML for ROS bags (topics, "
                                        "body→radar extrinsic), or the ColoRadar calib/ folder."),
        imu: Path = options.IMU,
        board: str = options.BOARD,
        radar_cfg: Path = options.RADAR_CFG,
    ) -> None:
        """Run odometry METHODs on TRACEs; print APE/RPE per method and where the run directories are.

        Exit code 0 when at least one method produced a result, 1 when every method on every trace failed,
        2 on bad input, 130 when interrupted (Ctrl-C; what was done is written and marked interrupted)."""
        from unrio.cli.calibrate import open_user_trace
        from unrio.errors import UnrioError
        from unrio.eval.runs import run_and_evaluate
        from unrio.runner.config import load_run_config
        from unrio.runner.methods import label
        from unrio.runner.rundir import ensure_writable

        cfg = load_run_config(config, cli_overrides(methods=method, mode=mode, weights=weights,
                                                    max_frames=max_frames, seed=seed, threads=threads))
        ensure_writable(out)
        estimators: dict = {}
        n_results, bad_traces = 0, []
        for path in traces:
            try:
                tr = open_user_trace(path, kind=kind, calib=calib, imu=imu, board=board, radar_cfg=radar_cfg)
                ev = run_and_evaluate(tr, cfg, out, progress=progress, estimators=estimators)
            except (UnrioError, OSError, ValueError) as exc:  # one bad trace: reported, the batch goes on
                bad_traces.append(str(path))
                typer.secho(f"{path}: failed: {exc}", fg=typer.colors.RED, err=True)
                continue
            for f in ev.run.findings:
                if f.severity != "info":
                    typer.secho(f"  {'error' if f.severity == 'error' else 'warning'}: {f.message}"
                                + (f" — {f.hint}" if f.hint else ""), fg=typer.colors.YELLOW, err=True)
                elif f.field == "mode":
                    typer.echo(f"  note: {f.message}")
            run_mode = ev.run.config.mode
            for name in ev.metrics:
                m = ev.metrics[name].get(run_mode) or {}
                where = ev.run_dirs.get(name)
                status = ev.status(name)
                n_results += status in ("ok", "degraded", "interrupted")
                if status in ("ok", "degraded") and m:
                    flag = f"  [degraded: {ev.error(name)}]" if status == "degraded" else ""
                    typer.echo(f"  {label(name):<18} APE {m['ape_rmse_m']:.3f} m  RPE {m['rpe_rmse_m']:.3f} m  "
                               f"({m['n_matched']} poses, {m['n_rpe_pairs']} RPE pairs)  → {where}{flag}")
                else:
                    why = ev.error(name) or ev.metrics[name].get("trajectory_error") or "not scored"
                    typer.secho(f"  {label(name):<18} {status}: {why}  → {where}",
                                fg=typer.colors.YELLOW if status != "failed" else typer.colors.RED)
            if ev.run.interrupted:
                typer.secho(f"interrupted: partial results written under {out}/ (marked interrupted in "
                            f"metrics.json)", fg=typer.colors.YELLOW, err=True)
                raise typer.Exit(130)
        typer.echo(f"run directories under {out}/ ; compare with: unrio evaluate {out}")
        if bad_traces:
            typer.secho(f"{len(bad_traces)} of {len(traces)} trace(s) could not be run: {', '.join(bad_traces)}",
                        fg=typer.colors.RED, err=True)
        if n_results == 0:
            typer.secho("every method failed (see the messages above)", fg=typer.colors.RED, err=True)
            raise typer.Exit(1)
