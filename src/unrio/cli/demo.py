"""``unrio demo``: simulate a small held-out suite, run every method, print the table, write a report.

Library API: :func:`unrio.eval.demo.run_demo`.
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo_cmd(
        out: Path = typer.Option(Path("unrio-demo"), "--out", "-o", help="Output folder (traces, runs, report)."),
        duration: float = typer.Option(20.0, "--duration", help="Seconds per simulated trace."),
        config: str = typer.Option(None, "--config", "-c", help="Run config preset or YAML (default: all methods, 2-D)."),
        method: list[str] = typer.Option(None, "--method", "-m", help="Methods (repeatable) or 'all'."),
        weights: list[str] = typer.Option(None, "--weights", help="Network weights (default: shipped)."),
        workers: int = typer.Option(2, "--workers", help="Parallel simulator processes (1 = frame-level progress)."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
        random_model: str = typer.Option("cpu", "--random-model", hidden=True,
                                         help="Model preset behind --weights random (timing checks)."),
        max_frames: int = typer.Option(None, "--max-frames", help="Stop after N frames per trace (quick checks)."),
        traces: int = typer.Option(None, "--traces", min=1, help="Only the first N demo traces (quick checks)."),
    ) -> None:
        """Simulate forward, lateral, fast (aliased) and dynamic traces; run every method; report."""
        from unrio.cli.run import cli_overrides
        from unrio.eval.demo import DEMO_TRACES, run_demo
        from unrio.runner.config import load_run_config

        cfg = load_run_config(config, cli_overrides(methods=method, weights=weights, max_frames=max_frames,
                                                    random_model=random_model))
        res = run_demo(out, config=cfg, duration_s=duration, workers=workers, progress=progress, echo=typer.echo,
                       jobs=DEMO_TRACES[:traces] if traces else DEMO_TRACES)
        typer.echo("")
        typer.echo(res.evaluation.table.to_markdown())
        typer.echo("")
        typer.echo(f"done in {res.wall_s['total_s'] / 60:.1f} min. Results:")
        typer.echo(f"  report:        {res.report}")
        for k, p in res.evaluation.files.items():
            typer.echo(f"  {k + ':':<14} {p}")
        typer.echo(f"  run dirs:      {res.out_dir / 'runs'}  (compare again: unrio evaluate {res.out_dir / 'runs'})")
