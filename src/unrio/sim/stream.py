"""The training stream: fresh simulated scenes, poses, motions and radar physics, simulated on the fly.

:class:`SimStream` is a :class:`torch.utils.data.IterableDataset` of ready **batches** (use it with
``DataLoader(stream, batch_size=None, num_workers=W)``). Every batch is a pure function of
``(StreamConfig, batch index)``: batch ``b`` holds global samples ``k = b·B … b·B + B − 1``; sample ``k``
belongs to scene ``j = k // frames_per_scene`` and is that scene's frame ``k mod frames_per_scene``. So the
stream is reproducible per seed whatever the number of workers, and its **position is one integer** (the
next batch index): a run resumes exactly by starting the stream there (:meth:`SimStream.at`). Worker ``w`` of
``W`` makes batches ``w, w + W, …`` of this rank's sequence, which is the order in which the DataLoader
hands them out (it takes one batch from each worker in turn). With DDP, rank ``r`` of ``R`` gets global
batches ``r, r + R, …``.

A scene draws (all from generators seeded by its scene seed): a radar preset (``presets`` weights), a scene
kind and layout, the simulator's physical parameters (:func:`unrio.sim.radar.draw_physics`: the trace
simulator's domain randomisation), pedestrians (share
``pedestrian_fraction``) and, per frame, a free pose (random heading and height) and a motion: static,
forward/backward, lateral, diagonal, vertical or any 3-D direction, speed from 0 to ``max_speed_vmax ×
v_max`` of the preset (half of the moving frames below v_max, half up to the maximum: aliasing up to that
multiple), a yaw rate up to ``yaw_rate_max_rps``. Frames are simulated with the trace simulator
(:class:`unrio.sim.radar.RadarSimulator`, :func:`unrio.sim.lidar.label_images`).

**The held-out split rule** (:func:`scene_seed`, :func:`split_of_scene_seed`, :func:`allowed_layouts`):

* scene seeds of split ``s`` lie in ``[offset(s) + 2³⁹, offset(s) + 2⁴⁰)`` with the trace suites' split
  offsets (train 0, val 2⁴⁰, test 2·2⁴⁰), so stream scenes of different splits never coincide, and never
  coincide with a suite trace (whose scene seeds lie below ``offset(s) + 10¹¹ < offset(s) + 2³⁹``);
* the layout families in ``held_out_layouts`` (default: the indoor ``hall``) are never drawn for ``train``;
  ``val`` and ``test`` draw every layout.

Item (batch) keys, as :class:`unrio.model.data.SpectrumDataset` gives them (stacked): ``spectrum (B, D, E, A,
R, 2)`` float32 (re, im of the cube, each frame divided by its mean magnitude), ``v_radar (B, 3)`` m/s
(radar frame), ``depth_m``/``doppler_true_mps (B, O_E, O_A)`` (NaN = no return), ``depth_max_m``,
``v_max_mps (B,)``, ``group (B,)`` (0), plus ``ood (B,)`` bool (out-of-distribution negatives, share
``ood_fraction``: all-zero, white-noise or random-int16 I/Q with no usable label), ``scene_seed (B,)``
int64, ``preset (B,)`` (index into ``presets``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator

from unrio.errors import ConfigError
from unrio.radar.config import RadarConfig
from unrio.radar.config import preset as radar_preset
from unrio.radar.iq import decode_iiqq
from unrio.radar.spectrum import SpectrumConfig
from unrio.radar.spectrum_torch import TorchSpectrum
from unrio.sim.lidar import label_images
from unrio.sim.radar import RadarSimConfig, RadarSimulator, draw_physics, nominal_physics, radar_pose
from unrio.sim.trajectory import constant_velocity_trajectory
from unrio.sim.world import INDOOR_LAYOUTS, make_scene

SPLITS = ("train", "val", "test")
#: the trace suites' split offsets (unrio.sim.suites): scene seeds of split s lie in [offset, offset + 2⁴⁰)
SPLIT_OFFSET = {"train": 0, "val": 1 << 40, "test": 2 << 40}
#: stream scenes use the upper half of each split's range (suite traces stay below 10¹¹ < 2³⁹)
STREAM_BASE = 1 << 39
_SEED_BITS = 10  # stream seed mod 1024 …
_INDEX_BITS = 29  # … and scene index < 2²⁹ per (split, seed)
MOTIONS = ("static", "forward", "lateral", "diagonal", "vertical", "random")
OOD_KINDS = ("zeros", "noise", "garbage")


def scene_seed(split: str, index: int, seed: int = 0) -> int:
    """Scene seed of stream scene ``index`` of ``split`` (the rule in the module docstring)."""
    if split not in SPLIT_OFFSET:
        raise ConfigError(f"stream split: expected one of {SPLITS}, found {split!r}")
    if not 0 <= index < (1 << _INDEX_BITS):
        raise ConfigError(f"stream scene index: expected 0 ≤ index < 2^{_INDEX_BITS}, found {index}")
    return SPLIT_OFFSET[split] + STREAM_BASE + ((int(seed) % (1 << _SEED_BITS)) << _INDEX_BITS) + int(index)


def split_of_scene_seed(s: int) -> str | None:
    """The split whose stream range holds scene seed ``s`` (None: not a stream scene seed)."""
    for name, off in SPLIT_OFFSET.items():
        if off + STREAM_BASE <= s < off + (1 << 40):
            return name
    return None


def allowed_layouts(split: str, kind: str, held_out: tuple[str, ...]) -> tuple[str, ...]:
    """Layouts a scene of ``kind`` may use in ``split``: training never sees the ``held_out`` families."""
    base = INDOOR_LAYOUTS if kind == "indoor" else ("street",)
    if split == "train":
        base = tuple(x for x in base if x not in held_out)
    return base


_DEFAULT_KINDS = {"iq1m-indoor": ("indoor",), "iq1m-outdoor": ("outdoor", "indoor"), "iq1m-bike": ("outdoor",),
                  "coloradar": ("indoor", "outdoor")}
_DEFAULT_SPEED = {"iq1m-indoor": 1.5, "iq1m-outdoor": 3.5, "iq1m-bike": 1.2, "coloradar": 3.5}


class StreamConfig(BaseModel):
    """What the stream draws. Defaults in code; ``configs/train/*.yaml`` may carry a ``stream:`` section."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    split: Literal["train", "val", "test"] = "train"
    seed: int = Field(0, ge=0)
    #: radar preset → share of scenes (presets of one stream must give the model the same input shape)
    presets: dict[str, float] = Field(default_factory=lambda: {"iq1m-indoor": 0.6, "iq1m-outdoor": 0.4})
    #: radar preset → scene kinds drawn for it (default: indoor for iq1m-indoor, street + indoor otherwise)
    scene_kinds: dict[str, tuple[str, ...]] = Field(default_factory=dict)
    held_out_layouts: tuple[str, ...] = ("hall",)
    frames_per_scene: int = Field(4, ge=1)
    #: radar preset → largest speed as a multiple of its v_max (default 1.5 indoor, 3.5 outdoor/ColoRadar)
    max_speed_vmax: dict[str, float] = Field(default_factory=dict)
    #: motion kind → weight (see MOTIONS)
    motions: dict[str, float] = Field(default_factory=lambda: {"static": 0.08, "forward": 0.3, "lateral": 0.2,
                                                               "diagonal": 0.2, "vertical": 0.07, "random": 0.15})
    yaw_rate_max_rps: float = Field(1.0, ge=0)
    pedestrian_fraction: float = Field(0.3, ge=0, le=1)
    pedestrians: tuple[int, int] = (1, 3)
    ood_fraction: float = Field(0.0, ge=0, le=1)
    #: draw each scene's physics (:func:`unrio.sim.radar.draw_physics`); False: the calibrated nominal values
    randomise_physics: bool = True
    radar_sim: RadarSimConfig = Field(default_factory=RadarSimConfig)
    #: cap on scatterers per frame (None: the simulator's); lower is faster and cruder
    max_scatterers: int | None = Field(None, ge=1)
    label_grid: tuple[int, int] = (8, 32)
    clearance_m: float = 0.4

    @model_validator(mode="after")
    def _check(self) -> StreamConfig:
        if not self.presets or min(self.presets.values()) < 0 or sum(self.presets.values()) <= 0:
            raise ConfigError(f"stream: field 'presets': expected positive weights, found {self.presets}")
        for name in self.presets:
            radar_preset(name)
        bad = set(self.motions) - set(MOTIONS)
        if bad or sum(self.motions.values()) <= 0:
            raise ConfigError(f"stream: field 'motions': expected positive weights over {MOTIONS}, found "
                              f"{self.motions}")
        for p, kinds in self.kinds().items():
            if not kinds or set(kinds) - {"indoor", "outdoor"}:
                raise ConfigError(f"stream: field 'scene_kinds.{p}': expected indoor/outdoor, found {kinds}")
            for k in kinds:
                if not allowed_layouts(self.split, k, self.held_out_layouts):
                    raise ConfigError(f"stream: field 'held_out_layouts': leaves no {k} layout for split "
                                      f"{self.split!r}, found {self.held_out_layouts}")
        return self

    def kinds(self) -> dict[str, tuple[str, ...]]:
        return {p: tuple(self.scene_kinds.get(p, _DEFAULT_KINDS.get(p, ("indoor",)))) for p in self.presets}

    def speed_limit(self, preset: str) -> float:
        return float(self.max_speed_vmax.get(preset, _DEFAULT_SPEED.get(preset, 3.5)))

    def for_split(self, split: str) -> StreamConfig:
        return self.model_copy(update={"split": split})


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def draw_velocity(rng: np.random.Generator, motion: str, v_limit_mps: float, v_max_mps: float) -> np.ndarray:
    """Radar-frame velocity (m/s) of one frame for ``motion`` (see :data:`MOTIONS`)."""
    if motion == "static":
        return np.zeros(3)
    # half the frames below v_max (the unaliased regime), half up to the limit (aliased up to limit / v_max)
    hi = v_max_mps if rng.random() < 0.5 else v_limit_mps
    speed = float(rng.uniform(0.02, 1.0) * hi)
    sign = 1.0 if rng.random() < 0.5 else -1.0
    if motion == "forward":
        d = np.array([sign, rng.normal(0, 0.08), rng.normal(0, 0.03)])
    elif motion == "lateral":
        d = np.array([rng.normal(0, 0.08), sign, rng.normal(0, 0.03)])
    elif motion == "diagonal":
        az = rng.uniform(-math.pi, math.pi)
        d = np.array([math.cos(az), math.sin(az), rng.normal(0, 0.1)])
    elif motion == "vertical":
        d = np.array([rng.normal(0, 0.3), rng.normal(0, 0.3), sign])
        speed = min(speed, 1.5)
    else:
        d = rng.normal(size=3)
    return speed * d / max(np.linalg.norm(d), 1e-9)


class SimStream(torch.utils.data.IterableDataset):
    """Batches of freshly simulated frames (module docstring), from batch index ``start`` on.

    ``spectra`` maps each radar preset to the front-end settings of the model (angle sizes, range crop);
    ``scales`` maps it to ``(depth_max_m, v_max_mps)``, the normalisers the model uses for that preset
    (:meth:`unrio.model.config.ModelConfig.geometry`). ``augment(sample, rng)`` (optional) is applied per
    sample with ``numpy.random.default_rng([seed, batch, i, 3])``. ``stop`` (exclusive) ends the stream.
    """

    def __init__(self, cfg: StreamConfig, spectra: dict[str, SpectrumConfig], scales: dict[str, tuple[float, float]],
                 batch: int, *, start: int = 0, stop: int | None = None, rank: int = 0, world: int = 1,
                 augment=None):
        super().__init__()
        missing = [p for p in cfg.presets if p not in spectra or p not in scales]
        if missing:
            raise ConfigError(f"SimStream: field 'spectra/scales': expected an entry for every stream preset, "
                              f"missing {missing}")
        shapes = {(radar_preset(p).chirp_loops, s.elevation_size, s.azimuth_size,
                   min(s.range_crop or radar_preset(p).samples_per_chirp, radar_preset(p).samples_per_chirp))
                  for p, s in spectra.items() if p in cfg.presets}
        if len(shapes) > 1:
            raise ConfigError(f"stream: field 'presets': expected presets with one model input shape, found "
                              f"{sorted(shapes)} for {list(cfg.presets)} (train ColoRadar as a separate stream)")
        if batch < 1:
            raise ConfigError(f"SimStream: field 'batch': expected ≥ 1, found {batch}")
        self.cfg, self.spectra, self.scales, self.batch = cfg, dict(spectra), dict(scales), int(batch)
        self.start, self.stop, self.rank, self.world = int(start), stop, int(rank), int(world)
        self.augment = augment
        self._names = list(cfg.presets)
        w = np.asarray([cfg.presets[p] for p in self._names], float)
        self._p_preset = w / w.sum()
        self._m_names = list(cfg.motions)
        mw = np.asarray([cfg.motions[m] for m in self._m_names], float)
        self._p_motion = mw / mw.sum()
        self._front: dict[str, torch.nn.Module] = {}
        self._scene_cache: dict[int, dict] = {}

    def at(self, start: int) -> SimStream:
        """The same stream from batch index ``start`` (resume)."""
        return SimStream(self.cfg, self.spectra, self.scales, self.batch, start=start, stop=self.stop,
                         rank=self.rank, world=self.world, augment=self.augment)

    # ---- iteration ---------------------------------------------------------------------------------
    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        info = torch.utils.data.get_worker_info()
        w, n_w = (info.id, info.num_workers) if info is not None else (0, 1)
        if info is not None:
            torch.set_num_threads(1)
        i = self.start + w
        while self.stop is None or i < self.stop:
            yield self.make_batch(i * self.world + self.rank)
            i += n_w

    # ---- one batch ---------------------------------------------------------------------------------
    def make_batch(self, b: int) -> dict[str, torch.Tensor]:
        """Global batch ``b`` (deterministic)."""
        fps = self.cfg.frames_per_scene
        samples = [self.sample(k // fps, k % fps) for k in range(b * self.batch, (b + 1) * self.batch)]
        by_preset: dict[str, list[int]] = {}
        for i, s in enumerate(samples):
            by_preset.setdefault(s["_preset"], []).append(i)
        spec = [None] * len(samples)
        for p, idx in by_preset.items():
            cube = self._frontend(p)(torch.from_numpy(np.stack([samples[i]["_iq"] for i in idx])))
            x = torch.view_as_real(cube).float()  # (n, D, E, A, R, 2)
            m = torch.linalg.vector_norm(x, dim=-1).mean(dim=(1, 2, 3, 4), keepdim=True).clamp_min(1e-30)
            x = x / m[..., None]
            for j, i in enumerate(idx):
                spec[i] = x[j]
        out = []
        for i, s in enumerate(samples):
            d = {"spectrum": spec[i], "v_radar": torch.from_numpy(s["v_radar"].astype(np.float32)),
                 "depth_m": torch.from_numpy(s["depth_m"]), "doppler_true_mps": torch.from_numpy(s["doppler_true_mps"])}
            if self.augment is not None:
                d = self.augment(d, np.random.default_rng([self.cfg.seed, b, i, 3]))
            depth_max, v_max = self.scales[s["_preset"]]
            d.update(depth_max_m=torch.tensor(depth_max, dtype=torch.float32),
                     v_max_mps=torch.tensor(v_max, dtype=torch.float32), group=torch.tensor(0),
                     ood=torch.tensor(s["ood"]), scene_seed=torch.tensor(s["scene_seed"], dtype=torch.int64),
                     preset=torch.tensor(self._names.index(s["_preset"])))
            out.append(d)
        return {k: torch.stack([d[k] for d in out]) for k in out[0]}

    def _frontend(self, p: str):
        if p not in self._front:
            mod = TorchSpectrum(radar_preset(p), self.spectra[p])

            def run(iq: torch.Tensor, mod=mod) -> torch.Tensor:
                with torch.no_grad():
                    return mod(iq)
            self._front[p] = run
        return self._front[p]

    # ---- scenes and frames ---------------------------------------------------------------------------
    @staticmethod
    def _scene_rng(s_seed: int) -> np.random.Generator:
        return np.random.default_rng([s_seed & 0xFFFFFFFF, s_seed >> 32, 11])

    def preset_of_scene(self, j: int) -> str:
        """Radar preset of scene ``j`` without building it (the scene's first draw)."""
        rng = self._scene_rng(scene_seed(self.cfg.split, j, self.cfg.seed))
        return self._names[int(rng.choice(len(self._names), p=self._p_preset))]

    def scene(self, j: int) -> dict:
        """Scene ``j`` of this split: radar, scene, simulator and the per-frame poses/motions (cached)."""
        if j in self._scene_cache:
            return self._scene_cache[j]
        cfg = self.cfg
        s_seed = scene_seed(cfg.split, j, cfg.seed)
        rng = self._scene_rng(s_seed)
        name = self._names[int(rng.choice(len(self._names), p=self._p_preset))]
        radar = radar_preset(name)
        kinds = cfg.kinds()[name]
        kind = kinds[int(rng.integers(len(kinds)))]
        layouts = allowed_layouts(cfg.split, kind, cfg.held_out_layouts)
        layout = layouts[int(rng.integers(len(layouts)))]
        scene = make_scene(kind, seed=s_seed, layout=layout if kind == "indoor" else None)
        sim_cfg = cfg.radar_sim
        if cfg.max_scatterers is not None:
            sim_cfg = sim_cfg.model_copy(update={"max_scatterers": cfg.max_scatterers})
        physics = draw_physics(rng, sim_cfg) if cfg.randomise_physics else nominal_physics(sim_cfg)
        frames = []
        for _ in range(cfg.frames_per_scene):
            x, y, heading = scene.start_pose(rng, cfg.clearance_m)
            if rng.random() < 0.6:
                heading = float(rng.uniform(-math.pi, math.pi))
            z = scene.sensor_height_m + float(rng.uniform(-0.3, 0.5))
            motion = self._m_names[int(rng.choice(len(self._m_names), p=self._p_motion))]
            v = draw_velocity(rng, motion, cfg.speed_limit(name) * radar.max_velocity_mps, radar.max_velocity_mps)
            yaw_rate = 0.0 if motion == "static" or rng.random() < 0.3 else float(
                rng.uniform(-cfg.yaw_rate_max_rps, cfg.yaw_rate_max_rps))
            ood = str(rng.choice(OOD_KINDS)) if rng.random() < cfg.ood_fraction else None
            frames.append({"p": (x, y, z), "yaw": heading, "v_radar": v, "yaw_rate": yaw_rate, "motion": motion,
                           "ood": ood})
        if rng.random() < cfg.pedestrian_fraction:
            anchors = np.array([f["p"][:2] for f in frames])
            look = np.array([[math.cos(f["yaw"]), math.sin(f["yaw"])] for f in frames])
            scene.add_pedestrians(rng, int(rng.integers(cfg.pedestrians[0], cfg.pedestrians[1] + 1)), anchors, look)
        traj0 = constant_velocity_trajectory(np.zeros(3), start=frames[0]["p"], yaw_rad=frames[0]["yaw"])
        sim = RadarSimulator(radar, sim_cfg, scene, traj0, np.eye(4), seed=s_seed, physics=physics)
        entry = {"seed": s_seed, "preset": name, "radar": radar, "scene": scene, "sim": sim, "frames": frames,
                 "kind": kind, "layout": scene.layout}
        if len(self._scene_cache) > 4:
            self._scene_cache.pop(next(iter(self._scene_cache)))
        self._scene_cache[j] = entry
        return entry

    def sample(self, j: int, f: int) -> dict:
        """Frame ``f`` of scene ``j``: complex IQ and labels (SI units, radar frame)."""
        sc = self.scene(j)
        radar: RadarConfig = sc["radar"]
        fr = sc["frames"][f]
        E, A = self.cfg.label_grid
        rng = np.random.default_rng([sc["seed"] & 0xFFFFFFFF, sc["seed"] >> 32, f, 12])
        out = {"_preset": sc["preset"], "scene_seed": sc["seed"], "layout": sc["layout"], "motion": fr["motion"],
               "ood": fr["ood"] is not None}
        if fr["ood"] is not None:
            shape = radar.iq_shape
            if fr["ood"] == "zeros":
                iq = np.zeros(shape, np.complex64)
            elif fr["ood"] == "noise":
                std = float(np.exp(rng.uniform(0.0, math.log(200.0))))
                iq = (std * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))).astype(np.complex64)
            else:
                raw = rng.integers(-32768, 32768, size=shape[:3] + (2 * shape[3],), dtype=np.int16)
                iq = decode_iiqq(raw, shape)
            nan = np.full((E, A), np.nan, np.float32)
            out.update(_iq=iq, v_radar=np.zeros(3), depth_m=nan, doppler_true_mps=nan.copy())
            return out
        R0 = _rz(fr["yaw"])
        traj = constant_velocity_trajectory(R0 @ fr["v_radar"], start=fr["p"], yaw_rad=fr["yaw"], duration_s=1.0,
                                            yaw_rate_rps=fr["yaw_rate"])
        sim: RadarSimulator = sc["sim"]
        sim.traj = traj  # one simulator per scene (its receiver errors, noise bank, mirrors); a motion per frame
        t_mid = 0.5 * sim.active_time_s
        pose = radar_pose(traj, np.eye(4), np.array([t_mid]))
        raw, _ = sim.frame(t_mid, rng)
        depth, dop, _ = label_images(sc["scene"], t_mid, pose.p[0], pose.R[0], pose.v[0], E, A, radar.max_range_m)
        out.update(_iq=decode_iiqq(raw, radar.iq_shape), v_radar=pose.R[0].T @ pose.v[0], depth_m=depth,
                   doppler_true_mps=dop)
        return out


def stream_for_model(cfg: StreamConfig, spectrum_config, geometry, batch: int, **kw) -> SimStream:
    """A :class:`SimStream` whose front end and normalisers come from a model config's
    ``spectrum_config(radar)`` and ``geometry(radar)`` callables (what :mod:`unrio.model.training` passes)."""
    spectra, scales = {}, {}
    for p in cfg.presets:
        radar = radar_preset(p)
        g = geometry(radar)
        spectra[p] = spectrum_config(radar)
        scales[p] = (float(g.depth_max_m), float(g.v_max_mps))
    return SimStream(cfg, spectra, scales, batch, **kw)
