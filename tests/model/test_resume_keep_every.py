"""``unrio train --resume RUN --keep-every K`` honours K (H11 finding 12: the CLI dropped it silently)."""

from __future__ import annotations

import json


def test_train_cli_resume_passes_keep_every(tmp_path, monkeypatch):
    import typer
    from typer.testing import CliRunner

    import unrio.model.training as training
    from unrio.cli.train import register
    from unrio.model.training import TrainConfig

    run = tmp_path / "run"
    run.mkdir()
    cfg = TrainConfig(stage=2, branch="velocity", max_steps=9, eval_every=3)
    (run / "config.json").write_text(json.dumps({"train": cfg.model_dump(mode="json"), "data": {"traces": []}}))
    seen: list[dict] = []

    class Done:
        checkpoint, best, steps, minutes, val, compute = run / "last.safetensors", None, 9, 0.0, {}, {}

    monkeypatch.setattr(training, "train", lambda **kw: seen.append(kw) or Done())
    app = typer.Typer(add_completion=False)
    register(app)
    app.command("noop")(lambda: None)   # two commands: the CLI takes the command name
    for extra, want in (([], None), (["--keep-every", "2"], 2)):
        res = CliRunner().invoke(app, ["train", "--resume", str(run), *extra])
        assert res.exit_code == 0, res.output
        assert seen[-1]["cfg"].keep_every == want and seen[-1]["cfg"].max_steps == 9 and seen[-1]["resume"]
