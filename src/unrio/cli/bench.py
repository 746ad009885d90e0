"""``unrio bench``: per-frame runtime of FFT front end, network and pose graph (paper's runtime table).

Library API: :func:`unrio.eval.runtime.bench_runtime`.
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("bench")
    def bench_cmd(
        radar: list[str] = typer.Option(["iq1m-indoor"], "--radar", help="Radar preset(s) (repeatable)."),
        branch: list[str] = typer.Option(["doppler", "velocity"], "--branch", help="Network branch(es)."),
        dtype: list[str] = typer.Option(["fp32", "bf16"], "--dtype", help="fp32 and/or bf16 (autocast)."),
        weights: list[str] = typer.Option(None, "--weights",
                                          help="Checkpoint, BRANCH=PATH, or 'random' (untrained, same cost). "
                                               "Default: shipped weights."),
        random_model: str = typer.Option("cpu", "--random-model", help="Model preset for --weights random "
                                                                       "(cpu, paper)."),
        n: int = typer.Option(30, "--n", help="Timed repetitions per configuration."),
        threads: int = typer.Option(None, "--threads", help="torch CPU threads (default: torch's)."),
        device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
        out: Path = typer.Option(None, "--out", help="Also write the table (Markdown) and JSON here (stem)."),
    ) -> None:
        """Time each stage per frame (batch 1) in ms and as a share of the frame period."""
        import json

        from unrio.cli.run import parse_weights
        from unrio.eval.runtime import bench_runtime, runtime_markdown

        rep = bench_runtime(tuple(radar), tuple(branch), tuple(dtype), weights=parse_weights(weights), n=n,
                            threads=threads, device=device, random_model=random_model)
        md = runtime_markdown(rep)
        typer.echo(md)
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.with_suffix(".md").write_text(md + "\n")
            out.with_suffix(".json").write_text(json.dumps(rep.to_dict(), indent=2))
            typer.echo(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.json')}")
