"""``unrio run``: run odometry methods on traces (one pass per trace for all methods), write run directories.

Library API: :func:`unrio.pipeline.run_methods`; this command parses, calls it per trace and prints.
"""

from __future__ import annotations

from pathlib import Path

import typer


def parse_weights(values: list[str] | None):
    """``--weights`` values → PipelineConfig.weights: None, ``'random'``, one path, or ``{branch: path}``."""
    if not values:
        return None
    if len(values) == 1 and "=" not in values[0]:
        return values[0]
    out = {}
    for v in values:
        if "=" not in v:
            from unrio.errors import ConfigError

            raise ConfigError(f"--weights: expected BRANCH=PATH when given several times, found {v!r}")
        k, p = v.split("=", 1)
        out[k.strip()] = p.strip()
    return out


def register(app: typer.Typer) -> None:
    @app.command("run")
    def run_cmd(
        traces: list[Path] = typer.Argument(..., help="Trace folders/files (IQ1M/simulated, ColoRadar, ROS bag)."),
        method: list[str] = typer.Option(["all"], "--method", "-m",
                                         help="Method (repeatable) or 'all': unrio-velocity, unrio-doppler, "
                                              "unrio-doppler-unc, grt, pc, ekf-rio, gt-velocity."),
        out: Path = typer.Option(Path("runs"), "--out", "-o", help="Output root: OUT/<trace>/<method>/<stamp>/."),
        mode: str = typer.Option("2d", "--mode", help="Back end and evaluation: 2d (planar, as the paper) or 3d."),
        weights: list[str] = typer.Option(None, "--weights",
                                          help="Network weights: a checkpoint, BRANCH=PATH (repeatable), or "
                                               "'random' (untrained; plumbing checks). Default: shipped weights."),
        max_frames: int = typer.Option(None, "--max-frames", help="Stop after N frames per trace."),
        seed: int = typer.Option(0, "--seed", help="Seed of the gt-velocity noise."),
        threads: int = typer.Option(None, "--threads", help="torch CPU threads."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
        kind: str = typer.Option(None, "--kind", help="Dataset kind (roverd | coloradar | rosbag); guessed if not given."),
        calib: Path = typer.Option(None, "--calib",
                                   help="Calibration: a RIO-style YAML for ROS bags (topics, body→radar "
                                        "extrinsic), or the ColoRadar calib/ folder."),
    ) -> None:
        """Run odometry METHODs on TRACEs; print APE/RPE per method and where the run directories are."""
        from unrio.errors import ConfigError
        from unrio.eval.methods import label
        from unrio.pipeline import PipelineConfig, resolve_methods, run_methods

        if mode not in ("2d", "3d"):
            raise ConfigError(f"--mode: expected 2d or 3d, found {mode!r}")
        specs = resolve_methods(method)
        cfg = PipelineConfig(mode=mode, weights=parse_weights(weights), max_frames=max_frames, seed=seed,
                             num_threads=threads)
        from unrio.datasets.registry import guess_kind, open_trace

        for path in traces:
            kw = {}
            if calib is not None:
                k = (kind or guess_kind(path) or "").lower()
                kw = {"calib_dir": calib} if k == "coloradar" else {"calib_yaml": calib}
            tr = open_trace(path, kind=kind, **kw) if (kind or kw) else path
            res = run_methods(tr, specs, out, mode=mode, progress=progress, config=cfg)
            for name, r in res.items():
                m = r.metrics.get(mode) or {}
                if r.ok and m:
                    typer.echo(f"  {label(name):<18} APE {m['ape_rmse_m']:.3f} m  RPE {m['rpe_rmse_m']:.3f} m  "
                               f"({m['n_matched']} poses, {m['n_rpe_pairs']} RPE pairs)  → {r.run_dir}")
                else:
                    typer.secho(f"  {label(name):<18} {r.status}: {r.error}  → {r.run_dir}",
                                fg=typer.colors.YELLOW if r.ok else typer.colors.RED)
        typer.echo(f"run directories under {out}/ ; compare with: unrio evaluate {out}")
