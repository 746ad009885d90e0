"""The roverd trace reader: IQ1M (red-rover "roverd" layout) and the simulator's traces.

Conventions (DESIGN.md): radar, IMU (body) and LiDAR frames are FLU; ``T_a_b`` maps b-coordinates to a.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from unrio.datasets.roverd.channels import (
    META,
    Channel,
    ChannelSpec,
    open_channel,
    read_json_object,
    read_meta,
)
from unrio.datasets.roverd.lidar import (
    OusterInfo,
    destagger,
    ouster_points,
    points_to_depth_image,
    resample_angle_image,
)
from unrio.datasets.roverd.radar_config import load_radar_config
from unrio.datasets.roverd.writer import COMPLETE_MARKER, is_complete, read_marker
from unrio.datasets.sync import rotation_rates
from unrio.datasets.trace import Finding, Trace, TraceMeta, clean_imu, increasing_keep
from unrio.errors import DatasetError
from unrio.radar.config import PRESETS, RadarConfig
from unrio.radar.iq import decode_iiqq
from unrio.types import GroundTruth, ImuSamples

#: IQ1M default radar pose in the IMU (body) frame. red-rover.urdf gives all sensor rotations as identity
#: except the LiDAR (yaw π). The radar origin is listed as ``xyz="0.006 0 -0.011"`` while the comment beside
#: it says "60 mm in front, 110 mm below"; the two disagree by 10×, so the lever arm is UNCERTAIN. We take
#: the machine-readable URDF value; override with ``RoverdTrace(path, T_body_radar=...)`` if you know better.
IQ1M_T_BODY_RADAR = np.array([[1.0, 0, 0, 0.006], [0, 1.0, 0, 0.0], [0, 0, 1.0, -0.011], [0, 0, 0, 1.0]])

#: IQ1M default LiDAR pose in the radar frame: yaw π (URDF), zero translation (the LiDAR–radar offset is a
#: few cm and not confirmed from public files; it shifts depth labels by at most that much). Points are
#: computed in the Ouster *lidar* frame (encoder angle 2π(1 − m/W)), where the centre columns of the
#: destaggered image look along −x; with yaw π they become the radar's forward view, which matches nrdk
#: cropping the central half of the azimuth columns as the radar's field of view (inferred, not verified).
IQ1M_T_RADAR_LIDAR = np.array([[-1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])


def _transform(value: object, where: object, field: str) -> np.ndarray:
    """A 4×4 rigid transform from user data, or :class:`DatasetError` naming ``where`` and ``field``."""
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{where}: field '{field}': expected a 4×4 matrix of numbers, found {value!r:.80}") from exc
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise DatasetError(f"{where}: field '{field}': expected a finite 4×4 matrix, found shape {T.shape}"
                           + ("" if T.shape != (4, 4) else " with NaN/inf"))
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or abs(np.linalg.det(R) - 1) > 1e-4:
        raise DatasetError(f"{where}: field '{field}': the rotation block is not a rotation (RᵀR ≠ I or det ≠ 1)")
    return T


class RoverdTrace(Trace):
    """A roverd trace folder: real IQ1M or a simulated trace (same layout; see the common brief / DESIGN.md).

    * radar: ``radar/{iq, ts, valid}`` memory-mapped; frames with non-increasing timestamps are dropped
      (``skipped['radar_ts_nonmonotonic']``); ``valid`` is exposed, not applied (users skip and count).
      Trace frame ``i`` is raw record ``raw_index[i]``.
    * config: see :func:`load_radar_config`.
    * IMU: ``imu/{acc, avel, rot, ts}``; rows with NaN dropped (``imu_nan``), non-increasing timestamps
      dropped (``imu_ts_nonmonotonic``). ``imu_orientation()`` gives the Xsens Euler angles.
    * ground truth: ``_radar/pose.npz`` rows at the radar frames selected by ``mask``;
      ``v_radar = R_world_radarᵀ · vel``; ``w_radar`` from ``_sim/w_radar`` else differentiated rotations.
    * extrinsics: ``_sim/sim.json`` ``T_body_radar`` (simulated) else :data:`IQ1M_T_BODY_RADAR` (uncertain
      lever arm); ``T_radar_lidar`` = :data:`IQ1M_T_RADAR_LIDAR` when a ``lidar`` sensor exists.
    * depth: ``_sim/depth`` (resampled nearest-bin if the grid differs), else from ``lidar/rng``.
    * damage: a channel cut inside a record keeps its whole records (the cut one is counted in
      ``skipped``); an empty radar channel, a malformed ``meta.json`` and non-finite ground truth raise
      :class:`DatasetError` at open. A simulated trace (``_sim/``) must hold the completeness marker
      ``_sim/complete.json`` written last by :class:`~unrio.datasets.roverd.writer.TraceWriter`, else it is
      refused (``require_complete=False`` reads it anyway). :meth:`validate` adds the roverd checks: sim
      metadata and marker against the files, the radar config against ``radar.json`` / the simulator's preset,
      the ``pose.npz`` mask against the radar frames.
    """

    def __init__(self, path: str | Path, *, radar: RadarConfig | None = None,
                 T_body_radar: np.ndarray | None = None, T_radar_lidar: np.ndarray | None = None,
                 require_complete: bool = True):
        self.path = Path(path)
        if not self.path.is_dir():
            raise DatasetError(f"{self.path}: trace folder not found (expected a roverd trace folder holding "
                               f"radar/meta.json, imu/meta.json)")
        self.imu_source = str(self.path / "imu")
        self.gt_source = str(self.path / "_radar" / "pose.npz")
        self.marker: dict | None = None
        if (self.path / "_sim").is_dir():
            if is_complete(self.path):
                self.marker = read_marker(self.path)
            elif require_complete:
                raise DatasetError(f"{self.path}: simulated trace is incomplete: {self.path / COMPLETE_MARKER} is "
                                   f"missing (the simulator stopped before finishing, or wrote this trace before "
                                   f"completeness markers existed); re-simulate it with `unrio simulate … --force` "
                                   f"(or open it with require_complete=False to read what is there)")
            else:
                self._note("warn", COMPLETE_MARKER.as_posix(), f"{self.path}: simulated trace without the "
                           f"completeness marker {COMPLETE_MARKER} (opened with require_complete=False)",
                           "re-simulate it with --force")
        radar_dir = self.path / "radar"
        if not radar_dir.is_dir():
            raise DatasetError(f"{radar_dir}: radar sensor folder not found (expected radar/meta.json with "
                               f"channels iq, ts, valid)")
        rmeta = read_meta(radar_dir)
        for ch in ("iq", "ts"):
            if ch not in rmeta:
                raise DatasetError(f"{radar_dir / META}: expected channel '{ch}', found {sorted(rmeta)}")
        self.radar = radar if radar is not None else load_radar_config(self.path)
        iq_spec = rmeta["iq"]
        c, t, r, s = self.radar.iq_shape
        if tuple(iq_spec.shape) != (c, t, r, 2 * s) or np.dtype(iq_spec.type) != np.dtype("i2"):
            raise DatasetError(f"{radar_dir / META}: channel 'iq': expected i2 shape {[c, t, r, 2 * s]} for radar "
                               f"'{self.radar.name}', found {iq_spec.type} {list(iq_spec.shape)}")
        self._iq = open_channel(radar_dir, "iq", rmeta)
        ts_ch = open_channel(radar_dir, "ts", rmeta)
        chans = [self._iq, ts_ch]
        for ch in chans:
            if len(ch) == 0:
                raise DatasetError(f"{ch.path}: radar channel '{ch.path.name}' holds no complete frame "
                                   f"({ch.path.stat().st_size} bytes; one frame is {ch.spec.frame_bytes} bytes)")
        ts = np.asarray(ts_ch.read_all(), dtype=np.float64).reshape(-1)
        if "valid" in rmeta:
            valid_ch = open_channel(radar_dir, "valid", rmeta)
            chans.append(valid_ch)
            valid = np.asarray(valid_ch.read_all()).reshape(-1) != 0
        else:
            valid = np.ones(ts.shape[0], dtype=bool)
        self.n_ts_records = int(ts.shape[0])
        n = min(len(self._iq), ts.shape[0], valid.shape[0])
        cut = [ch.path for ch in chans if ch.partial_tail_bytes]  # a copy or recording cut inside a frame
        self._count_skipped("radar_frame_cut_short" if cut else "radar_channel_length_mismatch",
                            max(len(self._iq), ts.shape[0], valid.shape[0]) - n, cut[0] if cut else radar_dir)
        keep = increasing_keep(ts[:n])
        if keep.size == 0:
            raise DatasetError(f"{radar_dir}: no usable radar frame: {len(self._iq)} iq, {ts.shape[0]} ts"
                               + (f", {valid.shape[0]} valid" if "valid" in rmeta else "") + " records, "
                               f"{int(np.isfinite(ts[:n]).sum())} finite timestamps among the first {n}")
        self._count_skipped("radar_ts_nonmonotonic", n - keep.shape[0], radar_dir / "ts")
        self.raw_index = keep
        self._t = ts[keep]
        self._valid = valid[keep]
        self._raw_to_frame = np.full(n, -1, dtype=np.int64)
        self._raw_to_frame[keep] = np.arange(keep.shape[0])

        sim_json = self.path / "_sim" / "sim.json"
        self.sim_info = read_json_object(sim_json, "simulator metadata") if sim_json.is_file() else None
        if T_body_radar is not None:
            self.T_body_radar, ext_src = _transform(T_body_radar, "argument", "T_body_radar"), "argument"
        elif self.sim_info is not None and "T_body_radar" in self.sim_info:
            self.T_body_radar = _transform(self.sim_info["T_body_radar"], sim_json, "T_body_radar")
            ext_src = str(sim_json)
        else:
            self.T_body_radar, ext_src = IQ1M_T_BODY_RADAR.copy(), "IQ1M URDF default (lever arm uncertain)"
        has_lidar = (self.path / "lidar" / META).is_file()
        if T_radar_lidar is not None:
            self.T_radar_lidar = _transform(T_radar_lidar, "argument", "T_radar_lidar")
        elif self.sim_info is not None and "T_radar_lidar" in self.sim_info:
            self.T_radar_lidar = _transform(self.sim_info["T_radar_lidar"], sim_json, "T_radar_lidar")
        else:
            self.T_radar_lidar = IQ1M_T_RADAR_LIDAR.copy() if has_lidar else None

        kind = "sim" if self.sim_info is not None else "iq1m"
        self.meta = TraceMeta(kind=kind, name=self.path.name, extra={
            "format": "roverd", "radar_preset": self.radar.name, "extrinsic_source": ext_src,
            "n_invalid_frames": int((~self._valid).sum()),
            **({"sim": self.sim_info} if self.sim_info is not None else {})})
        self._imu: ImuSamples | None = None
        self._gt: GroundTruth | None | bool = False
        self._lidar = None
        self._sim_channels: dict[str, Channel] | None = None
        self.ground_truth()  # non-finite or malformed ground truth fails here, at open, not after a pass

    # ---- radar ------------------------------------------------------------------------------------
    @property
    def radar_t_s(self) -> np.ndarray:
        return self._t

    @property
    def valid(self) -> np.ndarray:
        return self._valid

    def raw_iq(self, i: int) -> np.ndarray:
        """The stored int16 record ``[chirp, tx, rx, 2·sample]`` of frame ``i`` (a memmap view)."""
        if not 0 <= i < self.n_frames:
            raise DatasetError(f"{self.path / 'radar' / 'iq'}: frame {i} out of range ({self.n_frames} frames)")
        return self._iq[int(self.raw_index[i])]

    def iq(self, i: int) -> np.ndarray:
        return decode_iiqq(self.raw_iq(i), self.radar.iq_shape, what=f"{self.path / 'radar' / 'iq'} frame {i}")

    # ---- IMU --------------------------------------------------------------------------------------
    def _imu_channels(self) -> tuple[Path, dict[str, ChannelSpec]]:
        imu_dir = self.path / "imu"
        meta = read_meta(imu_dir)
        for ch in ("acc", "avel", "ts"):
            if ch not in meta:
                raise DatasetError(f"{imu_dir / META}: expected channels acc, avel, rot, ts; found {sorted(meta)}")
        return imu_dir, meta

    def imu(self) -> ImuSamples:
        if self._imu is None:
            imu_dir, meta = self._imu_channels()
            chans = [open_channel(imu_dir, k, meta) for k in ("ts", "acc", "avel")]
            t, acc, gyro = (ch.read_all() for ch in chans)
            n = min(t.shape[0], acc.shape[0], gyro.shape[0])
            cut = [ch.path for ch in chans if ch.partial_tail_bytes]
            self._count_skipped("imu_sample_cut_short" if cut else "imu_channel_length_mismatch",
                                max(t.shape[0], acc.shape[0], gyro.shape[0]) - n, cut[0] if cut else imu_dir)
            imu, counts = clean_imu(t[:n], acc[:n], gyro[:n])
            for k, v in counts.items():
                self._count_skipped(k, v, imu_dir)
            self._imu = imu
        return self._imu

    def imu_orientation(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Xsens orientation: ``(t_s (N,), R_world_imu (N, 3, 3))`` from ``imu/rot`` Euler XYZ, or None."""
        imu_dir, meta = self._imu_channels()
        if "rot" not in meta:
            return None
        t = open_channel(imu_dir, "ts", meta).read_all().astype(np.float64)
        e = open_channel(imu_dir, "rot", meta).read_all().astype(np.float64)
        n = min(t.shape[0], e.shape[0])
        t, e = t[:n], e[:n]
        ok = np.isfinite(t) & np.isfinite(e).all(1)
        t, e = t[ok], e[ok]
        k = increasing_keep(t)
        return t[k], Rotation.from_euler("XYZ", e[k]).as_matrix()

    # ---- ground truth -----------------------------------------------------------------------------
    def _sim(self) -> dict[str, Channel] | None:
        if self._sim_channels is None:
            sim_dir = self.path / "_sim"
            if not (sim_dir / META).is_file():
                return None
            meta = read_meta(sim_dir)
            self._sim_channels = {k: open_channel(sim_dir, k, meta) for k in meta}
        return self._sim_channels

    def ground_truth(self) -> GroundTruth | None:
        if self._gt is not False:
            return self._gt  # type: ignore[return-value]
        path = self.path / "_radar" / "pose.npz"
        if not path.is_file():
            self._gt = None
            return None
        try:
            with np.load(path) as z:
                t, pos, vel, rot, mask = (np.asarray(z[k]) for k in ("t", "pos", "vel", "rot", "mask"))
        except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise DatasetError(f"{path}: expected npz keys t, pos, vel, acc, rot, mask ({type(exc).__name__}: "
                               f"{exc})") from exc
        for key, arr in (("t", t), ("pos", pos), ("vel", vel), ("rot", rot)):
            if not np.issubdtype(arr.dtype, np.number):
                raise DatasetError(f"{path}: field '{key}': expected numbers, found dtype {arr.dtype}")
            bad = ~np.isfinite(arr.reshape(arr.shape[0], -1)).all(1) if arr.ndim and arr.size else ~np.isfinite(arr)
            if np.any(bad):
                rows = np.flatnonzero(bad)
                raise DatasetError(f"{path}: field '{key}': expected finite values, found NaN/inf in {rows.size} "
                                   f"row(s) (first: row {int(rows[0])}); remove those rows and their mask entries, "
                                   f"or delete the file to run without ground truth")
        self.pose_mask_length = int(np.asarray(mask).reshape(-1).shape[0])
        mask = mask.astype(bool).reshape(-1)
        n_raw = self._raw_to_frame.shape[0]
        if mask.shape[0] < n_raw:
            mask = np.concatenate([mask, np.zeros(n_raw - mask.shape[0], bool)])
        raw_rows = np.flatnonzero(mask)
        if raw_rows.shape[0] != t.shape[0] or pos.shape != (t.shape[0], 3) or rot.shape != (t.shape[0], 3, 3) \
                or vel.shape != (t.shape[0], 3):
            raise DatasetError(f"{path}: expected mask.sum() == len(t) with pos/vel (N,3), rot (N,3,3); found "
                               f"mask.sum()={raw_rows.shape[0]}, t {t.shape}, pos {pos.shape}, vel {vel.shape}, "
                               f"rot {rot.shape}")
        in_range = raw_rows < n_raw
        frame = np.where(in_range, self._raw_to_frame[np.minimum(raw_rows, n_raw - 1)], -1)
        keep = frame >= 0  # rows whose radar frame was dropped (non-monotonic ts) go too
        self._count_skipped("gt_rows_of_dropped_frames", int((~keep).sum()), path)
        t, pos, vel, rot, frame, raw_rows = t[keep], pos[keep], vel[keep], rot[keep], frame[keep], raw_rows[keep]
        v_radar = np.einsum("nji,nj->ni", rot, vel)  # R_world_radarᵀ · v_world
        sim = self._sim()
        if sim is not None and "w_radar" in sim and len(sim["w_radar"]) >= n_raw:
            w = np.asarray(sim["w_radar"].read_all(), dtype=np.float64)[raw_rows]
        else:
            w = rotation_rates(t.astype(np.float64), rot)
        self._gt = GroundTruth(t_s=t.astype(np.float64), frame_index=frame, p_world_radar=pos.astype(np.float64),
                               R_world_radar=rot.astype(np.float64), v_radar=v_radar, w_radar=w)
        return self._gt

    # ---- checks (see Trace.validate) --------------------------------------------------------------
    def _declared_imu_rate_hz(self) -> float | None:
        rate = (self.sim_info or {}).get("imu_rate_hz")
        return float(rate) if isinstance(rate, (int, float)) and rate > 0 else None

    def _validate(self) -> list[Finding]:
        out: list[Finding] = []
        if self.sim_info is not None:
            n_sim = self.sim_info.get("n_frames")
            if isinstance(n_sim, int) and n_sim != self.n_ts_records:
                out.append(Finding("warn", "_sim/sim.json", f"{self.path / '_sim' / 'sim.json'}: field 'n_frames': "
                                   f"the simulator wrote {n_sim} radar frames, radar/ts holds {self.n_ts_records}",
                                   "the trace was changed after simulation; re-simulate it with --force"))
        if self.marker is not None and isinstance(self.marker.get("files"), dict):
            changed = []
            for rel, size in self.marker["files"].items():
                p = self.path / rel
                now = p.stat().st_size if p.is_file() else None
                if now != size:
                    changed.append(f"{rel} ({size} → {'missing' if now is None else now} bytes)")
            if changed:
                out.append(Finding("warn", COMPLETE_MARKER.as_posix(), f"{self.path}: {len(changed)} file(s) changed "
                                   f"after the trace was written: {', '.join(changed[:5])}"
                                   + (" …" if len(changed) > 5 else ""), "re-simulate it with --force"))
        out += self._check_radar_config()
        if self._gt is not None and self._gt is not False and self.pose_mask_length != self.n_ts_records:
            out.append(Finding("warn", "_radar/pose.npz:mask", f"{self.gt_source}: field 'mask': expected one entry per "
                               f"radar record ({self.n_ts_records}), found {self.pose_mask_length}",
                               "the pose file may belong to another version of this trace"))
        return out

    def _check_radar_config(self) -> list[Finding]:
        """The radar config in use against ``radar/radar.json`` (its ``config`` key, else its Δr/Δv intrinsics:
        Δv ∝ λ exposes a wrong start frequency) and against the preset recorded in ``_sim/sim.json``."""
        out: list[Finding] = []
        fields = ("start_frequency_hz", "frequency_slope_hz_per_s", "adc_sample_rate_hz", "idle_time_s",
                  "ramp_end_time_s", "iq_shape")

        def differ(a: RadarConfig, b: RadarConfig) -> list[str]:
            return [f"{f} {getattr(a, f)} vs {getattr(b, f)}" for f in fields
                    if not (getattr(a, f) == getattr(b, f) or (isinstance(getattr(a, f), float)
                            and np.isclose(getattr(a, f), getattr(b, f), rtol=1e-6)))]

        rj_path = self.path / "radar" / "radar.json"
        rj = read_json_object(rj_path, "radar intrinsics") if rj_path.is_file() else {}
        if isinstance(rj.get("config"), dict):
            try:
                stored = RadarConfig(**rj["config"])
            except (TypeError, ValueError) as exc:
                return [Finding("error", "radar/radar.json:config", f"{rj_path}: field 'config': invalid ({exc})")]
            d = differ(self.radar, stored)
            if d:
                out.append(Finding("error", "radar/radar.json:config", f"{rj_path}: the radar config in use "
                                   f"('{self.radar.name}') disagrees with the one recorded with the data: "
                                   f"{'; '.join(d)}", "open the trace without overriding radar="))
        elif "range_resolution" in rj and "doppler_resolution" in rj:
            try:
                dr, dv = float(rj["range_resolution"]), float(rj["doppler_resolution"])
            except (TypeError, ValueError):
                dr = dv = float("nan")
            if not (np.isclose(dr, self.radar.range_resolution_m, rtol=0.02)
                    and np.isclose(dv, self.radar.velocity_resolution_mps, rtol=0.02)):
                out.append(Finding("error", "radar/radar.json", f"{rj_path}: the radar config in use "
                                   f"('{self.radar.name}': Δr {self.radar.range_resolution_m:.5g} m, Δv "
                                   f"{self.radar.velocity_resolution_mps:.5g} m/s, start "
                                   f"{self.radar.start_frequency_hz / 1e9:.4g} GHz) disagrees with the recorded "
                                   f"range_resolution {dr:.5g} m / doppler_resolution {dv:.5g} m/s",
                                   "a wrong slope/sample rate changes Δr, a wrong start frequency changes Δv"))
        name = (self.sim_info or {}).get("radar_preset")
        if isinstance(name, str) and name in PRESETS:
            d = differ(self.radar, PRESETS[name])
            if d:
                out.append(Finding("error", "_sim/sim.json:radar_preset", f"{self.path / '_sim' / 'sim.json'}: the "
                                   f"radar config in use ('{self.radar.name}') disagrees with the preset "
                                   f"'{name}' the simulator recorded: {'; '.join(d)}",
                                   "open the trace without overriding radar="))
        return out

    # ---- labels -----------------------------------------------------------------------------------
    def sim_labels(self, i: int) -> dict[str, np.ndarray] | None:
        """Simulator labels of frame ``i`` on the label grid: ``depth``, ``doppler`` (true radial velocity,
        m/s, NaN = no return) ``(E_out, A_out)`` float32, plus ``v_radar``/``w_radar`` (3,) if stored;
        None for real traces."""
        sim = self._sim()
        if sim is None:
            return None
        raw = int(self.raw_index[i])
        out = {}
        for k in ("depth", "doppler", "v_radar", "w_radar"):
            if k in sim:
                if raw >= len(sim[k]):
                    raise DatasetError(f"{sim[k].path}: frame {i} (raw {raw}) missing: channel has "
                                       f"{len(sim[k])} frames")
                out[k] = np.asarray(sim[k][raw])
        return out

    def _lidar_reader(self):
        if self._lidar is None:
            lidar_dir = self.path / "lidar"
            meta = read_meta(lidar_dir)
            if "rng" not in meta or "ts" not in meta:
                raise DatasetError(f"{lidar_dir / META}: expected channels rng, ts; found {sorted(meta)}")
            info = OusterInfo.from_json(lidar_dir / "lidar.json")
            rng = open_channel(lidar_dir, "rng", meta)
            ts_ch = open_channel(lidar_dir, "ts", meta)
            ts = np.asarray(ts_ch.read_all(), dtype=np.float64)
            n = min(len(rng), ts.shape[0])
            cut = [ch.path for ch in (rng, ts_ch) if ch.partial_tail_bytes]
            self._count_skipped("lidar_frame_cut_short" if cut else "lidar_channel_length_mismatch",
                                max(len(rng), ts.shape[0]) - n, cut[0] if cut else lidar_dir)
            keep = increasing_keep(ts[:n])
            self._count_skipped("lidar_ts_nonmonotonic", n - keep.shape[0], lidar_dir / "ts")
            self._lidar = (info, rng, ts[keep], keep)
        return self._lidar

    def lidar_frame_for(self, i: int) -> int:
        """Raw LiDAR record nearest in time to radar frame ``i``."""
        _, _, ts, keep = self._lidar_reader()
        if ts.size == 0:
            raise DatasetError(f"{self.path / 'lidar'}: no LiDAR frames")
        t = self._t[i]
        k = int(np.clip(np.searchsorted(ts, t), 1, ts.size - 1)) if ts.size > 1 else 0
        if ts.size > 1 and abs(ts[k - 1] - t) <= abs(ts[k] - t):
            k -= 1
        return int(keep[k])

    def lidar_points_radar(self, i: int) -> np.ndarray:
        """Points ``(H·W, 3)`` of the LiDAR frame nearest to radar frame ``i``, in the radar frame (NaN rows =
        no return)."""
        info, rng, _, _ = self._lidar_reader()
        k = self.lidar_frame_for(i)
        rng_m = destagger(np.asarray(rng[k]), info.pixel_shift_by_row).astype(np.float64) * 1e-3
        p = ouster_points(rng_m, info, destaggered=True).reshape(-1, 3)
        T = self.T_radar_lidar if self.T_radar_lidar is not None else IQ1M_T_RADAR_LIDAR
        return p @ T[:3, :3].T + T[:3, 3]

    def depth(self, i: int, elevation_size: int, azimuth_size: int) -> np.ndarray | None:
        labels = self.sim_labels(i)
        if labels is not None and "depth" in labels:
            d = labels["depth"].astype(np.float32)
            if d.shape == (elevation_size, azimuth_size):
                return d
            if not (self.path / "lidar" / META).is_file():
                return resample_angle_image(d, elevation_size, azimuth_size)
        if (self.path / "lidar" / META).is_file():
            return points_to_depth_image(self.lidar_points_radar(i), elevation_size, azimuth_size,
                                         self.radar.max_range_m)
        return None
