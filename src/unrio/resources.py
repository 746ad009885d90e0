"""Locate files shipped with unrio (YAML presets, weights) in a source checkout or an installed wheel."""

from __future__ import annotations

from pathlib import Path

from unrio.errors import ConfigError

_PKG = Path(__file__).resolve().parent


def configs_dir() -> Path:
    """The ``configs/`` folder: the repo's own in a checkout, ``unrio/_configs`` in a wheel."""
    for cand in (_PKG / "_configs", _PKG.parent.parent / "configs"):
        if cand.is_dir():
            return cand
    raise ConfigError(f"{_PKG}: cannot find the configs/ folder (looked in _configs and ../../configs)")


def config_path(*parts: str) -> Path:
    """Path of a shipped config file, e.g. ``config_path('suites', 'indoor-forward.yaml')``."""
    p = configs_dir().joinpath(*parts)
    if not p.exists():
        raise ConfigError(f"{p}: shipped config file not found")
    return p


def weights_dir() -> Path:
    """Folder of the shipped checkpoints (``src/unrio/weights``)."""
    return _PKG / "weights"
