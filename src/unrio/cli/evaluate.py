"""``unrio evaluate``: paper-style tables and figures from run directories (``unrio run`` output).

Library API: :func:`unrio.eval.report.evaluate_runs`.
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("evaluate")
    def evaluate_cmd(
        rundirs: list[Path] = typer.Argument(..., help="Run directories or folders containing them."),
        out: Path = typer.Option(None, "--out", "-o", help="Where to write results.{md,csv,json} and PNGs "
                                                           "(default: <first RUNDIR>/eval)."),
        mode: str = typer.Option("2d", "--mode", help="2d (planar, as the paper), 3d, or auto (each run in the "
                                                      "mode it ran in)."),
        recompute: bool = typer.Option(False, "--recompute", help="Re-evaluate TUM files with evo instead of "
                                                                  "reading metrics.json."),
        title: str = typer.Option("", "--title"),
        figures: bool = typer.Option(True, "--figures/--no-figures"),
    ) -> None:
        """Print the APE/RPE table (best **bold**, second _italic_), wins, medians and velocity metrics."""
        from unrio.errors import ConfigError, DatasetError
        from unrio.eval.report import evaluate_runs, write_report

        if mode not in ("2d", "3d", "auto"):
            raise ConfigError(f"--mode: expected 2d, 3d or auto, found {mode!r}")
        from unrio.runner.rundir import ensure_writable

        for p in rundirs:
            if not p.exists():
                raise DatasetError(f"{p}: not found (expected a run directory or a folder holding them)")
        out = ensure_writable(out or (rundirs[0] / "eval"))
        ev = evaluate_runs(rundirs, out, mode=mode, title=title, recompute=recompute, figures=figures)
        rep = write_report(ev, out / "report.md", title=title or "unrio evaluation")
        typer.echo(ev.markdown())
        typer.echo("")
        for k, p in ev.files.items():
            typer.echo(f"  {k}: {p}")
        typer.echo(f"  report: {rep}")
