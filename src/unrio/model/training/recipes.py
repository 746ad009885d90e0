"""The training recipes: the stage table (what each stage/branch trains, computes and is judged on), the
train config and the objective of each stage — in one place.

=========  ==========  =================================  ==================================  ===============
stage      branch      trains                             objective                           val metric
=========  ==========  =================================  ==================================  ===============
1          any         tokenizer, encoder, decoder        DepthLoss (masked L1 + 0.5·grad)    depth MAE (m)
2          velocity    tokenizer, encoder, velocity head  VelocityLoss (L1, m/s)              velocity RMSE
2          doppler     tokenizer, encoder, decoder        DopplerLoss (+ depth term)          WLS RMSE
2          grt         tokenizer, encoder, velocity head  GrtVelocityLoss                     velocity RMSE
3          velocity    log-variance head only             VelocityNLL (+ OOD term)            NLL
3          doppler     uncertainty decoder only           DenseNLL (depth [+ Doppler], OOD)   NLL
=========  ==========  =================================  ==================================  ===============

Everything else is frozen (``requires_grad = False``), so the uncertainty parts are untouched by stages 1–2
and stage 3 moves nothing but them. The GRT baseline uses GRT's encoding and no uncertainty modules.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import yaml
from pydantic import BaseModel, ConfigDict, Field

from unrio.errors import ConfigError, ModelError
from unrio.model.config import ModelConfig
from unrio.model.losses import DenseNLL, DepthLoss, DopplerLoss, GrtVelocityLoss, VelocityLoss, VelocityNLL
from unrio.model.network import UnrioNet
from unrio.resources import configs_dir

Branch = Literal["velocity", "doppler", "grt"]


@dataclass(frozen=True)
class Recipe:
    """One row of the stage table: trainable modules, heads computed, the held-out metric to select on
    (lower is better)."""

    trains: tuple[str, ...]
    heads: tuple[str, ...]
    val_metric: str


_BACKBONE = ("tokenizer", "encoder", "encoder_norm")
STAGES: dict[tuple[int, str], Recipe] = {
    (1, "velocity"): Recipe((*_BACKBONE, "decoder"), ("dense",), "depth_mae_m"),
    (1, "doppler"): Recipe((*_BACKBONE, "decoder"), ("dense",), "depth_mae_m"),
    (1, "grt"): Recipe((*_BACKBONE, "decoder"), ("dense",), "depth_mae_m"),
    (2, "velocity"): Recipe((*_BACKBONE, "velocity_head"), ("velocity",), "vel_rmse_mps"),
    (2, "grt"): Recipe((*_BACKBONE, "velocity_head"), ("velocity",), "vel_rmse_mps"),
    (2, "doppler"): Recipe((*_BACKBONE, "decoder"), ("dense",), "wls_rmse_mps"),
    (3, "velocity"): Recipe(("logvar_head",), ("velocity", "velocity_unc"), "nll"),
    (3, "doppler"): Recipe(("unc_decoder",), ("dense", "dense_unc"), "nll"),
}


def recipe(stage: int, branch: str) -> Recipe:
    key = (stage, branch)
    if key not in STAGES:
        raise ConfigError(f"train: field 'stage/branch': expected one of {sorted(STAGES)}, found {key}")
    return STAGES[key]


class AugmentConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    azimuth_flip: float = 0.5
    doppler_flip: float = 0.5
    amplitude_sigma: float = 0.2
    phase_rotation: bool = True


class TrainConfig(BaseModel):
    """One training run. Defaults in code; ``configs/train/*.yaml`` presets override; CLI options last."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    stage: Literal[1, 2, 3]
    branch: Branch = "velocity"
    preset: str = "cpu"
    epochs: int = Field(10, ge=1)
    batch: int = Field(16, ge=1)
    lr: float = Field(3e-4, gt=0)
    weight_decay: float = 1e-2
    warmup_frac: float = Field(0.05, ge=0, lt=1)
    grad_clip: float = 1.0
    seed: int = 0
    #: wall-clock cap of this invocation. Trace data: the LR schedule anneals to it. Stream data: the run
    #: stops (checkpointed) and ``--resume`` continues it; the schedule stays on steps (reproducible).
    max_minutes: float | None = None
    #: trace data: cap on steps; stream data: the total length of the run (the cosine schedule's end)
    max_steps: int | None = None
    val_fraction: float = Field(0.1, ge=0, lt=1)
    bf16: Literal["auto", "on", "off"] = "auto"
    threads: int | None = None
    augment: AugmentConfig = AugmentConfig()
    lambda_grad: float = 0.5
    #: stage-2 Doppler branch: weight of the depth term that keeps the shared decoder's depth channel
    depth_weight: float = 1.0
    #: stage-3 Doppler branch: weight of the per-pixel Doppler NLL (dedicated Doppler log-variance)
    doppler_nll_weight: float = 1.0
    #: the GRT baseline's loss: NRDK's sqrt(‖e‖² + 1) (``grt``) or the UNRIO L1 (``l1``)
    grt_loss: Literal["grt", "l1"] = "grt"
    #: stage 2 velocity/GRT: weight of the direction term 1 − cos(n̂, v*) (see losses.direction_loss)
    direction_weight: float = 0.0
    #: stage 3: weight of the out-of-distribution term (frames flagged ``ood`` must get a log-variance of at
    #: least ``ood_log_var`` in normalised units; 2 = σ ≥ e·v_max ≈ 3.3 m/s indoors) — see losses.ood_logvar_loss
    ood_weight: float = 1.0
    ood_log_var: float = 2.0
    log_every: int = 10
    #: stream data: steps between held-out evaluations / checkpoints (an "epoch" of the stream)
    eval_every: int = Field(200, ge=1)
    #: stop after this many held-out evaluations (stream: every ``eval_every`` steps; traces/pool: every epoch)
    #: without a better ``val_metric`` (None: never)
    patience: int | None = None
    #: keep a copy of the weights every this many held-out evaluations as ``checkpoints/step<N>.safetensors``
    #: (None: only best / last), so a read-out the training does not evaluate (the refined one on the trace
    #: suites' val split, benchmarks/select_checkpoint.py) can choose among them afterwards
    keep_every: int | None = Field(None, ge=1)
    #: stream data: train epoch-wise on this many frames of the stream's train split, simulated once and
    #: cached (the faster feed on few cores: see benchmarks/RESULTS_model.md) instead of fresh frames per step
    pool_frames: int | None = Field(None, ge=1)
    #: stream data: frames of the held-out validation pool (the stream's ``val`` split, cached)
    val_frames: int = Field(256, ge=1)
    #: stream data, stage 3: un-augmented training-stream frames the calibration is fitted on
    calibration_frames: int = Field(512, ge=1)
    #: stream data: DataLoader worker processes simulating frames (0 = in the training process)
    workers: int = Field(1, ge=0)
    #: model-config fields to change when starting from ``init`` — only ones that keep every tensor's shape
    #: (``speed``, ``dropout``, ``log_var_min``/``log_var_max``)
    model_overrides: dict = Field(default_factory=dict)


def load_train_config(stage: int, branch: str, path: str | Path | None = None, **overrides) -> TrainConfig:
    """The preset ``configs/train/stage{stage}-{branch}.yaml`` (stage 1: ``stage1.yaml``) or ``path``,
    with ``overrides`` (None values ignored)."""
    if path is None:
        name = "stage1" if stage == 1 and branch != "grt" else f"stage{stage}-{branch}"
        path = configs_dir() / "train" / f"{name}.yaml"
    path = Path(path)
    data = yaml.safe_load(path.read_text()) if path.is_file() else {}
    if data is None:
        data = {}
    data.pop("stream", None)  # a stream section belongs to the data, not to TrainConfig (see cli/train.py)
    data.update({"stage": stage, "branch": branch})
    data.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return TrainConfig(**data)
    except Exception as exc:
        raise ConfigError(f"{path}: invalid train config: {exc}") from exc


def set_trainable(model: UnrioNet, stage: int, branch: str) -> list[torch.nn.Parameter]:
    """Freeze everything but the modules stage/branch trains (table above); return the trainable params."""
    names = recipe(stage, branch).trains
    for n in names:
        if not hasattr(model, n):
            raise ModelError(f"train stage {stage} branch {branch}: model '{model.cfg.name}' has no module '{n}' "
                             f"(uncertainty={model.cfg.uncertainty})")
    for p in model.parameters():
        p.requires_grad_(False)
    out = []
    for n in names:
        for p in getattr(model, n).parameters():
            p.requires_grad_(True)
            out.append(p)
    return out


def objective(cfg: TrainConfig, model_cfg: ModelConfig):
    """The loss callable ``(outputs, batch) -> (loss, metrics)`` of ``cfg``'s stage and branch."""
    s, b = cfg.stage, cfg.branch
    if s == 1:
        return DepthLoss(cfg.lambda_grad)
    if s == 2 and b == "velocity":
        return VelocityLoss(cfg.direction_weight)
    if s == 2 and b == "grt":
        return GrtVelocityLoss(direction_weight=cfg.direction_weight) if cfg.grt_loss == "grt" else \
            VelocityLoss(cfg.direction_weight)
    if s == 2 and b == "doppler":
        return DopplerLoss(model_cfg.output_grid, cfg.depth_weight, cfg.lambda_grad)
    if s == 3 and b == "velocity":
        return VelocityNLL(cfg.ood_weight, cfg.ood_log_var)
    if s == 3 and b == "doppler":
        return DenseNLL(model_cfg.output_grid, cfg.doppler_nll_weight if model_cfg.doppler_uncertainty else 0.0,
                        cfg.ood_weight, cfg.ood_log_var)
    raise ConfigError(f"train: field 'stage/branch': no objective for stage {s} branch {b}")
