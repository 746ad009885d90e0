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
        weights: list[str] = typer.Option(None, "--weights", help="Network weights (default: shipped)."),
        mode: str = typer.Option("2d", "--mode"),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
    ) -> None:
        """Per-frame Σ vs constant Σ̄_net / Σ̄_emp (velocity and Doppler branches), learned vs uniform WLS."""
        from unrio.cli.run import parse_weights
        from unrio.eval.ablation import constants_markdown, run_ablation
        from unrio.eval.demo import simulate_traces
        from unrio.pipeline import PipelineConfig

        if not train:
            train = simulate_traces([(s, 0) for s in suite], out / "traces", duration_s=duration, split="train",
                                    progress=progress)
        if not test:
            test = simulate_traces([(s, i) for s in suite for i in range(n_test)], out / "traces",
                                   duration_s=duration, split="test", progress=progress)
        cfg = PipelineConfig(mode=mode, weights=parse_weights(weights))
        ab = run_ablation(test, train, out, config=cfg, progress=progress)
        typer.echo(ab.markdown())
        typer.echo("")
        typer.echo(constants_markdown(ab.constants))
        typer.echo(f"\nwrote {out / 'ablation.md'}, {out / 'ablation.json'}; run directories in {out / 'runs'}")
