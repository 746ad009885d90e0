"""Realism statistics of radar data: ONE implementation, applied to real recordings and to simulated traces.

Definitions follow ``../shared/notes/realism.md`` (indoor, ``iq1m-indoor`` preset for the simulator, the
project's default CFAR unless stated):

* :func:`range_doppler_map` — power summed non-coherently over virtual channels, ``(doppler, range)``,
  Doppler fftshifted; "raw" = no DC removal and no window, "processed" = DC removal + Hann on both axes.
* :func:`noise_floor` — per range bin, the median over Doppler bins more than 3 bins from zero Doppler.
* :func:`static_cnr_db` — zero-Doppler power over that floor (raw map), median (and p90) over range bins
  6 … N−10 (radar at rest).
* :func:`floor_slope_db` — processed map: mean floor (dB) of the last 40 minus the first 20 of the range bins
  6 … N−10 (far minus near).
* :func:`channel_error` — on the dominant return of the processed map (zero-Doppler ±1 excluded), after TDM
  Doppler compensation: residual std of a linear-phase fit across the virtual array (phase, °, ddof = number
  of fit parameters) and the std of the channel amplitudes (dB, ddof 1).
* :func:`point_stats` — per-frame point clouds: points/frame (all and gated to |az| ≤ 60°, |el| ≤ 30°),
  |azimuth| median and shares within ±15/30/45°, static-world outlier share (|Doppler − static Doppler| >
  0.15 m/s) pooled, by range and by |azimuth|. The static Doppler comes from the RANSAC/LSQ fit for real
  data and from the true radar velocity for simulated data.
* :func:`velocity_errors` — CFAR/RANSAC ego-velocity error per axis (RMS) against the truth.

Readers for the real data in ``../shared/realdata``: :func:`openradar_frame` (OpenRadar raw frames) and
:func:`rio_bag_points` (the RIO IWR6843AOP bag through :class:`unrio.datasets.rosbag.RosbagTrace`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from unrio.radar.config import AntennaArray, RadarConfig
from unrio.radar.spectrum import hann, tdm_phase
from unrio.types import RadarPoints

REALDATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "realdata"
OUTLIER_MPS = 0.15
GATE_AZ_DEG, GATE_EL_DEG = 60.0, 30.0
RANGE_EDGES_M = (0.0, 2.0, 4.0, 6.0, 9.0, np.inf)
AZ_EDGES_DEG = (0.0, 15.0, 30.0, 45.0, 60.0)

#: the OpenRadar notebooks' chirp configuration (SOURCE.md); ADC start is not stated (6 µs assumed)
OPENRADAR_CONFIG = RadarConfig(
    name="openradar-example", start_frequency_hz=77.4201e9, frequency_slope_hz_per_s=60e12,
    adc_sample_rate_hz=2.5e6, samples_per_chirp=128, chirp_loops=128, tx_order=(0, 1), rx_count=4,
    idle_time_s=30e-6, ramp_end_time_s=62e-6, adc_start_time_s=6e-6, frame_period_s=0.1,
    antenna=AntennaArray(tx=((0, 0), (4, 0)), rx=((0, 0), (1, 0), (2, 0), (3, 0)), name="2x4-ula"))


# ---- readers ------------------------------------------------------------------------------------------
def openradar_frame(path: str | Path) -> np.ndarray:
    """An OpenRadar ``.npy`` frame as complex IQ ``(chirp, channel, sample)``: ``(128, 8, 128)`` for
    ``doppler_example_1`` (channel = tx·4 + rx), ``(128, 1, 128)`` for ``simple_frame_1``. Real and imaginary
    parts are stored as unsigned 16-bit values (x > 32767 → x − 65536)."""
    raw = np.load(path)
    def signed(u: np.ndarray) -> np.ndarray:
        u = u.astype(np.float64)
        return np.where(u > 32767, u - 65536, u)
    iq = signed(raw.real) + 1j * signed(raw.imag)
    return (iq if iq.ndim == 3 else iq[:, None, :]).astype(np.complex64)


def rio_bag_points(path: Path | None = None) -> tuple[list[RadarPoints], float]:
    """All scans of the RIO demo bag (radar frame of the TI driver's points) and the scan rate (Hz)."""
    from unrio.datasets.rosbag import RosbagTrace

    rio = REALDATA / "rio"
    tr = RosbagTrace(path or rio / "ti_mmwave_rospkg_demo.bag", rio / "calib_ti_mmwave_rospkg_dataset.yaml")
    return [tr.points(i) for i in range(tr.n_frames)], 1.0 / float(np.median(np.diff(tr.radar_t_s)))


# ---- maps and floors ----------------------------------------------------------------------------------
def range_doppler_map(iq: np.ndarray, processed: bool) -> np.ndarray:
    """``(doppler, range)`` power of IQ ``(chirp, [tx, rx | channel], sample)``, Σ |X|² over channels."""
    x = np.asarray(iq, np.complex128)
    x = x.reshape(x.shape[0], -1, x.shape[-1])
    if processed:
        x = x - x.mean(axis=0, keepdims=True)
        x = x * hann(x.shape[-1]) * hann(x.shape[0])[:, None, None]
    X = np.fft.fftshift(np.fft.fft(np.fft.fft(x, axis=-1), axis=0), axes=0)
    return (np.abs(X) ** 2).sum(axis=1)


def noise_floor(p: np.ndarray) -> np.ndarray:
    """Per range bin: median over Doppler bins more than 3 bins from zero Doppler."""
    k = np.arange(p.shape[0]) - p.shape[0] // 2
    return np.median(p[np.abs(k) > 3], axis=0)


def static_cnr_db(p_raw: np.ndarray) -> tuple[float, float]:
    """(median, p90) over range bins 6 … N−10 of zero-Doppler power / floor (dB), raw map."""
    r = 10 * np.log10(p_raw[p_raw.shape[0] // 2] / noise_floor(p_raw))[6:p_raw.shape[1] - 10]
    return float(np.median(r)), float(np.percentile(r, 90))


def floor_slope_db(p_proc: np.ndarray) -> float:
    """Far minus near noise floor (dB) of the processed map over range bins 6 … N−10 (last 40 − first 20)."""
    f = 10 * np.log10(noise_floor(p_proc))[6:p_proc.shape[1] - 10]
    return float(f[-40:].mean() - f[:20].mean())


def peak_to_median_db(p_raw: np.ndarray) -> float:
    return float(10 * np.log10(p_raw.max() / np.median(p_raw)))


def channel_error(iq: np.ndarray, cfg: RadarConfig) -> tuple[float, float]:
    """(phase °, amplitude dB) error across the virtual array on the dominant return (module doc).

    ``iq (chirp, tx, rx, sample)``. The steering phase is removed with the peak of a zero-padded angle FFT,
    then a linear phase in (az, el) is fitted to the (small) residual."""
    x = np.asarray(iq, np.complex64)
    L = x.shape[0]
    x = (x - x.mean(axis=0, keepdims=True)) * hann(x.shape[-1]) * hann(L)[:, None, None, None]
    X = np.fft.fftshift(np.fft.fft(np.fft.fft(x, axis=-1), axis=0), axes=0) * tdm_phase(cfg)
    p = (np.abs(X) ** 2).sum(axis=(1, 2))
    k = np.arange(L) - L // 2
    p[np.abs(k) <= 1] = 0
    d, r = np.unravel_index(int(np.argmax(p)), p.shape)
    snap = X[d, :, :, r].reshape(-1)
    pos = cfg.antenna.virtual_positions().reshape(-1, 2).astype(float)  # (az, el) in λ/2 units
    # coarse steering from a padded FFT over the azimuth positions (el via the residual fit below)
    u = np.linspace(-1, 1, 1025)
    steer = np.exp(-1j * np.pi * np.outer(u, pos[:, 0]))
    u0 = u[int(np.argmax(np.abs(steer @ snap)))]
    z = snap * np.exp(-1j * np.pi * u0 * pos[:, 0])
    z = z * np.exp(-1j * np.angle(z.sum()))
    ph = np.angle(z)
    cols = [pos[:, 0], np.ones(len(ph))] + ([pos[:, 1]] if np.ptp(pos[:, 1]) > 0 else [])
    A = np.stack(cols, axis=1)
    c, *_ = np.linalg.lstsq(A, ph, rcond=None)
    res = ph - A @ c
    amp = 20 * np.log10(np.abs(snap))
    return float(np.degrees(res.std(ddof=A.shape[1]))), float(amp.std(ddof=1))


# ---- point clouds -------------------------------------------------------------------------------------
@dataclass
class PointStats:
    """Pooled statistics of point clouds (see the module doc); ``n_frames`` moving frames used."""

    n_frames: int = 0
    points_per_frame: float = 0.0
    gated_per_frame: float = 0.0
    az_median_deg: float = 0.0
    az_share: tuple[float, float, float] = (0.0, 0.0, 0.0)
    outlier_share: float = 0.0
    outlier_by_range: list[float] = field(default_factory=list)
    outlier_by_az: list[float] = field(default_factory=list)
    n_by_range: list[int] = field(default_factory=list)
    far_near_ratio: float = float("nan")  #: outlier share beyond 5 m ÷ below 2 m


def _angles(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = np.linalg.norm(xyz, axis=1)
    u = xyz / np.maximum(r, 1e-12)[:, None]
    az = np.degrees(np.arctan2(u[:, 1], u[:, 0]))
    el = np.degrees(np.arcsin(np.clip(u[:, 2], -1, 1)))
    return r, az, el


def point_stats(clouds: list[RadarPoints], v_radar: list[np.ndarray | None],
                v_max_mps: float | None = None) -> PointStats:
    """Pooled statistics over frames; ``v_radar[i]`` is the radar velocity (radar frame) that defines the
    static-world Doppler ``−u·v`` of frame i (None: the frame is skipped). With ``v_max_mps`` the residual is
    wrapped into [−v_max, v_max) (frames above the unambiguous velocity: the static Doppler aliases)."""
    n_all, n_gate, az_all, res_all, r_all = [], [], [], [], []
    for pts, v in zip(clouds, v_radar, strict=True):
        if v is None:
            continue
        r, az, el = _angles(pts.xyz)
        gate = (np.abs(az) <= GATE_AZ_DEG) & (np.abs(el) <= GATE_EL_DEG) & (r > 0)
        n_all.append(len(r))
        n_gate.append(int(gate.sum()))
        u = pts.xyz[gate] / r[gate, None]
        res = pts.doppler[gate] + u @ np.asarray(v, float)
        if v_max_mps is not None:
            res = (res + v_max_mps) % (2 * v_max_mps) - v_max_mps
        res_all.append(res)
        az_all.append(np.abs(az[gate]))
        r_all.append(r[gate])
    if not n_all:
        return PointStats()
    az_a = np.concatenate(az_all)
    res = np.abs(np.concatenate(res_all))
    rr = np.concatenate(r_all)
    out = res > OUTLIER_MPS
    by_r, n_r = [], []
    for lo, hi in zip(RANGE_EDGES_M[:-1], RANGE_EDGES_M[1:], strict=True):
        m = (rr >= lo) & (rr < hi)
        by_r.append(float(out[m].mean()) if m.any() else float("nan"))
        n_r.append(int(m.sum()))
    by_az = []
    for lo, hi in zip(AZ_EDGES_DEG[:-1], AZ_EDGES_DEG[1:], strict=True):
        m = (az_a >= lo) & (az_a < hi)
        by_az.append(float(out[m].mean()) if m.any() else float("nan"))
    far, near = out[rr > 5.0], out[rr < 2.0]
    ratio = float(far.mean() / near.mean()) if far.size and near.size and near.mean() > 0 else float("nan")
    return PointStats(n_frames=len(n_all), points_per_frame=float(np.mean(n_all)), far_near_ratio=ratio,
                      gated_per_frame=float(np.mean(n_gate)), az_median_deg=float(np.median(az_a)),
                      az_share=tuple(float((az_a <= a).mean()) for a in (15.0, 30.0, 45.0)),
                      outlier_share=float(out.mean()), outlier_by_range=by_r, outlier_by_az=by_az, n_by_range=n_r)


def ransac_velocities(clouds: list[RadarPoints], min_speed_mps: float = 0.1) -> list[np.ndarray | None]:
    """Per frame the RANSAC/LSQ ego-velocity (REVE defaults of :class:`PointCloudVelocityEstimator`), None for
    rejected or (near-)stationary frames (|v| < ``min_speed_mps``)."""
    from unrio.velocity.measurement import VelocityMeasurement
    from unrio.velocity.pointcloud import PointCloudVelocityEstimator

    est = PointCloudVelocityEstimator()
    out: list[np.ndarray | None] = []
    for pts in clouds:
        m = est.estimate(pts)
        ok = isinstance(m, VelocityMeasurement) and np.linalg.norm(m.v_radar) >= min_speed_mps
        out.append(np.asarray(m.v_radar) if ok else None)
    return out


def velocity_errors(estimates: list[np.ndarray | None], truth: list[np.ndarray]) -> tuple[np.ndarray, int]:
    """Per-axis RMS error (m/s) of the accepted estimates and how many there were."""
    e = np.array([m - t for m, t in zip(estimates, truth, strict=True) if m is not None]).reshape(-1, 3)
    return (np.sqrt(np.mean(e**2, axis=0)) if len(e) else np.full(3, np.nan)), len(e)
