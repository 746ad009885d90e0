"""``unrio doctor``: the "works on the demo, fails on my data" checklist for one trace.

Each :class:`Check` is ``pass`` / ``warn`` / ``fail`` with what was measured and what to do. The checks, in
order: radar rate, IMU rate, timestamp units and monotonicity (and whether radar and IMU share a clock),
gaps, dropped/invalid frames, gravity magnitude (and the IMU's units), static start, Doppler sign and frame
conventions (static frames → zero velocity; moving frames → radar velocity agrees with the IMU — with ground
truth, against it), extrinsic plausibility and the estimated time offset (:mod:`unrio.odometry.calibration`),
aliasing (share of frames faster than the radar's v_max), CFAR points per frame, and which methods are
expected to work. The radar velocities come from the classical CFAR/RANSAC front end on up to
``max_frames`` frames (or are passed in as ``velocities``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from unrio.constants import GRAVITY_MPS2
from unrio.errors import UnrioError
from unrio.odometry.calibration import CalibrationResult, calibrate, static_start_s
from unrio.resources import weights_dir
from unrio.velocity.pointcloud import CfarVelocityEstimator

STATUSES = ("pass", "warn", "fail")
#: complex IQ shapes (chirp, tx, rx, sample) the shipped network weights were trained on
_SHIPPED_SHAPES = {"iq1m": (64, 3, 4, 256), "coloradar": (128, 3, 4, 128)}


@dataclass
class Check:
    """One line of the report: ``name``, ``status`` (pass | warn | fail), ``message`` (what was measured),
    ``todo`` (what to do; empty on pass), ``values`` (the numbers, for JSON)."""

    name: str
    status: str
    message: str
    todo: str = ""
    values: dict = field(default_factory=dict)

    def line(self) -> str:
        s = f"{self.status.upper():<4}  {self.name:<22} {self.message}"
        return s + (f"\n      → {self.todo}" if self.todo else "")


@dataclass
class DoctorReport:
    """All checks of one trace, plus the calibration fit when one was run and the methods expected to work."""

    trace: str
    checks: list[Check]
    calibration: CalibrationResult | None = None
    methods_ok: list[str] = field(default_factory=list)

    @property
    def worst(self) -> str:
        return max((c.status for c in self.checks), key=STATUSES.index, default="pass")

    def by_name(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def text(self) -> str:
        n = {s: sum(c.status == s for c in self.checks) for s in STATUSES}
        head = f"unrio doctor: {self.trace}  ({n['pass']} pass, {n['warn']} warn, {n['fail']} fail)"
        return "\n".join([head] + [c.line() for c in self.checks])

    def to_dict(self) -> dict:
        return {"trace": self.trace, "worst": self.worst, "methods_ok": self.methods_ok,
                "checks": [{"name": c.name, "status": c.status, "message": c.message, "todo": c.todo,
                            "values": c.values} for c in self.checks],
                "calibration": self.calibration.summary() if self.calibration is not None else None}


def _grade(x: float, warn_at: float, fail_at: float) -> str:
    return "pass" if x < warn_at else "warn" if x < fail_at else "fail"


def _dt_stats(t: np.ndarray) -> tuple[float, float, int]:
    """(median dt, relative jitter, number of gaps > 3 median dt)."""
    d = np.diff(t)
    if d.size == 0:
        return float("nan"), float("nan"), 0
    med = float(np.median(d))
    jit = float(np.std(d) / med) if med > 0 else float("inf")
    return med, jit, int(np.sum(d > 3.0 * med))


def _units_hint(dt: float) -> str:
    if dt > 1e5:
        return "nanoseconds"
    if dt > 100:
        return "microseconds"
    if dt > 1.5:
        return "milliseconds"
    return ""


def run_doctor(trace, *, max_frames: int = 300, velocities: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
               calibrate_fit: bool = True, progress: bool = False) -> DoctorReport:
    """Run every check on ``trace`` (module docstring). ``velocities = (t_s, v_radar (N, 3), sigma (N,))`` on
    the trace's radar clock replaces the CFAR/RANSAC pass (frames evenly spaced, NaN = rejected)."""
    checks: list[Check] = []
    t_r = np.asarray(trace.radar_t_s, dtype=float)
    imu = trace.imu()
    t_i = np.asarray(imu.t_s, dtype=float)
    radar = trace.radar
    skipped = dict(getattr(trace, "skipped", {}) or {})

    # -- rates --
    med_r, jit_r, gaps_r = _dt_stats(t_r)
    rate_r = 1.0 / med_r if med_r > 0 else float("nan")
    unit_r = _units_hint(med_r) if np.isfinite(med_r) else ""
    if t_r.size < 2:
        checks.append(Check("radar rate", "fail", f"{t_r.size} radar frame(s)", "record at least a few seconds"))
    elif unit_r:
        checks.append(Check("radar rate", "fail", f"median frame interval {med_r:g} — timestamps look like {unit_r}",
                            f"convert radar timestamps to seconds (divide by {'1e9' if unit_r[0] == 'n' else '1e6' if unit_r[0] == 'm' and unit_r[1] == 'i' else '1e3'})",
                            {"median_dt": med_r}))
    else:
        msg = f"{rate_r:.1f} Hz (median interval {med_r * 1e3:.1f} ms, jitter {100 * jit_r:.0f} %)"
        st, todo = "pass", ""
        if radar is not None and abs(med_r - radar.frame_period_s) > 0.05 * radar.frame_period_s:
            st, todo = "warn", (f"the config's frame period is {radar.frame_period_s * 1e3:.1f} ms: frames were dropped "
                                f"or the config does not match the recording")
        if rate_r < 5:
            st, todo = "warn", "below 5 Hz the velocity factors are sparse; a 10–20 Hz frame rate works best"
        checks.append(Check("radar rate", st, msg, todo, {"rate_hz": rate_r, "jitter": jit_r}))
    med_i, jit_i, gaps_i = _dt_stats(t_i)
    unit_i = _units_hint(med_i) if np.isfinite(med_i) else ""
    if len(imu) < 10:
        checks.append(Check("IMU rate", "fail", f"{len(imu)} IMU samples", "pair the radar with an IMU (--imu imu.csv)"))
    elif unit_i:
        checks.append(Check("IMU rate", "fail", f"median sample interval {med_i:g} — timestamps look like {unit_i}",
                            "convert IMU timestamps to seconds", {"median_dt": med_i}))
    else:
        rate_i = 1.0 / med_i
        st = "pass" if rate_i >= 95 else "warn" if rate_i >= 50 else "fail"
        todo = "" if st == "pass" else "use ≥ 100 Hz IMU data (preintegration between radar frames needs it)"
        if jit_i > 0.5 and st == "pass":
            st, todo = "warn", "IMU intervals vary a lot: check for dropped samples or a host-clock stamp"
        checks.append(Check("IMU rate", st, f"{rate_i:.0f} Hz (jitter {100 * jit_i:.0f} %)", todo,
                            {"rate_hz": rate_i, "jitter": jit_i}))

    # -- timestamps: monotonic, shared clock --
    nonmono = {k: v for k, v in skipped.items() if "nonmonotonic" in k or "nan" in k}
    overlap = 0.0
    if t_r.size and t_i.size:
        lo, hi = max(t_r[0], t_i[0]), min(t_r[-1], t_i[-1])
        overlap = max(0.0, hi - lo) / max(t_r[-1] - t_r[0], 1e-9)
    if unit_r or unit_i:
        which = ", ".join(f"{n} timestamps look like {u}" for n, u in (("radar", unit_r), ("IMU", unit_i)) if u)
        checks.append(Check("timestamps", "fail", f"units: {which}", "give every timestamp in seconds",
                            {"radar_units": unit_r, "imu_units": unit_i}))
    elif t_r.size and t_i.size and overlap < 0.5:
        checks.append(Check("timestamps", "fail", f"radar [{t_r[0]:.3f}, {t_r[-1]:.3f}] s and IMU [{t_i[0]:.3f}, "
                            f"{t_i[-1]:.3f}] s overlap on {100 * overlap:.0f} % of the radar span",
                            "put radar and IMU on one clock (trigger/timestamp side file, or t0_s), then run "
                            "unrio calibrate for the residual offset", {"overlap": overlap}))
    elif not t_i.size:
        checks.append(Check("timestamps", "warn", "radar timestamps only (no IMU to compare clocks with)",
                            "pair the radar with an IMU"))
    elif nonmono:
        checks.append(Check("timestamps", "warn", f"records dropped while reading: {nonmono}",
                            "non-increasing or NaN stamps were dropped; check the recorder's clock", nonmono))
    else:
        checks.append(Check("timestamps", "pass", f"increasing, seconds, one clock ({100 * min(overlap, 1):.0f} % of "
                            f"the radar span has IMU)", values={"overlap": overlap}))

    # -- gaps --
    big_i = int(np.sum(np.diff(t_i) > 5.0 * med_i)) if t_i.size > 1 else 0
    st = "pass" if gaps_r == 0 and big_i == 0 else "warn" if gaps_r <= max(2, 0.01 * t_r.size) else "fail"
    checks.append(Check("gaps", st, f"{gaps_r} radar gap(s) > 3 frame intervals, {big_i} IMU gap(s) > 5 intervals",
                        "" if st == "pass" else "gaps break the IMU chain: check the capture log for lost "
                        "packets/frames and the IMU driver's buffer", {"radar_gaps": gaps_r, "imu_gaps": big_i}))

    # -- invalid frames --
    valid = np.asarray(trace.valid, dtype=bool)
    share_bad = float((~valid).mean()) if valid.size else 0.0
    st = _grade(share_bad, 0.01, 0.10)
    checks.append(Check("invalid frames", st, f"{int((~valid).sum())} of {valid.size} frames invalid "
                        f"({100 * share_bad:.1f} %, lost packets / zero runs)",
                        "" if st == "pass" else "lower the DCA1000 packet delay / use a direct Ethernet link; "
                        "invalid frames are skipped and counted", {"share": share_bad}))

    # -- gravity and IMU units --
    T_static = static_start_s(imu) if len(imu) >= 10 and not unit_i else 0.0
    if len(imu) >= 10:
        n0 = max(5, int(np.searchsorted(t_i, t_i[0] + max(min(T_static, 2.0), 0.2))))
        g_meas = float(np.linalg.norm(np.asarray(imu.acc[:n0]).mean(0)))
        gyro_max = float(np.abs(imu.gyro).max())
        if abs(g_meas - 1.0) < 0.15:
            checks.append(Check("gravity", "fail", f"|f| at start = {g_meas:.3f}: accelerometer in g",
                                f"multiply acc by {GRAVITY_MPS2} (m/s² expected)", {"g_meas": g_meas}))
        elif g_meas < 2.0:
            checks.append(Check("gravity", "fail", f"|f| at start = {g_meas:.3f} m/s²: gravity removed?",
                                "give specific force with gravity (raw accelerometer), not linear acceleration",
                                {"g_meas": g_meas}))
        elif gyro_max > 35.0:
            checks.append(Check("gravity", "fail", f"|f| {g_meas:.2f} m/s² but |gyro| up to {gyro_max:.0f}: gyro in deg/s?",
                                "convert the gyro to rad/s (× π/180)", {"g_meas": g_meas, "gyro_max": gyro_max}))
        else:
            st = _grade(abs(g_meas - GRAVITY_MPS2), 0.3, 1.0)
            checks.append(Check("gravity", st, f"|f| at start = {g_meas:.3f} m/s² (expected {GRAVITY_MPS2})",
                                "" if st == "pass" else "check accelerometer scale/units and the static window",
                                {"g_meas": g_meas, "gyro_max": gyro_max}))
    st = "pass" if T_static >= 1.0 else "warn" if T_static >= 0.3 else "fail"
    if unit_i or len(imu) < 10:
        checks.append(Check("static start", "warn", "not checked (" + ("IMU timestamps not in seconds)" if unit_i
                            else "no IMU)")))
    else:
        checks.append(Check("static start", st, f"{T_static:.1f} s at rest at the start",
                            "" if st == "pass" else "start each recording with 1–2 s at rest (gravity alignment and "
                            "gyro bias need it)", {"static_s": T_static}))

    # -- radar velocities (CFAR/RANSAC) --
    pts_per_frame = None
    if velocities is None and (radar is not None or _has_points(trace)):
        velocities, pts_per_frame = _pc_velocities(trace, max_frames, progress)
    cal = None
    if velocities is not None:
        tv, vv, sv = (np.asarray(x, dtype=float) for x in velocities)
        ok = np.isfinite(vv).all(1)
        gt = trace.ground_truth()
        # static frames: inside the IMU's static start
        st_m = ok & (tv <= (t_i[0] if t_i.size else 0) + 0.8 * T_static)
        if st_m.sum() >= 3:
            sp = float(np.median(np.linalg.norm(vv[st_m], axis=1)))
            st = _grade(sp, 0.1, 0.3)
            checks.append(Check("static → zero", st, f"median radar speed {sp:.3f} m/s over {int(st_m.sum())} frames at "
                                f"rest", "" if st == "pass" else "static frames should read ≈ 0: check DC/clutter "
                                "removal, moving objects in view, or mis-set timestamps", {"speed": sp}))
        else:
            checks.append(Check("static → zero", "warn", "no radar frames during a static start",
                                "start recordings at rest so zero velocity can be checked"))
        if gt is not None and len(gt):
            idx = np.searchsorted(tv, gt.t_s)
            idx = np.clip(idx, 0, max(tv.size - 1, 0))
            match = np.abs(tv[idx] - gt.t_s) < 1e-6
            vg = gt.v_radar[match]
            vm = vv[idx[match]]
            m = np.isfinite(vm).all(1) & (np.linalg.norm(vg, axis=1) > 0.2)
            if m.sum() >= 5:
                cos = np.sum(vm[m] * vg[m], 1) / np.maximum(np.linalg.norm(vm[m], axis=1) * np.linalg.norm(vg[m], axis=1), 1e-9)
                c = float(np.median(cos))
                st = "pass" if c > 0.8 else "warn" if c > 0.3 else "fail"
                what = ("Doppler sign flipped (velocity opposite to the ground truth)" if c < -0.5 else
                        "axes disagree with the ground truth (frame convention / azimuth sign)" if c < 0.3 else "")
                checks.append(Check("Doppler sign/frame", st, f"median cos(radar v, ground-truth v) = {c:.2f} over "
                                    f"{int(m.sum())} moving frames" + (f": {what}" if what else ""),
                                    "" if st == "pass" else "positive Doppler must mean range increasing and "
                                    "axes FLU: set doppler_sign=-1 / check the board's azimuth sign",
                                    {"median_cos": c}))
        if calibrate_fit and len(imu) >= 10 and ok.sum() >= 20 and not (unit_i or unit_r) and overlap >= 0.5:
            cal, sign_check = _calibration_checks(trace, tv, vv, sv, imu, checks)
            if gt is None or not len(gt):
                checks.append(sign_check)
        # aliasing
        vmax = radar.max_velocity_mps if radar is not None else None
        if vmax is not None:
            if gt is not None and len(gt):
                speed = np.linalg.norm(gt.v_radar, axis=1)
                src = "ground truth"
            elif cal is not None and cal.v_radar_imu is not None:
                speed = np.linalg.norm(cal.v_radar_imu, axis=1)
                src = "IMU-propagated"
            else:
                speed = np.linalg.norm(vv[ok], axis=1)
                src = "radar"
            share = float(np.mean(speed > vmax)) if speed.size else 0.0
            st = _grade(share, 0.01, 0.10)
            checks.append(Check("aliasing", st, f"{100 * share:.1f} % of frames faster than v_max = {vmax:.2f} m/s "
                                f"({src} speed, max {float(speed.max(initial=0)):.2f} m/s)",
                                "" if st == "pass" else "shorten the chirp period (idle + ramp) or use fewer TX for a "
                                "higher v_max, or move slower", {"share": share, "v_max": vmax}))
    else:
        checks.append(Check("radar velocity", "warn", "no radar frames to estimate velocity from", ""))
    if pts_per_frame is not None:
        med_pts = float(np.median(pts_per_frame)) if pts_per_frame.size else 0.0
        st = "pass" if med_pts >= 20 else "warn" if med_pts >= 8 else "fail"
        checks.append(Check("CFAR points", st, f"median {med_pts:.0f} points per frame over {pts_per_frame.size} frames",
                            "" if st == "pass" else "few detections: raise TX power / RX gain, lower the CFAR "
                            "threshold, check the antenna is not covered and the scene has static structure",
                            {"median_points": med_pts}))
    ok_methods, why = _methods(trace, checks)
    calib_bad = {c.name for c in checks if c.status == "fail"} & {"time offset", "extrinsic"}
    st = "fail" if not ok_methods else "warn" if calib_bad else "pass"
    checks.append(Check("methods", st, "expected to work: " + (", ".join(ok_methods) or "none")
                        + (" (once the calibration is fixed)" if calib_bad and ok_methods else "")
                        + (f"; not: {'; '.join(why)}" if why else ""),
                        "fix the failures above first" if st != "pass" else "", {"ok": ok_methods}))
    return DoctorReport(trace=str(trace.path), checks=checks, calibration=cal, methods_ok=ok_methods)


def _has_points(trace) -> bool:
    try:
        trace.points(0)
        return True
    except (UnrioError, IndexError, AttributeError):
        return False


def _pc_velocities(trace, max_frames: int, progress: bool):

    n = trace.n_frames
    idx = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))
    t = np.asarray(trace.radar_t_s, dtype=float)[idx]
    v = np.full((idx.size, 3), np.nan)
    s = np.full(idx.size, np.nan)
    pts = np.zeros(idx.size)
    valid = np.asarray(trace.valid, dtype=bool)
    est = CfarVelocityEstimator(trace.radar)
    it = enumerate(idx)
    if progress:

        it = tqdm(list(it), desc="doctor: CFAR/RANSAC", unit="frame")
    for k, i in it:
        if not valid[i]:
            continue
        m = est(float(t[k]), trace.iq(int(i))) if trace.has_iq else est.from_points(float(t[k]), trace.points(int(i)))
        pts[k] = len(est.last_points.doppler) if est.last_points is not None else 0
        if hasattr(m, "v_radar"):
            v[k] = m.v_radar
            s[k] = float(np.sqrt(max(np.trace(np.asarray(m.cov)) / 3.0, 4e-4)))
    return (t, v, s), pts[valid[idx]]


def _calibration_checks(trace, tv, vv, sv, imu, checks):
    """Fit the calibration with v and with mirrored/negated v; add the offset and extrinsic lines."""
    T = np.asarray(trace.T_body_radar, dtype=float)
    R0 = T[:3, :3]
    sig = np.where(np.isfinite(sv), np.maximum(sv, 0.02), np.nan)
    kw = dict(R_body_radar0=R0, p_body_radar0=T[:3, 3], sigma_v_mps=sig, max_offset_s=0.25)
    fits = {}
    for name, M in (("as is", np.eye(3)), ("negated", -np.eye(3)), ("y mirrored", np.diag([1.0, -1.0, 1.0]))):
        try:
            fits[name] = calibrate(tv, vv @ M.T, imu, source="pc", **kw)
        except UnrioError:
            continue
    cal = fits.get("as is")
    if cal is None:
        checks.append(Check("extrinsic/time offset", "warn", "calibration fit failed (too few usable frames)",
                            "record ≥ 20 s with turns and accelerations"))
        return None, Check("Doppler sign/frame", "warn", "not checked (calibration fit failed)")
    rms = {k: f.residual_rms_mps for k, f in fits.items()}
    best = min(rms, key=rms.get)
    if best != "as is" and rms[best] < 0.6 * rms["as is"]:
        what = "Doppler sign flipped" if best == "negated" else "azimuth/y axis mirrored (left/right swapped: the board's azimuth sign or a left-handed frame)"
        sign = Check("Doppler sign/frame", "fail", f"radar velocity fits the IMU {rms['as is'] / rms[best]:.1f}× "
                     f"better {best} (residual {rms['as is']:.3f} vs {rms[best]:.3f} m/s): {what}",
                     "positive Doppler must mean range increasing and axes FLU: flip the sign (doppler_sign=-1) "
                     "or the y axis", {"residual_rms": rms})
    else:
        sign = Check("Doppler sign/frame", "pass", f"radar velocity agrees with the IMU (residual {rms['as is']:.3f} m/s; "
                     + ", ".join(f"{k} {v:.3f}" for k, v in rms.items() if k != "as is") + ")", values={"residual_rms": rms})

    d_deg = float(np.degrees(Rotation.from_matrix(R0.T @ cal.R_body_radar).magnitude()))
    off, sd = cal.time_offset_s, cal.time_offset_sigma_s
    sd_ok = np.isfinite(sd)
    st_off = "pass" if abs(off) < 0.010 or (sd_ok and abs(off) < 2 * sd) else "warn" if abs(off) < 0.050 else "fail"
    applied = float(getattr(trace, "time_offset_s", 0.0) or 0.0)
    note = f", on top of the {applied * 1e3:+.1f} ms the calibration applied" if applied else ""
    checks.append(Check("time offset", st_off, f"estimated t_imu − t_radar = {off * 1e3:+.1f} ms (σ {sd * 1e3:.1f} ms"
                        f"{note})",
                        "" if st_off == "pass" else "write it with unrio calibrate TRACE -o calib.yaml and run with "
                        "--calib calib.yaml (or fix the trigger/clock)", {"time_offset_s": off, "sigma_s": sd}))
    det_ok = abs(np.linalg.det(R0) - 1.0) < 1e-3 and np.allclose(R0.T @ R0, np.eye(3), atol=1e-3)
    lever = float(np.linalg.norm(T[:3, 3]))
    if not det_ok:
        checks.append(Check("extrinsic", "fail", f"T_body_radar rotation is not a rotation (det {np.linalg.det(R0):.3f})",
                            "fix the calibration file (orthonormal, det +1)"))
    else:
        # 5°: the CFAR/RANSAC velocities themselves read 1–3° rotated on simulated traces (2-row elevation
        # aperture), so a smaller difference is not evidence of a wrong extrinsic; unrio calibrate refines it
        st = "pass" if d_deg < max(5.0, 3 * cal.rotation_sigma_deg) else "warn" if d_deg < 10 else "fail"
        if lever > 1.0:
            st = "warn" if st == "pass" else st
        checks.append(Check("extrinsic", st, f"fit differs from the given T_body_radar by {d_deg:.1f}° "
                            f"(σ {cal.rotation_sigma_deg:.1f}°), lever arm {lever:.2f} m",
                            "" if st == "pass" else "the stated radar→IMU rotation looks wrong: write the fit with "
                            "unrio calibrate and use --calib", {"rotation_diff_deg": d_deg, "lever_m": lever}))
    return cal, sign


def _methods(trace, checks) -> tuple[list[str], list[str]]:
    bad = {c.name for c in checks if c.status == "fail"}
    why: list[str] = []
    ok: list[str] = []
    imu_ok = not ({"IMU rate", "gravity", "timestamps"} & bad)
    radar_ok = not ({"radar rate", "Doppler sign/frame", "aliasing"} & bad)
    if not imu_ok:
        why.append("every method needs a usable IMU on the radar's clock")
    if not radar_ok:
        why.append("radar timing/Doppler/aliasing failures break every front end")
    if imu_ok and radar_ok:
        if "CFAR points" not in bad:
            ok += ["pc", "ekf-rio"]
        else:
            why.append("pc/ekf-rio: too few CFAR points")
        radar = trace.radar
        if radar is not None:
            shape = tuple(radar.iq_shape)
            shipped = [k for k, s in _SHIPPED_SHAPES.items() if s == shape
                       and any(weights_dir().glob(f"*-{k}.safetensors"))]
            if shipped:
                ok += ["grt", "unrio-doppler", "unrio-doppler-unc", "unrio-velocity"]
            else:
                why.append(f"network methods: shipped weights are for {sorted(_SHIPPED_SHAPES.values())}, this radar is "
                           f"{shape} (train or pass --weights)")
        else:
            why.append("network methods need raw IQ (this trace has point clouds only)")
        gt = trace.ground_truth()
        if gt is not None and len(gt):
            ok.append("gt-velocity")
    return ok, why
