"""Scenario suites and the simulated-trace writer.

A suite (``configs/suites/<name>.yaml`` → :class:`SuiteConfig`) fixes the radar preset, scene kind, motion
kinds, IMU grade, share of dynamic traces and trace counts per split. Every trace is derived from
``(seed, suite, split, index)`` only, so the same arguments regenerate byte-identical files. Scene seeds of
the three splits live in disjoint ranges (:func:`scene_seed`).

Trace layout (see the common brief / DESIGN.md), streamed frame by frame::

    <trace>/radar/{iq i2 [C,T,R,2S] IIQQ, ts f8, valid u1} + radar.json
    <trace>/imu/{acc f4[3], avel f4[3], rot f4[3] Euler XYZ, ts f8}
    <trace>/_radar/pose.npz  t, pos, vel (world), acc (world), rot R_world_radar, mask
    <trace>/_sim/{depth f4[E,A], doppler f4[E,A], v_radar f8[3], w_radar f8[3], ts f8} + sim.json
    <trace>/_sim/imu_truth.npz  t, acc_bias, gyro_bias (true IMU biases per IMU sample; extra)

Radar timestamps are frame CENTRES (the chirps of frame ``j`` span ``ts ± active/2``), so Doppler-derived
velocities and the ground truth at ``ts`` refer to the same instant.
"""

from __future__ import annotations

import json
import logging
import zlib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from scipy.spatial.transform import Rotation
from tqdm.auto import tqdm

from unrio.datasets.roverd.channels import ChannelSpec, SensorWriter, write_pose_npz
from unrio.datasets.roverd.writer import TraceWriter
from unrio.errors import ConfigError, DatasetError
from unrio.radar.config import preset as radar_preset
from unrio.resources import configs_dir
from unrio.sim.imu import imu_preset, simulate_imu
from unrio.sim.lidar import label_images
from unrio.sim.radar import (
    PHYSICS_RANGES,
    RadarSimConfig,
    RadarSimulator,
    SimPhysics,
    draw_physics,
    nominal_physics,
    radar_pose,
)
from unrio.sim.trajectory import KINDS, Trajectory, make_trajectory
from unrio.sim.world import Scene, make_scene

log = logging.getLogger(__name__)

GENERATOR_VERSION = "unrio-sim 2.0"
SPLITS = ("train", "val", "test")
#: scene seeds of split s lie in [offset, offset + 2^40): disjoint by construction
_SPLIT_OFFSET = {"train": 0, "val": 1 << 40, "test": 2 << 40}


class SuiteConfig(BaseModel):
    """A named scenario suite (defaults in code; YAML presets override)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    description: str = ""
    radar_preset: str = "iq1m-indoor"
    scene_kind: str = "indoor"
    scene_layouts: tuple[str, ...] | None = None
    trajectory_kinds: tuple[str, ...] = ("forward",)
    planar: bool = True
    speed_scale: float = Field(1.0, gt=0)
    duration_s: float = Field(30.0, gt=0)
    stationary_s: float = Field(2.0, ge=0)
    n_traces: dict[str, int] = Field(default_factory=lambda: {"train": 8, "val": 2, "test": 2})
    imu_preset: str = "mti3"
    imu_rate_hz: float = 100.0
    imu_jitter_s: float = 2e-4
    dynamic_fraction: float = Field(0.0, ge=0, le=1)
    pedestrians: tuple[int, int] = (1, 3)
    moving_car_fraction: float = Field(0.0, ge=0, le=1)
    p_body_radar: tuple[float, float, float] = (0.06, 0.0, -0.11)
    rpy_body_radar_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    label_grid: tuple[int, int] = (8, 32)
    clearance_m: float = 0.5
    vibration_mps: float = Field(0.04, ge=0, description="rig vibration once moving, RMS velocity per axis "
                                 "(3–12 Hz; cart / hand)")
    frame_drop_probability: float = Field(0.0, ge=0, le=1, description="share of radar frames with lost "
                                          "packets: a random run of chirps zero-filled and valid = 0 (as DCA1000)")
    radar_sim: RadarSimConfig = Field(default_factory=RadarSimConfig)

    def T_body_radar(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("xyz", self.rpy_body_radar_deg, degrees=True).as_matrix()
        T[:3, 3] = self.p_body_radar
        return T


def list_suites() -> list[str]:
    return sorted(p.stem for p in (configs_dir() / "suites").glob("*.yaml"))


def load_suite(name: str | Path) -> SuiteConfig:
    """Load ``configs/suites/<name>.yaml`` (or a YAML path) into a :class:`SuiteConfig`."""
    path = Path(name)
    if path.suffix not in (".yaml", ".yml"):
        path = configs_dir() / "suites" / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"{path}: suite not found (expected one of {list_suites()})")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
        raw.setdefault("name", path.stem)
        cfg = SuiteConfig(**raw)
    except (yaml.YAMLError, ValidationError, TypeError) as exc:
        raise ConfigError(f"{path}: invalid suite ({exc})") from exc
    radar_preset(cfg.radar_preset)
    imu_preset(cfg.imu_preset)
    bad = [k for k in cfg.trajectory_kinds if k not in KINDS]
    if bad:
        raise ConfigError(f"{path}: field 'trajectory_kinds': expected items of {KINDS}, found {bad}")
    return cfg


def _h(*parts: Any) -> int:
    return zlib.crc32("/".join(map(str, parts)).encode())


def scene_seed(suite: str, split: str, index: int, seed: int = 0) -> int:
    """Scene seed of a trace: ``offset(split) + ((crc(suite) + 7919·seed) mod 10⁵)·10⁶ + index`` (index < 10⁶),
    so scene seeds of train / val / test never coincide."""
    if split not in _SPLIT_OFFSET:
        raise ConfigError(f"split: expected one of {SPLITS}, found {split!r}")
    if not 0 <= index < 1_000_000:
        raise ConfigError(f"trace index: expected 0 ≤ index < 10⁶, found {index}")
    return _SPLIT_OFFSET[split] + ((_h(suite) + 7919 * int(seed)) % 100_000) * 1_000_000 + int(index)


def trace_name(suite: str, split: str, index: int) -> str:
    return f"{suite}-{split}-{index:03d}"


def _setup(cfg: SuiteConfig, split: str, index: int, seed: int, duration_s: float
           ) -> tuple[Scene, Trajectory, dict[str, Any]]:
    s_seed = scene_seed(cfg.name, split, index, seed)
    rng = np.random.default_rng([s_seed & 0xFFFFFFFF, s_seed >> 32, 99])
    kind = str(cfg.trajectory_kinds[int(rng.integers(len(cfg.trajectory_kinds)))])
    layout = str(cfg.scene_layouts[int(rng.integers(len(cfg.scene_layouts)))]) if cfg.scene_layouts else None
    v_hi = (8.0 if kind == "fast" else 1.5) * cfg.speed_scale
    # streets always, corridors for fast rides: long enough that the rig need not turn around
    extent = 1.1 * v_hi * duration_s + 40.0 if (cfg.scene_kind == "outdoor" or kind == "fast") else None
    scene = make_scene(cfg.scene_kind, seed=s_seed, layout=layout, extent_m=extent)
    T_br = cfg.T_body_radar()
    radar_yaw = float(np.arctan2(T_br[1, 0], T_br[0, 0]))
    traj = make_trajectory(kind, duration_s=duration_s, seed=s_seed, scene=scene, planar=cfg.planar,
                           radar_yaw_rad=radar_yaw, stationary_s=cfg.stationary_s,
                           height_m=scene.sensor_height_m - T_br[2, 3], clearance_m=cfg.clearance_m,
                           speed_scale=cfg.speed_scale, vibration_mps=cfg.vibration_mps)
    dynamic = bool(rng.random() < cfg.dynamic_fraction)
    n_ped = 0
    if dynamic:
        tt = np.linspace(cfg.stationary_s, duration_s, 40)
        pose = radar_pose(traj, T_br, tt)
        look = pose.R[:, :2, 0]
        look = look / np.linalg.norm(look, axis=1, keepdims=True)
        n_ped = int(rng.integers(cfg.pedestrians[0], cfg.pedestrians[1] + 1))
        placed = scene.add_pedestrians(rng, n_ped, pose.p[:, :2], look)
        if placed < n_ped:  # no free place for the rest: said, so a "dynamic" trace is not taken on trust
            log.warning("%s %s %d (seed %d): placed %d of %d walkers drawn (no free place for the rest in the %s); "
                        "sim.json's n_pedestrians says how many stayed", cfg.name, split, index, seed, placed, n_ped,
                        scene.layout)
        if cfg.scene_kind == "outdoor" and rng.random() < cfg.moving_car_fraction / max(cfg.dynamic_fraction, 1e-9):
            k = int(rng.integers(len(tt)))
            lanes = scene.info.get("lane_y", (-2.0, 2.0))
            scene.add_car(rng, float(rng.choice(lanes)), float(pose.p[k, 0]), float(tt[k]))
    info = {"scene_seed": s_seed, "trajectory_kind": kind, "scene_layout": scene.layout, "dynamic": scene.dynamic,
            "n_pedestrians": len(scene.pedestrians), "n_pedestrians_drawn": n_ped,
            "n_cars": len(scene.cars)}
    return scene, traj, info


def trace_physics(suite: str | SuiteConfig, *, split: str = "train", index: int = 0, seed: int = 0) -> SimPhysics:
    """The physical parameters a trace uses: drawn from its own seed (:func:`unrio.sim.radar.draw_physics`)
    when the suite's ``radar_sim.randomize`` is on, else the calibrated nominal values."""
    cfg = load_suite(suite) if isinstance(suite, str) else suite
    if not cfg.radar_sim.randomize:
        return nominal_physics(cfg.radar_sim)
    return draw_physics(np.random.default_rng([_h("physics", seed, cfg.name, split, index), 6]), cfg.radar_sim)


def build_trace_world(suite: str | SuiteConfig, *, split: str = "train", index: int = 0, seed: int = 0,
                      duration_s: float | None = None) -> tuple[SuiteConfig, Scene, Trajectory, dict[str, Any]]:
    """The scene, trajectory and metadata a trace would use (for previews and tests), without writing."""
    cfg = load_suite(suite) if isinstance(suite, str) else suite
    dur = float(duration_s or cfg.duration_s)
    scene, traj, info = _setup(cfg, split, index, seed, dur)
    return cfg, scene, traj, info


def simulate_trace(out_dir: str | Path, suite: str | SuiteConfig, *, split: str = "train", index: int = 0,
                   seed: int = 0, duration_s: float | None = None, radar_rate_divider: int = 1,
                   label_grid: tuple[int, int] | None = (8, 32),
                   progress: Callable[[int, int], None] | None = None, force: bool = False) -> Path:
    """Simulate one trace into ``<out_dir>/<suite>/<split>/<suite>-<split>-<index:03d>``; returns that path.

    Crash-safe (:class:`~unrio.datasets.roverd.writer.TraceWriter`): written into a temporary sibling folder,
    ``_sim/complete.json`` last, then renamed into place; an existing trace is replaced only with ``force``.

    ``radar_rate_divider = k`` writes only every k-th radar frame (timestamps keep their true values; the
    IMU stays at full rate). ``label_grid = (E_out, A_out)`` (None: the suite's). ``progress(done, total)``
    is called after each written frame.
    """
    cfg = load_suite(suite) if isinstance(suite, str) else suite
    if radar_rate_divider < 1:
        raise ConfigError(f"radar_rate_divider: expected ≥ 1, found {radar_rate_divider}")
    grid = tuple(label_grid or cfg.label_grid)
    dur = float(duration_s or cfg.duration_s)
    rc = radar_preset(cfg.radar_preset)
    scene, traj, info = _setup(cfg, split, index, seed, dur)
    T_br = cfg.T_body_radar()
    tseed = _h("trace", seed, cfg.name, split, index)

    final = Path(out_dir) / cfg.name / split / trace_name(cfg.name, split, index)
    with TraceWriter(final, force=force) as path:  # temp folder; marker + rename into place on success

        # IMU (full rate)
        noise = imu_preset(cfg.imu_preset)
        imu, truth = simulate_imu(traj, rate_hz=cfg.imu_rate_hz, noise=noise, seed=_h("imu", tseed), t_end=dur,
                                  jitter_s=cfg.imu_jitter_s)
        eul = Rotation.from_matrix(traj.rotation(truth["t_true"])).as_euler("XYZ")
        with SensorWriter(path / "imu", {
                "acc": ChannelSpec(type="f4", shape=(3,), desc="specific force m/s², gravity included, IMU frame"),
                "avel": ChannelSpec(type="f4", shape=(3,), desc="angular rate rad/s, IMU frame"),
                "rot": ChannelSpec(type="f4", shape=(3,), desc="true orientation, Euler XYZ (roll, pitch, yaw) rad"),
                "ts": ChannelSpec(type="f8", shape=(), desc="s")}) as w:
            for k in range(len(imu)):
                w.write(acc=imu.acc[k], avel=imu.gyro[k], rot=eul[k], ts=imu.t_s[k])
        (path / "_sim").mkdir(exist_ok=True)
        np.savez(path / "_sim" / "imu_truth.npz", t=truth["t_true"], acc_bias=truth["acc_bias"],
                 gyro_bias=truth["gyro_bias"])

        # radar frames (frame centres), labels, pose
        period = rc.frame_period_s
        n_raw = int(np.floor(dur / period + 1e-9))
        raw_idx = np.arange(0, n_raw, radar_rate_divider)
        ts = (raw_idx + 0.5) * period
        physics = trace_physics(cfg, split=split, index=index, seed=seed)
        sim = RadarSimulator(rc, cfg.radar_sim, scene, traj, T_br, seed=tseed, physics=physics)
        pose = radar_pose(traj, T_br, ts)
        v_radar = np.einsum("nji,nj->ni", pose.R, pose.v)
        C, T, R, S = rc.iq_shape
        E, A = grid
        rjson = {"shape": [C, T, R, S], "range_resolution": rc.range_resolution_m,
                 "doppler_resolution": rc.velocity_resolution_mps, "config": rc.model_dump(mode="json")}
        (path / "radar").mkdir(exist_ok=True)
        (path / "radar" / "radar.json").write_text(json.dumps(rjson, indent=2))
        stats = {"n_scatterers": [], "n_dynamic": [], "n_ghosts": [], "n_through_wall": [], "clipped_fraction": []}
        with SensorWriter(path / "radar", {
                "iq": ChannelSpec(type="i2", shape=(C, T, R, 2 * S), desc="DCA1000 IIQQ int16"),
                "ts": ChannelSpec(type="f8", shape=(), desc="frame centre time, s"),
                "valid": ChannelSpec(type="u1", shape=(), desc="1 = complete frame")}) as wr, \
             SensorWriter(path / "_sim", {
                "depth": ChannelSpec(type="f4", shape=(E, A), desc="ray-cast depth m on bin_directions(E, A); NaN = none"),
                "doppler": ChannelSpec(type="f4", shape=(E, A), desc="true radial velocity m/s (+ = receding); NaN = none"),
                "v_radar": ChannelSpec(type="f8", shape=(3,), desc="radar velocity in the radar frame m/s"),
                "w_radar": ChannelSpec(type="f8", shape=(3,), desc="radar angular velocity in the radar frame rad/s"),
                "ts": ChannelSpec(type="f8", shape=(), desc="s")}) as ws:
            for j, (k, t) in enumerate(zip(raw_idx, ts, strict=True)):
                frng = np.random.default_rng([tseed, int(k), 5])
                iq, finfo = sim.frame(float(t), frng)
                valid = 1
                if cfg.frame_drop_probability > 0 and frng.random() < cfg.frame_drop_probability:
                    a = int(frng.integers(0, C))
                    iq[a:a + int(frng.integers(1, max(2, C // 4)))] = 0  # zero-filled lost packets
                    valid = 0
                depth, dop, _ = label_images(scene, float(t), pose.p[j], pose.R[j], pose.v[j], E, A, rc.max_range_m)
                wr.write(iq=iq, ts=t, valid=np.uint8(valid))
                ws.write(depth=depth, doppler=dop, v_radar=v_radar[j], w_radar=pose.w[j], ts=t)
                for key in stats:
                    stats[key].append(finfo[key])
                if progress is not None:
                    progress(j + 1, len(ts))
        write_pose_npz(path / "_radar" / "pose.npz", t=ts, pos=pose.p, vel=pose.v, acc=pose.a, rot=pose.R,
                       mask=np.ones(len(ts), bool))
        speed = np.linalg.norm(pose.v, axis=1)
        meta = {
            "generator_version": GENERATOR_VERSION, "seed": int(seed), "suite": cfg.name, "split": split,
            "index": int(index), "scene_kind": scene.kind, "scene_layout": info["scene_layout"],
            "scene_seed": int(info["scene_seed"]), "trajectory_kind": info["trajectory_kind"], "planar": traj.planar,
            "radar_preset": rc.name, "imu_preset": noise.name, "imu_rate_hz": cfg.imu_rate_hz,
            "imu_jitter_s": cfg.imu_jitter_s, "label_grid": [E, A], "T_body_radar": T_br.tolist(),
            "T_radar_lidar": np.eye(4).tolist(), "acc_bias": truth["acc_bias"][0].tolist(),
            "gyro_bias": truth["gyro_bias"][0].tolist(), "dynamic": bool(info["dynamic"]),
            "n_pedestrians": info["n_pedestrians"], "n_cars": info["n_cars"], "duration_s": dur,
            "stationary_s": traj.stationary_s, "radar_rate_divider": int(radar_rate_divider),
            "n_frames": int(len(ts)), "radar_ts": "frame centre", "max_speed_mps": float(speed.max(initial=0.0)),
            "v_max_mps": rc.max_velocity_mps, "scene_scatterers": int(scene.scatterers.n),
            "mean_frame_scatterers": float(np.mean(stats["n_scatterers"])) if len(ts) else 0.0,
            "max_clipped_fraction": float(np.max(stats["clipped_fraction"], initial=0.0)),
            "mean_frame_ghosts": float(np.mean(stats["n_ghosts"])) if len(ts) else 0.0,
            "mean_frame_through_wall": float(np.mean(stats["n_through_wall"])) if len(ts) else 0.0,
            "physics": physics.model_dump(mode="json"), "physics_randomized": bool(cfg.radar_sim.randomize),
            "physics_ranges": {k: list(v) for k, v in PHYSICS_RANGES.items()},
            "trajectory_info": {k: v for k, v in traj.info.items() if isinstance(v, (int, float, bool, list, str))},
            "radar_sim": cfg.radar_sim.model_dump(mode="json"), "suite_config": cfg.model_dump(mode="json"),
        }
        (path / "_sim" / "sim.json").write_text(json.dumps(meta, indent=2))
    return final


def _one(args: tuple) -> str:
    out_dir, cfg, split, index, seed, duration_s, divider, force = args
    return str(simulate_trace(out_dir, cfg, split=split, index=index, seed=seed, duration_s=duration_s,
                              radar_rate_divider=divider, force=force))


def generate_suite(name: str | SuiteConfig, out_dir: str | Path, *, split: str = "train",
                   n_traces: int | None = None, duration_s: float | None = None, seed: int = 0, workers: int = 1,
                   radar_rate_divider: int = 1, progress: bool = True, force: bool = False) -> list[Path]:
    """Generate ``n_traces`` (default: the suite's count for ``split``) traces of a suite; ``split='all'``
    does train, val and test. ``workers > 1`` runs traces in parallel processes. Returns the trace paths.
    Existing traces are refused up front (:class:`DatasetError` listing them) unless ``force``."""
    cfg = load_suite(name) if isinstance(name, str) else name
    splits = SPLITS if split == "all" else (split,)
    jobs = []
    for sp in splits:
        if sp not in SPLITS:
            raise ConfigError(f"split: expected one of {SPLITS + ('all',)}, found {sp!r}")
        n = int(n_traces if n_traces is not None else cfg.n_traces.get(sp, 0))
        jobs += [(str(out_dir), cfg, sp, i, seed, duration_s, radar_rate_divider, force) for i in range(n)]
    existing = [Path(out_dir) / cfg.name / sp / trace_name(cfg.name, sp, i) for _, _, sp, i, *_ in jobs]
    existing = [p for p in existing if p.exists()]
    if existing and not force:
        raise DatasetError(f"{existing[0].parent}: {len(existing)} trace(s) already exist (e.g. {existing[0].name}); "
                           f"refusing to overwrite them (pass force=True, or --force on the command line)")
    bar = None
    if progress:
        bar = tqdm(total=len(jobs), desc=f"simulate {cfg.name}", unit="trace")
    paths: list[Path] = []
    try:
        if workers <= 1:
            for job in jobs:
                out_dir, c, sp, i, sd, dur, div, frc = job
                fbar = None
                if bar is not None:
                    fbar = tqdm(desc=trace_name(c.name, sp, i), unit="frame", leave=False)

                def cb(done: int, total: int, fbar=fbar) -> None:
                    if fbar is not None:
                        fbar.total = total
                        fbar.update(done - fbar.n)

                paths.append(simulate_trace(out_dir, c, split=sp, index=i, seed=sd, duration_s=dur,
                                            radar_rate_divider=div, progress=cb, force=frc))
                if fbar is not None:
                    fbar.close()
                if bar is not None:
                    bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=workers) as ex:
                for p in ex.map(_one, jobs):
                    paths.append(Path(p))
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return paths
