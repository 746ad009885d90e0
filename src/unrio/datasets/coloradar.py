"""ColoRadar (Kramer et al., IJRR 2022) single-chip sequences: reader, writer and sim→ColoRadar export.

Sequence layout (``/work/shared/notes/formats.md`` §2)::

    single_chip/adc_samples/{timestamps.txt, data/frame_<i>.bin}   int16 (tx, rx, chirp, sample, [I, Q])
    imu/{timestamps.txt, imu_data.txt}                             ax ay az wx wy wz
    groundtruth/{timestamps.txt, groundtruth_poses.txt}            x y z qx qy qz qw  (base pose in world)
    lidar/{timestamps.txt, pointclouds/lidar_pointcloud_<i>.bin}   float32 N×4 (x, y, z, intensity)
    calib/transforms/base_to_{single_chip,imu,lidar}.txt           line 1 tx ty tz, line 2 qx qy qz qw
    calib/single_chip/{waveform_cfg,antenna_cfg,coupling_calib}.txt

Timestamps are one float (s) per line; line ``k`` belongs to the ``k``-th file in index order, whose
numbering starts at 0 (original release) or 1 (some newer exports) — detected from the files present.
``base_to_X`` is the pose of sensor X in the base frame (``T_base_X``). The body frame of unrio is the IMU,
so ``T_body_radar = T_base_imu⁻¹ · T_base_single_chip`` and ``T_radar_lidar = T_base_radar⁻¹ · T_base_lidar``.
Ground-truth poses are taken as ``T_world_base`` (Cartographer ``/carto_odom``; *assumed*, not confirmed).

**Coupling calibration.** ``coupling_calib.txt`` holds a complex ``(tx, rx, num_range_bins)`` array in the
range-FFT domain (the antenna-coupling response of a static target at the radar). It is static in slow
time, so subtracting it from every chirp before the Doppler FFT is the same as subtracting it after the
range FFT. We apply its *time-domain equivalent* ``c(s) = IFFT_N(C zero-padded to N bins)`` to every chirp
in :meth:`ColoradarTrace.iq` (``subtract_coupling=True``). This is exact for an unwindowed, unnormalised
N-point range FFT whose bin ``k`` (from ``coupling_first_bin``) is calibration bin ``k``; the devkit windows
fast time (Blackman) before its FFT, and whether its calibration values include that window's gain could
not be confirmed from public code — so the subtraction may be scaled wrongly on real data. The array is also
exposed raw as :attr:`ColoradarTrace.coupling` for a spectrum step that wants to subtract it itself. Note
that unrio's default spectrum (DC removal over chirps) removes any static coupling anyway.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.spatial.transform import Rotation

from unrio.datasets.roverd.lidar import points_to_depth_image
from unrio.datasets.roverd.trace import RoverdTrace
from unrio.datasets.sync import interpolate_poses, rotation_rates
from unrio.datasets.trace import Trace, TraceMeta, clean_imu, increasing_keep
from unrio.errors import ConfigError, DatasetError
from unrio.geometry import bin_directions
from unrio.radar.config import AntennaArray, RadarConfig
from unrio.radar.iq import decode_coloradar, encode_coloradar
from unrio.types import GroundTruth, ImuSamples

ADC_DIR = Path("single_chip") / "adc_samples"


# ---- small file helpers -------------------------------------------------------------------------------
def _need_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise DatasetError(f"{path}: {what} not found")
    return path


def read_timestamps(path: str | Path) -> np.ndarray:
    """One float (s) per line → ``(N,)`` float64."""
    path = _need_file(Path(path), "timestamps file (one float in seconds per line)")
    try:
        with warnings.catch_warnings():  # an empty file is reported by the reader / validate(), not numpy
            warnings.simplefilter("ignore", UserWarning)
            return np.atleast_1d(np.loadtxt(path, dtype=np.float64, ndmin=1))
    except ValueError as exc:
        raise DatasetError(f"{path}: expected one float per line, found invalid content ({exc})") from exc


def read_table(path: str | Path, n_cols: int, what: str) -> np.ndarray:
    path = _need_file(Path(path), what)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            a = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise DatasetError(f"{path}: expected {n_cols} numbers per line ({what}), found invalid content "
                           f"({exc})") from exc
    if a.size == 0:
        return np.zeros((0, n_cols))
    if a.shape[1] != n_cols:
        raise DatasetError(f"{path}: expected {n_cols} numbers per line ({what}), found {a.shape[1]}")
    return a


def read_transform(path: str | Path) -> np.ndarray:
    """``base_to_*.txt`` (line 1 ``tx ty tz``, line 2 ``qx qy qz qw``) → 4×4 ``T_base_sensor``."""
    path = _need_file(Path(path), "ColoRadar transform (line 1 'tx ty tz', line 2 'qx qy qz qw')")
    lines = [ln.replace(",", " ").split() for ln in path.read_text().splitlines() if ln.strip()]
    try:
        t = np.array([float(x) for x in lines[0]])
        q = np.array([float(x) for x in lines[1]])
    except (IndexError, ValueError) as exc:
        raise DatasetError(f"{path}: expected line 1 'tx ty tz' and line 2 'qx qy qz qw', found "
                           f"{lines[:2]}") from exc
    if t.shape != (3,) or q.shape != (4,):
        raise DatasetError(f"{path}: expected 3 translation and 4 quaternion values, found {lines[:2]}")
    if not (np.isfinite(q).all() and np.isfinite(t).all()) or np.linalg.norm(q) < 1e-9:
        raise DatasetError(f"{path}: line 2 'qx qy qz qw': expected a finite non-zero quaternion (and a finite "
                           f"translation), found q = {q.tolist()}, t = {t.tolist()}")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    T[:3, 3] = t
    return T


def write_transform(path: Path, T: np.ndarray) -> None:
    T = np.asarray(T, dtype=np.float64)
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(" ".join(f"{x:.9f}" for x in T[:3, 3]) + "\n" + " ".join(f"{x:.9f}" for x in q) + "\n")


def read_coupling(path: str | Path) -> np.ndarray:
    """``coupling_calib.txt`` (``key:value`` lines; ``data`` = re,im,… in C order) → complex64
    ``(num_tx, num_rx, num_range_bins)``."""
    path = _need_file(Path(path), "coupling calibration")
    vals: dict[str, str] = {}
    for ln in path.read_text().splitlines():
        if ":" in ln:
            k, v = ln.split(":", 1)
            vals[k.strip()] = v.strip()
    try:
        n_tx, n_rx, n_r = (int(float(vals[k])) for k in ("num_tx", "num_rx", "num_range_bins"))
        data = np.array([float(x) for x in re.split(r"[,\s]+", vals["data"]) if x], dtype=np.float64)
    except (KeyError, ValueError) as exc:
        raise DatasetError(f"{path}: expected keys num_tx, num_rx, num_range_bins, data (re,im,…), found "
                           f"{sorted(vals)} ({exc})") from exc
    if data.size != 2 * n_tx * n_rx * n_r:
        raise DatasetError(f"{path}: field 'data': expected {2 * n_tx * n_rx * n_r} values "
                           f"(2 × {n_tx} tx × {n_rx} rx × {n_r} range bins), found {data.size}")
    return (data[0::2] + 1j * data[1::2]).reshape(n_tx, n_rx, n_r).astype(np.complex64)


def coupling_time_domain(coupling: np.ndarray, n_samples: int, first_bin: int = 0) -> np.ndarray:
    """Time-domain equivalent ``(tx, rx, n_samples)`` of a range-domain coupling ``(tx, rx, K)``: the signal
    whose unwindowed N-point FFT is ``C`` on bins ``first_bin … first_bin+K−1`` and 0 elsewhere."""
    n_t, n_r, k = coupling.shape
    full = np.zeros((n_t, n_r, n_samples), dtype=np.complex128)
    kk = min(k, n_samples - first_bin)
    full[..., first_bin:first_bin + kk] = coupling[..., :kk]
    return np.fft.ifft(full, axis=-1).astype(np.complex64)


def _indexed_files(folder: Path, prefix: str, suffix: str = ".bin") -> dict[int, Path]:
    pat = re.compile(rf"^{re.escape(prefix)}(\d+){re.escape(suffix)}$")
    out = {}
    if folder.is_dir():
        for p in folder.iterdir():
            m = pat.match(p.name)
            if m:
                out[int(m.group(1))] = p
    return out


def _smooth_derivative(t: np.ndarray, x: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """First derivative at ``t_query`` of a smoothing spline fitted to ``x (N, D)`` (GCV-chosen smoothing;
    np.gradient for fewer than 5 samples)."""
    tt = t - t[0]
    if t.shape[0] < 5:
        g = np.gradient(x, tt, axis=0) if t.shape[0] > 1 else np.zeros_like(x)
        return np.stack([np.interp(t_query - t[0], tt, g[:, j]) for j in range(x.shape[1])], axis=1)
    return np.stack([make_smoothing_spline(tt, x[:, j]).derivative()(t_query - t[0]) for j in range(x.shape[1])],
                    axis=1)


# ---- reader -------------------------------------------------------------------------------------------
class ColoradarTrace(Trace):
    """A ColoRadar single-chip sequence (see the module docstring).

    ``calib_dir`` defaults to ``<seq>/calib``, else ``<seq>/../calib``. ``frame_period_s`` defaults to the
    median radar timestamp spacing (10 Hz in the dataset). Radar frames with non-increasing timestamps are
    dropped (``skipped['radar_ts_nonmonotonic']``); trace frame ``i`` reads file ``file_index[i]``.
    """

    def __init__(self, seq_dir: str | Path, calib_dir: str | Path | None = None, *,
                 frame_period_s: float | None = None, subtract_coupling: bool = True, coupling_first_bin: int = 0):
        self.path = Path(seq_dir)
        self.imu_source = str(self.path / "imu")
        self.gt_source = str(self.path / "groundtruth")
        if not self.path.is_dir():
            raise DatasetError(f"{self.path}: ColoRadar sequence folder not found (expected "
                               f"single_chip/adc_samples/{{timestamps.txt, data/frame_<i>.bin}}, imu/, groundtruth/)")
        adc = self.path / ADC_DIR
        if not adc.is_dir():
            raise DatasetError(f"{adc}: ColoRadar radar folder not found (expected timestamps.txt and "
                               f"data/frame_<i>.bin)")
        if calib_dir is None:
            cands = [self.path / "calib", self.path.parent / "calib"]
            calib_dir = next((c for c in cands if (c / "single_chip").is_dir()), cands[0])
        self.calib_dir = Path(calib_dir)
        sc = self.calib_dir / "single_chip"
        antenna, self.f_design_hz = AntennaArray.from_coloradar_cfg(
            _need_file(sc / "antenna_cfg.txt", "ColoRadar antenna config (calib/single_chip/antenna_cfg.txt)"))

        ts = read_timestamps(adc / "timestamps.txt")
        if ts.size == 0:
            raise DatasetError(f"{adc / 'timestamps.txt'}: no radar timestamps (file is empty)")
        files = _indexed_files(adc / "data", "frame_")
        if not files:
            raise DatasetError(f"{adc / 'data'}: no frame_<i>.bin files found")
        first = min(files)
        self.first_index = first
        n = ts.shape[0]
        present = np.array([first + k in files for k in range(n)])
        self._count_skipped("radar_frame_file_missing", int((~present).sum()), adc / "data")
        keep = increasing_keep(np.where(present, ts, np.nan))
        n_nonmono = int(present.sum()) - keep.shape[0]
        self._count_skipped("radar_ts_nonmonotonic", n_nonmono, adc / "timestamps.txt")
        self._t = ts[keep]
        self.file_index = keep + first
        self._files = files
        if frame_period_s is None:
            frame_period_s = float(np.median(np.diff(self._t))) if self._t.size > 1 else 0.1
        wf = _need_file(sc / "waveform_cfg.txt", "ColoRadar waveform config (calib/single_chip/waveform_cfg.txt)")
        try:
            self.radar = RadarConfig.from_coloradar_waveform(wf, antenna=antenna, frame_period_s=frame_period_s)
        except (ConfigError, ValueError) as exc:
            # frame spacing shorter than the active chirp time (jittery timestamps): say which and stop
            raise DatasetError(f"{wf}: radar config invalid with frame period {frame_period_s:.4f} s from "
                               f"{adc / 'timestamps.txt'} ({exc}); pass frame_period_s=") from exc

        # a frame file of the wrong size (cut short) is flagged invalid and counted, the others stay usable
        c, t_, r, s_ = self.radar.iq_shape
        self.frame_bytes = 2 * c * t_ * r * s_ * 2
        sizes = np.array([self._files[int(k)].stat().st_size for k in self.file_index], dtype=np.int64)
        self._valid = sizes == self.frame_bytes
        self._count_skipped("radar_frame_wrong_size", int((~self._valid).sum()), adc / "data")

        cpath = sc / "coupling_calib.txt"
        self.coupling = read_coupling(cpath) if cpath.is_file() else None
        self._coupling_td = None
        if self.coupling is not None and subtract_coupling:
            if self.coupling.shape[:2] != (self.radar.n_tx, self.radar.n_rx):
                raise DatasetError(f"{cpath}: expected (tx, rx) = ({self.radar.n_tx}, {self.radar.n_rx}), found "
                                   f"{self.coupling.shape[:2]}")
            self._coupling_td = coupling_time_domain(self.coupling, self.radar.samples_per_chirp, coupling_first_bin)

        tr = self.calib_dir / "transforms"
        self.T_base_radar = read_transform(tr / "base_to_single_chip.txt")
        self.T_base_imu = read_transform(tr / "base_to_imu.txt")
        self.T_body_radar = np.linalg.inv(self.T_base_imu) @ self.T_base_radar
        lidar_tf = tr / "base_to_lidar.txt"
        self.T_base_lidar = read_transform(lidar_tf) if lidar_tf.is_file() else None
        self.T_radar_lidar = (np.linalg.inv(self.T_base_radar) @ self.T_base_lidar
                              if self.T_base_lidar is not None else None)
        self.meta = TraceMeta(kind="coloradar", name=self.path.name, extra={
            "format": "coloradar", "first_frame_index": first, "F_design_hz": self.f_design_hz,
            "n_invalid_frames": int((~self._valid).sum()),
            "coupling": "subtracted (time-domain equivalent)" if self._coupling_td is not None
            else ("present, not subtracted" if self.coupling is not None else "absent")})
        self._imu: ImuSamples | None = None
        self._gt: GroundTruth | None | bool = False
        self._lidar: tuple[np.ndarray, np.ndarray, dict[int, Path]] | None = None

    @property
    def radar_t_s(self) -> np.ndarray:
        return self._t

    @property
    def valid(self) -> np.ndarray:
        """False for frames whose file has the wrong size (truncated); :meth:`raw_iq` raises on them."""
        return self._valid

    def frame_path(self, i: int) -> Path:
        if not 0 <= i < self.n_frames:
            raise DatasetError(f"{self.path / ADC_DIR}: frame {i} out of range ({self.n_frames} frames)")
        return self._files[int(self.file_index[i])]

    def raw_iq(self, i: int) -> np.ndarray:
        """The stored int16 record ``(tx, rx, chirp, sample, 2)`` of frame ``i``."""
        path = self.frame_path(i)
        c, t, r, s = self.radar.iq_shape
        expected = 2 * c * t * r * s * 2
        size = path.stat().st_size
        if size != expected:
            raise DatasetError(f"{path}: frame {i} truncated or wrong size: expected {expected} bytes (int16 "
                               f"[{t}, {r}, {c}, {s}, 2]), found {size}")
        return np.fromfile(path, dtype="<i2").reshape(t, r, c, s, 2)

    def iq(self, i: int) -> np.ndarray:
        iq = decode_coloradar(self.raw_iq(i), self.radar.iq_shape, what=str(self.frame_path(i)))
        if self._coupling_td is not None:
            iq = iq - self._coupling_td[None]
        return iq

    def imu(self) -> ImuSamples:
        if self._imu is None:
            d = self.path / "imu"
            t = read_timestamps(d / "timestamps.txt")
            a = read_table(d / "imu_data.txt", 6, "IMU 'ax ay az wx wy wz'")
            n = min(t.shape[0], a.shape[0])
            self._count_skipped("imu_length_mismatch", max(t.shape[0], a.shape[0]) - n, d)
            imu, counts = clean_imu(t[:n], a[:n, :3], a[:n, 3:])
            for k, v in counts.items():
                self._count_skipped(k, v, d)
            self._imu = imu
        return self._imu

    def base_poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Raw ground truth ``(t_s (M,), p_world_base (M, 3), q_world_base_xyzw (M, 4))`` (cleaned) or None."""
        d = self.path / "groundtruth"
        if not d.is_dir():
            return None
        t = read_timestamps(d / "timestamps.txt")
        P = read_table(d / "groundtruth_poses.txt", 7, "ground truth 'x y z qx qy qz qw'")
        n = min(t.shape[0], P.shape[0])
        ok = np.isfinite(P[:n]).all(1) & (np.linalg.norm(P[:n, 3:], axis=1) > 1e-9)
        self._count_skipped("gt_nan", int((~ok).sum()), d)
        t, P = t[:n][ok], P[:n][ok]
        k = increasing_keep(t)
        self._count_skipped("gt_ts_nonmonotonic", t.shape[0] - k.shape[0], d / "timestamps.txt")
        return t[k], P[k, :3], P[k, 3:]

    def ground_truth(self) -> GroundTruth | None:
        """Radar ground truth at radar timestamps inside the GT span: ``T_world_radar = T_world_base ·
        T_base_radar`` interpolated (SLERP); ``v_radar`` from the derivative of a smoothing-spline fit of the
        radar position, rotated into the radar frame; ``w_radar`` from the interpolated rotations.

        On noise-free 20 Hz poses the fitted velocity is within ~1 mm/s inside the span and ~6 mm/s at its
        two ends (spline end effects); sparser poses are less accurate."""
        if self._gt is not False:
            return self._gt  # type: ignore[return-value]
        raw = self.base_poses()
        if raw is None or raw[0].shape[0] == 0:
            self._gt = None
            return None
        t, p, q = raw
        R_wb = Rotation.from_quat(q).as_matrix()
        R_wr = R_wb @ self.T_base_radar[:3, :3]
        p_wr = p + R_wb @ self.T_base_radar[:3, 3]
        vals, inside = interpolate_poses(t, p_wr, R_wr, self._t)
        fi = np.flatnonzero(inside)
        tq = self._t[fi]
        v_world = _smooth_derivative(t, p_wr, tq) if fi.size else np.zeros((0, 3))
        R = vals["R_world_radar"][fi]
        v_radar = np.einsum("nji,nj->ni", R, v_world)
        w = rotation_rates(tq, R) if fi.size > 1 else np.full((fi.size, 3), np.nan)
        self._gt = GroundTruth(t_s=tq, frame_index=fi, p_world_radar=vals["p_world_radar"][fi], R_world_radar=R,
                               v_radar=v_radar, w_radar=w)
        return self._gt

    def _lidar_index(self):
        if self._lidar is None:
            d = self.path / "lidar"
            t = read_timestamps(d / "timestamps.txt")
            files = _indexed_files(d / "pointclouds", "lidar_pointcloud_")
            first = min(files) if files else 0
            k = increasing_keep(t)
            self._lidar = (t[k], k + first, files)
        return self._lidar

    def lidar_points(self, i: int) -> np.ndarray:
        """Points ``(N, 3)`` of the LiDAR scan nearest in time to radar frame ``i``, in the radar frame."""
        t, idx, files = self._lidar_index()
        if t.size == 0:
            raise DatasetError(f"{self.path / 'lidar'}: no LiDAR scans")
        j = int(np.argmin(np.abs(t - self._t[i])))
        path = files.get(int(idx[j]))
        if path is None:
            raise DatasetError(f"{self.path / 'lidar' / 'pointclouds'}: lidar_pointcloud_{int(idx[j])}.bin not found")
        raw = np.fromfile(path, dtype="<f4")
        if raw.size % 4:
            raise DatasetError(f"{path}: expected float32 N×4 (x, y, z, intensity), found {raw.size} values")
        pts = raw.reshape(-1, 4)[:, :3].astype(np.float64)
        T = self.T_radar_lidar if self.T_radar_lidar is not None else np.eye(4)
        return pts @ T[:3, :3].T + T[:3, 3]

    def depth(self, i: int, elevation_size: int, azimuth_size: int) -> np.ndarray | None:
        if not (self.path / "lidar" / "timestamps.txt").is_file():
            return None
        return points_to_depth_image(self.lidar_points(i), elevation_size, azimuth_size, self.radar.max_range_m)


# ---- writer -------------------------------------------------------------------------------------------
def _fmt_ts(t: Iterable[float]) -> str:
    return "".join(f"{x:.6f}\n" for x in t)


def write_coloradar_calib(calib_dir: str | Path, *, radar: RadarConfig, T_base_radar: np.ndarray,
                          T_base_imu: np.ndarray, T_base_lidar: np.ndarray | None = None,
                          coupling: np.ndarray | None = None) -> None:
    """Write ``transforms/base_to_{single_chip,imu,lidar}.txt`` and ``single_chip/{waveform,antenna,
    coupling}_cfg`` files for ``radar`` (SI units; antenna positions in half-wavelength units, F_design =
    centre frequency)."""
    calib_dir = Path(calib_dir)
    sc = calib_dir / "single_chip"
    sc.mkdir(parents=True, exist_ok=True)
    wf = {"num_rx": radar.n_rx, "num_tx": radar.n_tx, "num_adc_samples_per_chirp": radar.samples_per_chirp,
          "num_chirps_per_frame": radar.chirp_loops, "adc_sample_frequency": radar.adc_sample_rate_hz,
          "start_frequency": radar.start_frequency_hz, "idle_time": radar.idle_time_s,
          "adc_start_time": radar.adc_start_time_s, "ramp_end_time": radar.ramp_end_time_s,
          "frequency_slope": radar.frequency_slope_hz_per_s}
    (sc / "waveform_cfg.txt").write_text("".join(f"{k} {v!r}\n" for k, v in wf.items()))
    a = radar.antenna
    lines = [f"num_rx {a.n_rx}", f"num_tx {a.n_tx}", f"F_design {radar.center_frequency_hz / 1e9:.6f}"]
    lines += [f"rx {i} {az:g} {el:g}" for i, (az, el) in enumerate(a.rx)]
    lines += [f"tx {i} {az:g} {el:g}" for i, (az, el) in enumerate(a.tx)]
    (sc / "antenna_cfg.txt").write_text("\n".join(lines) + "\n")
    if coupling is not None:
        c = np.asarray(coupling, dtype=np.complex128)
        inter = np.stack([c.real.ravel(), c.imag.ravel()], axis=1).ravel()
        (sc / "coupling_calib.txt").write_text(
            f"num_tx:{c.shape[0]}\nnum_rx:{c.shape[1]}\nnum_range_bins:{c.shape[2]}\n"
            f"num_doppler_bins:{radar.chirp_loops}\ndata:" + ",".join(f"{x:.9g}" for x in inter) + "\n")
    tr = calib_dir / "transforms"
    write_transform(tr / "base_to_single_chip.txt", T_base_radar)
    write_transform(tr / "base_to_imu.txt", T_base_imu)
    if T_base_lidar is not None:
        write_transform(tr / "base_to_lidar.txt", T_base_lidar)


def write_coloradar_sequence(out_dir: str | Path, *, radar: RadarConfig, iq_frames: Iterable[np.ndarray],
                             radar_t_s: np.ndarray, imu: ImuSamples, gt_t_s: np.ndarray | None = None,
                             gt_p: np.ndarray | None = None, gt_q_xyzw: np.ndarray | None = None,
                             T_base_radar: np.ndarray | None = None, T_base_imu: np.ndarray | None = None,
                             T_base_lidar: np.ndarray | None = None,
                             lidar_points: Iterable[np.ndarray] | None = None, lidar_t_s: np.ndarray | None = None,
                             coupling: np.ndarray | None = None, first_index: int = 0,
                             calib_dir: str | Path | None = None) -> Path:
    """Write one sequence in the exact ColoRadar layout (module docstring); streams the IQ frames.

    ``iq_frames``: complex ``(chirp, tx, rx, sample)`` per radar timestamp (tx axis = physical TX; ColoRadar
    has no TX order field, so the reader assumes TX1, TX2, … order). ``gt_*``: base pose in the world.
    ``lidar_points``: float ``(N, 3|4)`` per ``lidar_t_s`` in the LiDAR frame. ``coupling``: complex
    ``(tx, rx, K)`` written to ``coupling_calib.txt`` (the frames are written as given: add its time-domain
    equivalent yourself if the data should contain it). Calibration goes to ``calib_dir`` (default
    ``<out_dir>/calib``). Returns ``out_dir``.
    """
    out = Path(out_dir)
    adc = out / ADC_DIR
    (adc / "data").mkdir(parents=True, exist_ok=True)
    radar_t_s = np.asarray(radar_t_s, dtype=np.float64)
    n = 0
    for k, iq in enumerate(iq_frames):
        iq = np.asarray(iq)
        if iq.shape != radar.iq_shape:
            raise DatasetError(f"{adc / 'data'}: frame {k}: expected complex {radar.iq_shape}, found {iq.shape}")
        encode_coloradar(iq).astype("<i2").tofile(adc / "data" / f"frame_{k + first_index}.bin")
        n += 1
    if n != radar_t_s.shape[0]:
        raise DatasetError(f"{adc}: expected one IQ frame per radar timestamp ({radar_t_s.shape[0]}), found {n}")
    (adc / "timestamps.txt").write_text(_fmt_ts(radar_t_s))
    (out / "imu").mkdir(parents=True, exist_ok=True)
    (out / "imu" / "timestamps.txt").write_text(_fmt_ts(imu.t_s))
    np.savetxt(out / "imu" / "imu_data.txt", np.concatenate([imu.acc, imu.gyro], axis=1), fmt="%.9g")
    if gt_t_s is not None:
        (out / "groundtruth").mkdir(parents=True, exist_ok=True)
        (out / "groundtruth" / "timestamps.txt").write_text(_fmt_ts(gt_t_s))
        np.savetxt(out / "groundtruth" / "groundtruth_poses.txt",
                   np.concatenate([np.asarray(gt_p), np.asarray(gt_q_xyzw)], axis=1), fmt="%.9f")
    if lidar_points is not None:
        if lidar_t_s is None:
            raise DatasetError(f"{out / 'lidar'}: lidar_points given without lidar_t_s")
        pc = out / "lidar" / "pointclouds"
        pc.mkdir(parents=True, exist_ok=True)
        m = 0
        for k, pts in enumerate(lidar_points):
            pts = np.asarray(pts, dtype=np.float32)
            if pts.ndim != 2 or pts.shape[1] not in (3, 4):
                raise DatasetError(f"{pc}: scan {k}: expected (N, 3|4) points, found {pts.shape}")
            if pts.shape[1] == 3:
                pts = np.concatenate([pts, np.zeros((pts.shape[0], 1), np.float32)], axis=1)
            pts.astype("<f4").tofile(pc / f"lidar_pointcloud_{k + first_index}.bin")
            m += 1
        (out / "lidar" / "timestamps.txt").write_text(_fmt_ts(np.asarray(lidar_t_s)[:m]))
    write_coloradar_calib(out / "calib" if calib_dir is None else calib_dir, radar=radar,
                          T_base_radar=np.eye(4) if T_base_radar is None else T_base_radar,
                          T_base_imu=np.eye(4) if T_base_imu is None else T_base_imu, T_base_lidar=T_base_lidar,
                          coupling=coupling)
    return out


def convert_sim_to_coloradar(sim_trace_dir: str | Path, out_dir: str | Path, *, first_index: int = 0,
                             skip_invalid: bool = True, with_lidar: bool = True) -> Path:
    """Export a simulated (or any roverd) trace in ColoRadar layout.

    Base frame = the IMU (body) frame, so ``T_base_imu = I`` and ``T_base_radar = T_body_radar``; ground truth
    ``T_world_base = T_world_radar · T_body_radar⁻¹`` at the frames with a pose row. Frames with valid=0 are
    skipped (ColoRadar has no valid flag). With ``with_lidar`` and ``_sim/depth`` present, a "LiDAR" scan per
    radar frame is synthesised from the depth label (one point per finite bin, radar frame = LiDAR frame),
    so :meth:`ColoradarTrace.depth` reproduces the label on its own grid.
    """
    tr = RoverdTrace(sim_trace_dir)
    if tuple(tr.radar.tx_order) != tuple(range(tr.radar.n_tx)):
        raise DatasetError(f"{tr.path}: radar tx_order {tr.radar.tx_order} cannot be expressed in ColoRadar "
                           f"(which assumes TX1, TX2, … order)")
    frames = np.flatnonzero(tr.valid) if skip_invalid else np.arange(tr.n_frames)
    T_br = tr.T_body_radar
    gt = tr.ground_truth()
    gt_t = gt_p = gt_q = None
    if gt is not None and len(gt):
        sel = np.isin(gt.frame_index, frames)
        R_wb = gt.R_world_radar[sel] @ T_br[:3, :3].T
        gt_p = gt.p_world_radar[sel] - R_wb @ T_br[:3, 3]
        gt_q = Rotation.from_matrix(R_wb).as_quat()
        gt_t = gt.t_s[sel]
    lidar_pts = lidar_t = None
    if with_lidar and tr.sim_labels(0) is not None and "depth" in tr.sim_labels(0):
        def scans():
            for i in frames:
                d = tr.sim_labels(int(i))["depth"]
                dirs, valid = bin_directions(*d.shape)
                ok = np.isfinite(d) & valid
                yield dirs[ok] * d[ok][:, None]
        lidar_pts, lidar_t = scans(), tr.radar_t_s[frames]
    return write_coloradar_sequence(
        out_dir, radar=tr.radar, iq_frames=(tr.iq(int(i)) for i in frames), radar_t_s=tr.radar_t_s[frames],
        imu=tr.imu(), gt_t_s=gt_t, gt_p=gt_p, gt_q_xyzw=gt_q, T_base_radar=T_br, T_base_imu=np.eye(4),
        T_base_lidar=T_br if lidar_pts is not None else None, lidar_points=lidar_pts, lidar_t_s=lidar_t,
        first_index=first_index)
