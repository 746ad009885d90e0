"""``unrio train``: one training stage of the spectrum transformer (thin shell over unrio.model.training).

Data: ``--data`` trace/suite folders, or ``--stream`` (fresh simulated scenes, :mod:`unrio.sim.stream`;
held-out validation scenes by default). ``--resume RUN`` continues a run folder exactly (model, optimiser,
schedule position, stream position, RNG) with the configs recorded in ``RUN/config.json``; only the
per-invocation knobs (``--max-minutes``, ``--threads``, ``--workers``) may change.

Multi-GPU / multi-node: ``torchrun --nproc_per_node N -m unrio.cli.train ...`` (or ``torchrun $(which unrio)
train ...``) — the trainer initialises DDP from torchrun's environment.
"""

from __future__ import annotations

from pathlib import Path

import typer


def load_stream_config(path: str | Path | None):
    """``default`` / None → the defaults; else a YAML of :class:`unrio.sim.stream.StreamConfig` fields (or a
    train YAML with a ``stream:`` section)."""
    from unrio.errors import ConfigError
    from unrio.files import read_yaml_mapping
    from unrio.sim.stream import StreamConfig

    if path is None or str(path) == "default":
        return StreamConfig()
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: stream config not found (expected a YAML file or 'default')")
    data = read_yaml_mapping(p, what="stream config")
    data = data.get("stream", data)
    try:
        return StreamConfig(**data)
    except ConfigError:
        raise
    except Exception as exc:  # pydantic ValidationError → our error naming the file
        raise ConfigError(f"{p}: invalid stream config: {exc}") from exc


def resume_args(run: Path, **knobs) -> dict:
    """``train`` keyword arguments that continue run folder ``run`` (from its ``config.json``)."""
    import json

    from unrio.errors import ConfigError
    from unrio.model.training import TrainConfig
    from unrio.sim.stream import StreamConfig

    f = Path(run) / "config.json"
    if not f.is_file():
        raise ConfigError(f"{f}: cannot resume: no config.json (expected a run folder written by unrio train)")
    rec = json.loads(f.read_text())
    cfg = TrainConfig(**{**rec["train"], **{k: v for k, v in knobs.items() if v is not None}})
    kw: dict = {"cfg": cfg, "out": Path(run), "init": rec.get("init"), "resume": True}
    data = rec.get("data") or {}
    if "stream" in data:
        kw["stream"] = StreamConfig(**data["stream"])
    else:
        kw["data"] = [t["trace"] for t in data.get("traces", [])]
        val = rec.get("val_data")
        if isinstance(val, dict):
            kw["val_data"] = [t["trace"] for t in val.get("traces", [])]
    return kw


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train_cmd(
        stage: int = typer.Option(None, "--stage", help="1 depth pretraining, 2 velocity/Doppler, 3 uncertainty."),
        branch: str = typer.Option("velocity", "--branch", help="velocity | doppler | grt (GRT baseline)."),
        data: list[Path] = typer.Option(None, "--data", help="Trace folders or suite folders (repeatable)."),
        stream: str = typer.Option(None, "--stream", help="Train on fresh simulated scenes: 'default' or a stream "
                                                          "YAML (StreamConfig fields); needs --max-steps."),
        out: Path = typer.Option(None, "--out", help="Run folder (model.safetensors, config.json, log.jsonl)."),
        preset: str = typer.Option("cpu", "--preset", help="Model size preset (configs/model/*.yaml)."),
        config: Path = typer.Option(None, "--config", help="Train YAML (default configs/train/stage<S>-<branch>.yaml)."),
        init: Path = typer.Option(None, "--init", help="Checkpoint to start from (stage ≥ 2, transfer)."),
        val: list[Path] = typer.Option(None, "--val", help="Validation traces (default: held-out stream scenes for "
                                                           "--stream, else the tail of each trace)."),
        resume: Path = typer.Option(None, "--resume", help="Continue this run folder exactly (configs from its "
                                                           "config.json)."),
        epochs: int = typer.Option(None, "--epochs"),
        batch: int = typer.Option(None, "--batch"),
        lr: float = typer.Option(None, "--lr"),
        max_minutes: float = typer.Option(None, "--max-minutes", help="Wall-clock cap of this invocation (traces: "
                                                                      "the LR schedule anneals to it)."),
        max_steps: int = typer.Option(None, "--max-steps", help="Run length in optimiser steps (stream: the "
                                                                "schedule's end)."),
        eval_every: int = typer.Option(None, "--eval-every", help="Stream: steps between held-out evaluations."),
        patience: int = typer.Option(None, "--patience", help="Stream: evaluations without improvement before "
                                                              "stopping."),
        val_frames: int = typer.Option(None, "--val-frames", help="Stream: held-out validation frames."),
        keep_every: int = typer.Option(None, "--keep-every", help="Copy the weights to checkpoints/step<N>."
                                                                  "safetensors every this many evaluations (with "
                                                                  "--resume: from the resumed step on)."),
        workers: int = typer.Option(None, "--workers", help="Stream: DataLoader processes simulating frames."),
        pool: int = typer.Option(None, "--pool", help="Stream: train epoch-wise on this many frames of the stream, "
                                                      "simulated once and cached (faster feed on few cores)."),
        seed: int = typer.Option(None, "--seed"),
        threads: int = typer.Option(None, "--threads", help="torch CPU threads."),
        bf16: str = typer.Option(None, "--bf16", help="auto | on | off (autocast)."),
        cache: Path = typer.Option(Path("cache/spectra"), "--cache", help="Spectrum cache folder."),
        model_set: list[str] = typer.Option(None, "--model-set",
                                            help="KEY=VALUE shape-preserving model-config change with --init "
                                                 "(e.g. speed=abs)."),
    ) -> None:
        """Train one stage; prints the final held-out metrics, the checkpoint path and the cumulative compute."""
        import json
        import logging

        from unrio.errors import ConfigError
        from unrio.model.training import load_train_config, train

        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
        if resume is not None:
            # --keep-every applies from the resumed step on (it was silently ignored: H11 finding 12)
            kw = resume_args(resume, max_minutes=max_minutes, threads=threads, workers=workers,
                             keep_every=keep_every)
        else:
            if stage is None or out is None:
                raise ConfigError("unrio train: options '--stage' and '--out': expected both (or --resume RUN), "
                                  f"found stage={stage}, out={out}")
            if not data and stream is None:
                raise ConfigError("unrio train: option '--data' or '--stream': expected one, found neither")
            overrides = dict(kv.split("=", 1) for kv in (model_set or []))
            cfg = load_train_config(stage, branch, config, preset=preset, epochs=epochs, batch=batch, lr=lr,
                                    max_minutes=max_minutes, max_steps=max_steps, seed=seed, threads=threads,
                                    bf16=bf16, eval_every=eval_every, patience=patience, val_frames=val_frames,
                                    workers=workers, pool_frames=pool, keep_every=keep_every,
                                    model_overrides=overrides or None)
            kw = {"cfg": cfg, "out": out, "init": init, "data": [str(p) for p in data] if data else None,
                  "val_data": [str(p) for p in val] if val else None,
                  "stream": load_stream_config(stream) if stream is not None else None}
        res = train(**kw, cache_root=cache)
        typer.echo(json.dumps({"checkpoint": str(res.checkpoint), "best": str(res.best) if res.best else None,
                               "steps": res.steps, "minutes": round(res.minutes, 2), "val": res.val,
                               "compute": res.compute}, indent=1))


def main() -> None:  # torchrun entry: python -m unrio.cli.train ...
    app = typer.Typer(add_completion=False)
    register(app)
    app()


if __name__ == "__main__":
    main()
