"""The one error hierarchy of unrio.

Every error raised on user data is a :class:`UnrioError`. Messages name the file (or object), the field,
what was expected and what was found, so a user can fix the input without reading our code.
"""

from __future__ import annotations

from pathlib import Path


class UnrioError(Exception):
    """Base class of all errors unrio raises on user input or configuration."""


class ConfigError(UnrioError):
    """A configuration value (radar waveform, model preset, suite, CLI option) is invalid."""


class FormatError(UnrioError):
    """Bytes or arrays do not have the layout, shape or dtype a format prescribes."""


class DatasetError(UnrioError):
    """A trace folder, file or record is missing, truncated or inconsistent."""


class ModelError(UnrioError):
    """A checkpoint or network input does not match what the model expects."""


class EstimationError(UnrioError):
    """An estimator or back end was given an input it cannot use (wrong shape, non-finite, not PD)."""


def describe(where: str | Path | None, field: str, expected: str, found: object) -> str:
    """Build the standard message: ``<where>: field '<field>': expected <expected>, found <found>``."""
    prefix = f"{where}: " if where is not None else ""
    return f"{prefix}field '{field}': expected {expected}, found {found}"
