"""``unrio config``: print the resolved run config (defaults ← ``--config`` preset/YAML ← command-line options).

Library API: :func:`unrio.runner.config.load_run_config`. The printed YAML is a valid ``--config`` file.
"""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("config")
    def config_cmd(
        config: str = typer.Option(None, "--config", "-c", help="A preset name (configs/run/) or a YAML file."),
        method: list[str] = typer.Option(None, "--method", "-m", help="Methods (repeatable) or 'all'."),
        mode: str = typer.Option(None, "--mode", help="2d or 3d."),
        weights: list[str] = typer.Option(None, "--weights", help="Checkpoint, BRANCH=PATH, or 'random'."),
        max_frames: int = typer.Option(None, "--max-frames"),
        seed: int = typer.Option(None, "--seed"),
        threads: int = typer.Option(None, "--threads"),
        presets: bool = typer.Option(False, "--presets", help="List the shipped presets instead."),
    ) -> None:
        """Print the resolved RunConfig tree as YAML (what `unrio run` would use)."""
        import yaml

        from unrio.cli.run import cli_overrides
        from unrio.runner.config import load_run_config, run_config_presets

        if presets:
            for name in run_config_presets():
                typer.echo(name)
            return
        cfg = load_run_config(config, cli_overrides(methods=method, mode=mode, weights=weights,
                                                    max_frames=max_frames, seed=seed, threads=threads))
        typer.echo(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False, allow_unicode=True).rstrip())
