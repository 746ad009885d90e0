"""Classical TI-style point cloud: range–Doppler CFAR + per-detection FFT angle of arrival.

Pipeline of :class:`PointCloudExtractor` (one IQ frame → :class:`~unrio.types.RadarPoints`):

1. range–Doppler map from the front end (:func:`unrio.radar.spectrum.range_doppler`: DC removal, range and
   Doppler FFTs, TDM-MIMO Doppler phase compensation of the later TX slots), non-coherent power
   ``P = Σ |X|²`` over the virtual channels, shape ``(doppler, range)``;
2. 2-D cell-averaging CFAR on ``P`` (:func:`cfar_2d`): the noise level of the cell under test is the mean of
   the training cells of a rectangle around it minus a guard rectangle (CA), or the smaller of the means of
   the training bands before and after it in range (CASO, TI's range-CFAR mode). Doppler is cyclic, range
   is not (edge cells average only the training cells that exist). A cell is detected when
   ``P > noise · 10^(threshold_db/10)``; range bins near the DC/coupling spike and near the anti-alias
   filter edge are excluded;
3. optional peak grouping: a detection must be the maximum of its 3 × 3 (range, Doppler) neighbourhood;
4. per detection, the virtual-array snapshot (:func:`unrio.radar.spectrum.virtual_array` layout, rows
   top-first, columns toward the radar's left after the FFT) is zero-padded to ``(N_e, N_a)`` and
   2-D FFT'd; the peak bin gives the sine coordinates ``u_y = 2k_a/N_a``, ``u_z = 2k_e/N_e`` (signed,
   fftshifted bins, λ/2 spacing, i.e. ``sin θ = ψ/(2π d_λ)`` with ``d_λ = 0.5``), refined by a parabola
   through the peak and its neighbours; ``u_x = √(1 − u_y² − u_z²)``;
5. point = range · u (radar frame, FLU), Doppler of the bin (parabolically refined, m/s, positive = range
   increasing), SNR = 10 log10(P / noise); gated to the main lobe (|azimuth| ≤ 60°, |elevation| ≤ 30°) and
   to a range window; at most ``max_points`` of the highest SNR are kept;
6. diagnostics in ``last`` (:class:`CfarStats`), including the peaks of the chirp-mean (zero-Doppler) range
   profile that DC removal discards — at rest every static return is there, which lets
   :class:`unrio.velocity.pointcloud.CfarVelocityEstimator` report zero velocity instead of an empty cloud.

Defaults follow the TI AWR1843 SDK ``cfarCfg`` (rio-algorithms.md §5) adapted to 2-D and tuned on simulated
static scenes (see tests/radar/test_cfar.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.fft as sfft
from pydantic import BaseModel, ConfigDict, Field
from scipy import ndimage

from unrio.radar.config import RadarConfig
from unrio.radar.spectrum import (
    FastRangeDoppler,
    SpectrumConfig,
    check_iq,
    doppler_bins_mps,
    hann,
    range_doppler,
)
from unrio.types import RadarPoints


class CfarConfig(BaseModel):
    """CFAR + AoA settings. Cell counts are one-sided, per axis ``(range, doppler)``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["ca", "caso"] = "caso"
    training_cells: tuple[int, int] = (8, 4)  #: one-sided training cells (range, doppler)
    guard_cells: tuple[int, int] = (4, 2)  #: one-sided guard cells (range, doppler)
    threshold_db: float = 10.0  #: detection threshold above the noise estimate (dB of power; tuned on sim val)
    peak_grouping: bool = True
    exclude_near_bins: int = Field(6, ge=0)  #: range bins dropped at the near edge (DC / TX–RX coupling)
    exclude_far_bins: int = Field(10, ge=0)  #: range bins dropped at the far edge (anti-alias roll-off)
    #: Doppler bins within ±k of zero dropped: after DC removal they hold only the windowed residue of the
    #: removed mean (ghosts of strong scatterers at 0 m/s), not scatterers. −1 keeps them all.
    exclude_zero_doppler_bins: int = Field(1, ge=-1)
    elevation_fft: int = Field(16, ge=1)  #: elevation FFT size N_e (zero padding)
    azimuth_fft: int = Field(64, ge=1)  #: azimuth FFT size N_a (zero padding)
    refine_angle: bool = True  #: parabolic interpolation of the angle-FFT peak
    refine_doppler: bool = True  #: parabolic interpolation of the Doppler peak
    max_azimuth_deg: float = 60.0  #: main-lobe gate, |azimuth|
    max_elevation_deg: float = 30.0  #: main-lobe gate, |elevation|
    min_range_m: float = 0.3
    max_range_m: float = 100.0
    max_points: int = Field(512, ge=1)
    #: 'scipy': :class:`unrio.radar.spectrum.FastRangeDoppler` (the same steps as :func:`~unrio.radar.spectrum.range_doppler` with ``scipy.fft`` in complex64)
    #: (≈4–5× faster than numpy's complex128 FFT; equality pinned by tests); 'reference': call it directly
    fft_backend: Literal["scipy", "reference"] = "scipy"


def _box_sum_doppler(x: np.ndarray, half: int) -> np.ndarray:
    """Cyclic box sum over axis 0 (Doppler), window ``[-half, half]``."""
    if half == 0:
        return x.copy()
    n = x.shape[0]
    xp = np.concatenate([x[n - half:], x, x[:half]], axis=0) if half < n else np.tile(x, (3, 1))
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(xp, axis=0)], axis=0)
    if half >= n:
        return np.broadcast_to(x.sum(axis=0, keepdims=True) * (2 * half + 1) / n, x.shape).copy()
    return c[2 * half + 1:] - c[: n]


def _range_window_sum(x: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Zero-padded (non-cyclic) sum over range offsets ``[lo, hi]`` (inclusive) along axis 1."""
    n = x.shape[1]
    c = np.concatenate([np.zeros((x.shape[0], 1)), np.cumsum(x, axis=1)], axis=1)
    k = np.arange(n)
    a = np.clip(k + lo, 0, n)
    b = np.clip(k + hi + 1, 0, n)
    return c[:, b] - c[:, a]


def cfar_2d(power: np.ndarray, cfg: CfarConfig) -> tuple[np.ndarray, np.ndarray]:
    """2-D CFAR on a ``(doppler, range)`` power map.

    Returns ``(detections (D, R) bool, noise (D, R) float64)``. Range-edge exclusion and peak grouping are
    applied here. CA: mean over (rectangle − guard rectangle). CASO: the smaller of the means of the two
    range bands ``[-(G+T), -(G+1)]`` and ``[G+1, G+T]`` spanning Doppler ``[-(G_d+T_d), G_d+T_d]``.
    """
    p = np.asarray(power, dtype=np.float64)
    tr, td = cfg.training_cells
    gr, gd = cfg.guard_cells
    ones = np.ones_like(p)
    hd = td + gd
    pd_full = _box_sum_doppler(p, hd)
    od_full = _box_sum_doppler(ones, hd)
    if cfg.mode == "ca":
        s = _range_window_sum(pd_full, -(tr + gr), tr + gr) - _range_window_sum(
            _box_sum_doppler(p, gd), -gr, gr)
        n = _range_window_sum(od_full, -(tr + gr), tr + gr) - _range_window_sum(
            _box_sum_doppler(ones, gd), -gr, gr)
        noise = s / np.maximum(n, 1.0)
    else:
        s_lo = _range_window_sum(pd_full, -(tr + gr), -(gr + 1))
        s_hi = _range_window_sum(pd_full, gr + 1, gr + tr)
        n_lo = _range_window_sum(od_full, -(tr + gr), -(gr + 1))
        n_hi = _range_window_sum(od_full, gr + 1, gr + tr)
        m_lo = np.where(n_lo > 0, s_lo / np.maximum(n_lo, 1.0), np.inf)
        m_hi = np.where(n_hi > 0, s_hi / np.maximum(n_hi, 1.0), np.inf)
        noise = np.minimum(m_lo, m_hi)
    noise = np.maximum(noise, np.finfo(np.float64).tiny)
    det = p > noise * 10.0 ** (cfg.threshold_db / 10.0)
    n_r = p.shape[1]
    det[:, : min(cfg.exclude_near_bins, n_r)] = False
    if cfg.exclude_far_bins:
        det[:, max(n_r - cfg.exclude_far_bins, 0):] = False
    if 0 <= cfg.exclude_zero_doppler_bins < p.shape[0] // 2:
        c0 = p.shape[0] // 2  # fftshifted zero-Doppler bin
        k = cfg.exclude_zero_doppler_bins
        det[c0 - k: c0 + k + 1] = False
    if cfg.peak_grouping:
        local_max = ndimage.maximum_filter(p, size=3, mode=("wrap", "nearest"))
        det &= p >= local_max
    return det, noise


def _parabolic_offset(ym: np.ndarray, y0: np.ndarray, yp: np.ndarray) -> np.ndarray:
    """Vertex offset in (−0.5, 0.5) of the parabola through (−1, ym), (0, y0), (1, yp)."""
    den = ym - 2.0 * y0 + yp
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, 0.5 * (ym - yp) / den, 0.0)
    return np.clip(np.nan_to_num(off), -0.5, 0.5)


@dataclass
class CfarStats:
    """Per-frame diagnostics of the last call (for tuning and reports)."""

    n_bins: int = 0
    n_detections: int = 0
    n_points: int = 0
    n_static: int = 0  #: zero-Doppler (pre-DC-removal) range peaks: static returns seen at rest
    static_power: float = 0.0  #: their summed power
    moving_power: float = 0.0  #: summed power of all range–Doppler CFAR detections (same scale)

    @property
    def share_kept(self) -> float:
        """Share of range–Doppler bins that became points."""
        return self.n_points / self.n_bins if self.n_bins else 0.0


class PointCloudExtractor:
    """One IQ frame ``(chirp, tx, rx, sample)`` → :class:`RadarPoints` in the radar frame (see module doc)."""

    def __init__(self, radar_cfg: RadarConfig, cfar_cfg: CfarConfig | None = None,
                 spectrum_cfg: SpectrumConfig | None = None) -> None:
        self.radar = radar_cfg
        self.cfg = cfar_cfg or CfarConfig()
        # Hann windows on both axes by default (as the TI demo): range/Doppler sidelobes of strong scatterers
        # would otherwise pass CFAR next to the DC-removed zero-Doppler bin as ghosts.
        spec = spectrum_cfg or SpectrumConfig(range_window=True, doppler_window=True)
        # CFAR needs DC removal and TDM compensation (AoA) regardless of what the caller's cube uses.
        self.spec = spec.model_copy(update={"dc_removal": True, "tdm_compensation": True, "range_crop": None})
        self.last = CfarStats()
        row, col, self._n_rows, self._n_cols = radar_cfg.antenna.grid_indices
        self._row, self._col = row, col
        self._doppler_mps = doppler_bins_mps(radar_cfg)
        self._dr = radar_cfg.range_resolution_m
        self._dv = radar_cfg.velocity_resolution_mps
        self._fast_rd = FastRangeDoppler(radar_cfg, self.spec)
        self._w_range = hann(radar_cfg.samples_per_chirp) if self.spec.range_window else None
        self._dc: np.ndarray | None = None

    @property
    def config(self) -> CfarConfig:
        return self.cfg

    def range_doppler(self, iq: np.ndarray) -> np.ndarray:
        """``(chirp, tx, rx, sample)`` → ``(doppler, tx, rx, range)`` complex64, as
        :func:`unrio.radar.spectrum.range_doppler` with this extractor's spectrum config."""
        if self.cfg.fft_backend == "reference":
            return range_doppler(iq, self.radar, self.spec)
        rd = self._fast_rd(iq)
        self._dc = self._fast_rd.dc
        return rd

    def __call__(self, t_s: float, iq: np.ndarray) -> RadarPoints:
        rd = self.range_doppler(iq)  # (D, tx, rx, R)
        power = (rd.real**2 + rd.imag**2).sum(axis=(1, 2), dtype=np.float64)
        pts = self.from_range_doppler(t_s, rd, power)
        if self.cfg.fft_backend == "reference":
            self._dc = check_iq(iq, self.radar).mean(axis=0, keepdims=True)
        self.last.n_static, self.last.static_power = self._static_returns(self._dc[0])
        return pts

    def _static_returns(self, dc: np.ndarray) -> tuple[int, float]:
        """Range peaks of the chirp-mean (zero-Doppler) profile ``Σ_ch |FFT_r(mean_c x)|²`` — what DC removal
        discards. 1-D CASO CFAR along range with this config's range cells, threshold and edge exclusion."""
        cfg = self.cfg
        x = dc * self._w_range if self._w_range is not None else dc
        X = sfft.fft(x, axis=-1)
        prof = (X.real**2 + X.imag**2).sum(axis=(0, 1), dtype=np.float64)[None]  # (1, R)
        tr, gr = cfg.training_cells[0], cfg.guard_cells[0]
        n_lo = _range_window_sum(np.ones_like(prof), -(tr + gr), -(gr + 1))
        n_hi = _range_window_sum(np.ones_like(prof), gr + 1, gr + tr)
        m_lo = np.where(n_lo > 0, _range_window_sum(prof, -(tr + gr), -(gr + 1)) / np.maximum(n_lo, 1), np.inf)
        m_hi = np.where(n_hi > 0, _range_window_sum(prof, gr + 1, gr + tr) / np.maximum(n_hi, 1), np.inf)
        noise = np.maximum(np.minimum(m_lo, m_hi), np.finfo(np.float64).tiny)
        det = (prof > noise * 10.0 ** (cfg.threshold_db / 10.0))[0]
        n_r = det.size
        det[: min(cfg.exclude_near_bins, n_r)] = False
        if cfg.exclude_far_bins:
            det[max(n_r - cfg.exclude_far_bins, 0):] = False
        p = prof[0]
        det &= p >= ndimage.maximum_filter1d(p, size=3, mode="nearest")
        # × N_d²: a zero-Doppler tone's Doppler-FFT power, so it compares with the range–Doppler map's scale
        return int(det.sum()), float(p[det].sum()) * self.radar.chirp_loops**2

    def from_range_doppler(self, t_s: float, rd: np.ndarray, power: np.ndarray) -> RadarPoints:
        """Steps 2–5 on a precomputed range–Doppler cube ``(D, tx, rx, R)`` and its power ``(D, R)``."""
        cfg = self.cfg
        n_d, n_r = power.shape
        det, noise = cfar_2d(power, cfg)
        d_idx, r_idx = np.nonzero(det)
        self.last = CfarStats(n_bins=n_d * n_r, n_detections=int(d_idx.size),
                              moving_power=float(power[d_idx, r_idx].sum()))
        if d_idx.size == 0:
            return _empty(t_s)
        snr_db = 10.0 * np.log10(power[d_idx, r_idx] / noise[d_idx, r_idx])
        range_m = r_idx * self._dr
        keep = (range_m >= cfg.min_range_m) & (range_m <= cfg.max_range_m)
        d_idx, r_idx, snr_db, range_m = d_idx[keep], r_idx[keep], snr_db[keep], range_m[keep]
        if d_idx.size > 4 * cfg.max_points:  # AoA only for the strongest candidates
            top = np.argsort(-snr_db)[: 4 * cfg.max_points]
            d_idx, r_idx, snr_db, range_m = d_idx[top], r_idx[top], snr_db[top], range_m[top]
        if d_idx.size == 0:
            return _empty(t_s)
        # Doppler (m/s), parabolic refinement on log power (cyclic neighbours).
        dop = self._doppler_mps[d_idx].astype(np.float64)
        if cfg.refine_doppler:
            lp = np.log(np.maximum(power, 1e-30))
            off = _parabolic_offset(lp[(d_idx - 1) % n_d, r_idx], lp[d_idx, r_idx], lp[(d_idx + 1) % n_d, r_idx])
            dop = dop + off * self._dv
        # AoA: virtual snapshot per detection → zero-padded 2-D FFT.
        snap = np.zeros((d_idx.size, self._n_rows, self._n_cols), dtype=np.complex64)
        snap[:, self._row, self._col] = rd[d_idx, :, :, r_idx]  # (n, tx, rx) → grid cells
        n_e, n_a = max(cfg.elevation_fft, self._n_rows), max(cfg.azimuth_fft, self._n_cols)
        spec = np.abs(sfft.fftshift(sfft.fft2(snap, s=(n_e, n_a)), axes=(1, 2)))
        flat = spec.reshape(d_idx.size, -1).argmax(axis=1)
        ke, ka = np.unravel_index(flat, (n_e, n_a))
        ke_f, ka_f = ke.astype(np.float64), ka.astype(np.float64)
        if cfg.refine_angle:
            i = np.arange(d_idx.size)
            la = np.log(np.maximum(spec, 1e-30))
            ka_f = ka_f + _parabolic_offset(la[i, ke, (ka - 1) % n_a], la[i, ke, ka], la[i, ke, (ka + 1) % n_a])
            if n_e > 1 and self._n_rows > 1:
                ke_f = ke_f + _parabolic_offset(la[i, (ke - 1) % n_e, ka], la[i, ke, ka],
                                                la[i, (ke + 1) % n_e, ka])
        u_y = 2.0 * (ka_f - n_a // 2) / n_a
        u_z = 2.0 * (ke_f - n_e // 2) / n_e if self._n_rows > 1 else np.zeros_like(u_y)
        r2 = u_y**2 + u_z**2
        ok = r2 < 1.0
        u_x = np.sqrt(np.clip(1.0 - r2, 0.0, None))
        az = np.degrees(np.arctan2(u_y, u_x))
        el = np.degrees(np.arcsin(np.clip(u_z, -1.0, 1.0)))
        ok &= (np.abs(az) <= cfg.max_azimuth_deg) & (np.abs(el) <= cfg.max_elevation_deg)
        if not ok.any():
            return _empty(t_s)
        u = np.stack([u_x, u_y, u_z], axis=1)[ok]
        rng, dop, snr = range_m[ok], dop[ok], snr_db[ok]
        if rng.size > cfg.max_points:
            top = np.argsort(-snr)[: cfg.max_points]
            u, rng, dop, snr = u[top], rng[top], dop[top], snr[top]
        self.last.n_points = int(rng.size)
        return RadarPoints(t_s=float(t_s), xyz=(u * rng[:, None]).astype(np.float64),
                           doppler=dop.astype(np.float64), snr=snr.astype(np.float64))


def _empty(t_s: float) -> RadarPoints:
    return RadarPoints(t_s=float(t_s), xyz=np.zeros((0, 3)), doppler=np.zeros(0), snr=np.zeros(0))
