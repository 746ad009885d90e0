"""Training data: spectra preprocessed once into an on-disk cache, a torch Dataset over it, batching.

**Cache** (one folder per (trace, front-end settings), under e.g. ``/work/main/cache/spectra``):

* ``spectrum.npy`` float16 ``(N, D, E, A, R, 2)``: the cube (re, im), each frame divided by its mean
  magnitude (the encodings are gain-normalised anyway; this keeps float16 in range), memory-mapped;
* ``labels.npz``: ``frame_index (N,)`` trace frame, ``t_s (N,)``, ``v_radar (N, 3)`` m/s (radar frame),
  ``depth_m (N, O_E, O_A)`` (NaN = no return), ``doppler_true_mps (N, O_E, O_A)`` (the simulator's true
  per-bin radial velocity; all NaN for real traces);
* ``meta.json``: trace path, radar preset and config, front-end settings, geometry, frame count, and
  ``complete: true`` once written — an interrupted build is redone.

Only frames that are ``valid`` and have ground truth are cached. The cache key hashes the trace path and
the front-end settings, so a second model preset with the same input sizes reuses the cache.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import multiprocessing as mp
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset, DistributedSampler, Sampler
from tqdm import tqdm

from unrio.datasets.registry import open_trace
from unrio.datasets.roverd.splits import discover_traces
from unrio.datasets.trace import Trace
from unrio.errors import DatasetError
from unrio.model.augment import Augment
from unrio.model.config import InputGeometry, ModelConfig
from unrio.radar.config import RadarConfig, preset
from unrio.radar.spectrum_torch import TorchSpectrum
from unrio.sim.stream import stream_for_model
from unrio.sim.suites import GENERATOR_VERSION

log = logging.getLogger(__name__)

#: 2: stream pools keyed by the simulator's GENERATOR_VERSION (pools made before the full-seed fix are stale)
CACHE_VERSION = 2
F16_MAX = 60000.0


def resolve_trace_dirs(paths: Sequence[str | Path]) -> list[Path]:
    """Expand each path: a trace folder (holds ``radar/meta.json``) stays, any other folder contributes
    every trace folder below it (a suite output). Raises :class:`DatasetError` if nothing is found."""
    out: list[Path] = []
    for p in map(Path, paths):
        if (p / "radar" / "meta.json").is_file():
            out.append(p)
        elif p.is_dir():
            found = discover_traces(p)
            if not found:
                raise DatasetError(f"{p}: no trace folders found (expected <trace>/radar/meta.json below it)")
            out.extend(found)
        else:
            raise DatasetError(f"{p}: not found (expected a trace folder or a folder of traces)")
    return out


def _frontend(radar: RadarConfig, cfg: ModelConfig):
    """A batched callable complex IQ ``(B, C, T, R, S)`` → cube ``(B, D, E, A, R)`` complex64 numpy."""
    mod = TorchSpectrum(radar, cfg.spectrum_config(radar))

    def run(iq: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return mod(torch.from_numpy(np.ascontiguousarray(iq, dtype=np.complex64))).numpy()
    return run


def cube_to_storage(cube: np.ndarray) -> tuple[np.ndarray, int]:
    """Complex ``(B, D, E, A, R)`` → float16 ``(B, D, E, A, R, 2)`` normalised by each frame's mean |X|;
    also returns how many values hit the float16 clip."""
    m = np.abs(cube).mean(axis=tuple(range(1, cube.ndim)), keepdims=True)
    x = cube / np.maximum(m, 1e-30)
    out = np.stack([x.real, x.imag], axis=-1)
    n_clip = int((np.abs(out) > F16_MAX).sum())
    return np.clip(out, -F16_MAX, F16_MAX).astype(np.float16), n_clip


def cache_key(trace_path: Path, radar: RadarConfig, cfg: ModelConfig) -> str:
    spec = cfg.spectrum_config(radar).model_dump(mode="json")
    blob = json.dumps({"v": CACHE_VERSION, "trace": str(Path(trace_path).resolve()), "radar": radar.name,
                       "spec": spec, "grid": list(cfg.output_grid)}, sort_keys=True)
    return f"{Path(trace_path).name}-{hashlib.sha1(blob.encode()).hexdigest()[:12]}"


@dataclass(frozen=True)
class CacheEntry:
    """One cached trace: its folder, geometry and label arrays (loaded), spectra memory-mapped lazily."""

    folder: Path
    meta: dict
    geometry: InputGeometry
    labels: dict[str, np.ndarray]

    @property
    def n(self) -> int:
        return int(self.labels["v_radar"].shape[0])

    def spectra(self) -> np.ndarray:
        return np.load(self.folder / "spectrum.npy", mmap_mode="r")


def load_cache_entry(folder: Path) -> CacheEntry:
    meta = json.loads((folder / "meta.json").read_text())
    z = np.load(folder / "labels.npz")
    return CacheEntry(folder, meta, InputGeometry(**meta["geometry"]), {k: z[k] for k in z.files})


def build_cache(trace: Trace | str | Path, cfg: ModelConfig, cache_root: str | Path,
                batch: int = 8, progress: bool = True) -> CacheEntry:
    """Preprocess one trace into the cache (or reuse a complete one). Returns its :class:`CacheEntry`."""
    if not isinstance(trace, Trace):
        trace = open_trace(trace)
    radar = trace.radar
    if radar is None:
        raise DatasetError(f"{trace.path}: trace has no raw IQ (radar config is None); cannot train on it")
    geom = cfg.geometry(radar)
    folder = Path(cache_root) / cache_key(trace.path, radar, cfg)
    if (folder / "meta.json").is_file():
        try:
            entry = load_cache_entry(folder)
            if entry.meta.get("complete"):
                return entry
        except (OSError, ValueError, KeyError):
            pass
    folder.mkdir(parents=True, exist_ok=True)
    gt = trace.ground_truth()
    if gt is None:
        raise DatasetError(f"{trace.path}: no ground truth (expected _radar/pose.npz); cannot train on it")
    valid = np.asarray(trace.valid, dtype=bool)
    rows = [(int(f), k) for k, f in enumerate(gt.frame_index) if 0 <= f < trace.n_frames and valid[f]]
    if not rows:
        raise DatasetError(f"{trace.path}: no valid radar frame with ground truth")
    n = len(rows)
    grid = cfg.output_grid
    spec_arr = np.lib.format.open_memmap(folder / "spectrum.npy", mode="w+", dtype=np.float16,
                                         shape=(n,) + geom.cube_shape + (2,))
    depth = np.full((n,) + grid, np.nan, np.float32)
    dop = np.full((n,) + grid, np.nan, np.float32)
    frontend = _frontend(radar, cfg)
    n_clip = 0
    it = range(0, n, batch)
    if progress:
        it = tqdm(it, desc=f"cache {trace.path.name}", unit="batch", leave=False)
    for s in it:
        chunk = rows[s:s + batch]
        iq = np.stack([trace.iq(f) for f, _ in chunk])
        stored, c = cube_to_storage(frontend(iq))
        spec_arr[s:s + len(chunk)] = stored
        n_clip += c
        for j, (f, _) in enumerate(chunk):
            lab = trace.sim_labels(f) if hasattr(trace, "sim_labels") else None
            if lab is not None and "depth" in lab and lab["depth"].shape == grid:
                depth[s + j] = lab["depth"]
                if "doppler" in lab:
                    dop[s + j] = lab["doppler"]
            else:
                d = trace.depth(f, *grid)
                if d is not None:
                    depth[s + j] = d
    spec_arr.flush()
    del spec_arr
    fi = np.array([f for f, _ in rows], np.int64)
    ki = np.array([k for _, k in rows], np.int64)
    np.savez(folder / "labels.npz", frame_index=fi, t_s=np.asarray(gt.t_s)[ki],
             v_radar=np.asarray(gt.v_radar, np.float32)[ki], depth_m=depth, doppler_true_mps=dop)
    meta = {"version": CACHE_VERSION, "trace": str(Path(trace.path).resolve()), "trace_kind": trace.meta.kind,
            "radar_preset": radar.name, "radar": radar.model_dump(mode="json"),
            "spectrum": cfg.spectrum_config(radar).model_dump(mode="json"), "output_grid": list(grid),
            "geometry": geom.__dict__, "n_frames": n, "n_f16_clipped": n_clip,
            "sim": (trace.meta.extra.get("sim") or {}) if trace.meta.extra else {}, "complete": True}
    (folder / "meta.json").write_text(json.dumps(meta, indent=1, default=str))
    if n_clip:
        log.warning("%s: %d spectrum values clipped to ±%g in float16", trace.path, n_clip, F16_MAX)
    return load_cache_entry(folder)


def manifest(entries: Sequence[CacheEntry]) -> dict:
    """What a checkpoint records about its data: per trace path, preset, frames, suite/split/seed."""
    rows = []
    for e in entries:
        sim = e.meta.get("sim") or {}
        rows.append({"trace": e.meta["trace"], "radar_preset": e.meta["radar_preset"], "frames": e.n,
                     **{k: sim[k] for k in ("suite", "split", "seed", "scene_seed", "scene_seeds", "trajectory_kind",
                                            "duration_s") if k in sim}})
    return {"n_traces": len(rows), "n_frames": int(sum(r["frames"] for r in rows)), "traces": rows}


class SpectrumDataset(Dataset):
    """Frames of cached traces as dicts of tensors (optionally augmented).

    Item keys: ``spectrum (D, E, A, R, 2)`` float32, ``v_radar (3,)`` m/s, ``depth_m``/``doppler_true_mps``
    ``(O_E, O_A)``, ``depth_max_m``/``v_max_mps`` scalars, ``group`` (index of the input shape), ``ood``
    (an out-of-distribution negative of a stream pool; False for traces). Augment
    draws come from ``numpy.random.default_rng([seed, epoch, index])``: reproducible and identical on
    every DDP rank; call :meth:`set_epoch` each epoch.
    """

    def __init__(self, entries: Sequence[CacheEntry], augment: Augment | None = None, seed: int = 0,
                 frames: Sequence[tuple[int, int]] | None = None):
        self.entries = list(entries)
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        self.index = list(frames) if frames is not None else [(e, k) for e, ent in enumerate(self.entries)
                                                                 for k in range(ent.n)]
        shapes = sorted({ent.geometry.cube_shape for ent in self.entries})
        self.shape_of_group = shapes
        self._group_of_entry = [shapes.index(ent.geometry.cube_shape) for ent in self.entries]
        self._mm: dict[int, np.ndarray] = {}

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.index)

    def group(self, i: int) -> int:
        return self._group_of_entry[self.index[i][0]]

    def _spectra(self, e: int) -> np.ndarray:
        if e not in self._mm:
            self._mm[e] = self.entries[e].spectra()
        return self._mm[e]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        e, k = self.index[i]
        ent = self.entries[e]
        lab = ent.labels
        s = {"spectrum": torch.from_numpy(np.array(self._spectra(e)[k])).float(),  # f16 → f32 in torch (SIMD)
             "v_radar": torch.from_numpy(lab["v_radar"][k].astype(np.float32)),
             "depth_m": torch.from_numpy(lab["depth_m"][k].astype(np.float32)),
             "doppler_true_mps": torch.from_numpy(lab["doppler_true_mps"][k].astype(np.float32))}
        s["ood"] = torch.tensor(bool(lab["ood"][k]) if "ood" in lab else False)
        if self.augment is not None:
            s = self.augment(s, np.random.default_rng([self.seed, self.epoch, i]))
        s["depth_max_m"] = torch.tensor(ent.geometry.depth_max_m, dtype=torch.float32)
        s["v_max_mps"] = torch.tensor(ent.geometry.v_max_mps, dtype=torch.float32)
        s["group"] = torch.tensor(self._group_of_entry[e])
        return s

    def split(self, val_fraction: float, seed: int = 0) -> tuple[SpectrumDataset, SpectrumDataset]:
        """Hold out whole contiguous blocks (last ``val_fraction`` of each trace) — neighbouring frames are
        near-duplicates, so a random frame split would leak."""
        train, val = [], []
        for e, ent in enumerate(self.entries):
            n_val = int(round(ent.n * val_fraction))
            train += [(e, k) for k in range(ent.n - n_val)]
            val += [(e, k) for k in range(ent.n - n_val, ent.n)]
        return (SpectrumDataset(self.entries, self.augment, self.seed, train),
                SpectrumDataset(self.entries, None, self.seed, val))


class GroupedDistributedBatchSampler(Sampler[list[int]]):
    """Batches of one input shape, sharded over DDP ranks with :class:`~torch.utils.data.DistributedSampler`.

    Per shape group a ``DistributedSampler`` (seeded, shuffled, ``drop_last``) gives this rank's indices;
    they are cut into full batches and the batches of all groups are shuffled with the same seed on every
    rank, so all ranks run the same number of steps (no DDP hang) on disjoint data.
    """

    def __init__(self, dataset: SpectrumDataset, batch_size: int, world_size: int = 1, rank: int = 0,
                 shuffle: bool = True, seed: int = 0, drop_last: bool = True):
        self.batch_size, self.shuffle, self.seed, self.drop_last = batch_size, shuffle, seed, drop_last
        self.epoch = 0
        groups: dict[int, list[int]] = {}
        for i in range(len(dataset)):
            groups.setdefault(dataset.group(i), []).append(i)
        self.groups = [groups[g] for g in sorted(groups)]
        self.samplers = [DistributedSampler(range(len(g)), num_replicas=world_size, rank=rank, shuffle=shuffle,
                                            seed=seed, drop_last=True) if len(g) >= world_size else None
                         for g in self.groups]

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch
        for s in self.samplers:
            if s is not None:
                s.set_epoch(epoch)

    def _batches(self) -> list[list[int]]:
        out = []
        for g, s in zip(self.groups, self.samplers, strict=True):
            if s is None:
                continue
            idx = [g[j] for j in s]
            n_full = len(idx) // self.batch_size
            out += [idx[b * self.batch_size:(b + 1) * self.batch_size] for b in range(n_full)]
            if not self.drop_last and len(idx) % self.batch_size:
                out.append(idx[n_full * self.batch_size:])
        if self.shuffle:
            perm = np.random.default_rng([self.seed, self.epoch, 7]).permutation(len(out))
            out = [out[p] for p in perm]
        return out

    def __iter__(self) -> Iterator[list[int]]:
        return iter(self._batches())

    def __len__(self) -> int:
        return len(self._batches())


def collate(samples: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


def constant_sigma(v_err: np.ndarray) -> np.ndarray:
    """Per-axis RMS of training-set velocity errors: the constant-σ baseline of the calibration table."""
    return np.sqrt(np.mean(np.asarray(v_err, dtype=np.float64) ** 2, axis=0))


def nll_gaussian_np(err: np.ndarray, sigma: np.ndarray) -> float:
    """Mean per-axis Gaussian NLL ``e²/(2σ²) + ln σ + ½ ln 2π`` (numpy; for evaluation)."""
    err, sigma = np.asarray(err, np.float64), np.asarray(sigma, np.float64)
    return float(np.mean(0.5 * (err / sigma) ** 2 + np.log(sigma) + 0.5 * math.log(2 * math.pi)))


# ---- pools of stream frames ---------------------------------------------------------------------------------
def stream_pool(stream_cfg, cfg: ModelConfig, n_frames: int, cache_root: str | Path, batch: int = 16,
                progress: bool = True, workers: int = 1) -> list[CacheEntry]:
    """The first ``n_frames`` frames of ``stream_cfg`` (a :class:`unrio.sim.stream.StreamConfig`) simulated
    once and cached like traces (one entry per radar preset, keyed by the stream config, frame count and
    model input settings), so :class:`SpectrumDataset` serves them: the held-out validation pool of stream
    training, and the pre-generated alternative to on-the-fly frames. Labels add ``ood`` and ``scene_seed``.
    Spectra are written straight into float16 memmaps (memory stays small for large pools); ``workers > 1``
    simulates batches in that many forked processes (same content)."""
    spec = {p: cfg.spectrum_config(RadarConfig(**_preset_json(p))).model_dump(mode="json") for p in stream_cfg.presets}
    blob = json.dumps({"v": CACHE_VERSION, "generator": GENERATOR_VERSION, "stream": stream_cfg.model_dump(mode="json"),
                       "n": n_frames,
                       "spec": spec, "grid": list(cfg.output_grid), "batch": batch}, sort_keys=True, default=str)
    root = Path(cache_root) / f"stream-{stream_cfg.split}-{hashlib.sha1(blob.encode()).hexdigest()[:12]}"
    done = root / "complete.json"
    if done.is_file():
        return [load_cache_entry(root / p) for p in json.loads(done.read_text())["presets"]]
    stream = stream_for_model(stream_cfg, cfg.spectrum_config, cfg.geometry, batch)
    names = list(stream_cfg.presets)
    fps = stream_cfg.frames_per_scene
    preset_of = [stream.preset_of_scene(k // fps) for k in range(n_frames)]
    slot, counts = [], dict.fromkeys(names, 0)
    for p in preset_of:
        slot.append(counts[p])
        counts[p] += 1
    for p in names:
        if counts[p]:
            (root / p).mkdir(parents=True, exist_ok=True)
            shape = (counts[p],) + cfg.geometry(RadarConfig(**_preset_json(p))).cube_shape + (2,)
            mm = np.lib.format.open_memmap(root / p / "spectrum.npy", mode="w+", dtype=np.float16, shape=shape)
            del mm  # allocated on disk; the jobs write into it
    n_b = -(-n_frames // batch)
    job = _PoolJob(stream, root, names, preset_of, slot, n_frames, batch)
    if workers > 1:
        with mp.get_context("fork").Pool(workers) as pool:
            it = pool.imap(job, range(n_b))
            if progress:
                it = tqdm(it, total=n_b, desc=f"stream pool {stream_cfg.split}", unit="batch", leave=False)
            rows = [r for part in it for r in part]
    else:
        it = range(n_b)
        if progress:
            it = tqdm(it, desc=f"stream pool {stream_cfg.split}", unit="batch", leave=False)
        rows = [r for b in it for r in job(b)]
    out = []
    for p in names:
        r = sorted((x for x in rows if x["preset"] == p), key=lambda x: x["slot"])
        if not r:
            continue
        folder = root / p
        np.savez(folder / "labels.npz", frame_index=np.array([x["k"] for x in r], np.int64),
                 t_s=np.zeros(len(r)), v_radar=np.stack([x["v_radar"] for x in r]).astype(np.float32),
                 depth_m=np.stack([x["depth_m"] for x in r]), doppler_true_mps=np.stack([x["doppler_true_mps"] for x in r]),
                 ood=np.array([bool(x["ood"]) for x in r]), scene_seed=np.array([int(x["scene_seed"]) for x in r]))
        radar = RadarConfig(**_preset_json(p))
        meta = {"version": CACHE_VERSION, "trace": f"stream:{stream_cfg.split}:seed{stream_cfg.seed}:{root.name}",
                "trace_kind": "sim-stream", "generator_version": GENERATOR_VERSION, "radar_preset": p,
                "radar": radar.model_dump(mode="json"),
                "spectrum": spec[p], "output_grid": list(cfg.output_grid), "geometry": cfg.geometry(radar).__dict__,
                "n_frames": len(r), "n_f16_clipped": int(sum(x["clipped"] for x in r)),
                "sim": {"split": stream_cfg.split, "seed": stream_cfg.seed, "stream": stream_cfg.model_dump(mode="json"),
                        "scene_seeds": [int(min(x["scene_seed"] for x in r)), int(max(x["scene_seed"] for x in r))]},
                "complete": True}
        (folder / "meta.json").write_text(json.dumps(meta, indent=1, default=str))
        out.append(load_cache_entry(folder))
    done.write_text(json.dumps({"presets": [e.meta["radar_preset"] for e in out], "n_frames": n_frames}))
    return out


@dataclass
class _PoolJob:
    """Simulate batch ``b`` of a pool and write its spectra into the per-preset memmaps; returns label rows."""

    stream: object
    root: Path
    names: list
    preset_of: list
    slot: list
    n_frames: int
    batch: int

    def __call__(self, b: int) -> list[dict]:
        torch.set_num_threads(1)
        x = self.stream.make_batch(b)
        mms: dict[str, np.ndarray] = {}
        rows = []
        for i in range(x["v_radar"].shape[0]):
            k = b * self.batch + i
            if k >= self.n_frames:
                break
            p = self.names[int(x["preset"][i])]
            if p != self.preset_of[k]:
                raise DatasetError(f"{self.root}: stream pool: frame {k} has preset {p}, expected {self.preset_of[k]}")
            if p not in mms:
                mms[p] = np.load(self.root / p / "spectrum.npy", mmap_mode="r+")
            stored, n_clip = cube_to_storage(torch.view_as_complex(x["spectrum"][i].contiguous()).numpy()[None])
            mms[p][self.slot[k]] = stored[0]
            rows.append({**{key: x[key][i].numpy() for key in ("v_radar", "depth_m", "doppler_true_mps", "ood",
                                                               "scene_seed")},
                         "k": k, "preset": p, "slot": self.slot[k], "clipped": n_clip})
        for mm in mms.values():
            mm.flush()
        return rows


def _preset_json(name: str) -> dict:
    return preset(name).model_dump()
