"""``unrio bench``: per-frame runtime of the pipeline stages on one thread (issue #12's budget: ≤ 25 ms per frame).

Default: every stage of each method as ``unrio run`` runs it, timed per frame over ``--n`` frames of a trace
(``--trace PATH``, or a simulated indoor-forward trace made once in the temp folder), with mean / median / p95 per
stage and the refiner's path counts. ``--synthetic``: the paper's runtime-table layout on one synthetic frame,
repeated ``--n`` times (the FFT and network cost does not depend on the frame; the refiner's does).

Library API: :func:`unrio.eval.runtime.bench_trace`, :func:`unrio.eval.runtime.bench_runtime`.
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("bench")
    def bench_cmd(
        trace: Path = typer.Option(None, "--trace", help="Trace to time over (default: a simulated indoor-forward "
                                                          "trace, made once in the temp folder)."),
        method: list[str] = typer.Option(None, "--method", "-m",
                                         help="Method(s) to time over the trace (repeatable; default: unrio-<branch> "
                                              "of each --branch, e.g. unrio-velocity, unrio-doppler; pc, ekf-rio …)."),
        warmup: int = typer.Option(60, "--warmup", help="Untimed frames from the trace's start (60 = the pose "
                                                        "graph's 3 s window at 20 Hz)."),
        synthetic: bool = typer.Option(False, "--synthetic", help="One synthetic frame repeated --n times "
                                                                  "(the paper's table layout), no trace."),
        radar: list[str] = typer.Option(None, "--radar", help="--synthetic: radar preset(s) (repeatable; default "
                                                              "iq1m-indoor)."),
        branch: list[str] = typer.Option(["doppler", "velocity"], "--branch", help="Network branch(es)."),
        dtype: list[str] = typer.Option(None, "--dtype", help="fp32 and/or bf16 (autocast); default fp32 over a "
                                                              "trace, both with --synthetic."),
        weights: list[str] = typer.Option(None, "--weights",
                                          help="Checkpoint, BRANCH=PATH, or 'random' (untrained, same cost). "
                                               "Default: shipped weights."),
        random_model: str = typer.Option("cpu", "--random-model", help="Model preset for --weights random "
                                                                       "(cpu, paper, tiny)."),
        n: int = typer.Option(None, "--n", help="Timed frames of the trace (default 100), or timed repetitions "
                                                "with --synthetic (default 30)."),
        threads: int = typer.Option(1, "--threads", help="torch CPU threads (default 1: the budget is one thread; "
                                                         "0: torch's default)."),
        device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
        out: Path = typer.Option(None, "--out", help="Also write the table (Markdown) and JSON here (stem)."),
    ) -> None:
        """Time each stage per frame (batch 1) in ms and as a share of the frame period."""
        import json

        from unrio.cli.run import parse_weights
        from unrio.errors import ConfigError
        from unrio.eval.runtime import bench_runtime, bench_trace, runtime_markdown, trace_runtime_markdown

        if n is not None and n < 1:
            raise ConfigError(f"--n: expected ≥ 1, found {n}")
        if threads < 0:
            raise ConfigError(f"--threads: expected ≥ 1, or 0 for torch's default, found {threads}")
        if synthetic:
            if trace is not None or method:
                raise ConfigError("--synthetic times one synthetic frame: it takes no --trace or --method")
            rep = bench_runtime(tuple(radar or ["iq1m-indoor"]), tuple(branch), tuple(dtype or ["fp32", "bf16"]),
                                weights=parse_weights(weights), n=n or 30, threads=threads or None, device=device,
                                random_model=random_model, progress=progress)
            md = runtime_markdown(rep)
        else:
            if radar:
                raise ConfigError("--radar applies to --synthetic; over a trace the trace's radar is used")
            methods = tuple(method) if method else tuple("grt" if b == "grt" else f"unrio-{b}" for b in branch)
            rep = bench_trace(trace, methods, tuple(dtype or ["fp32"]), frames=n or 100, warmup=warmup,
                              weights=parse_weights(weights), threads=threads or None, device=device,
                              random_model=random_model, progress=progress)
            md = trace_runtime_markdown(rep)
        typer.echo(md)
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.with_suffix(".md").write_text(md + "\n")
            out.with_suffix(".json").write_text(json.dumps(rep.to_dict(), indent=2))
            typer.echo(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.json')}")
