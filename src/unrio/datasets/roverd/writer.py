"""Crash-safe writing of a whole roverd trace: :class:`TraceWriter`.

A trace is written into a hidden temporary sibling folder (``.<name>.partial-<pid>-<random>``, skipped by
:func:`~unrio.datasets.roverd.splits.discover_traces`), the completeness marker ``_sim/complete.json`` is
written last, and only then is the folder renamed into place. So a trace at its final path is always
complete, an interrupted writer leaves the destination as it was (old trace or nothing), and old and new
files are never mixed. Re-writing an existing trace needs ``force=True``; the old trace is moved aside and
deleted only after the new one is in place.

>>> with TraceWriter(root / "indoor-forward-train-000", force=False) as path:
...     with SensorWriter(path / "radar", specs) as w: ...      # write everything under ``path``
>>> # here the trace exists at its final path, with _sim/complete.json

The marker records the radar frame count and the size of every file, so a reader can tell a trace that was
changed afterwards (a file cut short, a stale ``pose.npz`` copied in).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path

from unrio.errors import DatasetError

#: the completeness marker of a simulated trace, relative to the trace folder
COMPLETE_MARKER = Path("_sim") / "complete.json"
MARKER_FORMAT = "unrio-trace-complete/1"


def is_complete(trace_dir: str | Path) -> bool:
    """Whether ``trace_dir`` holds the completeness marker (a trace written by :class:`TraceWriter`)."""
    return (Path(trace_dir) / COMPLETE_MARKER).is_file()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _file_sizes(root: Path) -> dict[str, int]:
    return {p.relative_to(root).as_posix(): p.stat().st_size for p in sorted(root.rglob("*")) if p.is_file()}


def read_marker(trace_dir: str | Path) -> dict:
    """The parsed completeness marker; :class:`DatasetError` naming the file if it is unreadable."""
    path = Path(trace_dir) / COMPLETE_MARKER
    try:
        data = json.loads(path.read_text())
    except (ValueError, OSError) as exc:
        raise DatasetError(f"{path}: expected the JSON completeness marker ({MARKER_FORMAT}), found invalid "
                           f"content ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != MARKER_FORMAT:
        raise DatasetError(f"{path}: field 'format': expected {MARKER_FORMAT!r}, found "
                           f"{data.get('format') if isinstance(data, dict) else type(data).__name__!r}")
    return data


class TraceWriter:
    """Context manager: yields a temporary folder to write a trace into; on a clean exit writes the marker
    and renames the folder to ``path`` (module docstring). On an exception the temporary folder is removed
    and ``path`` is left untouched.

    ``force``: replace an existing trace at ``path`` (else :class:`DatasetError` before anything is written).
    ``marker``: write ``_sim/complete.json`` (simulated traces); ``info`` is stored in it.
    """

    def __init__(self, path: str | Path, *, force: bool = False, marker: bool = True, info: dict | None = None):
        self.path = Path(path)
        self.force = bool(force)
        self.marker = bool(marker)
        self.info = dict(info or {})
        self.tmp: Path | None = None

    def _clean_stale(self) -> None:
        """Remove partial folders of this trace left by writers that no longer run."""
        for p in self.path.parent.glob(f".{self.path.name}.partial-*"):
            try:
                pid = int(p.name.rsplit(".partial-", 1)[1].split("-")[0])
            except (IndexError, ValueError):
                continue
            if pid != os.getpid() and not _pid_alive(pid):
                shutil.rmtree(p, ignore_errors=True)

    def __enter__(self) -> Path:
        if self.path.exists() and not self.force:
            raise DatasetError(f"{self.path}: a trace already exists here; refusing to overwrite it (pass "
                               f"force=True, or --force on the command line, to replace it)")
        if self.path.exists() and not self.path.is_dir():
            raise DatasetError(f"{self.path}: exists and is not a folder; cannot write a trace there")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DatasetError(f"{self.path.parent}: cannot create the output folder ({exc})") from exc
        self._clean_stale()
        self.tmp = self.path.parent / f".{self.path.name}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.tmp.mkdir()
        return self.tmp

    def _finish(self) -> None:
        assert self.tmp is not None
        if self.marker:
            n_frames = None
            ts = self.tmp / "radar" / "ts"
            if ts.is_file():
                n_frames = ts.stat().st_size // 8
            # no wall-clock time in it: same seed → byte-identical traces, marker included
            doc = {"format": MARKER_FORMAT, "n_frames": n_frames, "files": _file_sizes(self.tmp), **self.info}
            mpath = self.tmp / COMPLETE_MARKER
            mpath.parent.mkdir(parents=True, exist_ok=True)
            part = mpath.with_name(mpath.name + ".part")
            part.write_text(json.dumps(doc, indent=1))
            os.replace(part, mpath)
        old = None
        if self.path.exists():  # force: move the old trace aside, put the new one in place, then delete
            old = self.path.parent / f".{self.path.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            os.replace(self.path, old)
        os.replace(self.tmp, self.path)
        self.tmp = None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            try:
                self._finish()
            except BaseException:
                if self.tmp is not None:
                    shutil.rmtree(self.tmp, ignore_errors=True)
                raise
        elif self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
