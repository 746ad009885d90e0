"""Checkpoints: weights in safetensors, everything needed to rebuild and trust them in its metadata.

The metadata key ``unrio`` holds JSON: ``model`` (the resolved :class:`ModelConfig`), ``branch``,
``stage``, ``radar_presets`` (what it was trained on, with their geometry), ``train`` (the resolved train
config), ``git_revision``, ``data`` (the data manifest), and after stage 3 ``calibration`` (WLS covariance
scales and the constant-σ baseline fitted on training data).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from unrio.errors import ModelError
from unrio.model.config import ModelConfig
from unrio.model.network import UnrioNet


def git_revision(cwd: str | Path | None = None) -> str:
    """``git describe --always --dirty`` of the source tree, or ``unknown``."""
    try:
        here = Path(cwd) if cwd else Path(__file__).resolve().parent
        return subprocess.run(["git", "describe", "--always", "--dirty"], cwd=here, capture_output=True,
                              text=True, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save_checkpoint(model: UnrioNet, path: str | Path, meta: dict, half: bool = False) -> Path:
    """Write ``model``'s weights (fp16 if ``half``) and ``meta`` (+ the model config) to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sd = {k: (v.detach().half() if half and v.is_floating_point() else v.detach()).contiguous().cpu()
          for k, v in model.state_dict().items()}
    meta = {**meta, "model": model.cfg.model_dump(mode="json")}
    tmp = path.with_suffix(path.suffix + ".tmp")
    save_file(sd, str(tmp), metadata={"unrio": json.dumps(meta, default=str)})
    tmp.replace(path)
    return path


def read_metadata(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: checkpoint not found (expected a .safetensors file written by unrio train)")
    try:
        with safe_open(str(path), framework="pt") as f:
            md = f.metadata() or {}
    except Exception as exc:  # safetensors raises its own error types
        raise ModelError(f"{path}: not a readable safetensors checkpoint ({exc})") from exc
    if "unrio" not in md:
        raise ModelError(f"{path}: field 'metadata.unrio': expected unrio checkpoint metadata, found keys "
                         f"{sorted(md)}")
    return json.loads(md["unrio"])


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> tuple[UnrioNet, dict]:
    """Rebuild the model from a checkpoint; returns ``(model (fp32, eval mode), metadata)``."""
    meta = read_metadata(path)
    cfg = ModelConfig(**meta["model"])
    model = UnrioNet(cfg)
    sd = {k: v.float() if v.is_floating_point() else v for k, v in load_file(str(path)).items()}
    missing, unexpected = model.load_state_dict(sd, strict=False)
    if missing or unexpected:
        raise ModelError(f"{path}: field 'weights': expected the tensors of model '{cfg.name}', found "
                         f"missing {missing[:5]} unexpected {unexpected[:5]}")
    return model.to(device).eval(), meta
