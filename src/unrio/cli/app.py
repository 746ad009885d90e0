"""The ``unrio`` command: one Typer app. Sub-commands live in sibling modules, each exposing
``register(app)``; heavy imports happen inside the command functions so ``--help`` stays fast."""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version

import typer

import unrio
from unrio.errors import UnrioError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Radar-inertial odometry from raw mmWave radar I/Q.")

#: sub-command modules, in the order they appear in --help
COMMAND_MODULES = ("demo", "simulate", "spectrum", "train", "run", "config", "evaluate", "ablate", "bench",
                   "calibrate", "doctor")


def _dist_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"unrio {unrio.__version__}")
        for dist in ("torch", "gtsam", "numpy"):
            typer.echo(f"  {dist} {_dist_version(dist)}")
        raise typer.Exit()


@app.callback()
def _root(version_: bool = typer.Option(False, "--version", callback=_version_callback, is_eager=True,
                                        help="Print unrio's version and those of torch, gtsam, numpy.")) -> None:
    """Radar-inertial odometry from raw mmWave radar I/Q."""


for _name in COMMAND_MODULES:
    try:
        _mod = importlib.import_module(f"unrio.cli.{_name}")
    except ModuleNotFoundError as _exc:  # a command module not built yet
        if _exc.name != f"unrio.cli.{_name}":
            raise
        continue
    _mod.register(app)


def main() -> None:
    try:
        app()
    except UnrioError as exc:  # user-facing errors: message, no traceback
        typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
