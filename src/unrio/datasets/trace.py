"""The one Trace interface every reader implements and everything downstream uses.

Frames and names (DESIGN.md): ``body`` is the IMU frame, all frames FLU, world z-up.
``T_body_radar`` is the pose of the radar in the body (IMU) frame (the radar→IMU extrinsic: it maps radar
coordinates to body coordinates). Ground truth is the *radar* pose in the world at radar timestamps.

**Checking a trace before using it.** Readers fail at open (a :class:`~unrio.errors.DatasetError` naming the
file and field) only where nothing sensible can be read. Everything else is reported, not raised:

* ``trace.skipped`` counts records dropped while reading (a partial last frame, NaN IMU rows, …), by reason;
  ``trace.valid`` flags frames that exist but must not be used (dropped packets, a truncated frame file).
* ``trace.validate() -> list[Finding]`` checks what a reader cannot see record by record: timestamp units
  against the declared / plausible rates (IMU in ms, radar in ns), IMU dropouts against the IMU rate, an
  IMU that is missing or unusable, accelerations in g, ground truth that no longer matches the frames
  (stale ``pose.npz``), a radar config that disagrees with what the trace records, and what a reader had to
  assume (identity extrinsic, bag clock). Each :class:`Finding` has ``severity`` (``info``: noted;
  ``warn``: results may be degraded — tell the user; ``error``: results would be wrong — do not run),
  ``field`` (the file or channel, relative to the trace, e.g. ``imu/ts``), ``message`` (names the file,
  says what was expected and what was found) and ``hint`` (how to fix it). Each warn/error is logged once
  per trace object.
* ``trace.check()`` runs :meth:`Trace.validate` and raises :class:`~unrio.errors.DatasetError` listing every
  ``error`` finding; the runner calls it before a pass.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from unrio.errors import DatasetError, UnrioError
from unrio.radar.config import RadarConfig
from unrio.types import GroundTruth, ImuSamples, RadarPoints

log = logging.getLogger(__name__)


Severity = Literal["info", "warn", "error"]
SEVERITIES: tuple[str, ...] = ("info", "warn", "error")

#: plausible IMU sample periods (10 kHz … 20 Hz) and radar frame periods of point-cloud traces without a
#: waveform (500 Hz … 0.5 Hz); timestamps outside are tested against ms / µs / ns before being called wrong.
IMU_PERIOD_RANGE_S = (1e-4, 0.05)
RADAR_PERIOD_RANGE_S = (2e-3, 2.0)
#: a radar frame spacing from 0.5× to 50× the configured frame period is accepted (rate dividers, drops)
RADAR_PERIOD_RATIO = (0.5, 50.0)
#: an IMU gap longer than this many sample periods, and at least IMU_GAP_MIN_S, is a dropout
IMU_GAP_FACTOR, IMU_GAP_MIN_S = 20.0, 0.1
_UNITS = (("ms", 1e3), ("µs", 1e6), ("ns", 1e9))


@dataclass(frozen=True)
class Finding:
    """One problem (or notable fact) about a trace; see the module docstring.

    ``severity``: ``info`` | ``warn`` | ``error``; ``field``: the file or channel it concerns, relative to the
    trace (``imu/ts``, ``_radar/pose.npz:t``, ``calibration``); ``message``: names the file, what was expected
    and what was found; ``hint``: how to fix it (may be empty).
    """

    severity: Severity
    field: str
    message: str
    hint: str = ""

    def __post_init__(self) -> None:
        if self.severity not in SEVERITIES:
            raise ValueError(f"Finding.severity: expected one of {SEVERITIES}, found {self.severity!r}")

    def __str__(self) -> str:
        return f"{self.severity}: {self.message}" + (f" — {self.hint}" if self.hint else "")


def _unit_guess(period: float, lo: float, hi: float) -> str | None:
    """The unit (ms, µs, ns) in which ``period`` (read as seconds) falls inside ``[lo, hi]`` seconds."""
    for unit, f in _UNITS:
        if lo <= period / f <= hi:
            return unit
    return None


@dataclass
class TraceMeta:
    """Free-form description: dataset kind, name, split, motion kind, simulator seed, …"""

    kind: str
    name: str
    extra: dict = field(default_factory=dict)


class Trace(ABC):
    """A recorded (or simulated) sequence. Radar frames are read lazily by index.

    Subclasses set ``path``, ``radar`` (None for point-cloud-only traces), ``meta``, ``T_body_radar``
    (4×4), ``T_radar_lidar`` (4×4 or None) and implement the abstract methods.
    """

    path: Path
    radar: RadarConfig | None
    meta: TraceMeta
    T_body_radar: np.ndarray
    T_radar_lidar: np.ndarray | None = None

    @property
    def has_iq(self) -> bool:
        return self.radar is not None

    @property
    def skipped(self) -> dict[str, int]:
        """Counts of records dropped while reading (e.g. ``radar_ts_nonmonotonic``, ``imu_nan``), by reason."""
        return self.__dict__.setdefault("_skipped", {})

    #: where the IMU comes from (files / channels / topic), for messages; readers override
    imu_source: str = "IMU"
    #: where the ground truth comes from, for messages; readers override
    gt_source: str = "ground truth"

    def _count_skipped(self, reason: str, n: int, where: object = None) -> None:
        """Record ``n`` dropped records under ``reason`` and log one warning naming ``where``."""
        if n <= 0:
            return
        self.skipped[reason] = self.skipped.get(reason, 0) + int(n)
        self.__dict__.setdefault("_skipped_where", {})[reason] = where if where is not None else self.path
        log.warning("%s: dropped %d record(s): %s", where if where is not None else self.path, n, reason)

    # ---- findings -------------------------------------------------------------------------------------
    @property
    def findings(self) -> list[Finding]:
        """Findings recorded while opening (e.g. what a reader assumed); :meth:`validate` adds the rest."""
        return self.__dict__.setdefault("_findings", [])

    def _rel(self, where: object) -> str:
        """``where`` relative to the trace folder when inside it (for ``Finding.field``)."""
        try:
            return Path(str(where)).relative_to(self.path).as_posix() or "."
        except ValueError:
            return str(where)

    def _log_once(self, f: Finding) -> None:
        logged = self.__dict__.setdefault("_logged", set())
        key = (f.severity, f.field, f.message)
        if key in logged:
            return
        logged.add(key)
        log.log(logging.INFO if f.severity == "info" else logging.WARNING, "%s", f)

    def _note(self, severity: Severity, field: str, message: str, hint: str = "") -> Finding:
        """Record (and log once) a finding made while opening the trace."""
        f = Finding(severity, field, message, hint)
        if f not in self.findings:
            self.findings.append(f)
        self._log_once(f)
        return f

    def validate(self) -> list[Finding]:
        """All findings about this trace (module docstring): what the reader noted at open, the records it
        dropped, and the clock / unit / IMU / ground-truth / reader-specific checks. Never raises on bad data:
        a check that cannot run becomes an ``error`` finding. Warn and error findings are logged once."""
        out = list(self.findings)
        where = self.__dict__.get("_skipped_where", {})
        for reason, n in self.skipped.items():
            w = where.get(reason, self.path)
            out.append(Finding("warn", self._rel(w), f"{w}: dropped {n} record(s): {reason}"))
        n_bad = int((~np.asarray(self.valid, dtype=bool)).sum()) if self.n_frames else 0
        if n_bad:
            out.append(Finding("warn" if n_bad > self.n_frames / 2 else "info", "radar",
                               f"{self.path}: {n_bad} of {self.n_frames} radar frames are flagged invalid (skip "
                               f"and count them)"))
        for field_name, check in (("radar", self._check_radar_clock), (self.imu_source, self._check_imu),
                                  (self.gt_source, self._check_ground_truth), ("trace", self._validate)):
            try:
                out += check()
            except UnrioError as exc:
                out.append(Finding("error", self._rel(field_name), str(exc)))
        unique: list[Finding] = []
        for f in out:
            if f not in unique:
                unique.append(f)
                self._log_once(f)
        return unique

    def check(self) -> list[Finding]:
        """:meth:`validate`, raising :class:`DatasetError` that lists every ``error`` finding; else the findings."""
        found = self.validate()
        errors = [f for f in found if f.severity == "error"]
        if errors:
            raise DatasetError(f"{self.path}: {len(errors)} problem(s) make this trace unusable:\n  "
                               + "\n  ".join(str(f) for f in errors))
        return found

    def _validate(self) -> list[Finding]:
        """Reader-specific checks (override); the generic ones are in :meth:`validate`."""
        return []

    def _declared_imu_rate_hz(self) -> float | None:
        """The IMU rate the trace declares (e.g. a simulator's metadata), or None (override)."""
        return None

    def _check_radar_clock(self) -> list[Finding]:
        t = np.asarray(self.radar_t_s, dtype=np.float64)
        if t.size == 0:
            return [Finding("error", "radar", f"{self.path}: no radar frames")]
        if t.size < 2:
            return []
        dt = float(np.median(np.diff(t)))
        if self.radar is not None:
            period = float(self.radar.frame_period_s)
            lo, hi = period * RADAR_PERIOD_RATIO[0], period * RADAR_PERIOD_RATIO[1]
            expect = f"the radar config's frame period {period:g} s ('{self.radar.name}')"
        else:
            lo, hi = RADAR_PERIOD_RANGE_S
            expect = f"a plausible radar frame period ({lo:g} … {hi:g} s)"
        if lo <= dt <= hi:
            return []
        unit = _unit_guess(dt, lo, hi)
        if unit is not None:
            return [Finding("error", "radar/ts", f"{self.path}: radar timestamps look like {unit}, not seconds: "
                            f"median frame spacing {dt:g} against {expect}",
                            f"convert the radar timestamps to seconds (divide by {dict(_UNITS)[unit]:g})")]
        return [Finding("error", "radar/ts", f"{self.path}: median radar frame spacing {dt:g} s disagrees with "
                        f"{expect}", "check the radar timestamps and the radar config")]

    def _check_imu(self) -> list[Finding]:
        imu = self.imu()
        src = self.imu_source
        if len(imu) < 2:
            dropped = {k: v for k, v in self.skipped.items() if k.startswith("imu")}
            return [Finding("error", self._rel(src), f"{src}: no usable IMU: {len(imu)} valid sample(s)"
                            + (f" (dropped: {dropped})" if dropped else ""),
                            "the IMU channels are empty or all NaN; odometry needs an IMU")]
        out: list[Finding] = []
        t = imu.t_s
        dt = np.diff(t)
        med = float(np.median(dt))
        rate = self._declared_imu_rate_hz()
        if rate:
            lo, hi = 0.5 / rate, 2.0 / rate
            expect = f"the declared IMU rate {rate:g} Hz"
        else:
            lo, hi = IMU_PERIOD_RANGE_S
            expect = f"a plausible IMU period ({lo:g} … {hi:g} s)"
        if not lo <= med <= hi:
            unit = _unit_guess(med, lo, hi)
            if unit is not None:
                out.append(Finding("error", self._rel(src), f"{src}: IMU timestamps look like {unit}, not seconds: "
                                   f"median sample spacing {med:g} against {expect}",
                                   f"convert the IMU timestamps to seconds (divide by {dict(_UNITS)[unit]:g})"))
            else:
                out.append(Finding("error", self._rel(src), f"{src}: median IMU sample spacing {med:g} s "
                                   f"disagrees with {expect}", "check the IMU timestamps"))
            return out
        gap = dt > max(IMU_GAP_FACTOR * med, IMU_GAP_MIN_S)
        if gap.any():
            k = int(np.argmax(dt))
            out.append(Finding("warn", self._rel(src), f"{src}: {int(gap.sum())} IMU dropout(s) totalling "
                               f"{float(dt[gap].sum()):.2f} s; longest {float(dt[k]):.2f} s after t={t[k]:.3f} s "
                               f"(IMU period {med * 1e3:.2f} ms); radar frames in a dropout get IMU interpolated "
                               f"across it", "exclude the dropout span, or expect degraded odometry there"))
        tr = np.asarray(self.radar_t_s, dtype=np.float64)
        if tr.size:
            inside = float(np.mean((tr >= t[0]) & (tr <= t[-1])))
            if inside == 0.0:
                out.append(Finding("error", self._rel(src), f"{src}: IMU span [{t[0]:.6g}, {t[-1]:.6g}] s and radar "
                                   f"span [{tr[0]:.6g}, {tr[-1]:.6g}] s do not overlap",
                                   "the two clocks differ (or one is in another unit)"))
            elif inside < 0.9:
                out.append(Finding("warn", self._rel(src), f"{src}: only {100 * inside:.0f} % of the radar frames lie "
                                   f"inside the IMU span [{t[0]:.6g}, {t[-1]:.6g}] s"))
        g = float(np.median(np.linalg.norm(imu.acc, axis=1)))
        if 0.7 <= g <= 1.3:
            out.append(Finding("error", self._rel(src), f"{src}: accelerations look like g units: median |acc| = "
                               f"{g:.3f}, expected ≈ 9.81 m/s² (specific force, gravity included)",
                               "multiply the accelerations by 9.80665"))
        elif not 7.0 <= g <= 13.0:
            out.append(Finding("warn", self._rel(src), f"{src}: median |acc| = {g:.3f} m/s², expected ≈ 9.81 "
                               f"(specific force with gravity included)", "is gravity removed, or a unit wrong?"))
        w95 = float(np.percentile(np.linalg.norm(imu.gyro, axis=1), 95))
        if w95 > 20.0:
            out.append(Finding("warn", self._rel(src), f"{src}: 95th-percentile angular rate {w95:.1f} rad/s is "
                               f"implausible for a handheld or vehicle rig", "are the rates in deg/s?"))
        return out

    def _check_ground_truth(self) -> list[Finding]:
        gt = self.ground_truth()
        src = self.gt_source
        if gt is None:
            return [Finding("info", self._rel(src), f"{self.path}: no ground truth")]
        if len(gt) == 0:
            return [Finding("warn", self._rel(src), f"{src}: no ground-truth row lies at a radar frame")]
        out: list[Finding] = []
        vals = np.concatenate([gt.p_world_radar.reshape(len(gt), -1), gt.R_world_radar.reshape(len(gt), -1),
                               gt.v_radar.reshape(len(gt), -1)], axis=1)
        bad = ~np.isfinite(vals).all(1)
        if bad.any():
            out.append(Finding("error", self._rel(src), f"{src}: {int(bad.sum())} ground-truth row(s) are not "
                               f"finite (first: row {int(np.flatnonzero(bad)[0])})"))
            return out
        R = gt.R_world_radar
        orth = float(np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max())
        if orth > 1e-3 or float(np.abs(np.linalg.det(R) - 1).max()) > 1e-3:
            out.append(Finding("error", self._rel(src), f"{src}: ground-truth rotations are not rotations "
                               f"(max |RᵀR − I| = {orth:.3g})"))
        tr = np.asarray(self.radar_t_s, dtype=np.float64)
        fi = np.asarray(gt.frame_index, dtype=np.int64)
        if fi.size and (fi.min() < 0 or fi.max() >= tr.size):
            out.append(Finding("error", self._rel(src), f"{src}: ground-truth frame index outside 0 … {tr.size - 1}"))
            return out
        tol = 0.5 * (float(np.median(np.diff(tr))) if tr.size > 1 else 0.1)
        off = np.abs(np.asarray(gt.t_s, dtype=np.float64) - tr[fi])
        if off.size and float(off.max()) > tol:
            k = int(np.argmax(off))
            out.append(Finding("error", self._rel(src), f"{src}: ground truth does not match the radar frames: "
                               f"{int((off > tol).sum())} of {len(gt)} rows are more than {tol:.3g} s from their "
                               f"frame (row {k}: t={float(gt.t_s[k]):.6g} s, frame {int(fi[k])}: "
                               f"t={float(tr[fi[k]]):.6g} s)", "the pose file is stale: regenerate it for these "
                               "radar frames"))
        if len(gt) < 0.5 * tr.size:
            out.append(Finding("warn", self._rel(src), f"{src}: ground truth covers only {len(gt)} of {tr.size} "
                               f"radar frames"))
        return out

    @property
    @abstractmethod
    def radar_t_s(self) -> np.ndarray:
        """``(n_frames,)`` radar frame timestamps (s), strictly increasing."""

    @property
    def n_frames(self) -> int:
        return int(self.radar_t_s.shape[0])

    @property
    def valid(self) -> np.ndarray:
        """``(n_frames,)`` bool: False for frames with dropped packets (to be skipped and counted)."""
        return np.ones(self.n_frames, dtype=bool)

    def iq(self, i: int) -> np.ndarray:
        """Complex64 IQ ``(chirp, tx, rx, sample)`` of frame ``i``."""
        raise DatasetError(f"{self.path}: trace kind '{self.meta.kind}' has no raw IQ")

    def points(self, i: int) -> RadarPoints:
        """The radar point cloud of frame ``i`` (point-cloud traces)."""
        raise DatasetError(f"{self.path}: trace kind '{self.meta.kind}' has no radar point clouds")

    @abstractmethod
    def imu(self) -> ImuSamples:
        """All IMU samples of the trace (cleaned: sorted, de-duplicated, finite)."""

    def ground_truth(self) -> GroundTruth | None:
        """Ground truth at radar timestamps, or None if the trace has none."""
        return None

    def depth(self, i: int, elevation_size: int, azimuth_size: int) -> np.ndarray | None:
        """Depth image (m) on the (elevation, azimuth) output grid of :func:`unrio.geometry.bin_directions`,
        NaN where invalid (no return / beyond max range); None if the trace has no depth."""
        return None

    def __len__(self) -> int:
        return self.n_frames

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.path}, {self.n_frames} frames, kind={self.meta.kind})"


# ---- cleaning helpers shared by the readers -----------------------------------------------------------
def increasing_keep(t_s: np.ndarray) -> np.ndarray:
    """Indices of the samples to keep so that timestamps are finite and strictly increasing.

    A sample is kept when it is later than every sample kept before it; duplicates and backward jumps
    are dropped (the earlier sample wins). Returns an int64 index array into ``t_s``.
    """
    t = np.asarray(t_s, dtype=np.float64)
    fin = np.isfinite(t)
    if t.size == 0:
        return np.zeros(0, dtype=np.int64)
    tt = np.where(fin, t, -np.inf)
    prev_max = np.maximum.accumulate(np.concatenate([[-np.inf], tt[:-1]]))
    keep = fin & (tt > prev_max)
    return np.flatnonzero(keep).astype(np.int64)


def clean_imu(t_s: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> tuple[ImuSamples, dict[str, int]]:
    """Drop non-finite rows, then non-increasing timestamps. Returns the samples and counts by reason
    (``imu_nan``, ``imu_ts_nonmonotonic``)."""
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    acc = np.asarray(acc, dtype=np.float64).reshape(-1, 3)
    gyro = np.asarray(gyro, dtype=np.float64).reshape(-1, 3)
    if not (t.shape[0] == acc.shape[0] == gyro.shape[0]):
        raise DatasetError(f"IMU: expected equal sample counts for t/acc/gyro, found "
                           f"{t.shape[0]}/{acc.shape[0]}/{gyro.shape[0]}")
    fin = np.isfinite(t) & np.isfinite(acc).all(1) & np.isfinite(gyro).all(1)
    counts = {"imu_nan": int((~fin).sum())}
    t, acc, gyro = t[fin], acc[fin], gyro[fin]
    keep = increasing_keep(t)
    counts["imu_ts_nonmonotonic"] = int(t.shape[0] - keep.shape[0])
    return ImuSamples(t[keep], acc[keep], gyro[keep]), counts
