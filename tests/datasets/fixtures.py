"""Writers of tiny traces in the exact IQ1M (roverd) and ColoRadar layouts, with the truth they encode.

Radar content: :func:`unrio.radar.synth.point_targets_iq` when that module exists, else a small closed-form
generator following the beat-signal convention of the common brief (so spectra are meaningful).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from unrio.datasets.roverd.channels import ChannelSpec, SensorWriter, write_pose_npz
from unrio.datasets.roverd.lidar import OusterInfo
from unrio.datasets.roverd.writer import TraceWriter
from unrio.radar.config import C_MPS, RadarConfig, preset
from unrio.radar.iq import encode_iiqq

T0 = 1_700_000_000.0  #: epoch-like start time (s) of the fixture traces


def target_iq(cfg: RadarConfig, range_m: float, velocity_mps: float, azimuth_rad: float,
              elevation_rad: float = 0.0, amplitude: float = 1000.0, noise_std: float = 0.0,
              seed: int = 0) -> np.ndarray:
    """IQ ``(chirp, tx, rx, sample)`` of one point target (beat convention; positive Doppler = receding)."""
    try:
        from unrio.radar.synth import point_targets_iq
    except ImportError:
        point_targets_iq = None
    if point_targets_iq is not None:
        try:
            return point_targets_iq(cfg, [{"range_m": range_m, "velocity_mps": velocity_mps,
                                           "azimuth_rad": azimuth_rad, "elevation_rad": elevation_rad,
                                           "amplitude": amplitude}], noise_std=noise_std, seed=seed)
        except TypeError:  # the simulator's API moved on: fall back to the closed form below
            pass
    u = np.array([np.cos(elevation_rad) * np.cos(azimuth_rad), np.cos(elevation_rad) * np.sin(azimuth_rad),
                  np.sin(elevation_rad)])
    n_c, n_t, n_r, n_s = cfg.iq_shape
    t_s = cfg.adc_start_time_s + np.arange(n_s) / cfg.adc_sample_rate_hz
    slot = np.empty(n_t)
    for m, tx in enumerate(cfg.tx_order):
        slot[tx] = m
    t_chirp = np.arange(n_c)[:, None] * cfg.chirp_period_s + slot[None, :] * cfg.single_chirp_time_s  # (c, tx)
    r = range_m + velocity_mps * t_chirp
    tau = 2 * r / C_MPS
    v = cfg.antenna.virtual_positions()  # (tx, rx, 2) (az, el)
    ph_ant = np.pi * (v[..., 0] * u[1] - v[..., 1] * u[2])
    ph = 2 * np.pi * (cfg.start_frequency_hz * tau[..., None, None]
                      + cfg.frequency_slope_hz_per_s * tau[..., None, None] * t_s) + ph_ant[None, :, :, None]
    iq = amplitude * np.exp(1j * ph)
    if noise_std:
        rng = np.random.default_rng(seed)
        iq = iq + noise_std * (rng.standard_normal(iq.shape) + 1j * rng.standard_normal(iq.shape))
    return iq.astype(np.complex64)


def imu_signal(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Affine-in-time IMU values (so linear interpolation is exact): ``acc, gyro (N, 3)``."""
    t = np.asarray(t, dtype=np.float64) - T0
    acc = np.stack([0.1 + 0.5 * t, -0.2 * t, 9.81 + 0.05 * t], axis=1)
    gyro = np.stack([0.01 * t, 0.02 + 0 * t, 0.3 - 0.1 * t], axis=1)
    return acc, gyro


def trajectory(t: np.ndarray, v_world=(1.0, 0.2, 0.0), yaw_rate=0.3) -> dict[str, np.ndarray]:
    """Constant world velocity and constant yaw rate; radar pose in the world."""
    tt = np.asarray(t, dtype=np.float64) - T0
    v = np.asarray(v_world, dtype=np.float64)
    pos = np.array([0.5, -1.0, 0.3]) + tt[:, None] * v
    rot = Rotation.from_euler("z", (0.1 + yaw_rate * tt)[:, None]).as_matrix()
    return {"t": np.asarray(t, dtype=np.float64), "pos": pos, "vel": np.tile(v, (tt.size, 1)),
            "acc": np.zeros((tt.size, 3)), "rot": rot}


def synthetic_ouster(rows: int = 128, cols: int = 2048, beam_origin_m: float = 0.015) -> OusterInfo:
    """An OS0-128-like SensorInfo: ±45° altitude, alternating beam azimuth offsets, consistent pixel shifts."""
    alt = np.linspace(45.0, -45.0, rows)
    az = np.tile([4.2, 1.4, -1.4, -4.2], rows // 4 + 1)[:rows]
    shift = np.rint(az * cols / 360.0).astype(int) + 12  # constant offset, as in real units
    return OusterInfo(alt, az, shift, cols, beam_origin_m)


def wall_range_image(info: OusterInfo, wall_x_lidar: float) -> np.ndarray:
    """Staggered range image (mm, uint16) of an infinite plane ``x = wall_x_lidar`` (lidar frame; negative =
    behind the lidar, i.e. in front of a yaw-π-mounted radar). Exact ray–plane intersection of the Ouster
    beam model (origin offset included); 0 where the beam misses."""
    h, w = info.rows, info.columns
    m = np.arange(w)[None, :]
    th_e = 2 * np.pi * (1 - m / w)
    th = th_e - np.deg2rad(info.azimuth_deg)[:, None]
    phi = np.deg2rad(info.altitude_deg)[:, None]
    n = info.beam_origin_m
    dx = np.cos(th) * np.cos(phi)
    ox = n * np.cos(th_e)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (wall_x_lidar - ox) / dx  # r - n
    r = s + n
    r_mm = np.where((s > 0) & (r < 60.0), np.rint(r * 1e3), 0)
    return np.broadcast_to(r_mm, (h, w)).astype(np.uint16)


def write_iq1m_trace(root: Path, *, sim: bool = False, marker: bool = True, **kwargs) -> dict:
    """:func:`_write_iq1m_trace` through :class:`TraceWriter` (atomic; simulated traces get the completeness
    marker unless ``marker=False``, which leaves an incomplete-looking simulated trace)."""
    with TraceWriter(root, force=True, marker=sim and marker) as tmp:
        return _write_iq1m_trace(tmp, sim=sim, **kwargs)


def _write_iq1m_trace(root: Path, *, cfg: RadarConfig | None = None, n_frames: int = 4, with_config_key: bool = False,
                     targets=((3.0, 0.5, 0.3),), pose_mask: np.ndarray | None = None, radar_ts: np.ndarray | None = None,
                     valid: np.ndarray | None = None, imu_rate_hz: float = 100.0, imu_nan_rows: tuple[int, ...] = (),
                     imu_duplicate_rows: tuple[int, ...] = (), lidar_wall_m: float | None = None,
                     sim: bool = False, label_grid=(8, 32), T_body_radar: np.ndarray | None = None) -> dict:
    """Write a tiny trace: ``radar/{iq,ts,valid,radar.json}``, ``imu/{acc,avel,rot,ts}`` (100 Hz),
    ``_radar/pose.npz`` (``mask`` default: all but the first and last frame), optional ``lidar/{rng,ts,lidar.json}``
    (a wall ``lidar_wall_m`` in front of the radar), optional simulator extras (``radar.json`` config key,
    ``_sim/``). ``targets`` are ``(range_m, radial_velocity_mps, azimuth_rad)``. Returns the truth."""
    cfg = cfg or preset("iq1m-indoor")
    root = Path(root)
    t = T0 + np.arange(n_frames) * cfg.frame_period_s if radar_ts is None else np.asarray(radar_ts, float)
    valid = np.ones(n_frames, bool) if valid is None else np.asarray(valid, bool)
    iq_frames = []
    spec = {"iq": ChannelSpec(type="i2", shape=(cfg.chirp_loops, cfg.n_tx, cfg.n_rx, 2 * cfg.samples_per_chirp)),
            "ts": ChannelSpec(type="f8"), "valid": ChannelSpec(type="u1")}
    with SensorWriter(root / "radar", spec) as w:
        for i in range(n_frames):
            iq = sum(target_iq(cfg, r + v * (t[i] - t[0]), v, az, seed=i) for r, v, az in targets)
            raw = encode_iiqq(iq)
            iq_frames.append(raw)
            w.write(iq=raw, ts=t[i], valid=np.uint8(valid[i]))
    rj = {"shape": list(cfg.iq_shape), "range_resolution": cfg.range_resolution_m,
          "doppler_resolution": cfg.velocity_resolution_mps}
    if with_config_key or sim:
        rj["config"] = cfg.model_dump(mode="json")
    (root / "radar" / "radar.json").write_text(json.dumps(rj))

    t_imu = np.arange(t[0] - 0.3, t[-1] + 0.3, 1.0 / imu_rate_hz)
    acc, gyro = imu_signal(t_imu)
    t_imu_w, acc_w, gyro_w = t_imu.copy(), acc.copy(), gyro.copy()
    for k in imu_nan_rows:
        acc_w[k, 1] = np.nan
    for k in imu_duplicate_rows:
        t_imu_w[k] = t_imu_w[k - 1]
    ispec = {"acc": ChannelSpec(type="f4", shape=(3,)), "avel": ChannelSpec(type="f4", shape=(3,)),
             "rot": ChannelSpec(type="f4", shape=(3,)), "ts": ChannelSpec(type="f8")}
    with SensorWriter(root / "imu", ispec) as w:
        for k in range(t_imu.size):
            w.write(acc=acc_w[k], avel=gyro_w[k], rot=np.array([0.0, 0.0, 0.1 * k / t_imu.size]), ts=t_imu_w[k])

    mask = np.zeros(n_frames, bool)
    mask[1:-1] = True
    if pose_mask is not None:
        mask = np.asarray(pose_mask, bool)
    tr = trajectory(t[mask])
    write_pose_npz(root / "_radar" / "pose.npz", tr["t"], tr["pos"], tr["vel"], tr["acc"], tr["rot"], mask,
                   smoothing=500.0)
    truth = {"cfg": cfg, "t": t, "valid": valid, "iq_raw": iq_frames, "t_imu": t_imu, "acc": acc, "gyro": gyro,
             "mask": mask, "traj": tr, "targets": targets}

    if lidar_wall_m is not None:
        info = synthetic_ouster()
        (root / "lidar").mkdir(parents=True, exist_ok=True)
        (root / "lidar" / "lidar.json").write_text(json.dumps(info.to_json()))
        # radar looks along +x; the lidar is yawed by π, so the wall is at x_lidar = −d
        stag = wall_range_image(info, -lidar_wall_m)  # written staggered, as the sensor delivers it
        t_l = T0 + np.arange(0, n_frames * cfg.frame_period_s, 0.1)
        lspec = {"rng": ChannelSpec(format="lzmaf", type="u2", shape=(info.rows, info.columns)),
                 "ts": ChannelSpec(type="f8")}
        with SensorWriter(root / "lidar", lspec) as w:
            for tl in t_l:
                w.write(rng=stag, ts=tl)
        truth["lidar_info"] = info

    if sim:
        e_out, a_out = label_grid
        T = np.eye(4) if T_body_radar is None else np.asarray(T_body_radar)
        sspec = {"depth": ChannelSpec(type="f4", shape=(e_out, a_out)),
                 "doppler": ChannelSpec(type="f4", shape=(e_out, a_out)),
                 "v_radar": ChannelSpec(type="f8", shape=(3,)), "w_radar": ChannelSpec(type="f8", shape=(3,)),
                 "ts": ChannelSpec(type="f8")}
        depth = np.arange(e_out * a_out, dtype=np.float32).reshape(e_out, a_out) / 10 + 1
        with SensorWriter(root / "_sim", sspec) as w:
            for i in range(n_frames):
                w.write(depth=depth + i, doppler=-depth * 0.1 - i, v_radar=np.array([1.0, 0, 0]) * i,
                        w_radar=np.array([0.0, 0.0, 0.3 + 0.01 * i]), ts=t[i])
        (root / "_sim" / "sim.json").write_text(json.dumps({
            "generator_version": "test", "seed": 0, "suite": "test", "split": "train", "scene_kind": "test",
            "label_grid": [e_out, a_out], "T_body_radar": T.tolist(), "radar_preset": cfg.name}))
        truth["sim_depth"] = depth
    return truth


# ---- ColoRadar ----------------------------------------------------------------------------------------
def _T(yaw: float = 0.0, t=(0.0, 0.0, 0.0), roll: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [roll, 0.0, yaw]).as_matrix()
    T[:3, 3] = t
    return T


COLORADAR_T_BASE_RADAR = _T(yaw=0.05, t=(0.12, -0.03, 0.08), roll=0.02)
COLORADAR_T_BASE_IMU = _T(yaw=np.pi / 2, t=(0.0, 0.02, -0.01))
COLORADAR_T_BASE_LIDAR = _T(yaw=np.pi, t=(0.0, 0.0, 0.25))


def example_coupling(cfg: RadarConfig) -> np.ndarray:
    """A deterministic complex (tx, rx, samples/2) coupling response with energy in the first range bins."""
    k = np.arange(cfg.samples_per_chirp // 2)
    tx = np.arange(cfg.n_tx)[:, None, None]
    rx = np.arange(cfg.n_rx)[None, :, None]
    return (2e4 * np.exp(-k / 2.0) * np.exp(1j * (0.3 * tx + 0.7 * rx + 0.1 * k))).astype(np.complex64)


def write_coloradar_fixture(seq: Path, *, n_frames: int = 4, first_index: int = 0, coupling: bool = True,
                            target=(4.0, -0.6, -0.25), lidar_wall_m: float | None = 4.0,
                            v_world=(0.8, -0.3, 0.05), yaw_rate=0.4) -> dict:
    """A tiny ColoRadar sequence (``coloradar`` preset shapes, 10 Hz radar, 200 Hz IMU, 50 Hz ground truth
    covering frames 1 … n−2, a LiDAR wall ``lidar_wall_m`` in front of the radar) in ``seq`` with ``seq/calib``."""
    from unrio.datasets.coloradar import coupling_time_domain, write_coloradar_sequence
    from unrio.types import ImuSamples

    cfg = preset("coloradar")
    t = T0 + np.arange(n_frames) * cfg.frame_period_s
    C = example_coupling(cfg) if coupling else None
    c_td = coupling_time_domain(C, cfg.samples_per_chirp) if coupling else 0
    r, v, az = target
    clean = [target_iq(cfg, r + v * (ti - t[0]), v, az, amplitude=800.0) for ti in t]
    frames = [x + c_td[None] if coupling else x for x in clean]
    t_imu = np.arange(t[0] - 0.2, t[-1] + 0.2, 1 / 200)
    acc, gyro = imu_signal(t_imu)
    t_gt = np.arange(t[0] + 0.05, t[-1] - 0.05 + 1e-9, 0.02)
    tt = t_gt - T0
    p_wb = np.array([1.0, 2.0, 0.0]) + tt[:, None] * np.asarray(v_world)
    R_wb = Rotation.from_euler("z", (yaw_rate * tt)[:, None])
    lidar = lidar_t = None
    if lidar_wall_m is not None:
        T_radar_lidar = np.linalg.inv(COLORADAR_T_BASE_RADAR) @ COLORADAR_T_BASE_LIDAR
        g = np.arange(-6, 6, 0.02)
        yy, zz = np.meshgrid(g, g[(g > -3) & (g < 3)])
        p_radar = np.stack([np.full(yy.size, lidar_wall_m), yy.ravel(), zz.ravel()], axis=1)
        T_lr = np.linalg.inv(T_radar_lidar)
        p_lidar = p_radar @ T_lr[:3, :3].T + T_lr[:3, 3]
        lidar_t = T0 + np.arange(0, n_frames * cfg.frame_period_s, 0.1) + 0.01
        lidar = [np.concatenate([p_lidar, np.ones((p_lidar.shape[0], 1))], axis=1) for _ in lidar_t]
    write_coloradar_sequence(seq, radar=cfg, iq_frames=frames, radar_t_s=t, imu=ImuSamples(t_imu, acc, gyro),
                             gt_t_s=t_gt, gt_p=p_wb, gt_q_xyzw=R_wb.as_quat(), T_base_radar=COLORADAR_T_BASE_RADAR,
                             T_base_imu=COLORADAR_T_BASE_IMU, T_base_lidar=COLORADAR_T_BASE_LIDAR,
                             lidar_points=lidar, lidar_t_s=lidar_t, coupling=C, first_index=first_index)
    return {"cfg": cfg, "t": t, "clean_iq": clean, "frames": frames, "t_imu": t_imu, "acc": acc, "gyro": gyro,
            "t_gt": t_gt, "v_world": np.asarray(v_world), "yaw_rate": yaw_rate, "coupling": C, "target": target}


# ---- ROS2 bag -----------------------------------------------------------------------------------------
def _ros_types(store):
    """``(typestore, (Header, PointField, PointCloud2, Imu, Vector3, Quaternion), stamp)`` for a rosbags store;
    ``stamp(t_s)`` is a ``builtin_interfaces/Time``."""
    from rosbags.typesys import get_typestore

    ts = get_typestore(store)
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]

    def stamp(t: float):
        ns = int(round(t * 1e9))
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    return ts, (T["std_msgs/msg/Header"], T["sensor_msgs/msg/PointField"], T["sensor_msgs/msg/PointCloud2"],
                T["sensor_msgs/msg/Imu"], T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]), stamp


def write_ros2_bag(path: Path, *, n_scans: int = 5, points_per_scan: int = 7, imu_rate_hz: float = 200.0,
                   zero_stamps: bool = False, doppler_field: str = "doppler", seed: int = 0) -> dict:
    """A tiny ROS2 (sqlite3) bag: ``/radar/points`` PointCloud2 (x, y, z, snr, <doppler_field>; float32, one
    padding byte block), ``/imu/data`` Imu, and with ``zero_stamps`` the scans have header stamp 0 and a
    ``/radar/trigger`` std_msgs/Header topic carries the scan start times. Returns the truth."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores

    ts, (Header, PF, PC2, Imu, V3, Q), stamp = _ros_types(Stores.ROS2_HUMBLE)

    rng = np.random.default_rng(seed)
    names = ["x", "y", "z", "snr", doppler_field]
    fields = [PF(name=n, offset=4 * k + (4 if k >= 3 else 0), datatype=7, count=1) for k, n in enumerate(names)]
    step = 24
    t_radar = T0 + 0.1 * np.arange(n_scans) + 0.013
    scans = []
    t_imu = np.arange(T0, t_radar[-1] + 0.05, 1 / imu_rate_hz)
    acc, gyro = imu_signal(t_imu)
    events = []  # (bag time, kind, index)
    for i, t in enumerate(t_radar):
        pts = rng.normal(size=(points_per_scan, 5)).astype(np.float32)
        scans.append(pts)
        events.append((t + 0.03, "scan", i))  # the scan message arrives 30 ms after the trigger
        if zero_stamps:
            events.append((t + 0.001, "trig", i))
    events += [(t + 0.002, "imu", k) for k, t in enumerate(t_imu)]
    events.sort()
    with Writer(path, version=9) as w:
        c_pc = w.add_connection("/radar/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
        c_imu = w.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=ts)
        c_tr = w.add_connection("/radar/trigger", "std_msgs/msg/Header", typestore=ts) if zero_stamps else None
        for tb, kind, i in events:
            if kind == "scan":
                buf = np.zeros((points_per_scan, step), np.uint8)
                p = scans[i]
                buf[:, :12] = p[:, :3].copy().view(np.uint8).reshape(points_per_scan, 12)
                buf[:, 16:24] = p[:, 3:].copy().view(np.uint8).reshape(points_per_scan, 8)
                hdr = Header(stamp=stamp(0.0) if zero_stamps else stamp(t_radar[i]), frame_id="radar")
                msg = PC2(header=hdr, height=1, width=points_per_scan, fields=fields, is_bigendian=False,
                          point_step=step, row_step=step * points_per_scan, data=buf.ravel(), is_dense=True)
                w.write(c_pc, int(tb * 1e9), ts.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))
            elif kind == "trig":
                w.write(c_tr, int(tb * 1e9), ts.serialize_cdr(Header(stamp=stamp(t_radar[i]), frame_id="trig"),
                                                             "std_msgs/msg/Header"))
            else:
                z9 = np.zeros(9)
                msg = Imu(header=Header(stamp=stamp(t_imu[i]), frame_id="imu"), orientation=Q(x=0, y=0, z=0, w=1),
                          orientation_covariance=z9, angular_velocity=V3(x=gyro[i, 0], y=gyro[i, 1], z=gyro[i, 2]),
                          angular_velocity_covariance=z9,
                          linear_acceleration=V3(x=acc[i, 0], y=acc[i, 1], z=acc[i, 2]),
                          linear_acceleration_covariance=z9)
                w.write(c_imu, int(tb * 1e9), ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
    return {"t_radar": t_radar, "scans": scans, "t_imu": t_imu, "acc": acc, "gyro": gyro}


# ---- ROS1 bag -----------------------------------------------------------------------------------------
def write_ros1_bag(path: Path, *, n_scans: int = 30, points_per_scan: int = 6, imu_rate_hz: float = 100.0,
                   zero_stamps: bool = True, with_trigger: bool = True, chunk_bytes: int = 4000,
                   seed: int = 0) -> dict:
    """A tiny ROS1 bag (several small uncompressed chunks of ``chunk_bytes``): ``/radar/points``
    PointCloud2 (x, y, z, intensity, velocity float32; header stamp 0 with ``zero_stamps``), ``/imu/data``
    Imu and, ``with_trigger``, ``/radar/trigger`` std_msgs/Header carrying the scan start times 1 ms before
    each scan. Returns the truth."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores

    ts, (Header, PF, PC2, Imu, V3, Q), stamp = _ros_types(Stores.ROS1_NOETIC)

    rng = np.random.default_rng(seed)
    names = ["x", "y", "z", "intensity", "velocity"]
    fields = [PF(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(names)]
    t_radar = T0 + 0.1 * np.arange(n_scans) + 0.013
    t_imu = np.arange(T0, t_radar[-1] + 0.05, 1 / imu_rate_hz)
    acc, gyro = imu_signal(t_imu)
    scans = [rng.normal(size=(points_per_scan, 5)).astype(np.float32) for _ in range(n_scans)]
    events = [(t + 0.03, "scan", i) for i, t in enumerate(t_radar)]
    if with_trigger:
        events += [(t + 0.001, "trig", i) for i, t in enumerate(t_radar)]
    events += [(t + 0.002, "imu", k) for k, t in enumerate(t_imu)]
    events.sort()
    w = Writer(path)
    w.chunk_threshold = chunk_bytes
    with w:
        c_pc = w.add_connection("/radar/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
        c_imu = w.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=ts)
        c_tr = w.add_connection("/radar/trigger", "std_msgs/msg/Header", typestore=ts) if with_trigger else None
        for tb, kind, i in events:
            if kind == "scan":
                hdr = Header(seq=i, stamp=stamp(0.0) if zero_stamps else stamp(t_radar[i]), frame_id="radar")
                msg = PC2(header=hdr, height=1, width=points_per_scan, fields=fields, is_bigendian=False,
                          point_step=20, row_step=20 * points_per_scan, data=scans[i].view(np.uint8).ravel(),
                          is_dense=True)
                w.write(c_pc, int(tb * 1e9), ts.serialize_ros1(msg, "sensor_msgs/msg/PointCloud2"))
            elif kind == "trig":
                w.write(c_tr, int(tb * 1e9), ts.serialize_ros1(Header(seq=i, stamp=stamp(t_radar[i]), frame_id="t"),
                                                              "std_msgs/msg/Header"))
            else:
                z9 = np.zeros(9)
                msg = Imu(header=Header(seq=i, stamp=stamp(t_imu[i]), frame_id="imu"),
                          orientation=Q(x=0, y=0, z=0, w=1), orientation_covariance=z9,
                          angular_velocity=V3(x=gyro[i, 0], y=gyro[i, 1], z=gyro[i, 2]),
                          angular_velocity_covariance=z9,
                          linear_acceleration=V3(x=acc[i, 0], y=acc[i, 1], z=acc[i, 2]),
                          linear_acceleration_covariance=z9)
                w.write(c_imu, int(tb * 1e9), ts.serialize_ros1(msg, "sensor_msgs/msg/Imu"))
    return {"t_radar": t_radar, "scans": scans, "t_imu": t_imu, "acc": acc, "gyro": gyro}
