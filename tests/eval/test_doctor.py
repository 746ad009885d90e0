"""``unrio doctor`` on a clean simulated trace (every check passes) and with each fault injected by a small
wrapper (each caught by the right check with the right message).

Fault table (check → injected fault):
    IMU rate        IMU timestamps in milliseconds
    timestamps      radar and IMU on different clocks (IMU epoch + 1000 s); non-monotonic stamps dropped
    gravity         accelerometer in g; gyro in deg/s
    static start    recording starts in motion (first 3 s cut)
    invalid frames  20 % of frames flagged (lost packets)
    gaps            1.5 s of radar frames missing
    Doppler sign    velocity negated (with ground truth; and without it, via the IMU fit)
    Doppler frame   y axis mirrored (azimuth sign), without ground truth
    time offset     IMU clock 120 ms ahead
    extrinsic       stated T_body_radar rotated by 25° in yaw
    aliasing        a radar config with v_max below the speed
    CFAR points     IQ replaced by receiver noise
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from unrio.datasets.registry import open_trace
from unrio.datasets.trace import Trace, TraceMeta
from unrio.eval.doctor import _pc_velocities, run_doctor
from unrio.sim.suites import load_suite, simulate_trace
from unrio.types import GroundTruth, ImuSamples


class Faulty(Trace):
    """A view of a trace with one thing broken (each keyword replaces or transforms one part)."""

    def __init__(self, inner, *, imu=None, radar=None, T_body_radar=None, valid=None, keep=None, gt=True,
                 iq=None, skipped=None):
        self.inner, self._imu, self._valid, self._iq = inner, imu, valid, iq
        self.path, self.radar = inner.path, radar or inner.radar
        self.T_body_radar = inner.T_body_radar if T_body_radar is None else T_body_radar
        self.meta = TraceMeta(inner.meta.kind, inner.meta.name)
        self._keep = np.arange(inner.n_frames) if keep is None else np.asarray(keep)
        self._gt = gt
        if skipped:
            self.skipped.update(skipped)

    @property
    def radar_t_s(self):
        return np.asarray(self.inner.radar_t_s)[self._keep]

    @property
    def valid(self):
        return (np.asarray(self.inner.valid) if self._valid is None else self._valid)[self._keep]

    def iq(self, i):
        x = self.inner.iq(int(self._keep[i]))
        return x if self._iq is None else self._iq(x)

    def imu(self):
        return self.inner.imu() if self._imu is None else self._imu

    def ground_truth(self):
        g = self.inner.ground_truth()
        if not self._gt or g is None:
            return None
        pos = {int(k): j for j, k in enumerate(self._keep)}
        rows = [r for r, fi in enumerate(g.frame_index) if int(fi) in pos]
        return GroundTruth(g.t_s[rows], np.array([pos[int(g.frame_index[r])] for r in rows]), g.p_world_radar[rows],
                           g.R_world_radar[rows], g.v_radar[rows], g.w_radar[rows])


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    cfg = load_suite("indoor-mixed").model_copy(update={"name": "ti-doctor", "trajectory_kinds": ("mixed",),
                                                        "dynamic_fraction": 0.0, "speed_scale": 0.6})
    p = simulate_trace(tmp_path_factory.mktemp("doctor"), cfg, split="test", index=0, duration_s=9.0)
    tr = open_trace(p)
    (t, v, s), _ = _pc_velocities(tr, 10**6, False)
    return tr, (t, v, s)


def _doc(tr, vel, **kw):
    return run_doctor(tr, velocities=vel, **kw)


def test_clean_trace_all_pass(clean):
    tr, _ = clean
    rep = run_doctor(tr)  # runs CFAR/RANSAC itself
    assert [c.name for c in rep.checks if c.status != "pass"] == [], rep.text()
    assert "pc" in rep.methods_ok and "unrio-velocity" in rep.methods_ok


def _imu(tr, t=None, acc=None, gyro=None):
    m = tr.imu()
    return ImuSamples(m.t_s if t is None else t, m.acc if acc is None else acc, m.gyro if gyro is None else gyro)


def _fails(rep, name, *words):
    c = rep.by_name(name)
    assert c.status == "fail", rep.text()
    for w in words:
        assert w in c.message + c.todo, c.line()


def test_imu_in_milliseconds(clean):
    tr, vel = clean
    rep = _doc(Faulty(tr, imu=_imu(tr, t=tr.imu().t_s * 1e3)), vel, calibrate_fit=False)
    _fails(rep, "IMU rate", "milliseconds")
    _fails(rep, "timestamps", "IMU timestamps look like milliseconds")


def test_different_clocks_and_dropped_stamps(clean):
    tr, vel = clean
    rep = _doc(Faulty(tr, imu=_imu(tr, t=tr.imu().t_s + 1000.0)), vel, calibrate_fit=False)
    _fails(rep, "timestamps", "one clock")
    rep = _doc(Faulty(tr, skipped={"radar_ts_nonmonotonic": 4}), vel, calibrate_fit=False)
    assert rep.by_name("timestamps").status == "warn" and "radar_ts_nonmonotonic" in rep.by_name("timestamps").message


def test_accelerometer_in_g_and_gyro_in_deg(clean):
    tr, vel = clean
    _fails(_doc(Faulty(tr, imu=_imu(tr, acc=tr.imu().acc / 9.81)), vel, calibrate_fit=False), "gravity", "in g")
    _fails(_doc(Faulty(tr, imu=_imu(tr, gyro=np.degrees(tr.imu().gyro))), vel, calibrate_fit=False),
           "gravity", "deg/s")


def test_no_static_start(clean):
    tr, vel = clean
    m = tr.imu()
    k = m.t_s >= m.t_s[0] + 3.0
    keep = np.flatnonzero(np.asarray(tr.radar_t_s) >= m.t_s[0] + 3.0)
    rep = _doc(Faulty(tr, imu=ImuSamples(m.t_s[k], m.acc[k], m.gyro[k]), keep=keep),
               tuple(x[keep] for x in vel), calibrate_fit=False)
    _fails(rep, "static start", "at rest")


def test_invalid_frames(clean):
    tr, vel = clean
    v = np.ones(tr.n_frames, bool)
    v[::5] = False
    _fails(_doc(Faulty(tr, valid=v), vel, calibrate_fit=False), "invalid frames", "20.")


def test_radar_gap(clean):
    tr, vel = clean
    keep = np.r_[0:100, 130:tr.n_frames]
    rep = _doc(Faulty(tr, keep=keep), tuple(x[keep] for x in vel), calibrate_fit=False)
    c = rep.by_name("gaps")
    assert c.status in ("warn", "fail") and "1 radar gap" in c.message


def test_doppler_sign_flip_with_and_without_ground_truth(clean):
    tr, (t, v, s) = clean
    _fails(_doc(tr, (t, -v, s), calibrate_fit=False), "Doppler sign/frame", "sign flipped")
    _fails(_doc(Faulty(tr, gt=False), (t, -v, s)), "Doppler sign/frame", "sign flipped")


def test_mirrored_azimuth_without_ground_truth(clean):
    tr, (t, v, s) = clean
    _fails(_doc(Faulty(tr, gt=False), (t, v * np.array([1.0, -1.0, 1.0]), s)), "Doppler sign/frame", "mirrored")


def test_time_offset(clean):
    tr, vel = clean
    rep = _doc(Faulty(tr, imu=_imu(tr, t=tr.imu().t_s + 0.120)), vel)
    _fails(rep, "time offset", "+1", "unrio calibrate")
    assert rep.calibration.time_offset_s == pytest.approx(0.120, abs=0.015)


def test_wrong_extrinsic(clean):
    tr, vel = clean
    T = np.array(tr.T_body_radar, dtype=float)
    T[:3, :3] = Rotation.from_euler("z", 25, degrees=True).as_matrix() @ T[:3, :3]
    _fails(_doc(Faulty(tr, T_body_radar=T), vel), "extrinsic", "looks wrong")


def test_aliasing(clean):
    tr, vel = clean
    slow = tr.radar.model_copy(update={"idle_time_s": 700e-6, "frame_period_s": 0.25})
    rep = _doc(Faulty(tr, radar=slow), vel, calibrate_fit=False)
    _fails(rep, "aliasing", "v_max")


def test_few_cfar_points(clean):
    tr, _ = clean
    rng = np.random.default_rng(0)

    def noise(x):
        return (rng.normal(0, 3, x.shape) + 1j * rng.normal(0, 3, x.shape)).astype(np.complex64)

    rep = run_doctor(Faulty(tr, iq=noise), max_frames=30, calibrate_fit=False)
    _fails(rep, "CFAR points", "few detections")
    assert "pc" not in rep.methods_ok
