"""The ``unrio`` command: one Typer app. Sub-commands live in sibling modules, each exposing
``register(app)``; heavy imports happen inside the command functions so ``--help`` stays fast."""

from __future__ import annotations

import functools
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

#: what an interrupted command leaves behind (the one line printed on Ctrl-C after "interrupted: unrio CMD")
INTERRUPT_NOTES = {
    "run": "outside the pass (opening a trace, building front ends, scoring or writing); a pass interrupted "
           "itself keeps its partial results, written and marked interrupted in metrics.json",
    "demo": "a pass interrupted itself keeps its partial results, marked interrupted",
    "ablate": "a pass interrupted itself keeps its partial results, marked interrupted",
    "simulate": "traces already complete are kept; the one being written was discarded (written to a "
                "temporary folder, renamed into place only when complete)",
    "evaluate": "the run directories it reads are unchanged; results/figures under --out may be partial, "
                "run it again",
    "train": "checkpoints saved before (last/best.safetensors) are kept",
}


class CommandInterrupted(Exception):
    """Ctrl-C inside command ``name`` (raised by the wrapper every registered command gets)."""

    def __init__(self, name: str):
        super().__init__(name)
        self.name = name

    def message(self) -> str:
        note = INTERRUPT_NOTES.get(self.name, "nothing after this point was done")
        return f"interrupted: unrio {self.name} (Ctrl-C); {note}"


def _interruptible(name: str, fn):
    """``fn`` with Ctrl-C turned into :class:`CommandInterrupted` (Typer would exit 130 without a word, or
    Click print "Aborted!" and exit 1); :func:`main` prints one line and exits 130."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except KeyboardInterrupt as exc:
            raise CommandInterrupted(name) from exc

    return wrapper


for _info in app.registered_commands:
    _info.callback = _interruptible(_info.name or _info.callback.__name__, _info.callback)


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
    except CommandInterrupted as exc:
        if debug:
            traceback.print_exc()
        typer.secho(exc.message(), fg=typer.colors.YELLOW, err=True)
        raise SystemExit(EXIT_INTERRUPTED) from None
    except KeyboardInterrupt:  # outside any command body (while the command line is parsed)
        if debug:
            traceback.print_exc()
        typer.secho("interrupted: unrio (Ctrl-C) before a command started; nothing was done", fg=typer.colors.YELLOW,
                    err=True)
        raise SystemExit(EXIT_INTERRUPTED) from None


if __name__ == "__main__":
    main()
