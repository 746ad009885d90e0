"""Open any trace by path: guess the dataset kind from what is on disk, or take it from ``kind``.

Kinds: ``roverd`` (aliases ``iq1m``, ``sim``: a folder holding ``radar/meta.json``), ``coloradar`` (a
sequence folder holding ``single_chip/adc_samples``), ``rosbag`` (a ROS1 ``.bag`` file, or a ROS2 bag folder
holding ``metadata.yaml``), ``dca1000`` (a TI DCA1000 capture folder: ``*.bin`` + a ``.cfg`` or ``*_LogFile.txt``).
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from unrio.datasets.coloradar import ColoradarTrace
from unrio.datasets.dca1000 import Dca1000Trace, looks_like_capture
from unrio.datasets.rosbag import RosbagTrace
from unrio.datasets.roverd.trace import RoverdTrace
from unrio.datasets.trace import Trace
from unrio.errors import ConfigError, DatasetError

KINDS = ("roverd", "coloradar", "rosbag", "dca1000")
_ALIASES = {"iq1m": "roverd", "sim": "roverd", "roverd": "roverd", "coloradar": "coloradar", "rosbag": "rosbag",
            "bag": "rosbag", "ros1": "rosbag", "ros2": "rosbag", "dca1000": "dca1000", "ti": "dca1000"}

_LOOKED_FOR = ("roverd/IQ1M/simulated: <path>/radar/meta.json; "
               "ColoRadar: <path>/single_chip/adc_samples/; "
               "ROS bag: a .bag file, or a folder with metadata.yaml (ROS2); "
               "DCA1000: <path>/*.bin + a TI .cfg or *_LogFile.txt")


def canonical_kind(kind: str | None) -> str | None:
    """The reader name (``roverd``, ``coloradar``, ``rosbag``, ``dca1000``) of a kind or its alias (``iq1m``, ``sim``,
    ``bag``, ``ti`` …), any case; None for an unknown or missing kind."""
    return _ALIASES.get(kind.lower()) if kind else None


def guess_kind(path: str | Path) -> str | None:
    """The dataset kind a path looks like, or None."""
    p = Path(path)
    if p.is_file():
        if p.suffix in (".bag", ".db3", ".mcap"):
            return "rosbag"
        try:
            with open(p, "rb") as f:
                return "rosbag" if f.read(13) == b"#ROSBAG V2.0\n" else None  # a ROS1 bag without its suffix
        except OSError:
            return None
    if not p.is_dir():
        return None
    if (p / "radar" / "meta.json").is_file():
        return "roverd"
    if (p / "single_chip" / "adc_samples").is_dir():
        return "coloradar"
    if (p / "metadata.yaml").is_file() and (any(p.glob("*.db3")) or any(p.glob("*.mcap"))):
        return "rosbag"
    if looks_like_capture(p):
        return "dca1000"
    return None


def open_trace(path: str | Path, kind: str | None = None, **kwargs: Any) -> Trace:
    """Open a trace folder/file as a :class:`~unrio.datasets.trace.Trace`.

    ``kind`` overrides the guess (``roverd``/``iq1m``/``sim``, ``coloradar``, ``rosbag``); ``kwargs`` go to the
    reader (e.g. ``calib_dir`` for ColoRadar, ``calib_yaml`` for bags). Raises :class:`DatasetError` naming
    the path and what was looked for.
    """
    p = Path(path)
    if kind is None:
        if not p.exists():
            raise DatasetError(f"{p}: not found (expected a trace: {_LOOKED_FOR})")
        kind = guess_kind(p)
        if kind is None:
            raise DatasetError(f"{p}: cannot tell the dataset kind; looked for {_LOOKED_FOR}. Pass kind= "
                               f"({', '.join(KINDS)}) to override")
    k = canonical_kind(kind)
    if k is None:
        raise DatasetError(f"open_trace: field 'kind': expected one of {sorted(_ALIASES)}, found {kind!r}")
    reader = {"roverd": RoverdTrace, "coloradar": ColoradarTrace, "rosbag": RosbagTrace, "dca1000": Dca1000Trace}[k]
    params = inspect.signature(reader.__init__).parameters
    unknown = sorted(set(kwargs) - set(params) - {"self"})
    if unknown:
        allowed = [n for n in params if n not in ("self", list(params)[1])]
        raise ConfigError(f"{p}: option(s) {unknown} do not apply to a {k} trace; {reader.__name__} takes "
                          f"{allowed}")
    return reader(p, **kwargs)
