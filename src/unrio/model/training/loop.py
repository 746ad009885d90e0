"""The training loop of one stage (recipes in :mod:`.recipes`), on cached traces or on the simulation stream.

Trainer: AdamW, linear warm-up + cosine decay, bf16 autocast (CUDA by default; CPU on request),
gradient-norm clipping, seeded; tqdm bar with loss and the stage's held-out metric.

* **Traces** (``data`` / ``entries``): epochs over cached frames; the schedule runs on
  ``max(step / total_steps, elapsed / max_minutes)`` (a time-capped run still anneals); validation on
  ``val_entries`` or, failing that, the last ``val_fraction`` of each trace.
* **Stream pool** (``stream`` and ``pool_frames``): the first ``pool_frames`` frames of the stream's train
  split, simulated once and cached, trained on epoch-wise as traces (validation: the held-out pool below).
* **Stream** (``stream``): batches of fresh scenes from :class:`unrio.sim.stream.SimStream` (train split);
  the run is ``max_steps`` long and the schedule runs on ``step / max_steps`` only, so a run can be stopped
  (``max_minutes`` caps one invocation) and resumed any number of times with the same result; every
  ``eval_every`` steps it evaluates on a fixed pool of **held-out validation scenes** (the stream's ``val``
  split: other seeds and the held-out layout families), checkpoints, keeps the best checkpoint by the
  stage's held-out metric and stops early after ``patience`` evaluations without improvement.

Run folder: ``model.safetensors`` (final), ``best.safetensors`` (stream: best held-out metric),
``last.safetensors`` + ``state.pt`` (optimizer, step = stream position, torch RNG, cumulative compute,
history; what ``resume`` reads), ``config.json`` (resolved configs, git revision, data manifest),
``log.jsonl``, with ``keep_every`` also ``checkpoints/step<N>.safetensors`` (a copy every ``keep_every``
evaluations, for selection on a read-out training does not evaluate). Checkpoint metadata ``compute``: cumulative optimiser steps, frames seen, CPU-hours and
wall-hours, including those of the ``init`` checkpoint's own chain.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file
from torch.nn.parallel import DistributedDataParallel as DDP
from tqdm import tqdm

from unrio.errors import ConfigError, ModelError
from unrio.model.augment import Augment
from unrio.model.checkpoint import git_revision, load_checkpoint, save_checkpoint
from unrio.model.config import ModelConfig, load_model_config
from unrio.model.data import (
    CacheEntry,
    GroupedDistributedBatchSampler,
    SpectrumDataset,
    build_cache,
    collate,
    manifest,
    resolve_trace_dirs,
    stream_pool,
)
from unrio.model.network import UnrioNet
from unrio.model.training.calibration import calibrate, predict_velocity, velocity_metrics
from unrio.model.training.distributed import Dist, all_max, barrier, setup_distributed
from unrio.model.training.recipes import TrainConfig, objective, recipe, set_trainable
from unrio.radar.config import RadarConfig, preset
from unrio.radar.iq import decode_iiqq
from unrio.radar.spectrum_torch import TorchSpectrum
from unrio.sim.stream import stream_for_model

log = logging.getLogger(__name__)


def _keep_snapshot(cfg: TrainConfig, out: Path, n_evals: int, step: int) -> Path | None:
    """With ``cfg.keep_every``: copy ``last.safetensors`` (just written) to ``checkpoints/step<step>.safetensors``
    after every ``keep_every``-th held-out evaluation; returns the copy (None: not kept this time)."""
    if not cfg.keep_every or n_evals % cfg.keep_every:
        return None
    dst = out / "checkpoints" / f"step{step:07d}.safetensors"
    dst.parent.mkdir(exist_ok=True)
    shutil.copyfile(out / "last.safetensors", dst)
    return dst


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


def cpu_seconds() -> float:
    """CPU time of this process (all threads) + its reaped children + its live children (DataLoader workers)."""
    t = os.times()
    total = time.process_time() + t.children_user + t.children_system
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    try:
        kids = set()
        for task in Path("/proc/self/task").iterdir():
            kids.update((task / "children").read_text().split())
        for pid in kids:
            f = (Path("/proc") / pid / "stat").read_text().rsplit(")", 1)[1].split()
            total += (int(f[11]) + int(f[12])) / tick  # utime, stime (fields 14, 15)
    except OSError:
        pass
    return total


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


# ---- evaluation -----------------------------------------------------------------------------------------
def ood_probes(model_cfg: ModelConfig, radar_name: str) -> dict[str, torch.Tensor]:
    """Model inputs ``{kind: (1, D, E, A, R, 2)}`` of I/Q frames unlike any scene, through the model's own
    front end: all-zero, white noise (30 counts) and random int16 words (the stream's OOD kinds)."""
    radar = preset(radar_name)
    shape = radar.iq_shape
    rng = np.random.default_rng(0)
    iq = {"zeros": np.zeros(shape, np.complex64),
          "noise": (30 * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))).astype(np.complex64),
          "garbage": decode_iiqq(rng.integers(-32768, 32768, size=shape[:3] + (2 * shape[3],), dtype=np.int16),
                                 shape)}
    front = TorchSpectrum(radar, model_cfg.spectrum_config(radar))
    out = {}
    with torch.no_grad():
        for k, x in iq.items():
            z = torch.view_as_real(front(torch.from_numpy(x[None]))).float()
            m = torch.linalg.vector_norm(z, dim=-1).mean().clamp_min(1e-30)
            out[k] = z / m
    return out


def evaluate(model: UnrioNet, cfg: TrainConfig, batches, device: torch.device,
             probes: dict[str, torch.Tensor] | None = None) -> dict[str, float]:
    """Held-out metrics of ``batches`` (an iterable of batch dicts): the mean of the stage objective's
    metrics, the velocity metrics of every estimator the branch offers (:func:`velocity_metrics`; Doppler
    branch prefixed ``wls_uniform_`` / ``wls_depth_`` / ``wls_doppler_``), the stage's selection metric
    (``vel_rmse_mps``, ``wls_rmse_mps``, ``depth_mae_m`` or ``nll``) and, for models with a velocity σ and
    ``probes`` (:func:`ood_probes`), ``ood_sigma_ratio_<kind>``: the smallest per-axis σ on that input over
    the median σ of the held-out frames (the reliability check: ≥ 10 wanted)."""
    loss_fn = objective(cfg, model.cfg)
    heads = recipe(cfg.stage, cfg.branch).heads
    sums: dict[str, float] = {}
    n = 0
    errs: dict[str, list] = {}
    sigs: dict[str, list] = {}
    norms: dict[str, list] = {"v_max_mps": [], "depth_max_m": []}
    was = model.training
    model.eval()
    with torch.no_grad(), _autocast(cfg, device):
        for b in batches:
            b = _to(b, device)
            ind = ~b["ood"].bool() if "ood" in b else torch.ones(b["v_radar"].shape[0], dtype=torch.bool,
                                                                  device=device)
            for k in norms:
                norms[k].extend(b[k].cpu().tolist())
            out = model(b, heads=heads)
            _, m = loss_fn({k: v.float() for k, v in out.items()}, b)
            k = int(ind.sum())
            n += k
            for key, val in m.items():
                if math.isfinite(val):
                    sums[key] = sums.get(key, 0.0) + val * k
            if cfg.stage == 1:
                continue
            for name, (v, sig, _) in predict_velocity(model, b, "grt" if cfg.branch == "grt" else cfg.branch).items():
                errs.setdefault(name, []).append((v - b["v_radar"].double())[ind].cpu().numpy())
                if sig is not None:
                    sigs.setdefault(name, []).append(sig[ind].cpu().numpy())
        res = {key: v / max(n, 1) for key, v in sums.items()}
        res["n_frames"] = n
        main = None
        for name, es in errs.items():
            e = np.concatenate(es)
            s = np.concatenate(sigs[name]) if name in sigs else None
            prefix = "" if name == "velocity" else f"wls_{name}_"
            res.update(velocity_metrics(e, s, prefix))
        if cfg.branch in ("velocity", "grt") and errs:
            main = "velocity"
        elif errs:
            res["wls_rmse_mps"] = res.get("wls_uniform_vel_rmse_mps", float("nan"))
            main = "doppler" if "doppler" in errs else "depth" if "depth" in errs else None
        if cfg.stage == 3 and main is not None:
            res["nll"] = res.get("nll" if main == "velocity" else f"wls_{main}_nll", float("nan"))
        if main is not None and main in sigs and probes:
            typical = float(np.median(np.concatenate(sigs[main])))
            scale = {k: torch.full((1,), float(np.median(v)), device=device) for k, v in norms.items()}
            for what, x in probes.items():
                sig = predict_velocity(model, {"spectrum": x.to(device), **scale}, cfg.branch)[main][1]
                res[f"ood_sigma_ratio_{what}"] = float(sig.min()) / max(typical, 1e-12)
    model.train(was)
    return res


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
    #: training loss of every step this call ran (what the resume test compares)
    losses: list[float] = field(default_factory=list)
    compute: dict = field(default_factory=dict)
    best: Path | None = None


def _radar_of(e: CacheEntry):
    return RadarConfig(**e.meta["radar"])


def _n_cols(e: CacheEntry) -> int:
    return int(_radar_of(e).antenna.grid_indices[3])


def _presets(entries: list[CacheEntry]) -> dict:
    out = {}
    for e in entries:
        out.setdefault(e.meta["radar_preset"], {**e.geometry.__dict__, "radar": e.meta["radar"]})
    return out


def _stream_presets(stream_cfg, model_cfg: ModelConfig) -> dict:
    out = {}
    for p in stream_cfg.presets:
        r = preset(p)
        out[p] = {**model_cfg.geometry(r).__dict__, "radar": r.model_dump(mode="json")}
    return out


def _val_loader(dataset: SpectrumDataset, batch: int = 32):
    sampler = GroupedDistributedBatchSampler(dataset, batch, shuffle=False, drop_last=False)
    return torch.utils.data.DataLoader(dataset, batch_sampler=sampler, collate_fn=collate)


class _Batches(list):
    """A materialised list of validation batches (evaluated every few hundred steps: load once)."""


def train(cfg: TrainConfig, out: str | Path, data: list | None = None, *, entries: list[CacheEntry] | None = None,
          val_data: list | None = None, val_entries: list[CacheEntry] | None = None, stream=None,
          init: str | Path | None = None, resume: bool = False, cache_root: str | Path = "cache/spectra",
          progress: bool = True, on_epoch_end=None) -> TrainResult:
    """Run one stage. Data: ``stream`` (a :class:`unrio.sim.stream.StreamConfig`; module docstring), or
    ``data`` (trace / suite folders, cached on first use under ``cache_root``) or ready ``entries``.
    Validation: ``val_data``/``val_entries`` if given; else for a stream ``cfg.val_frames`` frames of its
    held-out ``val`` split (cached under ``cache_root``), for traces the last ``val_fraction`` of each.
    ``init``: checkpoint to start from (required for stage 3). ``resume``: continue ``out`` exactly.
    ``on_epoch_end(epoch, record)`` is called on rank 0 after each checkpoint (trace epoch / stream
    evaluation). Returns the result; the final weights are ``out/model.safetensors``."""
    out = Path(out)
    d = setup_distributed()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed + d.rank)
    model, init_meta = build_model(cfg, init)
    seed_everything(cfg.seed)  # identical augmentation/sampling streams on every rank
    if val_entries is None and val_data:
        val_entries = prepare_entries(val_data, model.cfg, cache_root, d.main)
    if stream is not None and cfg.pool_frames:
        entries = stream_pool(stream, model.cfg, cfg.pool_frames, cache_root, progress=progress and d.main)
        if val_entries is None:
            val_entries = stream_pool(stream.for_split("val").model_copy(update={"ood_fraction": 0.0}), model.cfg,
                                      cfg.val_frames, cache_root, progress=progress and d.main)
        return _train_traces(cfg, out, d, model, init_meta, entries, val_entries, init, resume, progress,
                             on_epoch_end, stream)
    if stream is not None:
        return _train_stream(cfg, out, d, model, init_meta, stream, val_entries, init, resume, cache_root, progress,
                             on_epoch_end)
    if entries is None:
        if not data:
            raise ConfigError("train: field 'data': expected at least one trace or suite folder, found none")
        entries = prepare_entries(data, model.cfg, cache_root, d.main)
    return _train_traces(cfg, out, d, model, init_meta, entries, val_entries, init, resume, progress, on_epoch_end)


def _setup_opt(cfg: TrainConfig, model: UnrioNet, d: Dist):
    params = set_trainable(model, cfg.stage, cfg.branch)
    model.to(d.device)
    frozen = [m for n, m in model.named_children() if n not in recipe(cfg.stage, cfg.branch).trains]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    net = model
    if d.world > 1:
        net = DDP(model, device_ids=[d.device.index] if d.device.type == "cuda" else None)
    return params, frozen, opt, net


def _step(cfg, net, opt, params, loss_fn, heads, batch, d, lr, step) -> float:
    for g in opt.param_groups:
        g["lr"] = lr
    batch = _to(batch, d.device)
    with _autocast(cfg, d.device):
        outputs = net(batch, heads=heads)
    loss, _ = loss_fn({k: v.float() for k, v in outputs.items()}, batch)
    if not torch.isfinite(loss):
        raise ModelError(f"train stage {cfg.stage} {cfg.branch}: field 'loss': expected finite, found "
                         f"{float(loss)} at step {step}")
    opt.zero_grad(set_to_none=True)
    loss.backward()
    if cfg.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
    opt.step()
    return float(loss.detach())


def _load_state(out: Path, model: UnrioNet, opt) -> dict:
    st = torch.load(out / "state.pt", map_location="cpu", weights_only=False)
    model.load_state_dict({k: v.float() for k, v in load_file(str(out / "last.safetensors")).items()})
    opt.load_state_dict(st["optimizer"])
    torch.set_rng_state(st["torch_rng"])
    return st


def _compute(init_meta: dict, steps: int, frames: int, cpu_s: float, wall_s: float) -> dict:
    """Cumulative compute: this run's (all its invocations) + the init checkpoint's recorded totals."""
    prev = (init_meta.get("compute") or {}).get("total") or {}
    run = {"steps": steps, "frames_seen": frames, "cpu_hours": cpu_s / 3600, "wall_hours": wall_s / 3600}
    return {"run": run, "total": {k: (prev.get(k) or 0) + v for k, v in run.items()},
            "init_recorded": bool(prev)}


def _show_progress(bar, loss: float, opt, val: dict, key: str) -> None:
    """Progress-bar postfix: running training loss, current learning rate, last held-out ``val[key]``."""
    post = {"loss": f"{loss:.4f}", "lr": f"{opt.param_groups[0]['lr']:.1e}"}
    if key in val:
        post[f"val_{key}"] = f"{val[key]:.4f}"
    bar.set_postfix(post)


def _train_traces(cfg, out, d, model, init_meta, entries, val_entries, init, resume, progress, on_epoch_end,
                  stream=None):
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
    params, frozen_modules, opt, net = _setup_opt(cfg, model, d)
    probes = None
    if model.cfg.uncertainty and cfg.stage == 3:
        try:
            probes = ood_probes(model.cfg, entries[0].meta["radar_preset"])
        except ConfigError:  # a trace radar that is not a preset: no probes
            log.info("no OOD probes for radar %s", entries[0].meta["radar_preset"])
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
    heads = recipe(cfg.stage, cfg.branch).heads
    key = recipe(cfg.stage, cfg.branch).val_metric

    step, epoch0, elapsed0, history, cpu0 = 0, 0, 0.0, [], 0.0
    state_path = out / "state.pt"
    if resume and state_path.is_file():
        st = _load_state(out, model, opt)
        step, epoch0, elapsed0, history = st["step"], st["epoch"], st["elapsed_s"], st["history"]
        cpu0 = st.get("cpu_s", 0.0)
        if d.main:
            log.info("resumed %s at epoch %d step %d", out, epoch0, step)
    cpu_start = cpu_seconds()
    meta_base = {"stage": cfg.stage, "branch": cfg.branch, "train": cfg.model_dump(mode="json"),
                 "git_revision": git_revision(),
                 "data": {**manifest(entries), **({"stream": stream.model_dump(mode="json")} if stream else {})},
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
        bar = tqdm(total=total, initial=step, desc=f"stage {cfg.stage} {cfg.branch}", unit="step", dynamic_ncols=True)
    val: dict = history[-1]["val"] if history else {}
    done = step >= total
    stop_early = False
    epoch = epoch0
    losses: list[float] = []

    def compute_now() -> dict:
        return _compute(init_meta, step, step * cfg.batch * d.world, cpu0 + cpu_seconds() - cpu_start,
                        time.monotonic() - t0)

    while not done:
        sampler.set_epoch(epoch)
        train_set.set_epoch(epoch)
        model.train()
        for m in frozen_modules:
            m.eval()
        run_loss, run_n = 0.0, 0
        for batch in loader:
            prog = max(step / total, (time.monotonic() - t0) / max_s if max_s else 0.0)
            prog = all_max(prog, d)
            if prog >= 1.0:
                done = True
                break
            loss = _step(cfg, net, opt, params, loss_fn, heads, batch, d, cfg.lr * lr_factor(prog, cfg.warmup_frac),
                         step)
            step += 1
            losses.append(loss)
            run_loss += loss
            run_n += 1
            if bar is not None:
                bar.update(1)
                if step % cfg.log_every == 0 or step == 1:
                    _show_progress(bar, run_loss / run_n, opt, val, key)
            if step >= total:
                done = True
                break
        if run_n == 0:  # the cap was reached before this epoch's first step: nothing new to record
            break
        epoch += 1
        if d.main:
            val = evaluate(model, cfg, _val_loader(val_set), d.device, probes) if len(val_set) else {}
            rec = {"epoch": epoch, "step": step, "frames_seen": step * cfg.batch * d.world,
                   "cpu_hours": compute_now()["total"]["cpu_hours"], "train_loss": run_loss / max(run_n, 1),
                   "elapsed_s": time.monotonic() - t0, "val": val}
            history.append(rec)
            with open(out / "log.jsonl", "a") as f:
                f.write(json.dumps(rec) + "\n")
            comp = compute_now()
            save_checkpoint(model, out / "last.safetensors", {**meta_base, "history": history, "compute": comp})
            _keep_snapshot(cfg, out, len(history), step)
            scores = [h["val"][key] for h in history if key in h.get("val", {})]
            if key in val and val[key] <= min(scores):
                save_checkpoint(model, out / "best.safetensors", {**meta_base, "history": history, "compute": comp,
                                                                   "best_val": {key: val[key]}})
            if cfg.patience is not None and len(scores) > cfg.patience and \
                    min(scores[-cfg.patience:]) > min(scores[:-cfg.patience]):
                stop_early = True
            torch.save({"optimizer": opt.state_dict(), "step": step, "epoch": epoch,
                        "elapsed_s": time.monotonic() - t0, "history": history, "cpu_s": comp["run"]["cpu_hours"] * 3600,
                        "torch_rng": torch.get_rng_state()}, state_path)
            if bar is not None:
                bar.set_postfix({"loss": f"{rec['train_loss']:.4f}",
                                 **{f"val_{k}": f"{v:.4f}" for k, v in val.items() if k == key}})
            if on_epoch_end is not None:
                on_epoch_end(epoch, rec)
        barrier(d)
        if all_max(float(stop_early), d) > 0:
            log.info("%s: early stop at epoch %d (no better held-out %s in %d evaluations)", out, epoch, key,
                     cfg.patience)
            break
    if bar is not None:
        bar.close()
    minutes = (time.monotonic() - t0) / 60
    ckpt = out / "model.safetensors"
    comp = compute_now()
    if d.main:
        meta = {**meta_base, "history": history, "train_minutes": minutes, "steps": step, "compute": comp}
        if "calibration" in init_meta:
            meta["calibration"] = init_meta["calibration"]
        if cfg.stage == 3:
            ds = SpectrumDataset(train_set.entries, None, train_set.seed,
                                 train_set.index[:: max(1, len(train_set) // 2000)])
            meta["calibration"] = calibrate(model, _val_loader(ds), cfg.branch, d.device)
        save_checkpoint(model, ckpt, meta)
    barrier(d)
    best = out / "best.safetensors"
    return TrainResult(out, ckpt, step, minutes, val, history, model, losses, comp, best if best.is_file() else None)


def _train_stream(cfg, out, d, model, init_meta, stream_cfg, val_entries, init, resume, cache_root, progress,
                  on_epoch_end):
    if cfg.max_steps is None:
        raise ConfigError("train on a stream: field 'max_steps': expected the run length in optimiser steps (the "
                          "cosine schedule's end), found none")
    if stream_cfg.split != "train":
        raise ConfigError(f"train on a stream: field 'stream.split': expected 'train', found {stream_cfg.split!r}")
    total = cfg.max_steps
    aug = cfg.augment
    n_cols = int(preset(next(iter(stream_cfg.presets))).antenna.grid_indices[3])
    augment = Augment(aug.azimuth_flip, aug.doppler_flip, aug.amplitude_sigma, aug.phase_rotation,
                      n_azimuth_elements=n_cols)
    train_stream = stream_for_model(stream_cfg, model.cfg.spectrum_config, model.cfg.geometry, cfg.batch,
                                    rank=d.rank, world=d.world, augment=augment)
    if val_entries is None:
        val_cfg = stream_cfg.for_split("val").model_copy(update={"ood_fraction": 0.0})
        val_entries = stream_pool(val_cfg, model.cfg, cfg.val_frames, cache_root, progress=progress and d.main)
    val_batches = _Batches(_val_loader(SpectrumDataset(val_entries, None, seed=cfg.seed)))
    params, frozen_modules, opt, net = _setup_opt(cfg, model, d)
    probes = ood_probes(model.cfg, next(iter(stream_cfg.presets))) if model.cfg.uncertainty and cfg.stage == 3 \
        else None
    loss_fn = objective(cfg, model.cfg)
    rec_ = recipe(cfg.stage, cfg.branch)
    heads, key = rec_.heads, rec_.val_metric

    step, elapsed0, history, cpu0, best, since_best = 0, 0.0, [], 0.0, math.inf, 0
    state_path = out / "state.pt"
    if resume:
        if not state_path.is_file():
            raise ModelError(f"{state_path}: cannot resume: no state.pt (expected a run folder written by unrio "
                             f"train on a stream)")
        st = _load_state(out, model, opt)
        step, elapsed0, history = st["step"], st["elapsed_s"], st["history"]
        cpu0, best, since_best = st.get("cpu_s", 0.0), st.get("best", math.inf), st.get("since_best", 0)
        if d.main:
            log.info("resumed %s at step %d (stream position %d)", out, step, step)
    cpu_start = cpu_seconds()
    meta_base = {"stage": cfg.stage, "branch": cfg.branch, "train": cfg.model_dump(mode="json"),
                 "git_revision": git_revision(),
                 "data": {"stream": stream_cfg.model_dump(mode="json"), "batch": cfg.batch, "world": d.world},
                 "val_data": manifest(val_entries), "radar_presets": _stream_presets(stream_cfg, model.cfg),
                 "init": str(init) if init else None, "init_stage": init_meta.get("stage"),
                 "torch": torch.__version__}
    if d.main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps({**meta_base, "model": model.cfg.model_dump(mode="json")},
                                                    indent=1, default=str))
    t0 = time.monotonic() - elapsed0
    t_call = time.monotonic()
    max_s = cfg.max_minutes * 60 if cfg.max_minutes else None
    bar = None
    if progress and d.main:
        bar = tqdm(total=total, initial=step, desc=f"stage {cfg.stage} {cfg.branch} (stream)", unit="step",
                   dynamic_ncols=True)
    val: dict = history[-1]["val"] if history else {}
    losses: list[float] = []
    kw = {"num_workers": cfg.workers}
    if cfg.workers > 0:
        kw["prefetch_factor"] = 2
    loader = torch.utils.data.DataLoader(train_stream.at(step), batch_size=None, **kw)

    def compute_now() -> dict:
        return _compute(init_meta, step, step * cfg.batch * d.world, cpu0 + cpu_seconds() - cpu_start,
                        time.monotonic() - t0)

    def checkpoint(evaluated: bool) -> None:
        nonlocal val, best, since_best
        if not d.main:
            return
        rec = None
        if evaluated:
            val = evaluate(model, cfg, val_batches, d.device, probes)
            rec = {"step": step, "frames_seen": step * cfg.batch * d.world, "elapsed_s": time.monotonic() - t0,
                   "cpu_hours": compute_now()["total"]["cpu_hours"],
                   "train_loss": float(np.mean(window)) if window else None, "val": val}
            history.append(rec)
            with open(out / "log.jsonl", "a") as f:
                f.write(json.dumps(rec) + "\n")
            metric = val.get(key, math.inf)
            if metric < best:
                best, since_best = metric, 0
            else:
                since_best += 1
        comp = compute_now()
        meta = {**meta_base, "history": history, "compute": comp, "steps": step, "best_val": {key: best}}
        save_checkpoint(model, out / "last.safetensors", meta)
        if evaluated:
            _keep_snapshot(cfg, out, len(history), step)
        if evaluated and since_best == 0:
            save_checkpoint(model, out / "best.safetensors", meta)
        torch.save({"optimizer": opt.state_dict(), "step": step, "elapsed_s": time.monotonic() - t0,
                    "history": history, "cpu_s": comp["run"]["cpu_hours"] * 3600, "best": best,
                    "since_best": since_best, "torch_rng": torch.get_rng_state()}, state_path)
        if rec is not None and on_epoch_end is not None:
            on_epoch_end(len(history), rec)

    window: list[float] = []
    stopped = "done" if step >= total else None
    model.train()
    for m in frozen_modules:
        m.eval()
    it = iter(loader)
    while stopped is None:
        batch = next(it)
        loss = _step(cfg, net, opt, params, loss_fn, heads, batch, d, cfg.lr * lr_factor(step / total, cfg.warmup_frac),
                     step)
        step += 1
        losses.append(loss)
        window = (window + [loss])[-cfg.eval_every:]
        if bar is not None:
            bar.update(1)
            if step % cfg.log_every == 0 or step == 1:
                _show_progress(bar, float(np.mean(window)), opt, val, key)
        if step >= total:
            stopped = "done"
        elif step % cfg.eval_every == 0:
            checkpoint(True)
            model.train()
            for m in frozen_modules:
                m.eval()
            if cfg.patience is not None and all_max(float(since_best >= cfg.patience), d) > 0:  # rank 0 decides
                stopped = "early stop"
            continue
        if max_s is not None and all_max(time.monotonic() - t_call, d) >= max_s and stopped is None:
            stopped = "time cap"
            checkpoint(False)
    del it, loader
    if bar is not None:
        bar.close()
    if stopped != "time cap":
        checkpoint(step % cfg.eval_every != 0 or not history or history[-1]["step"] != step)
    minutes = (time.monotonic() - t0) / 60
    comp = compute_now()
    ckpt = out / "model.safetensors"
    if d.main:
        log.info("%s: %s at step %d/%d", out, stopped, step, total)
        meta = {**meta_base, "history": history, "train_minutes": minutes, "steps": step, "compute": comp,
                "stopped": stopped, "best_val": {key: best}}
        if "calibration" in init_meta:
            meta["calibration"] = init_meta["calibration"]
        if cfg.stage == 3 and stopped != "time cap":
            cal_stream = train_stream.at(0)
            cal_stream.augment = None
            n_cal = max(1, cfg.calibration_frames // cfg.batch)
            meta["calibration"] = calibrate(model, (cal_stream.make_batch(i) for i in range(n_cal)), cfg.branch,
                                            d.device)
        if stopped != "time cap":
            save_checkpoint(model, ckpt, meta)
    barrier(d)
    return TrainResult(out, ckpt if ckpt.is_file() else out / "last.safetensors", step, minutes, val, history, model,
                       losses, comp, out / "best.safetensors" if (out / "best.safetensors").is_file() else None)
