"""TI DCA1000EVM raw ADC captures (mmWave Studio and the DCA1000 CLI) → a :class:`Trace`.

**Files.** A capture folder holds the radar data — either mmWave Studio's post-processed file
(``adc_data.bin``, or any ``<prefix>.bin``: packets re-ordered and lost packets zero-filled by Studio's
``Packet_Reorder_Zerofill``) or the DCA1000 CLI's split raw files ``<prefix>_Raw_0.bin``,
``<prefix>_Raw_1.bin``, … (one stream cut at the CLI's max file size, *not* at frame boundaries; read as
their concatenation) — plus the chirp configuration (a mmWave SDK ``.cfg`` or Studio's ``*_LogFile.txt``;
see :mod:`unrio.radar.ticonfig`), optionally the capture log ``*_Raw_LogFile.csv``, an IMU (``imu.csv`` or a
ROS bag), ground truth (``*.tum``/``groundtruth.txt``, TUM), frame timestamps (``timestamps.txt``) and a
calibration YAML (``calibration.yaml``, what ``unrio calibrate`` writes).

**Byte layout** (complex 16-bit, little-endian int16, frame-major, then chirp in firing order — loop-major,
TX slot within the loop —; from TI's "mmWave Radar Device ADC Raw Data Capture" (SWRA581) descriptions):

* ``xwr14`` (xWR12xx / xWR14xx, 4 or 2 LVDS lanes, RX *r* on lane *r*): per chirp, sample-major; each ADC
  sample time is ``2·L`` int16 — ``I(lane 0) … I(lane L−1), Q(lane 0) … Q(lane L−1)``. With fewer RX than
  lanes the unused lanes carry zeros and are dropped.
* ``xwr16`` (xWR16xx / xWR18xx / xWR68xx / AWR2944, 2 lanes): per chirp, RX-major (all samples of RX0,
  then RX1, …); samples in pairs of four int16 — ``A(2k), A(2k+1), B(2k), B(2k+1)`` with ``A, B = I, Q``
  (``iq_order="iq"``) or ``Q, I`` (``"qi"``: SDK ``adcbufCfg`` sampleSwap = 1 and IQ1M's ``radar/iq``,
  decoded the same as :func:`unrio.radar.iq.decode_iiqq`).

**Frames** are memory-mapped (one ``np.memmap`` per file; a frame cut by a file boundary is joined from
two slices), never all loaded. A stream that is not a whole number of frames raises
:class:`~unrio.errors.DatasetError` naming the byte counts (``allow_partial=True`` drops the tail, counted).
**Lost packets**: the log's zero-filled / out-of-sequence counts plus a zero-run scan (runs of ≥
``min_zero_run`` consecutive zero int16 words; real ADC noise never has them) mark frames invalid, as
IQ1M's ``radar/valid``; samples are never shifted between frames.
**Time**: frame *i* starts at ``t0 + i·frame_period``; its timestamp is the centre of its chirp burst
(``+ chirp_loops·T_c / 2``, as the simulator's frame centre). A side file (one ``t_s`` per line, or
``index t_s``) replaces that. ``time_offset_s`` (``t_imu − t_radar`` of one instant, from the calibration
YAML) is added to the radar times so both share the IMU clock.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from unrio.datasets.rosbag import any_reader
from unrio.datasets.sync import interpolate_poses
from unrio.datasets.trace import Trace, TraceMeta, clean_imu
from unrio.errors import DatasetError, FormatError
from unrio.files import read_yaml_mapping
from unrio.radar.boards import apply_phase_flips
from unrio.radar.config import RadarConfig
from unrio.radar.ticonfig import TiRadarSetup, load_ti_config
from unrio.types import GroundTruth, ImuSamples

FAMILIES = ("xwr14", "xwr16")
_RAW_SPLIT = re.compile(r"^(?P<prefix>.*)_Raw_(?P<n>\d+)\.bin$")


# ---- layout -------------------------------------------------------------------------------------------
def frame_words(radar: RadarConfig, family: str, lanes: int | None = None) -> int:
    """int16 words per frame."""
    n_c, n_t, n_r, n_s = radar.iq_shape
    if family == "xwr14":
        return n_c * n_t * n_s * 2 * _xwr14_lanes(radar, lanes)
    if family == "xwr16":
        return n_c * n_t * n_r * n_s * 2
    raise FormatError(f"DCA1000 family: expected one of {FAMILIES}, found {family!r}")


def _xwr14_lanes(radar: RadarConfig, lanes: int | None) -> int:
    n_r = radar.n_rx
    lanes = 4 if lanes is None else int(lanes)
    if lanes not in (2, 4) or lanes < n_r:
        raise FormatError(f"DCA1000 xwr14 layout: field 'lanes': expected 2 or 4 lanes with ≥ {n_r} (RX count), "
                          f"found {lanes}")
    return lanes


def decode_frame(words: np.ndarray, radar: RadarConfig, family: str, iq_order: str = "iq",
                 lanes: int | None = None, what: str = "frame") -> np.ndarray:
    """One frame of int16 ``words`` → complex64 ``(chirp, tx, rx, sample)`` (layouts: module docstring); the
    chirps of a loop are stored in firing order ``radar.tx_order`` and land on their physical TX index."""
    n_c, n_t, n_r, n_s = radar.iq_shape
    if iq_order not in ("iq", "qi"):
        raise FormatError(f"{what}: field 'iq_order': expected 'iq' or 'qi', found {iq_order!r}")
    x = np.asarray(words)
    if family == "xwr14":
        lanes = _xwr14_lanes(radar, lanes)
        n_expected = n_c * n_t * n_s * 2 * lanes
    elif family == "xwr16":
        if n_s % 2:
            raise FormatError(f"{what}: xwr16 layout needs an even number of samples per chirp, found {n_s}")
        n_expected = n_c * n_t * n_r * n_s * 2
    else:
        raise FormatError(f"{what}: field 'family': expected one of {FAMILIES}, found {family!r}")
    if x.size != n_expected:
        raise FormatError(f"{what}: expected {n_expected} int16 words ({2 * n_expected} bytes), found {x.size}")
    iq = np.empty((n_c, n_t, n_r, n_s), dtype=np.complex64)
    if family == "xwr14":
        v = x.reshape(n_c, n_t, n_s, 2, lanes)[..., :n_r]  # (..., sample, [A, B], lane)
        a, b = v[..., 0, :], v[..., 1, :]
        re_, im_ = (a, b) if iq_order == "iq" else (b, a)
        iq.real = re_.transpose(0, 1, 3, 2)
        iq.imag = im_.transpose(0, 1, 3, 2)
    else:
        v = x.reshape(n_c, n_t, n_r, n_s // 2, 2, 2)  # (..., pair, [A, B], [2k, 2k+1])
        iv = iq.reshape(n_c, n_t, n_r, n_s // 2, 2)
        a, b = v[..., 0, :], v[..., 1, :]
        iv.real, iv.imag = (a, b) if iq_order == "iq" else (b, a)
    order = list(radar.tx_order)
    if order != list(range(n_t)):  # chirps are stored in firing (slot) order; the tx axis is the physical TX
        out = np.empty_like(iq)
        out[:, order] = iq
        iq = out
    return iq


def encode_frame(iq: np.ndarray, family: str, iq_order: str = "iq", lanes: int | None = None,
                 tx_order: tuple[int, ...] | None = None) -> np.ndarray:
    """complex ``(chirp, tx, rx, sample)`` (tx = physical TX) → int16 words of one frame in firing order
    ``tx_order`` (rounded, clipped): the inverse of :func:`decode_frame`, for writing captures from the
    simulator."""
    iq = np.asarray(iq)
    if tx_order is not None:
        iq = iq[:, list(tx_order)]
    n_c, n_t, n_r, n_s = iq.shape
    re_ = np.clip(np.rint(iq.real), -32768, 32767).astype("<i2")
    im_ = np.clip(np.rint(iq.imag), -32768, 32767).astype("<i2")
    a, b = (re_, im_) if iq_order == "iq" else (im_, re_)
    if family == "xwr14":
        lanes = 4 if lanes is None else lanes
        out = np.zeros((n_c, n_t, n_s, 2, lanes), dtype="<i2")
        out[..., 0, :n_r] = a.transpose(0, 1, 3, 2)
        out[..., 1, :n_r] = b.transpose(0, 1, 3, 2)
        return out.reshape(-1)
    if family == "xwr16":
        if n_s % 2:
            raise FormatError(f"encode_frame: xwr16 needs an even sample count, found {n_s}")
        out = np.empty((n_c, n_t, n_r, n_s // 2, 2, 2), dtype="<i2")
        out[..., 0, :] = a.reshape(n_c, n_t, n_r, n_s // 2, 2)
        out[..., 1, :] = b.reshape(n_c, n_t, n_r, n_s // 2, 2)
        return out.reshape(-1)
    raise FormatError(f"encode_frame: field 'family': expected one of {FAMILIES}, found {family!r}")


# ---- capture files ------------------------------------------------------------------------------------
def find_capture_bins(folder: Path) -> list[Path]:
    """The capture's data files: Studio's post-processed ``*.bin`` if there is exactly one, else the CLI's
    ``<prefix>_Raw_<n>.bin`` split files in ``n`` order."""
    bins = sorted(p for p in folder.glob("*.bin") if p.is_file())
    raw = [(m.group("prefix"), int(m.group("n")), p) for p in bins if (m := _RAW_SPLIT.match(p.name))]
    post = [p for p in bins if not _RAW_SPLIT.match(p.name)]
    if len(post) == 1:
        return post
    if len(post) > 1:
        raise DatasetError(f"{folder}: expected one capture .bin, found {[p.name for p in post]}; pass bins=[...]")
    prefixes = sorted({r[0] for r in raw})
    if len(prefixes) > 1:
        raise DatasetError(f"{folder}: expected one *_Raw_<n>.bin series, found prefixes {prefixes}; pass bins=[...]")
    if not raw:
        raise DatasetError(f"{folder}: no DCA1000 capture found (expected adc_data.bin or <prefix>_Raw_0.bin, …)")
    files = [p for _, _, p in sorted(raw, key=lambda r: r[1])]
    ns = sorted(r[1] for r in raw)
    if ns != list(range(len(ns))):
        raise DatasetError(f"{folder}: split files are not numbered 0..{len(ns) - 1}: found {ns} (a file is missing)")
    return files


def read_raw_log(path: str | Path) -> dict:
    """Parse a DCA1000 ``*_Raw_LogFile.csv`` → ``{lanes, zero_filled_packets, zero_filled_bytes,
    out_of_sequence, out_of_sequence_from, out_of_sequence_to, received_packets, first_packet_id,
    last_packet_id}`` (missing keys absent)."""
    path = Path(path)
    text = path.read_text(errors="replace")
    out: dict = {}
    pats = {"zero_filled_packets": r"zero filled packets\s*-\s*(\d+)", "zero_filled_bytes": r"zero filled bytes\s*-\s*(\d+)",
            "out_of_sequence": r"Out of sequence count\s*-\s*(\d+)", "received_packets": r"received packets\s*-\s*(\d+)",
            "first_packet_id": r"First Packet ID\s*-\s*(\d+)", "last_packet_id": r"Last Packet ID\s*-\s*(\d+)",
            "lanes": r"LVDS lane mode\s*:\s*(\d+)"}
    for k, p in pats.items():
        m = re.search(p, text, re.I)
        if m:
            out[k] = int(m.group(1))
    m = re.search(r"Out of sequence seen from\s*(\d+)\s*to\s*(\d+)", text, re.I)
    if m:
        out["out_of_sequence_from"], out["out_of_sequence_to"] = int(m.group(1)), int(m.group(2))
    return out


def _zero_extent(arr: np.ndarray, c: int, step: int = 4096) -> tuple[int, int]:
    """``[start, end)`` of the run of zeros in ``arr`` that contains index ``c`` (``arr[c] == 0``)."""
    n = arr.shape[0]
    i = c
    start = 0
    while i > 0:
        w = np.asarray(arr[max(0, i - step): i])
        nz = np.flatnonzero(w)
        if nz.size:
            start = i - w.shape[0] + int(nz[-1]) + 1
            break
        i -= w.shape[0]
    i = c
    end = n
    while i < n:
        w = np.asarray(arr[i: i + step])
        nz = np.flatnonzero(w)
        if nz.size:
            end = i + int(nz[0])
            break
        i += w.shape[0]
    return start, end


def zero_runs(stream: list[np.ndarray], min_run: int) -> list[tuple[int, int]]:
    """``[(start, end), …]`` word ranges of runs of ≥ ``min_run`` consecutive zeros across the concatenation
    of ``stream``.

    A run of length ≥ m contains a multiple of m, so only every m-th word is tested, and each hit is grown to
    its run's extent; runs touching an array's end are joined with the next array's leading zeros.
    """
    m = max(1, int(min_run))
    runs: list[tuple[int, int]] = []
    open_start: int | None = None  # a zero run reaching the end of the previous array (global start)
    pos = 0
    for arr in stream:
        n = arr.shape[0]
        if n == 0:
            continue
        if open_start is not None and arr[0] != 0:  # the previous array's trailing run ended at the boundary
            if pos - open_start >= m:
                runs.append((open_start, pos))
            open_start = None
        found: list[tuple[int, int]] = []
        if arr[0] == 0:
            found.append(_zero_extent(arr, 0))
        last_end = found[-1][1] if found else 0
        for c in (np.flatnonzero(np.asarray(arr[::m]) == 0) * m).tolist():
            if c < last_end:
                continue
            found.append(_zero_extent(arr, c))
            last_end = found[-1][1]
        if arr[n - 1] == 0 and (not found or found[-1][1] < n):
            found.append(_zero_extent(arr, n - 1))
        for a, b in found:
            ga = pos + a
            if a == 0 and open_start is not None:
                ga, open_start = open_start, None
            if b == n:
                open_start = ga
            elif pos + b - ga >= m:
                runs.append((ga, pos + b))
        pos += n
    if open_start is not None and pos - open_start >= m:
        runs.append((open_start, pos))
    return runs


# ---- side files ---------------------------------------------------------------------------------------
def read_imu_csv(path: str | Path) -> tuple[ImuSamples, dict[str, int]]:
    """IMU CSV: columns ``t, ax, ay, az, gx, gy, gz`` (s, m/s², rad/s; IMU frame); an optional header row
    and ``#`` comments; comma, semicolon or whitespace separated."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: IMU CSV not found (expected columns t, ax, ay, az, gx, gy, gz)")
    rows = []
    for lineno, raw in enumerate(path.read_text(errors="replace").splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [p for p in re.split(r"[,;\s]+", line) if p]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            if not rows:  # header
                continue
            raise DatasetError(f"{path}:{lineno}: field 't, ax, ay, az, gx, gy, gz': expected numbers, found {raw!r}") \
                from None
        if len(vals) < 7:
            raise DatasetError(f"{path}:{lineno}: expected 7 columns (t, ax, ay, az, gx, gy, gz), found {len(vals)}")
        rows.append(vals[:7])
    if not rows:
        raise DatasetError(f"{path}: no IMU rows (expected columns t, ax, ay, az, gx, gy, gz)")
    a = np.asarray(rows, dtype=np.float64)
    return clean_imu(a[:, 0], a[:, 1:4], a[:, 4:7])


def read_imu_bag(path: str | Path, topic: str | None = None) -> tuple[ImuSamples, dict[str, int]]:
    """``sensor_msgs/Imu`` from a ROS1/ROS2 bag (header stamps; the only Imu topic unless ``topic``)."""
    AnyReader = any_reader()
    path = Path(path)
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:  # rosbags raises several unrelated types
        raise DatasetError(f"{path}: cannot open as a ROS bag ({type(exc).__name__}: {exc})") from exc
    try:
        cands = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/Imu" and (topic in (None, c.topic))]
        if len({c.topic for c in cands}) != 1:
            raise DatasetError(f"{path}: field 'imu topic': expected one sensor_msgs/Imu topic, found "
                               f"{sorted({c.topic for c in cands})}")
        rows = []
        for conn, _t, raw in reader.messages(connections=cands):
            m = reader.deserialize(raw, conn.msgtype)
            st = m.header.stamp
            rows.append((st.sec + 1e-9 * getattr(st, "nanosec", getattr(st, "nsec", 0)),
                         m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z,
                         m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z))
    finally:
        reader.close()
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 7)
    o = np.argsort(a[:, 0], kind="stable")
    return clean_imu(a[o, 0], a[o, 1:4], a[o, 4:7])


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """TUM trajectory ``t x y z qx qy qz qw`` → ``(t (N,), p (N, 3), R (N, 3, 3))``."""
    path = Path(path)
    try:
        a = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: expected a TUM trajectory (t x y z qx qy qz qw per line): {exc}") from exc
    if a.shape[1] < 8:
        raise DatasetError(f"{path}: expected 8 columns (t x y z qx qy qz qw), found {a.shape[1]}")
    o = np.argsort(a[:, 0], kind="stable")
    a = a[o]
    keep = np.concatenate([[True], np.diff(a[:, 0]) > 0])
    a = a[keep]
    return a[:, 0], a[:, 1:4], Rotation.from_quat(a[:, 4:8]).as_matrix()


def read_timestamps(path: str | Path, n_frames: int) -> np.ndarray:
    """Frame timestamp side file: one ``t_s`` per line, or ``index t_s`` (CSV or whitespace)."""
    path = Path(path)
    rows = []
    for lineno, raw in enumerate(path.read_text(errors="replace").splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            rows.append([float(p) for p in re.split(r"[,;\s]+", line) if p])
        except ValueError:
            if not rows:
                continue
            raise DatasetError(f"{path}:{lineno}: field 't_s': expected a number, found {raw!r}") from None
    if not rows:
        raise DatasetError(f"{path}: no timestamps")
    width = {len(r) for r in rows}
    if len(width) != 1:
        raise DatasetError(f"{path}: expected the same number of columns on every line, found {sorted(width)}")
    a = np.asarray(rows)
    if a.shape[1] == 1:
        t = a[:, 0]
    else:
        idx = a[:, 0].astype(np.int64)
        if (idx < 0).any() or (idx >= n_frames).any():
            raise DatasetError(f"{path}: field 'index': expected frame indices in 0..{n_frames - 1}, found "
                               f"{int(idx.min())}..{int(idx.max())}")
        t = np.full(n_frames, np.nan)
        t[idx] = a[:, 1]
        return t
    if t.shape[0] != n_frames:
        raise DatasetError(f"{path}: expected {n_frames} timestamps (one per frame), found {t.shape[0]}")
    return t


# ---- calibration YAML ---------------------------------------------------------------------------------
def read_calibration(path: str | Path) -> dict:
    """A calibration YAML → ``{T_body_radar (4×4) | None, time_offset_s (float, default 0), raw}``.

    Keys: ``T_body_radar`` (4×4 nested list, unrio's radar frame), else RIO-style ``l_b_r_{x,y,z}`` /
    ``q_b_r_{x,y,z,w}`` (in the radar frame of the points, as ``unrio calibrate`` writes them for non-bag
    traces; ``radar_frame: reve`` marks the RIO/REVE frame, rotated back by R_z(+90°) as the bag reader does);
    ``time_offset_s`` = ``t_imu − t_radar`` of one instant.
    """
    path = Path(path)
    d = read_yaml_mapping(path, error=DatasetError, what="calibration YAML")
    T = None
    if "T_body_radar" in d:
        T = np.asarray(d["T_body_radar"], dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise DatasetError(f"{path}: field 'T_body_radar': expected a finite 4×4 matrix, found shape {T.shape}")
    elif all(k in d for k in ("q_b_r_x", "q_b_r_y", "q_b_r_z", "q_b_r_w")):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([float(d[k]) for k in ("q_b_r_x", "q_b_r_y", "q_b_r_z", "q_b_r_w")]).as_matrix()
        T[:3, 3] = [float(d.get(k, 0.0)) for k in ("l_b_r_x", "l_b_r_y", "l_b_r_z")]
        if d.get("radar_frame") == "reve":  # RIO/REVE radar frame: −90° yaw from the points' frame
            T[:3, :3] = T[:3, :3] @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    try:
        off = float(d.get("time_offset_s", 0.0))
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: field 'time_offset_s': expected a number, found {d.get('time_offset_s')!r}") \
            from exc
    return {"T_body_radar": T, "time_offset_s": off, "raw": d}


# ---- the trace ----------------------------------------------------------------------------------------
def _first(folder: Path, patterns: tuple[str, ...]) -> Path | None:
    for pat in patterns:
        hits = sorted(folder.glob(pat))
        if hits:
            return hits[0]
    return None


def looks_like_capture(path: str | Path) -> bool:
    """True for a folder with a DCA1000 ``.bin`` and a TI config (``*.cfg`` or ``*_LogFile.txt``)."""
    p = Path(path)
    if not p.is_dir() or not any(p.glob("*.bin")):
        return False
    return any(p.glob("*.cfg")) or any(q for q in p.glob("*LogFile.txt"))


class Dca1000Trace(Trace):
    """A DCA1000 capture folder (module docstring) as a :class:`Trace`.

    Arguments (each optional; found in the folder by name when not given): ``config`` (``.cfg`` or
    ``*_LogFile.txt``), ``board`` (antenna layout + family, :mod:`unrio.radar.boards`), ``family``
    (``xwr14``/``xwr16``, default from board/chip), ``iq_order``/``lanes`` (default from the config),
    ``imu`` (CSV or bag), ``groundtruth`` (TUM; ``gt_frame`` ``"body"``: poses of the IMU/body frame,
    converted with ``T_body_radar``; ``"radar"``), ``timestamps`` (side file), ``calib`` (YAML:
    ``T_body_radar``, ``time_offset_s``), ``t0_s`` (start of frame 0 on the IMU clock; default 0, or the
    first IMU sample when the IMU does not cover 0 — run ``unrio calibrate`` for the residual offset).
    """

    def __init__(self, path: str | Path, *, config: str | Path | None = None, board: str | None = None,
                 family: str | None = None, iq_order: str | None = None, lanes: int | None = None,
                 imu: str | Path | None = None, imu_topic: str | None = None, groundtruth: str | Path | None = None,
                 gt_frame: str = "body", timestamps: str | Path | None = None, calib: str | Path | None = None,
                 calib_yaml: str | Path | None = None, t0_s: float | None = None,
                 T_body_radar: np.ndarray | None = None, bins: list[str | Path] | None = None,
                 allow_partial: bool = False, min_zero_run: int = 128, packet_bytes: int = 1456):
        p = Path(path)
        folder = p if p.is_dir() else p.parent
        self.path = folder
        if not folder.is_dir():
            raise DatasetError(f"{folder}: DCA1000 capture folder not found")
        cfg_path = Path(config) if config else _first(folder, ("*_LogFile.txt", "*.cfg", "*.lua"))
        if cfg_path is None:
            raise DatasetError(f"{folder}: no TI config found (expected a mmWave SDK *.cfg or a mmWave Studio "
                               f"*_LogFile.txt); pass config=")
        self.setup: TiRadarSetup = load_ti_config(cfg_path, board)
        self.radar = self.setup.radar
        self.family = family or self.setup.family
        if self.family not in FAMILIES:
            raise DatasetError(f"{folder}: field 'family': cannot tell the DCA1000 layout from {cfg_path.name} "
                               f"(chip {self.setup.chip!r}); pass board= or family= ({FAMILIES})")
        self.iq_order = iq_order or self.setup.iq_order
        log_path = _first(folder, ("*_Raw_LogFile.csv",))
        self.raw_log = read_raw_log(log_path) if log_path else {}
        self.lanes = lanes or self.setup.lanes or self.raw_log.get("lanes")
        if self.family == "xwr14":
            self.lanes = _xwr14_lanes(self.radar, self.lanes)
        self._phase = self.setup.phase

        files = [Path(b) for b in bins] if bins else (find_capture_bins(folder) if p.is_dir() else [p])
        self.bin_files = files
        self._maps = [np.memmap(f, dtype="<i2", mode="r") if f.stat().st_size >= 2 else np.zeros(0, "<i2")
                      for f in files]
        sizes = [f.stat().st_size for f in files]
        total = int(sum(sizes))
        self._fw = frame_words(self.radar, self.family, self.lanes)
        fb = 2 * self._fw
        n_c, n_t, n_r, n_s = self.radar.iq_shape
        if any(s % 2 for s in sizes[:-1]) or total % fb:
            msg = (f"{folder}: capture is {total} bytes ({' + '.join(map(str, sizes))} in {len(files)} file(s)), not a "
                   f"whole number of {fb}-byte frames ({n_c} loops × {n_t} TX × {n_r} RX × {n_s} samples × 4 B"
                   f"{' × lanes ' + str(self.lanes) + '/' + str(n_r) if self.family == 'xwr14' and self.lanes != n_r else ''}"
                   f" from {cfg_path.name}): {total // fb} frames + {total % fb} bytes")
            if not allow_partial or any(s % 2 for s in sizes[:-1]):
                raise DatasetError(msg + "; check the config or pass allow_partial=True to drop the tail")
            self._count_skipped("partial_last_frame", 1, folder)
        n = total // fb
        if n == 0:
            raise DatasetError(f"{folder}: capture holds no whole frame ({total} bytes < {fb} bytes per frame)")
        self._n = n
        self._offsets = np.cumsum([0] + [m.shape[0] for m in self._maps])
        self._min_zero_run = int(min_zero_run)
        self._packet_bytes = int(packet_bytes)
        self._valid: np.ndarray | None = None

        # calibration, time base
        cal_path = calib or calib_yaml or _first(folder, ("calibration.yaml", "calib.yaml"))
        cal = read_calibration(cal_path) if cal_path else {"T_body_radar": None, "time_offset_s": 0.0}
        self.time_offset_s = float(cal["time_offset_s"])
        if T_body_radar is not None:
            self.T_body_radar, src = np.asarray(T_body_radar, dtype=np.float64), "argument"
        elif cal["T_body_radar"] is not None:
            self.T_body_radar, src = cal["T_body_radar"], str(cal_path)
        else:
            self.T_body_radar, src = np.eye(4), "identity (no calibration given)"
        self.T_radar_lidar = None

        imu_path = Path(imu) if imu else _first(folder, ("imu.csv", "*imu*.csv", "*.bag"))
        if imu_path is not None:
            self._imu, counts = (read_imu_bag(imu_path, imu_topic) if imu_path.suffix in (".bag", ".db3", ".mcap")
                                 or imu_path.is_dir() else read_imu_csv(imu_path))
            for k, v in counts.items():
                self._count_skipped(k, v, imu_path)
        else:
            self._imu = ImuSamples(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
        burst = 0.5 * self.radar.chirp_loops * self.radar.chirp_period_s
        ts_path = Path(timestamps) if timestamps else _first(folder, ("timestamps.txt", "frame_timestamps.txt"))
        clock = "frame period"
        if ts_path is not None:
            t = read_timestamps(ts_path, n)
            clock = f"side file {ts_path.name}"
        else:
            if t0_s is None:
                t0_s = 0.0
                if len(self._imu) and not (self._imu.t_s[0] <= burst <= self._imu.t_s[-1]):
                    t0_s = float(self._imu.t_s[0])
                    clock = "frame period from the first IMU sample (no timestamps given: run unrio calibrate)"
            t = float(t0_s) + np.arange(n) * self.radar.frame_period_s + burst
        self._t = np.asarray(t, dtype=np.float64) + self.time_offset_s
        self._gt = None
        gt_path = Path(groundtruth) if groundtruth else _first(folder, ("*.tum", "groundtruth.txt", "gt_tum.txt"))
        self.T_body_radar = np.asarray(self.T_body_radar, dtype=np.float64)
        if gt_path is not None:
            self._gt = self._make_gt(gt_path, gt_frame)
        self.meta = TraceMeta(kind="dca1000", name=folder.name, extra={
            "config": str(cfg_path), "config_kind": self.setup.kind, "chip": self.setup.chip,
            "board": self.setup.board.name if self.setup.board else None, "family": self.family,
            "iq_order": self.iq_order, "lanes": self.lanes, "bins": [f.name for f in files], "n_frames": n,
            "frames_in_config": self.setup.n_frames, "clock": clock, "time_offset_s": self.time_offset_s,
            "extrinsic_source": src, "imu": str(imu_path) if imu_path else None,
            "groundtruth": str(gt_path) if gt_path else None, "raw_log": self.raw_log,
            "config_notes": list(self.setup.notes)})

    # -- frames --
    def _words(self, i: int) -> np.ndarray:
        a, b = i * self._fw, (i + 1) * self._fw
        k = int(np.searchsorted(self._offsets, a, side="right") - 1)
        o = self._offsets
        if b <= o[k + 1]:
            return self._maps[k][a - o[k]: b - o[k]]
        parts, pos = [], a
        while pos < b:  # a frame cut by a split-file boundary
            k = int(np.searchsorted(o, pos, side="right") - 1)
            end = min(b, int(o[k + 1]))
            parts.append(np.asarray(self._maps[k][pos - o[k]: end - o[k]]))
            pos = end
        return np.concatenate(parts)

    def raw_words(self, i: int) -> np.ndarray:
        """The int16 words of frame ``i`` as stored (a memmap view when the frame lies in one file)."""
        if not 0 <= i < self._n:
            raise DatasetError(f"{self.path}: frame {i} out of range ({self._n} frames)")
        return self._words(i)

    def iq(self, i: int) -> np.ndarray:
        iq = decode_frame(self.raw_words(i), self.radar, self.family, self.iq_order, self.lanes,
                          what=f"{self.path}: frame {i}")
        return apply_phase_flips(iq, self._phase)

    @property
    def radar_t_s(self) -> np.ndarray:
        return self._t

    @property
    def n_frames(self) -> int:
        return self._n

    @property
    def valid(self) -> np.ndarray:
        """False for frames touched by a zero run (lost packets) or the log's out-of-sequence packet range.
        Computed on first use by one chunked pass over the capture."""
        if self._valid is None:
            v = np.ones(self._n, dtype=bool)
            runs = zero_runs(self._maps, self._min_zero_run)
            for a, b in runs:
                v[a // self._fw: min(self._n, (b - 1) // self._fw + 1)] = False
            lg = self.raw_log
            if lg.get("out_of_sequence", 0) and "out_of_sequence_from" in lg:
                first = lg.get("first_packet_id", 0)
                a = (lg["out_of_sequence_from"] - first) * self._packet_bytes // 2
                b = (lg["out_of_sequence_to"] - first + 1) * self._packet_bytes // 2
                v[max(0, a // self._fw): min(self._n, (b - 1) // self._fw + 1)] = False
            self.meta.extra["zero_runs"] = len(runs)
            self.meta.extra["n_invalid"] = int((~v).sum())
            if lg.get("zero_filled_packets", 0) and not runs:
                self.meta.extra["warning"] = (f"log reports {lg['zero_filled_packets']} zero-filled packets but no zero "
                                              f"run ≥ {self._min_zero_run} words was found")
            self._valid = v
        return self._valid

    # -- IMU, ground truth --
    def imu(self) -> ImuSamples:
        return self._imu

    def _make_gt(self, path: Path, frame: str) -> GroundTruth:
        t, p, R = read_tum(path)
        if frame not in ("body", "radar"):
            raise DatasetError(f"{path}: field 'gt_frame': expected 'body' or 'radar', found {frame!r}")
        if frame == "body":
            Tbr = self.T_body_radar
            p = p + np.einsum("nij,j->ni", R, Tbr[:3, 3])
            R = R @ Tbr[:3, :3]
        if t.shape[0] < 2:
            raise DatasetError(f"{path}: expected ≥ 2 poses, found {t.shape[0]}")
        v_world = np.gradient(p, t, axis=0)
        vals, inside = interpolate_poses(t, p, R, self._t, v_world=v_world)
        idx = np.flatnonzero(inside)
        Rq = vals["R_world_radar"][idx]
        v_radar = np.einsum("nji,nj->ni", Rq, vals["v_world"][idx])
        return GroundTruth(t_s=self._t[idx], frame_index=idx, p_world_radar=vals["p_world_radar"][idx],
                           R_world_radar=Rq, v_radar=v_radar, w_radar=np.full((idx.size, 3), np.nan))

    def ground_truth(self) -> GroundTruth | None:
        return self._gt


def sdk_cfg_text(radar: RadarConfig, iq_order: str = "qi", tx_enabled: tuple[int, ...] | None = None) -> str:
    """A mmWave SDK ``.cfg`` (frame mode, TDM) that :func:`unrio.radar.ticonfig.parse_sdk_cfg` reads back to
    ``radar``'s waveform; ``tx_enabled``: the device TX of each antenna-array TX (default 0..n_tx−1)."""
    tx_en = tuple(range(radar.n_tx)) if tx_enabled is None else tuple(tx_enabled)
    tx_mask = sum(1 << t for t in tx_en)
    lines = ["% written by unrio (datasets.dca1000.sdk_cfg_text)", "sensorStop", "flushCfg", "dfeDataOutputMode 1",
             f"channelCfg {(1 << radar.n_rx) - 1} {tx_mask} 0", "adcCfg 2 1",
             f"adcbufCfg -1 0 {1 if iq_order == 'qi' else 0} 1 1",
             f"profileCfg 0 {radar.start_frequency_hz / 1e9:.9g} {radar.idle_time_s * 1e6:.9g} "
             f"{radar.adc_start_time_s * 1e6:.9g} {radar.ramp_end_time_s * 1e6:.9g} 0 0 "
             f"{radar.frequency_slope_hz_per_s / 1e12:.9g} 1 {radar.samples_per_chirp} "
             f"{radar.adc_sample_rate_hz / 1e3:.9g} 0 0 30"]
    for s_, a in enumerate(radar.tx_order):
        lines.append(f"chirpCfg {s_} {s_} 0 0 0 0 0 {1 << tx_en[a]}")
    lines += [f"frameCfg 0 {radar.n_tx - 1} {radar.chirp_loops} 0 {radar.frame_period_s * 1e3:.9g} 1 0", "lowPower 0 0",
              "sensorStart"]
    return "\n".join(lines) + "\n"


def export_capture(trace: Trace, out_dir: str | Path, *, family: str = "xwr16", iq_order: str = "qi",
                   max_frames: int | None = None) -> Path:
    """Write ``trace`` as a DCA1000 capture folder the way a user's recording looks: ``radar.cfg`` (SDK),
    ``adc_data.bin`` (``family`` layout), ``timestamps.txt`` (the trace's radar times), ``imu.csv``,
    ``groundtruth.tum`` (body poses, when the trace has ground truth) and ``calibration.yaml``
    (``T_body_radar``). For examples and tests: simulated traces become "your own radar" recordings."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    radar = trace.radar
    if radar is None:
        raise DatasetError(f"{trace.path}: export_capture needs raw IQ (this trace has point clouds only)")
    n = trace.n_frames if max_frames is None else min(trace.n_frames, int(max_frames))
    (out / "radar.cfg").write_text(sdk_cfg_text(radar, iq_order))
    with (out / "adc_data.bin").open("wb") as f:
        for i in range(n):
            f.write(encode_frame(trace.iq(i), family, iq_order, tx_order=radar.tx_order).tobytes())
    np.savetxt(out / "timestamps.txt", np.asarray(trace.radar_t_s[:n]), fmt="%.9f")
    write_imu_csv(out / "imu.csv", trace.imu())
    T = np.asarray(trace.T_body_radar, dtype=float)
    gt = trace.ground_truth()
    if gt is not None and len(gt):
        R_wb = gt.R_world_radar @ T[:3, :3].T
        p_wb = gt.p_world_radar - np.einsum("nij,j->ni", R_wb, T[:3, 3])
        q = Rotation.from_matrix(R_wb).as_quat()
        np.savetxt(out / "groundtruth.tum", np.column_stack([gt.t_s, p_wb, q]), fmt="%.9f",
                   header="t x y z qx qy qz qw (body = IMU frame, world)")
    (out / "calibration.yaml").write_text(yaml.safe_dump({"T_body_radar": T.tolist(), "time_offset_s": 0.0}))
    return out


def write_imu_csv(path: str | Path, imu: ImuSamples) -> Path:
    """Write ``t, ax, ay, az, gx, gy, gz`` with a header (the layout :func:`read_imu_csv` reads)."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "ax", "ay", "az", "gx", "gy", "gz"])
        for k in range(len(imu)):
            w.writerow([f"{imu.t_s[k]:.9f}", *(f"{x:.7g}" for x in imu.acc[k]), *(f"{x:.7g}" for x in imu.gyro[k])])
    return path
