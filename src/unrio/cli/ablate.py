"""``unrio ablate``: the paper's uncertainty ablation (Table III) — sequences won on RPE (10 m).

Library API: :func:`unrio.eval.ablation.run_ablation`. Without trace arguments it simulates a test suite
(forward, lateral, fast, dynamic; test split) and one training trace per scene to fit the constants.
"""

from __future__ import annotations

from pathlib import Path

import typer

DEFAULT_SUITES = ("indoor-forward", "indoor-lateral", "indoor-mixed", "indoor-dynamic", "outdoor-forward",
                  "outdoor-fast")


def register(app: typer.Typer) -> None:
    @app.command("ablate")
    def ablate_cmd(
        test: list[Path] = typer.Option(None, "--test", help="Test trace folders (default: simulate)."),
        train: list[Path] = typer.Option(None, "--train", help="Training traces to fit Σ̄_net / Σ̄_emp, one per "
                                                               "scene (default: simulate)."),
        suite: list[str] = typer.Option(list(DEFAULT_SUITES), "--suite", help="Suites to simulate."),
        n_test: int = typer.Option(2, "--n-test", help="Simulated test traces per suite."),
        duration: float = typer.Option(30.0, "--duration", help="Seconds per simulated trace."),
        out: Path = typer.Option(Path("unrio-ablation"), "--out", "-o"),
        config: str = typer.Option(None, "--config", "-c", help="Run config preset or YAML (its methods are "
                                                                "replaced by the ablation arms)."),
        weights: list[str] = typer.Option(None, "--weights", help="Network weights (default: shipped)."),
        mode: str = typer.Option(None, "--mode", help="2d or 3d (default: the config's, 2d)."),
        max_frames: int = typer.Option(None, "--max-frames", help="Stop after N frames per trace (fit and runs)."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
    ) -> None:
        """Per-frame Σ vs constant Σ̄_net / Σ̄_emp (velocity and Doppler branches), learned vs uniform WLS."""
        from unrio.cli.run import cli_overrides
        from unrio.eval.ablation import constants_markdown, run_ablation
        from unrio.eval.demo import simulate_traces
        from unrio.runner.config import load_run_config

        if not train:
            train = simulate_traces([(s, 0) for s in suite], out / "traces", duration_s=duration, split="train",
                                    progress=progress)
        if not test:
            test = simulate_traces([(s, i) for s in suite for i in range(n_test)], out / "traces",
                                   duration_s=duration, split="test", progress=progress)
        cfg = load_run_config(config, cli_overrides(mode=mode, weights=weights, max_frames=max_frames))
        ab = run_ablation(test, train, out, config=cfg, progress=progress, max_fit_frames=max_frames)
        typer.echo(ab.markdown())
        typer.echo("")
        typer.echo(constants_markdown(ab.constants))
        typer.echo(f"\nwrote {out / 'ablation.md'}, {out / 'ablation.json'}; run directories in {out / 'runs'}")
