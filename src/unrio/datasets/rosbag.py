"""ROS1 / ROS2 bags with radar point clouds (TI ``ti_mmwave_rospkg`` style) + ``sensor_msgs/Imu``.

Read with the pure-Python ``rosbags`` library (``rosbags.highlevel.AnyReader``; no ROS install). The result is
a point-cloud trace: ``radar is None``, :meth:`RosbagTrace.points` gives :class:`RadarPoints` per scan.

* Point fields: ``x, y, z`` (m, radar frame); Doppler from ``velocity`` / ``doppler`` (m/s, multiplied by
  ``doppler_sign``; TI's driver reports positive = receding, which is unrio's convention); SNR from ``snr``
  / ``intensity`` (zeros if absent). Any PointCloud2 datatype/offset/endianness/row padding is handled.
* Clock: message *header* stamps (the sensor clock). A scan whose header stamp is 0 takes the stamp of its
  trigger (``std_msgs/Header`` on ``trigger_topic``): the latest trigger received before the scan, each
  trigger used once (the trigger marks the scan start). If neither is available both radar and IMU fall back
  to bag receive times, so they always share one clock (``meta.extra['clock']``).
* Calibration YAML (as in christopherdoer/rio's ``calib_*.yaml``): ``topic_imu``, ``topic_radar_scan``,
  ``topic_radar_trigger``, ``l_b_r_{x,y,z}`` (radar position in the body/IMU frame, m), ``q_b_r_{x,y,z,w}``
  (rotation radar → body), ``radar_frame_ms``, ``radar_rate``.

All scans are held in memory (point-cloud bags are small: ~40 points per scan).
"""

from __future__ import annotations

import io
import mmap
import struct
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from unrio.datasets.trace import Trace, TraceMeta, clean_imu, increasing_keep
from unrio.errors import DatasetError
from unrio.files import read_yaml_mapping
from unrio.types import ImuSamples, RadarPoints

#: sensor_msgs/PointField datatype codes → numpy base type
_PF_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_DOPPLER_FIELDS = ("velocity", "doppler", "v_doppler_mps", "radial_velocity")
_SNR_FIELDS = ("snr", "intensity", "rcs", "power")


_R_Z90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  #: R_z(+90°)


def read_calib_yaml(path: str | Path) -> dict:
    """Parse a RIO-style calibration YAML → ``{topics…, T_body_radar (4×4), radar_frame_ms, radar_rate}``."""
    path = Path(path)
    d = read_yaml_mapping(path, error=DatasetError,
                          what="calibration YAML (topic_imu, topic_radar_scan, l_b_r_x…, q_b_r_x…)")
    out: dict = {k: d.get(k) for k in ("topic_imu", "topic_radar_scan", "topic_radar_trigger")}
    T = np.eye(4)
    lk, qk = ["l_b_r_x", "l_b_r_y", "l_b_r_z"], ["q_b_r_x", "q_b_r_y", "q_b_r_z", "q_b_r_w"]
    if any(k in d for k in lk + qk):
        try:
            T[:3, 3] = [float(d[k]) for k in lk]
            q = np.array([float(d[k]) for k in qk])
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{path}: expected all of {lk + qk} as numbers ({exc})") from exc
        if not (np.isfinite(q).all() and np.isfinite(T[:3, 3]).all()) or np.linalg.norm(q) < 1e-6:
            raise DatasetError(f"{path}: fields {', '.join(qk)}: expected a finite non-zero quaternion (and finite "
                               f"{', '.join(lk)}), found q = {q.tolist()}, l = {T[:3, 3].tolist()}")
        T[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
        out["T_body_radar"] = T
    out["radar_frame_ms"] = d.get("radar_frame_ms")
    out["radar_rate"] = d.get("radar_rate")
    return out


def _is_ros1_file(path: Path) -> bool:
    if not path.is_file():
        return False
    with open(path, "rb") as f:
        return f.read(13) == b"#ROSBAG V2.0\n"


def _ros1_record(f, where: str) -> tuple[dict[str, bytes], bytes] | None:
    """One ROS1 record ``(header fields, data)`` from a file object; None at a clean end of file.
    Raises :class:`EOFError` when the record is cut off, :class:`ValueError` when it is garbage."""
    raw = f.read(4)
    if not raw:
        return None
    if len(raw) < 4:
        raise EOFError(where)
    (hlen,) = struct.unpack("<I", raw)
    hdr = f.read(hlen)
    if len(hdr) < hlen:
        raise EOFError(where)
    fields: dict[str, bytes] = {}
    pos = 0
    while pos < hlen:
        (n,) = struct.unpack_from("<I", hdr, pos)
        pos += 4
        name, sep, value = hdr[pos:pos + n].partition(b"=")
        if not sep or pos + n > hlen:
            raise ValueError(f"{where}: malformed record header")
        fields[name.decode("ascii", "replace")] = value
        pos += n
    raw = f.read(4)
    if len(raw) < 4:
        raise EOFError(where)
    (dlen,) = struct.unpack("<I", raw)
    data = f.read(dlen)
    if len(data) < dlen:
        raise EOFError(where)
    return fields, data


def scan_ros1(path: Path, types: tuple[str, ...], topics: set[str] = frozenset()):
    """Read a ROS1 (v2.0) bag record by record, ignoring its index — what ``rosbag reindex`` would recover.

    Keeps messages of connections whose type is in ``types`` (normalised ``pkg/msg/Name``) or whose topic is
    in ``topics``. A chunk that fails to decompress or parse is skipped and counted, an undecodable message
    too; after a damaged record header reading resumes at the next chunk that parses; it stops at a record cut
    off by the end of the file. Returns ``({topic: msgtype}, [(topic, t_bag_ns, message)], stats)`` with
    ``stats = {chunks, bad_chunks, bad_messages, messages, tail_bytes, skipped_bytes}``.
    """
    from rosbags.rosbag1.reader import decompressors
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    conns: dict[int, tuple[str, str]] = {}
    out: list[tuple[str, int, object]] = []
    stats = {"chunks": 0, "bad_chunks": 0, "bad_messages": 0, "messages": 0, "tail_bytes": 0, "skipped_bytes": 0}
    size = path.stat().st_size

    def connection(fields: dict[str, bytes], data: bytes) -> None:
        cid = struct.unpack("<I", fields["conn"])[0]
        topic = fields["topic"].decode()
        inner: dict[str, bytes] = {}
        pos = 0
        while pos + 4 <= len(data):
            (n,) = struct.unpack_from("<I", data, pos)
            name, _, value = data[pos + 4:pos + 4 + n].partition(b"=")
            inner[name.decode("ascii", "replace")] = value
            pos += 4 + n
        typ = inner.get("type", b"").decode()
        msgtype = typ if "/msg/" in typ else typ.replace("/", "/msg/", 1)
        if msgtype not in store.types and (msgtype in types or topic in topics):
            try:
                store.register(get_types_from_msg(inner.get("message_definition", b"").decode(), msgtype))
            except Exception:  # noqa: BLE001 - an unparsable definition only loses this topic
                pass
        conns[cid] = (topic, msgtype)

    def chunk_records(fields: dict[str, bytes], data: bytes) -> list[tuple[dict[str, bytes], bytes]]:
        comp = fields.get("compression", b"none").decode()
        body = io.BytesIO(decompressors[comp](data))
        recs = []
        while (inner := _ros1_record(body, str(path))) is not None:
            recs.append(inner)
        return recs

    def resync(f, pos: int) -> int | None:
        """The next position after ``pos`` where a whole, parsable chunk record starts (a chunk header holds
        the field ``op=\\x05``, 4 bytes long; the record starts up to a few hundred bytes before it)."""
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            k = pos
            while (k := mm.find(b"\x04\x00\x00\x00op=\x05", k + 1)) >= 0:
                for s in range(max(k - 512, pos + 1), k - 3):
                    (hlen,) = struct.unpack_from("<I", mm, s)
                    if not (k + 8 <= s + 4 + hlen <= min(s + 4 + 4096, size)):
                        continue
                    f.seek(s)
                    try:
                        rec = _ros1_record(f, str(path))
                        if rec is not None and rec[0].get("op", b"")[:1] == b"\x05":
                            chunk_records(*rec)
                            return s
                    except Exception:  # noqa: BLE001,S112 - not a record start: try the next candidate
                        continue
        return None

    with open(path, "rb") as f:
        f.readline()  # magic
        while True:
            start = f.tell()
            try:
                rec = _ros1_record(f, str(path))
            except EOFError:
                rec = "cut"
            except (ValueError, struct.error):
                rec = "garbage"
            if rec is None:
                break
            if isinstance(rec, str):  # a damaged record header: skip to the next chunk that parses, if any
                nxt = resync(f, start)
                if nxt is None:
                    stats["tail_bytes"] = size - start
                    break
                stats["skipped_bytes"] += nxt - start
                stats["bad_chunks"] += 1
                f.seek(nxt)
                continue
            fields, data = rec
            op = fields.get("op", b"\x00")[:1]
            if op == b"\x07":
                connection(fields, data)
            elif op == b"\x05":
                stats["chunks"] += 1
                try:
                    recs = chunk_records(fields, data)
                except Exception:  # noqa: BLE001 - any failure inside a chunk loses only that chunk
                    stats["bad_chunks"] += 1
                    recs = []
                for h, d in recs:
                    iop = h.get("op", b"\x00")[:1]
                    try:
                        if iop == b"\x07":
                            connection(h, d)
                        elif iop == b"\x02":
                            topic, msgtype = conns[struct.unpack("<I", h["conn"])[0]]
                            if msgtype in types or topic in topics:
                                sec, nsec = struct.unpack("<II", h["time"])
                                out.append((topic, sec * 1_000_000_000 + nsec, store.deserialize_ros1(d, msgtype)))
                    except Exception:  # noqa: BLE001 - one undecodable record
                        stats["bad_messages"] += 1
    stats["messages"] = len(out)
    return {t: m for t, m in conns.values()}, out, stats


def pointcloud2_fields(msg) -> dict[str, np.ndarray]:
    """Decode a ``sensor_msgs/PointCloud2`` into ``{field: (N,) array}`` (first element of each field)."""
    big = bool(msg.is_bigendian)
    names, formats, offsets = [], [], []
    for f in msg.fields:
        base = _PF_TYPES.get(int(f.datatype))
        if base is None:
            raise DatasetError(f"PointCloud2 field '{f.name}': expected datatype 1..8, found {f.datatype}")
        names.append(f.name)
        formats.append((">" if big else "<") + base)
        offsets.append(int(f.offset))
    dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)})
    h, w = int(msg.height), int(msg.width)
    raw = np.asarray(msg.data, dtype=np.uint8).tobytes()
    if h * w == 0:
        return {n: np.zeros(0) for n in names}
    if int(msg.row_step) != w * int(msg.point_step):
        rows = [np.frombuffer(raw[r * msg.row_step: r * msg.row_step + w * msg.point_step], dtype=dt)
                for r in range(h)]
        arr = np.concatenate(rows)
    else:
        arr = np.frombuffer(raw[: h * w * msg.point_step], dtype=dt)
    return {n: arr[n].astype(np.float64) for n in names}


def _stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(getattr(stamp, "nanosec", getattr(stamp, "nsec", 0)))


def any_reader():
    """``rosbags.highlevel.AnyReader``, or a DatasetError with the install hint (rosbags is the [rosbag] extra)."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError as exc:  # pragma: no cover - rosbags is the optional [rosbag] extra
        raise DatasetError("reading ROS bags needs the optional 'rosbags' package: pip install 'unrio[rosbag]'") from exc
    return AnyReader


class RosbagTrace(Trace):
    """A radar point-cloud + IMU trace from a ROS1 ``.bag`` file or a ROS2 bag folder (module docstring).

    Topics come from the arguments, else from ``calib_yaml``, else are auto-detected (the only
    ``sensor_msgs/PointCloud2`` / ``sensor_msgs/Imu`` topic). ``T_body_radar`` from the argument, else the
    calibration, else identity (``meta.extra['extrinsic_source']`` says which).

    ``calib_radar_frame``: the radar frame the calibration YAML's ``q_b_r`` refers to. RIO/REVE
    calibrations (``"reve"``, the default) describe a radar frame rotated by −90° about z from the TI
    driver's point frame (x forward, y left), so ``T_body_radar = T_yaml · R_z(+90°)``; ``"points"`` takes the
    YAML as the point frame. Found on the real RIO bag: with the YAML as is the EKF's predicted radar
    velocity is 90° off and the filter diverges; with the rotation the mean NIS is 2.4 (3 DOF).
    """

    def __init__(self, bag_path: str | Path, calib_yaml: str | Path | None = None, radar_topic: str | None = None,
                 imu_topic: str | None = None, trigger_topic: str | None = None, *,
                 T_body_radar: np.ndarray | None = None, doppler_sign: float = 1.0,
                 calib_radar_frame: str = "reve"):
        AnyReader = any_reader()

        self.path = Path(bag_path)
        if not self.path.exists():
            raise DatasetError(f"{self.path}: ROS bag not found (expected a ROS1 .bag file or a ROS2 bag folder "
                               f"with metadata.yaml)")
        self.imu_source = str(self.path)
        calib = read_calib_yaml(calib_yaml) if calib_yaml is not None else {}
        radar_topic = radar_topic or calib.get("topic_radar_scan")
        imu_topic = imu_topic or calib.get("topic_imu")
        trigger_topic = trigger_topic or calib.get("topic_radar_trigger")
        wanted_types = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/Imu", "std_msgs/msg/Header")
        try:
            reader = AnyReader([self.path])
            reader.open()
        except Exception as exc:  # rosbags raises several unrelated types (AnyReaderError, ReaderError, …)
            if not _is_ros1_file(self.path):
                raise DatasetError(f"{self.path}: cannot open as a ROS1/ROS2 bag ({type(exc).__name__}: {exc})") \
                    from exc
            why = (f"its index is missing or damaged ({exc})" if self.path.suffix == ".bag" else
                   f"rosbags opens ROS1 bags only by their .bag suffix ({exc})")
            conns, stream = self._scan_ros1(why, wanted_types, {radar_topic, imu_topic, trigger_topic} - {None})
        else:
            try:
                conns = {c.topic: c.msgtype for c in reader.connections}
                wanted = self._topics(conns, radar_topic, imu_topic, trigger_topic)
                sel = [c for c in reader.connections if c.topic in wanted]
                stream = [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(sel)]
            except DatasetError:
                raise
            except Exception as exc:  # damaged chunk / message inside an indexed bag
                if not _is_ros1_file(self.path):
                    raise DatasetError(f"{self.path}: bag is damaged: reading messages failed "
                                       f"({type(exc).__name__}: {exc})") from exc
                conns, stream = self._scan_ros1(f"reading through its index failed ({type(exc).__name__}: {exc})",
                                                wanted_types, {radar_topic, imu_topic, trigger_topic} - {None})
            finally:
                reader.close()
        radar_topic, imu_topic, trigger_topic = self._topics(conns, radar_topic, imu_topic, trigger_topic)
        scans: list[tuple[int, int, dict[str, np.ndarray]]] = []  # (bag_ns, header_ns, fields)
        imu_rows: list[tuple[int, int, tuple[float, ...]]] = []
        trig: list[tuple[int, int]] = []
        bad = {radar_topic: 0, imu_topic: 0, trigger_topic: 0}
        for topic, t_bag, msg in stream:
            try:
                if topic == radar_topic:
                    scans.append((t_bag, _stamp_ns(msg.header.stamp), pointcloud2_fields(msg)))
                elif topic == imu_topic:
                    a, g = msg.linear_acceleration, msg.angular_velocity
                    imu_rows.append((t_bag, _stamp_ns(msg.header.stamp), (a.x, a.y, a.z, g.x, g.y, g.z)))
                elif topic == trigger_topic:
                    trig.append((t_bag, _stamp_ns(msg.stamp)))
            except (DatasetError, AttributeError, TypeError, ValueError):
                bad[topic] = bad.get(topic, 0) + 1
        self._count_skipped("radar_scan_undecodable", bad.get(radar_topic, 0), radar_topic)
        self._count_skipped("imu_msg_undecodable", bad.get(imu_topic, 0), imu_topic)
        if not scans:
            raise DatasetError(f"{self.path}: radar topic '{radar_topic}' has no messages")
        self.imu_source = f"{self.path}:{imu_topic}"

        # --- pick one clock for radar and IMU ---
        scan_bag = np.array([s[0] for s in scans], dtype=np.int64)
        scan_hdr = np.array([s[1] for s in scans], dtype=np.int64)
        imu_bag = np.array([r[0] for r in imu_rows], dtype=np.int64)
        imu_hdr = np.array([r[1] for r in imu_rows], dtype=np.int64)
        imu_hdr_ok = imu_hdr.size > 0 and bool(np.all(imu_hdr > 0))
        scan_t = scan_hdr.astype(np.float64)
        n_from_trigger = 0
        zero = scan_hdr == 0
        if zero.any() and trig:
            tb = np.array([x[0] for x in trig], dtype=np.int64)
            th = np.array([x[1] for x in trig], dtype=np.int64)
            o = np.argsort(tb, kind="stable")
            tb, th = tb[o], th[o]
            k = np.searchsorted(tb, scan_bag, side="left") - 1  # latest trigger received before the scan
            used = np.zeros(tb.size, bool)
            for i in np.flatnonzero(zero):
                j = int(k[i])
                if j >= 0 and not used[j]:
                    used[j] = True
                    scan_t[i] = th[j]
                    n_from_trigger += 1
                else:
                    scan_t[i] = np.nan
            self._count_skipped("radar_scan_without_trigger", int(np.isnan(scan_t).sum()), trigger_topic)
        header_clock = imu_hdr_ok and not (zero.any() and not trig)
        if header_clock:
            clock = "header"
            imu_t = imu_hdr
        else:
            clock = "bag"
            scan_t = scan_bag.astype(np.float64)
            imu_t = imu_bag
            if not imu_hdr_ok:
                why = f"IMU topic '{imu_topic}' has zero or missing header stamps"
            elif trigger_topic is None:
                why = (f"radar scans on '{radar_topic}' have header stamp 0 and no trigger topic is known "
                       f"({'the calibration has no topic_radar_trigger' if calib_yaml is not None else 'no calibration given'})")
            else:
                why = f"radar scans have header stamp 0 and trigger topic '{trigger_topic}' has no messages"
            self._note("warn", "clock", f"{self.path}: radar and IMU use the bag receive clock because {why}; the "
                       f"transport latency between radar and IMU is not compensated",
                       "give the trigger topic (calibration topic_radar_trigger, or trigger_topic=)")
        scan_t = scan_t * 1e-9
        keep = increasing_keep(scan_t)  # NaN (no trigger) and non-increasing stamps are dropped
        self._count_skipped("radar_ts_nonmonotonic", int(np.isfinite(scan_t).sum()) - keep.shape[0], radar_topic)
        self._t = scan_t[keep]
        self._scans = [scans[i][2] for i in keep]
        self._doppler_sign = float(doppler_sign)
        if imu_rows:
            vals = np.array([r[2] for r in imu_rows], dtype=np.float64)
            order = np.argsort(imu_t, kind="stable")  # bags interleave; keep per-sample order by stamp
            imu, counts = clean_imu(imu_t[order] * 1e-9, vals[order, :3], vals[order, 3:])
            for key, v in counts.items():
                self._count_skipped(key, v, imu_topic)
        else:
            imu = ImuSamples(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
        self._imu = imu

        self.radar = None
        if T_body_radar is not None:
            self.T_body_radar, src = np.asarray(T_body_radar, dtype=np.float64), "argument"
        elif "T_body_radar" in calib:
            if calib_radar_frame not in ("reve", "points"):
                raise DatasetError(f"{calib_yaml}: calib_radar_frame: expected 'reve' or 'points', found "
                                   f"{calib_radar_frame!r}")
            self.T_body_radar, src = calib["T_body_radar"].copy(), f"{calib_yaml} ({calib_radar_frame} frame)"
            if calib_radar_frame == "reve":
                self.T_body_radar[:3, :3] = self.T_body_radar[:3, :3] @ _R_Z90
        else:
            if calib_yaml is None:
                why = "no calibration given"
            elif not any(calib.get(k) for k in ("topic_imu", "topic_radar_scan", "topic_radar_trigger")):
                why = f"calibration {calib_yaml} is empty (no topics, no l_b_r_*/q_b_r_*)"
            else:
                why = f"calibration {calib_yaml} has no extrinsic (l_b_r_*, q_b_r_*)"
            self.T_body_radar, src = np.eye(4), f"identity ({why})"
            self._note("warn", "calibration", f"{self.path}: {why}: assuming T_body_radar = identity (radar frame = "
                       f"IMU frame, no lever arm)", "pass the rig's calibration YAML (calib_yaml= / --calib)")
        self.T_radar_lidar = None
        fields = sorted(self._scans[0]) if self._scans else []
        self.meta = TraceMeta(kind="rosbag", name=self.path.stem, extra={
            "format": "ros2" if self.path.is_dir() else "ros1", "radar_topic": radar_topic, "imu_topic": imu_topic,
            "trigger_topic": trigger_topic, "clock": clock, "scan_stamps_from_trigger": n_from_trigger,
            "fields": fields, "extrinsic_source": src, "radar_frame_ms": calib.get("radar_frame_ms"),
            "radar_rate_hz": calib.get("radar_rate")})

    def _topics(self, conns: dict[str, str], radar_topic: str | None, imu_topic: str | None,
                trigger_topic: str | None) -> tuple[str, str, str | None]:
        """Resolve the radar / IMU / trigger topics against the bag's ``{topic: msgtype}``."""
        def pick(topic: str | None, msgtype: str, what: str) -> str:
            if topic is not None:
                if topic not in conns:
                    raise DatasetError(f"{self.path}: {what} topic '{topic}' not in bag (has {sorted(conns)})")
                return topic
            cands = [t for t, m in conns.items() if m == msgtype]
            if len(cands) != 1:
                raise DatasetError(f"{self.path}: expected exactly one {msgtype} topic for the {what}, found "
                                   f"{cands}; pass the topic name or a calibration YAML")
            self._note("info", "topics", f"{self.path}: {what} topic auto-detected: '{cands[0]}'")
            return cands[0]

        radar_topic = pick(radar_topic, "sensor_msgs/msg/PointCloud2", "radar scan")
        imu_topic = pick(imu_topic, "sensor_msgs/msg/Imu", "IMU")
        if trigger_topic is not None and trigger_topic not in conns:
            raise DatasetError(f"{self.path}: trigger topic '{trigger_topic}' not in bag (has {sorted(conns)})")
        return radar_topic, imu_topic, trigger_topic

    def _scan_ros1(self, why: str, types: tuple[str, ...], topics: set[str]):
        """Read a ROS1 bag record by record without its index (:func:`scan_ros1`); note what was recovered."""
        conns, stream, stats = scan_ros1(self.path, types, topics)
        lost = []
        if stats["bad_chunks"]:
            lost.append(f"{stats['bad_chunks']} damaged chunk(s) skipped")
        if stats["tail_bytes"]:
            lost.append(f"the last {stats['tail_bytes']} bytes are an incomplete record (cut off)")
        if stats["skipped_bytes"]:
            lost.append(f"{stats['skipped_bytes']} unreadable bytes skipped")
        if stats["bad_messages"]:
            lost.append(f"{stats['bad_messages']} undecodable message(s) skipped")
        self._count_skipped("bag_chunk_damaged", stats["bad_chunks"], self.path)
        self._count_skipped("bag_message_undecodable", stats["bad_messages"], self.path)
        self._count_skipped("bag_record_cut_off", int(stats["tail_bytes"] > 0), self.path)
        if why.startswith("rosbags opens") and not lost:
            hint, severity = "name the file *.bag", "info"
        elif why.startswith("reading through its index"):
            hint, severity = "the file is damaged: copy it again from its source", "warn"
        else:
            hint, severity = (f"repair the file with `rosbag reindex {self.path.name}` (ROS1 tools) to read it "
                              f"through its index"), "warn"
        self._note(severity, "bag", f"{self.path}: {why}; read the bag sequentially instead: {stats['chunks']} "
                   f"chunk(s), {stats['messages']} message(s) recovered" + (f", {'; '.join(lost)}" if lost else ""),
                   hint)
        return conns, stream

    @property
    def radar_t_s(self) -> np.ndarray:
        return self._t

    def points(self, i: int) -> RadarPoints:
        if not 0 <= i < self.n_frames:
            raise DatasetError(f"{self.path}: scan {i} out of range ({self.n_frames} scans)")
        f = self._scans[i]
        try:
            xyz = np.stack([f["x"], f["y"], f["z"]], axis=1)
        except KeyError as exc:
            raise DatasetError(f"{self.path}: scan {i}: expected PointCloud2 fields x, y, z, found {sorted(f)}") \
                from exc
        n = xyz.shape[0]
        dop = next((f[k] for k in _DOPPLER_FIELDS if k in f), None)
        if dop is None:
            raise DatasetError(f"{self.path}: scan {i}: expected a Doppler field (one of {_DOPPLER_FIELDS}), "
                               f"found {sorted(f)}")
        snr = next((f[k] for k in _SNR_FIELDS if k in f), np.zeros(n))
        return RadarPoints(t_s=float(self._t[i]), xyz=xyz, doppler=self._doppler_sign * dop, snr=snr)

    def imu(self) -> ImuSamples:
        return self._imu
