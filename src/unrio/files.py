"""Reading small user-supplied text files (configs, calibrations) with errors that name the file."""

from __future__ import annotations

from pathlib import Path

import yaml

from unrio.errors import ConfigError, UnrioError


def read_yaml_mapping(path: str | Path, *, error: type[UnrioError] = ConfigError, what: str = "YAML file") -> dict:
    """The top-level mapping of the YAML file ``path`` (an empty file reads as ``{}``).

    Raises ``error`` (a :class:`UnrioError` subclass) naming the file when it is missing, is not valid YAML or
    does not hold a mapping at the top level.
    """
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: {what} not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise error(f"{path}: expected a {what}, found invalid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise error(f"{path}: expected a mapping at the top level of the {what}, found {type(data).__name__}")
    return data
