"""Trace discovery under a dataset root and train/val/test split files (nrdk ``grt/config/traces``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from unrio.datasets.roverd.channels import META
from unrio.errors import DatasetError


def discover_traces(root: str | Path) -> list[Path]:
    """All trace folders under ``root`` (a folder holding ``radar/meta.json``): IQ1M's
    ``indoor/<building>/<trace>``, ``outdoor/<trace>``, ``bike/<trace>`` and any other depth. Sorted; a trace
    folder is not searched further; folders starting with ``_`` or ``.`` are skipped."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset root not found (expected a folder of traces, e.g. "
                           f"indoor/<building>/<trace>/radar/meta.json)")
    found: list[Path] = []

    def walk(d: Path) -> None:
        if (d / "radar" / META).is_file():
            found.append(d)
            return
        for c in sorted(d.iterdir()):
            if c.is_dir() and not c.name.startswith(("_", ".")):
                walk(c)

    walk(root)
    return found


def _split_leaves(node: Any, prefix: tuple[str, ...]) -> list[str]:
    if isinstance(node, str):
        return ["/".join((*prefix, node))]
    if isinstance(node, list):
        return [x for v in node for x in _split_leaves(v, prefix)]
    if isinstance(node, dict):
        return [x for k, v in node.items() for x in _split_leaves(v, (*prefix, str(k)))]
    return []


def load_split(yaml_path: str | Path, root: str | Path | None = None,
               splits: tuple[str, ...] = ("train", "val", "test")) -> dict[str, list[Path]]:
    """Read a train/val/test split file as in nrdk ``grt/config/traces/*.yaml``.

    The YAML may nest the split mapping under wrapper keys (``datamodule: traces: …``); under each split
    name, nested mappings give the path (``indoor: baker: [baker.1.fwd, …]`` → ``indoor/baker/baker.1.fwd``).
    Plain lists of names or relative paths work too. With ``root`` the names are resolved against the
    discovered traces (by relative path, else by unique folder name) and a missing trace raises
    :class:`DatasetError`; without it, relative paths are returned.
    """
    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise DatasetError(f"{yaml_path}: split file not found (expected YAML with train/val/test lists)")
    try:
        doc = yaml.safe_load(yaml_path.read_text())
    except yaml.YAMLError as exc:
        raise DatasetError(f"{yaml_path}: expected YAML, found invalid content ({exc})") from exc

    def find(node: Any) -> dict | None:
        if isinstance(node, dict):
            if any(k in node for k in splits):
                return node
            for v in node.values():
                r = find(v)
                if r is not None:
                    return r
        return None

    node = find(doc)
    if node is None:
        if isinstance(doc, list):
            node = {"all": doc}
        else:
            raise DatasetError(f"{yaml_path}: expected a mapping with keys {list(splits)} (or a list of traces), "
                               f"found {type(doc).__name__}")
    names = {k: _split_leaves(v, ()) for k, v in node.items() if k in splits or k == "all"}
    if root is None:
        return {k: [Path(n) for n in v] for k, v in names.items()}
    root = Path(root)
    traces = discover_traces(root)
    by_rel = {t.relative_to(root).as_posix(): t for t in traces}
    by_name: dict[str, list[Path]] = {}
    for t in traces:
        by_name.setdefault(t.name, []).append(t)
    out: dict[str, list[Path]] = {}
    for split, lst in names.items():
        res = []
        for n in lst:
            if n in by_rel:
                res.append(by_rel[n])
            elif len(by_name.get(Path(n).name, [])) == 1:
                res.append(by_name[Path(n).name][0])
            else:
                raise DatasetError(f"{yaml_path}: split '{split}': trace '{n}' not found under {root} "
                                   f"(expected a folder {root / n} holding radar/meta.json)")
        out[split] = res
    return out
