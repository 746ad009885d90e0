"""``unrio train``: one training stage of the spectrum transformer (thin shell over unrio.model.train).

Multi-GPU / multi-node: ``torchrun --nproc_per_node N -m unrio.cli.train ...`` (or ``torchrun $(which unrio)
train ...``) — the trainer initialises DDP from torchrun's environment.
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train_cmd(
        stage: int = typer.Option(..., "--stage", help="1 depth pretraining, 2 velocity/Doppler, 3 uncertainty."),
        branch: str = typer.Option("velocity", "--branch", help="velocity | doppler | grt (GRT baseline)."),
        data: list[Path] = typer.Option(..., "--data", help="Trace folders or suite folders (repeatable)."),
        out: Path = typer.Option(..., "--out", help="Run folder (model.safetensors, config.json, log.jsonl)."),
        preset: str = typer.Option("cpu", "--preset", help="Model size preset (configs/model/*.yaml)."),
        config: Path = typer.Option(None, "--config", help="Train YAML (default configs/train/stage<S>-<branch>.yaml)."),
        init: Path = typer.Option(None, "--init", help="Checkpoint to start from (stage ≥ 2, transfer)."),
        val: list[Path] = typer.Option(None, "--val", help="Validation traces (default: tail of each trace)."),
        resume: bool = typer.Option(False, "--resume", help="Continue from OUT/last.safetensors + state.pt."),
        epochs: int = typer.Option(None, "--epochs"),
        batch: int = typer.Option(None, "--batch"),
        lr: float = typer.Option(None, "--lr"),
        max_minutes: float = typer.Option(None, "--max-minutes", help="Wall-clock cap; the LR schedule anneals to it."),
        seed: int = typer.Option(None, "--seed"),
        threads: int = typer.Option(None, "--threads", help="torch CPU threads."),
        bf16: str = typer.Option(None, "--bf16", help="auto | on | off (autocast)."),
        cache: Path = typer.Option(Path("cache/spectra"), "--cache", help="Spectrum cache folder."),
        model_set: list[str] = typer.Option(None, "--model-set",
                                            help="KEY=VALUE shape-preserving model-config change with --init "
                                                 "(e.g. speed=abs)."),
    ) -> None:
        """Train one stage; prints the final validation metrics and the checkpoint path."""
        import json
        import logging

        from unrio.model.train import load_train_config, train

        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
        overrides = dict(kv.split("=", 1) for kv in (model_set or []))
        cfg = load_train_config(stage, branch, config, preset=preset, epochs=epochs, batch=batch, lr=lr,
                                max_minutes=max_minutes, seed=seed, threads=threads, bf16=bf16,
                                model_overrides=overrides or None)
        res = train(cfg, out, data=[str(p) for p in data], val_data=[str(p) for p in val] if val else None,
                    init=init, resume=resume, cache_root=cache)
        typer.echo(json.dumps({"checkpoint": str(res.checkpoint), "steps": res.steps,
                               "minutes": round(res.minutes, 2), "val": res.val}, indent=1))


def main() -> None:  # torchrun entry: python -m unrio.cli.train ...
    app = typer.Typer(add_completion=False)
    register(app)
    app()


if __name__ == "__main__":
    main()
