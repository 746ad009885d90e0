"""``unrio simulate SUITE --out DIR``: generate simulated roverd traces of a scenario suite.

Thin shell over :func:`unrio.sim.suites.generate_suite` (traces) and :func:`unrio.sim.preview.preview_trace`
(``--preview``: a top-down scene/scatterer/trajectory view plus one frame's range–Doppler map, saved as
``<out>/<suite>/<split>/<trace>-preview.png`` next to the first trace of each split).
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("simulate")
    def simulate(
        suite: str = typer.Argument(..., help="Suite name (configs/suites/<name>.yaml) or a suite YAML path; "
                                              "'list' prints the shipped suites."),
        out: Path = typer.Option(Path("data/sim"), "--out", "-o", help="Output folder."),
        traces: int | None = typer.Option(None, "--traces", "-n", help="Traces per split (default: the suite's)."),
        duration: float | None = typer.Option(None, "--duration", help="Trace length in seconds (default: suite)."),
        seed: int = typer.Option(0, "--seed", help="Global seed; same seed → byte-identical traces."),
        workers: int = typer.Option(1, "--workers", "-w", help="Parallel worker processes."),
        split: str = typer.Option("train", "--split", help="train | val | test | all"),
        radar_rate_divider: int = typer.Option(1, "--radar-rate-divider",
                                               help="Write only every k-th radar frame (IMU stays full rate)."),
        preview: bool = typer.Option(False, "--preview", help="Also save a preview PNG per split."),
        force: bool = typer.Option(False, "--force", help="Replace traces that already exist (default: refuse)."),
    ) -> None:
        """Simulate raw-IQ radar + IMU + LiDAR-label traces for a scenario suite."""
        from unrio.sim.suites import SPLITS, generate_suite, list_suites, load_suite, trace_name

        if suite == "list":
            for name in list_suites():
                cfg = load_suite(name)
                typer.echo(f"{name:22s} {cfg.radar_preset:13s} {cfg.description}")
            return
        cfg = load_suite(suite)
        paths = generate_suite(cfg, out, split=split, n_traces=traces, duration_s=duration, seed=seed,
                               workers=workers, radar_rate_divider=radar_rate_divider, progress=True, force=force)
        typer.echo(f"wrote {len(paths)} trace(s) of suite '{cfg.name}' under {Path(out) / cfg.name}")
        if preview:
            from unrio.sim.preview import preview_trace

            for sp in (SPLITS if split == "all" else (split,)):
                png = Path(out) / cfg.name / sp / f"{trace_name(cfg.name, sp, 0)}-preview.png"
                preview_trace(png, cfg, split=sp, index=0, seed=seed, duration_s=duration)
                typer.echo(f"preview: {png}")
