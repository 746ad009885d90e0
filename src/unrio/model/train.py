"""Three-stage training of the spectrum transformer (paper §III-C) and the GRT baseline.

=========  ==========  =================================  ==================================  ===============
stage      branch      trains                             objective                           val metric
=========  ==========  =================================  ==================================  ===============
1          any         tokenizer, encoder, decoder        DepthLoss (masked L1 + 0.5·grad)    depth MAE (m)
2          velocity    tokenizer, encoder, velocity head  VelocityLoss (L1, m/s)              velocity RMSE
2          doppler     tokenizer, encoder, decoder        DopplerLoss (+ depth term)          Doppler MAE
2          grt         tokenizer, encoder, velocity head  GrtVelocityLoss                     velocity RMSE
3          velocity    log-variance head only             VelocityNLL                         NLL
3          doppler     uncertainty decoder only           DenseNLL (depth [+ Doppler])        NLL
=========  ==========  =================================  ==================================  ===============

Everything else is frozen (``requires_grad = False``), so the uncertainty parts are untouched by stages 1–2
and stage 3 moves nothing but them. The GRT baseline uses GRT's encoding and no uncertainty modules.

Trainer: AdamW, linear warm-up + cosine decay on a *progress* that is ``max(step / total_steps,
elapsed / max_minutes)`` (so a time-capped run still anneals), bf16 autocast (CUDA by default; CPU on
request), gradient-norm clipping, seeded; tqdm bar with loss and the stage's validation metric;
checkpoints: ``model.safetensors`` (final) and ``last.safetensors`` + ``state.pt`` (optimizer, step,
RNG; for ``resume``), ``config.json`` (resolved configs, git revision, data manifest), ``log.jsonl``.
DDP: with ``WORLD_SIZE > 1`` (``torchrun``) the process group is initialised from the environment (gloo
on CPU, NCCL on CUDA), data are sharded per rank, rank 0 validates and writes.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import yaml
from pydantic import BaseModel, ConfigDict, Field

from unrio.errors import ConfigError, ModelError
from unrio.model.augment import Augment
from unrio.model.checkpoint import git_revision, load_checkpoint, read_metadata, save_checkpoint
from unrio.model.config import ModelConfig, load_model_config
from unrio.model.data import (
    CacheEntry,
    GroupedDistributedBatchSampler,
    SpectrumDataset,
    build_cache,
    collate,
    manifest,
    resolve_trace_dirs,
)
from unrio.model.losses import (
    DenseNLL,
    DepthLoss,
    DopplerLoss,
    GrtVelocityLoss,
    VelocityLoss,
    VelocityNLL,
    directions,
)
from unrio.model.network import UnrioNet
from unrio.model.wls import wls_velocity_torch

log = logging.getLogger("unrio.model")

Branch = Literal["velocity", "doppler", "grt"]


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
    max_minutes: float | None = None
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
    log_every: int = 10
    #: model-config fields to change when starting from ``init`` — only ones that keep every tensor's shape
    #: (``speed``, ``dropout``, ``log_var_min``/``log_var_max``)
    model_overrides: dict = Field(default_factory=dict)


TRAINABLE: dict[tuple[int, str], tuple[str, ...]] = {
    (1, "velocity"): ("tokenizer", "encoder", "encoder_norm", "decoder"),
    (1, "doppler"): ("tokenizer", "encoder", "encoder_norm", "decoder"),
    (1, "grt"): ("tokenizer", "encoder", "encoder_norm", "decoder"),
    (2, "velocity"): ("tokenizer", "encoder", "encoder_norm", "velocity_head"),
    (2, "grt"): ("tokenizer", "encoder", "encoder_norm", "velocity_head"),
    (2, "doppler"): ("tokenizer", "encoder", "encoder_norm", "decoder"),
    (3, "velocity"): ("logvar_head",),
    (3, "doppler"): ("unc_decoder",),
}
HEADS: dict[tuple[int, str], tuple[str, ...]] = {
    (1, "velocity"): ("dense",), (1, "doppler"): ("dense",), (1, "grt"): ("dense",),
    (2, "velocity"): ("velocity",), (2, "grt"): ("velocity",), (2, "doppler"): ("dense",),  # velocity → +direction
    (3, "velocity"): ("velocity", "velocity_unc"), (3, "doppler"): ("dense", "dense_unc"),
}
VAL_METRIC = {(1, "velocity"): "depth_mae_m", (1, "doppler"): "depth_mae_m", (1, "grt"): "depth_mae_m",
              (2, "velocity"): "vel_rmse_mps", (2, "grt"): "vel_rmse_mps", (2, "doppler"): "wls_rmse_mps",
              (3, "velocity"): "nll", (3, "doppler"): "nll"}


def load_train_config(stage: int, branch: str, path: str | Path | None = None, **overrides) -> TrainConfig:
    """The preset ``configs/train/stage{stage}-{branch}.yaml`` (stage 1: ``stage1.yaml``) or ``path``,
    with ``overrides`` (None values ignored)."""
    from unrio.resources import configs_dir

    if path is None:
        name = "stage1" if stage == 1 and branch != "grt" else f"stage{stage}-{branch}"
        path = configs_dir() / "train" / f"{name}.yaml"
    path = Path(path)
    data = yaml.safe_load(path.read_text()) if path.is_file() else {}
    if data is None:
        data = {}
    data.update({"stage": stage, "branch": branch})
    data.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return TrainConfig(**data)
    except Exception as exc:
        raise ConfigError(f"{path}: invalid train config: {exc}") from exc


def set_trainable(model: UnrioNet, stage: int, branch: str) -> list[torch.nn.Parameter]:
    """Freeze everything but the modules stage/branch trains (table above); return the trainable params."""
    key = (stage, branch)
    if key not in TRAINABLE:
        raise ConfigError(f"train: field 'stage/branch': expected one of {sorted(TRAINABLE)}, found {key}")
    names = TRAINABLE[key]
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
        return VelocityNLL()
    if s == 3 and b == "doppler":
        return DenseNLL(model_cfg.output_grid, cfg.doppler_nll_weight if model_cfg.doppler_uncertainty else 0.0)
    raise ConfigError(f"train: field 'stage/branch': no objective for stage {s} branch {b}")


# ---- distributed helpers ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Dist:
    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed() -> Dist:
    """Initialise ``torch.distributed`` from torchrun's env vars when ``WORLD_SIZE > 1``."""
    import torch.distributed as dist

    world = int(os.environ.get("WORLD_SIZE", "1"))
    cuda = torch.cuda.is_available()
    if world <= 1:
        return Dist(device=torch.device("cuda" if cuda else "cpu"))
    if not dist.is_initialized():
        dist.init_process_group("nccl" if cuda else "gloo")
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if cuda:
        torch.cuda.set_device(local)
    return Dist(dist.get_rank(), dist.get_world_size(), torch.device(f"cuda:{local}" if cuda else "cpu"))


def _all_max(x: float, d: Dist) -> float:
    if d.world <= 1:
        return x
    import torch.distributed as dist

    t = torch.tensor([x], dtype=torch.float64, device=d.device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return float(t)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def lr_factor(progress: float, warmup: float) -> float:
    """Linear warm-up to 1 over ``warmup`` of the run, then cosine to 0 at progress 1."""
    if warmup > 0 and progress < warmup:
        return max(progress / warmup, 1e-3)
    p = (progress - warmup) / max(1.0 - warmup, 1e-9)
    return 0.5 * (1.0 + math.cos(math.pi * min(max(p, 0.0), 1.0)))


def _autocast(cfg: TrainConfig, device: torch.device):
    if cfg.bf16 == "on" or (cfg.bf16 == "auto" and device.type == "cuda" and torch.cuda.is_bf16_supported()):
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return torch.autocast(device.type, enabled=False)


def _to(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


# ---- model construction --------------------------------------------------------------------------------
def build_model(cfg: TrainConfig, init: str | Path | None) -> tuple[UnrioNet, dict]:
    """A fresh model for ``cfg.preset`` (GRT encoding and no uncertainty for branch ``grt``) or the model of
    checkpoint ``init`` (architecture unchanged — what transfer to another radar preset relies on)."""
    if init is not None:
        model, meta = load_checkpoint(init)
        if cfg.model_overrides:
            bad = set(cfg.model_overrides) - {"speed", "dropout", "log_var_min", "log_var_max"}
            if bad:
                raise ConfigError(f"train: field 'model_overrides': expected shape-preserving keys (speed, dropout, "
                                  f"log_var_min, log_var_max), found {sorted(bad)}")
            sd = model.state_dict()
            model = UnrioNet(ModelConfig(**{**model.cfg.model_dump(), **cfg.model_overrides}))
            model.load_state_dict(sd)
        want_grt = cfg.branch == "grt"
        if want_grt != (model.cfg.encoding == "grt" and not model.cfg.uncertainty):
            raise ModelError(f"{init}: field 'branch': expected a {'GRT' if want_grt else 'UNRIO'} checkpoint for "
                             f"branch {cfg.branch}, found encoding={model.cfg.encoding}, "
                             f"uncertainty={model.cfg.uncertainty}")
        if cfg.stage >= 2 and meta.get("stage", 0) > cfg.stage:
            log.warning("%s: initialising stage %d from a stage-%s checkpoint", init, cfg.stage, meta.get("stage"))
        if cfg.stage == 3 and meta.get("branch") not in (cfg.branch, None):
            raise ModelError(f"{init}: field 'branch': expected a stage-2 {cfg.branch} checkpoint for stage 3, "
                             f"found branch {meta.get('branch')}")
        return model.train(), meta
    if cfg.stage == 3:
        raise ConfigError("train stage 3: field 'init': expected a stage-2 checkpoint (--init), found none")
    over = {"encoding": "grt", "uncertainty": False, "doppler_uncertainty": False} if cfg.branch == "grt" else {}
    return UnrioNet(load_model_config(cfg.preset, **over)), {}


def prepare_entries(paths, model_cfg: ModelConfig, cache_root: str | Path, main: bool = True) -> list[CacheEntry]:
    """Cache every trace below ``paths`` for ``model_cfg`` (preprocessing once; reused afterwards)."""
    dirs = resolve_trace_dirs(paths)
    return [build_cache(d, model_cfg, cache_root, progress=main) for d in dirs]


# ---- the loop -------------------------------------------------------------------------------------------
@dataclass
class TrainResult:
    out: Path
    checkpoint: Path
    steps: int
    minutes: float
    val: dict
    history: list
    model: UnrioNet | None = None


def evaluate(model: UnrioNet, cfg: TrainConfig, dataset: SpectrumDataset, device: torch.device,
             batch: int = 32) -> dict[str, float]:
    """Mean validation metrics of the stage's objective (+ velocity RMSE where velocity is predicted)."""
    if len(dataset) == 0:
        return {}
    loss_fn = objective(cfg, model.cfg)
    heads = HEADS[(cfg.stage, cfg.branch)]
    sampler = GroupedDistributedBatchSampler(dataset, batch, shuffle=False, drop_last=False)
    loader = torch.utils.data.DataLoader(dataset, batch_sampler=sampler, collate_fn=collate)
    sums: dict[str, float] = {}
    n = 0
    sq = torch.zeros(3, dtype=torch.float64)
    sq_wls = torch.zeros(3, dtype=torch.float64)
    dirs, vis = directions(model.cfg.output_grid)
    was = model.training
    model.eval()
    with torch.no_grad(), _autocast(cfg, device):
        for b in loader:
            b = _to(b, device)
            out = model(b, heads=heads)
            loss, m = loss_fn(out, b)
            k = b["v_radar"].shape[0]
            n += k
            for key, val in {"loss": float(loss), **m}.items():
                sums[key] = sums.get(key, 0.0) + val * k
            if "velocity" in out:
                e = out["velocity"].float() * b["v_max_mps"][:, None] - b["v_radar"]
                sq += e.double().pow(2).sum(0).cpu()
            if "doppler" in out and cfg.stage == 2:
                dop = (out["doppler"].float() * b["v_max_mps"][:, None, None]).double().cpu()
                v, _ = wls_velocity_torch(dop, torch.zeros_like(dop), dirs.double(), vis, ridge=1e-6)
                sq_wls += (v - b["v_radar"].double().cpu()).pow(2).sum(0)
    model.train(was)
    res = {k: v / n for k, v in sums.items()}
    if "velocity" in HEADS[(cfg.stage, cfg.branch)]:
        rmse = (sq / n).sqrt()
        res.update({f"val_rmse_{a}_mps": float(r) for a, r in zip("xyz", rmse, strict=True)})
        res["vel_rmse_mps"] = float(rmse.pow(2).sum().sqrt())
    if cfg.stage == 2 and cfg.branch == "doppler":
        rmse = (sq_wls / n).sqrt()
        res.update({f"val_wls_rmse_{a}_mps": float(r) for a, r in zip("xyz", rmse, strict=True)})
        res["wls_rmse_mps"] = float(rmse.pow(2).sum().sqrt())
    if cfg.stage == 3:
        res["nll"] = res["loss"]
    return res


def train(cfg: TrainConfig, out: str | Path, data: list | None = None, *, entries: list[CacheEntry] | None = None,
          val_data: list | None = None, val_entries: list[CacheEntry] | None = None,
          init: str | Path | None = None, resume: bool = False, cache_root: str | Path = "cache/spectra",
          progress: bool = True, on_epoch_end=None) -> TrainResult:
    """Run one stage. ``data``: trace folders / suite folders (cached on first use under ``cache_root``) or
    ready ``entries``. Validation: ``val_data``/``val_entries`` if given, else the last ``val_fraction`` of
    each training trace. ``init``: checkpoint to start from (required for stage 3). ``on_epoch_end(epoch,
    record)`` is called on rank 0 after each epoch's checkpoint. Returns the result; the final weights are
    ``out/model.safetensors``."""
    out = Path(out)
    d = setup_distributed()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed + d.rank)
    model, init_meta = build_model(cfg, init)
    seed_everything(cfg.seed)  # identical augmentation/sampling streams on every rank
    if entries is None:
        if not data:
            raise ConfigError("train: field 'data': expected at least one trace or suite folder, found none")
        entries = prepare_entries(data, model.cfg, cache_root, d.main)
    if val_entries is None and val_data:
        val_entries = prepare_entries(val_data, model.cfg, cache_root, d.main)
    for e in entries + list(val_entries or []):
        model.cfg.geometry(_radar_of(e))  # raises ModelError if the patch does not tile this radar
    aug = cfg.augment
    augment = Augment(aug.azimuth_flip, aug.doppler_flip, aug.amplitude_sigma, aug.phase_rotation,
                      n_azimuth_elements=_n_cols(entries[0]))
    full = SpectrumDataset(entries, augment, seed=cfg.seed)
    if val_entries:
        train_set, val_set = full, SpectrumDataset(val_entries, None, seed=cfg.seed)
    elif cfg.val_fraction > 0:
        train_set, val_set = full.split(cfg.val_fraction)
    else:
        train_set, val_set = full, SpectrumDataset([], None)

    params = set_trainable(model, cfg.stage, cfg.branch)
    model.to(d.device)
    frozen_modules = [m for n, m in model.named_children() if n not in TRAINABLE[(cfg.stage, cfg.branch)]]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    net = model
    if d.world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        net = DDP(model, device_ids=[d.device.index] if d.device.type == "cuda" else None)
    sampler = GroupedDistributedBatchSampler(train_set, cfg.batch, d.world, d.rank, shuffle=True, seed=cfg.seed)
    loader = torch.utils.data.DataLoader(train_set, batch_sampler=sampler, collate_fn=collate)
    steps_per_epoch = len(sampler)
    if steps_per_epoch == 0:
        raise ConfigError(f"train: field 'batch': expected ≤ {len(train_set) // max(d.world, 1)} frames per rank, "
                          f"found batch {cfg.batch} (too few training frames)")
    total = cfg.epochs * steps_per_epoch
    if cfg.max_steps is not None:
        total = min(total, cfg.max_steps)
    loss_fn = objective(cfg, model.cfg)
    heads = HEADS[(cfg.stage, cfg.branch)]

    step, epoch0, elapsed0, history = 0, 0, 0.0, []
    state_path = out / "state.pt"
    if resume and state_path.is_file():
        st = torch.load(state_path, map_location="cpu", weights_only=False)
        from safetensors.torch import load_file

        model.load_state_dict({k: v.float() for k, v in load_file(str(out / "last.safetensors")).items()})
        opt.load_state_dict(st["optimizer"])
        step, epoch0, elapsed0, history = st["step"], st["epoch"], st["elapsed_s"], st["history"]
        torch.set_rng_state(st["torch_rng"])
        if d.main:
            log.info("resumed %s at epoch %d step %d", out, epoch0, step)

    data_manifest = manifest(entries)
    meta_base = {"stage": cfg.stage, "branch": cfg.branch, "train": cfg.model_dump(mode="json"),
                 "git_revision": git_revision(), "data": data_manifest,
                 "val_data": manifest(val_entries) if val_entries else "last val_fraction of each training trace",
                 "radar_presets": _presets(entries), "init": str(init) if init else None,
                 "init_stage": init_meta.get("stage"), "torch": torch.__version__}
    if d.main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps({**meta_base, "model": model.cfg.model_dump(mode="json")},
                                                    indent=1, default=str))
    t0 = time.monotonic() - elapsed0
    max_s = cfg.max_minutes * 60 if cfg.max_minutes else None
    bar = None
    if progress and d.main:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=step, desc=f"stage {cfg.stage} {cfg.branch}", unit="step",
                   dynamic_ncols=True)
    val: dict = history[-1]["val"] if history else {}
    done = step >= total
    epoch = epoch0
    while not done:
        sampler.set_epoch(epoch)
        train_set.set_epoch(epoch)
        model.train()
        for m in frozen_modules:
            m.eval()
        run_loss, run_n = 0.0, 0
        for batch in loader:
            prog = max(step / total, (time.monotonic() - t0) / max_s if max_s else 0.0)
            prog = _all_max(prog, d)
            if prog >= 1.0:
                done = True
                break
            for g in opt.param_groups:
                g["lr"] = cfg.lr * lr_factor(prog, cfg.warmup_frac)
            batch = _to(batch, d.device)
            with _autocast(cfg, d.device):
                outputs = net(batch, heads=heads)
            loss, metrics = loss_fn({k: v.float() for k, v in outputs.items()}, batch)
            if not torch.isfinite(loss):
                raise ModelError(f"train stage {cfg.stage} {cfg.branch}: field 'loss': expected finite, found "
                                 f"{float(loss)} at step {step}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            opt.step()
            step += 1
            run_loss += float(loss.detach())
            run_n += 1
            if bar is not None:
                bar.update(1)
                if step % cfg.log_every == 0 or step == 1:
                    post = {"loss": f"{run_loss / run_n:.4f}", "lr": f"{opt.param_groups[0]['lr']:.1e}"}
                    key = VAL_METRIC[(cfg.stage, cfg.branch)]
                    if key in val:
                        post[f"val_{key}"] = f"{val[key]:.4f}"
                    bar.set_postfix(post)
            if step >= total:
                done = True
                break
        if run_n == 0:  # the cap was reached before this epoch's first step: nothing new to record
            break
        epoch += 1
        if d.main:
            val = evaluate(model, cfg, val_set, d.device)
            rec = {"epoch": epoch, "step": step, "train_loss": run_loss / max(run_n, 1),
                   "elapsed_s": time.monotonic() - t0, "val": val}
            history.append(rec)
            with open(out / "log.jsonl", "a") as f:
                f.write(json.dumps(rec) + "\n")
            save_checkpoint(model, out / "last.safetensors", {**meta_base, "history": history})
            torch.save({"optimizer": opt.state_dict(), "step": step, "epoch": epoch,
                        "elapsed_s": time.monotonic() - t0, "history": history,
                        "torch_rng": torch.get_rng_state()}, state_path)
            if bar is not None:
                bar.set_postfix({"loss": f"{rec['train_loss']:.4f}",
                                 **{f"val_{k}": f"{v:.4f}" for k, v in val.items()
                                    if k == VAL_METRIC[(cfg.stage, cfg.branch)]}})
            if on_epoch_end is not None:
                on_epoch_end(epoch, rec)
        if d.world > 1:
            import torch.distributed as dist

            dist.barrier()
    if bar is not None:
        bar.close()
    minutes = (time.monotonic() - t0) / 60
    ckpt = out / "model.safetensors"
    if d.main:
        meta = {**meta_base, "history": history, "train_minutes": minutes, "steps": step}
        for k in ("calibration",):
            if k in init_meta:
                meta[k] = init_meta[k]
        if cfg.stage == 3:
            meta["calibration"] = calibrate(model, train_set, cfg, d.device)
        save_checkpoint(model, ckpt, meta)
    if d.world > 1:
        import torch.distributed as dist

        dist.barrier()
    return TrainResult(out, ckpt, step, minutes, val, history, model)


def _radar_of(e: CacheEntry):
    from unrio.radar.config import RadarConfig

    return RadarConfig(**e.meta["radar"])


def _n_cols(e: CacheEntry) -> int:
    return int(_radar_of(e).antenna.grid_indices[3])


def _presets(entries: list[CacheEntry]) -> dict:
    out = {}
    for e in entries:
        out.setdefault(e.meta["radar_preset"], {**e.geometry.__dict__, "radar": e.meta["radar"]})
    return out


# ---- post-stage-3 calibration -----------------------------------------------------------------------------
def calibrate(model: UnrioNet, dataset: SpectrumDataset, cfg: TrainConfig, device: torch.device,
              max_frames: int = 2000) -> dict:
    """Fit, on (un-augmented) *training* frames, what evaluation compares against:

    * ``constant_sigma_mps`` (3,): per-axis RMS velocity error — the constant-σ baseline;
    * Doppler branch: the global scale ``s`` of the WLS covariance ``s·(DᵀWD)⁻¹`` for each weighting
      (``depth``: w = exp(−ℓ_r), ``doppler``: w = exp(−ℓ_d)), the closed-form NLL optimum
      ``s = mean(eᵀ (DᵀWD) e) / 3`` — the paper's covariance is defined only up to such a scale.
    """
    ds = SpectrumDataset(dataset.entries, None, dataset.seed, dataset.index[:: max(1, len(dataset) // max_frames)])
    loader = torch.utils.data.DataLoader(ds, batch_sampler=GroupedDistributedBatchSampler(
        ds, 32, shuffle=False, drop_last=False), collate_fn=collate)
    dirs, vis = directions(model.cfg.output_grid)
    errs: dict[str, list] = {}
    mahal: dict[str, list] = {}
    model.eval()
    with torch.no_grad():
        for b in loader:
            b = _to(b, device)
            o = model(b)
            vmax = b["v_max_mps"][:, None]
            gt = b["v_radar"].double().cpu()
            if cfg.branch == "velocity":
                errs.setdefault("velocity", []).append((o["velocity"] * vmax).double().cpu() - gt)
                continue
            dop = (o["doppler"] * vmax[:, :, None]).double().cpu()
            weights = {"depth": o["depth_logvar"] + 2 * torch.log(b["depth_max_m"])[:, None, None]}
            if "doppler_logvar" in o:
                weights["doppler"] = o["doppler_logvar"] + 2 * torch.log(vmax)[:, :, None]
            for name, lv in weights.items():
                v, cov = wls_velocity_torch(dop, lv.double().cpu(), dirs.double(), vis, ridge=1e-6)
                e = v - gt
                errs.setdefault(name, []).append(e)
                info = torch.linalg.inv(cov)
                mahal.setdefault(name, []).append(torch.einsum("bi,bij,bj->b", e, info, e))
    res: dict = {"n_frames": len(ds)}
    for name, es in errs.items():
        e = torch.cat(es)
        res.setdefault("constant_sigma_mps", {})[name] = e.pow(2).mean(0).sqrt().tolist()
        if name in mahal:
            res.setdefault("wls_scale", {})[name] = float(torch.cat(mahal[name]).mean() / 3.0)
    return res


def stage_metadata(path: str | Path) -> dict:
    """Metadata of a checkpoint (stage, branch, presets, calibration …)."""
    return read_metadata(path)
