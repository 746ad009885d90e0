"""The ``unrio`` command: one Typer app. Sub-commands live in sibling modules, each exposing
``register(app)``; heavy imports happen inside the command functions so ``--help`` stays fast."""

from __future__ import annotations

import importlib
import os
import sys
import traceback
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
                                        help="Print unrio's version and those of torch, gtsam, numpy."),
          debug: bool = typer.Option(False, "--debug", help="Show the Python traceback of an error (also: "
                                                            "UNRIO_DEBUG=1; accepted anywhere on the line).")) -> None:
    """Radar-inertial odometry from raw mmWave radar I/Q."""


for _name in COMMAND_MODULES:
    try:
        _mod = importlib.import_module(f"unrio.cli.{_name}")
    except ModuleNotFoundError as _exc:  # a command module not built yet
        if _exc.name != f"unrio.cli.{_name}":
            raise
        continue
    _mod.register(app)


#: exit codes: 2 bad input (UnrioError, a file that cannot be read or written, a bad value), 130 Ctrl-C
EXIT_USER_ERROR, EXIT_INTERRUPTED = 2, 130


def _debug_wanted(argv: list[str]) -> bool:
    return os.environ.get("UNRIO_DEBUG", "") not in ("", "0") or "--debug" in argv


def main(argv: list[str] | None = None) -> None:
    """Entry point: every error on user input is one clear line and exit code 2, Ctrl-C exits 130;
    ``--debug`` (anywhere on the command line) or ``UNRIO_DEBUG=1`` prints the traceback as well."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = _debug_wanted(args)
    args = [a for a in args if a != "--debug"]
    try:
        app(args=args, standalone_mode=True)
    except (UnrioError, OSError, ValueError) as exc:  # user-facing errors: message, no traceback
        if debug:
            traceback.print_exc()
        what = "" if isinstance(exc, UnrioError) else f"{type(exc).__name__}: "
        typer.secho(f"error: {what}{exc}", fg=typer.colors.RED, err=True)
        if not debug:
            typer.secho("(run with --debug or UNRIO_DEBUG=1 for the traceback)", err=True)
        raise SystemExit(EXIT_USER_ERROR) from None
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        typer.secho("interrupted", fg=typer.colors.YELLOW, err=True)
        raise SystemExit(EXIT_INTERRUPTED) from None


if __name__ == "__main__":
    main()
