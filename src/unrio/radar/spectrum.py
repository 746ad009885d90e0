"""IQ → 4-D radar spectrum ``(doppler, elevation, azimuth, range)`` and its encodings.

These numpy functions are the readable reference; :class:`unrio.radar.spectrum_torch.TorchSpectrum` is the
batched fast path, equal to the reference to float32 rounding (parity-tested), with torch twins of the
encodings.
Steps (paper §III-A, DESIGN.md conventions):

1. optional DC removal: subtract the slow-time (chirp) mean per (tx, rx, sample) — removes the static
   TX→RX coupling and zero-Doppler clutter leakage;
2. optional Hann windows (normalised by their mean) on fast and slow time;
3. range FFT over samples (not shifted: bin k ↔ k·Δr);
4. Doppler FFT over chirps, fftshifted (bin N/2 ↔ 0 m/s; positive = range increasing);
5. optional TDM-MIMO Doppler phase compensation of the later TX slots;
6. virtual-array assembly on the antenna grid (rows top-first, columns toward the radar's right);
7. elevation and azimuth FFTs, zero-padded to the requested sizes, fftshifted;
8. optional range crop to the first N bins.

Bin helpers give range (m) and radial velocity (m/s); the unit direction of each angle bin is
:func:`unrio.geometry.bin_directions`. Angle bins are uniform in sine: azimuth bin ``a`` of ``N_A`` has
``u_y = 2(a − N_A/2)/N_A``, elevation bin ``e`` of ``N_E`` has ``u_z = 2(e − N_E/2)/N_E`` (for λ/2 spacing), so bin indices grow toward the left and upward.
"""

from __future__ import annotations

import numpy as np
import scipy.fft as sfft
from pydantic import BaseModel, ConfigDict, Field

from unrio.errors import FormatError
from unrio.radar.config import AntennaArray, RadarConfig


class SpectrumConfig(BaseModel):
    """How to turn an IQ frame into the cube. Defaults follow the paper (DC removal on, 64 × 64 angles)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dc_removal: bool = True
    range_window: bool = False
    doppler_window: bool = False
    tdm_compensation: bool = True
    elevation_size: int = Field(64, ge=1)
    azimuth_size: int = Field(64, ge=1)
    range_crop: int | None = Field(None, ge=1)


def hann(n: int) -> np.ndarray:
    """Hann window without zero end points, normalised to unit mean."""
    w = np.hanning(n + 2)[1:-1]
    return (w / w.mean()).astype(np.float32)


def check_iq(iq: np.ndarray, cfg: RadarConfig, what: str = "iq") -> np.ndarray:
    """Validate a complex IQ frame (or batch) against the radar config; returns it as complex64."""
    iq = np.asarray(iq)
    if iq.shape[-4:] != cfg.iq_shape or not np.iscomplexobj(iq):
        raise FormatError(f"{what}: expected complex (…, chirp, tx, rx, sample) = (…, "
                          f"{', '.join(map(str, cfg.iq_shape))}) for radar '{cfg.name}', found "
                          f"{iq.dtype} {tuple(iq.shape)}")
    return iq.astype(np.complex64, copy=False)


def range_doppler(iq: np.ndarray, cfg: RadarConfig, spec: SpectrumConfig = SpectrumConfig()) -> np.ndarray:
    """Steps 1–5: complex ``(…, chirp, tx, rx, sample)`` → ``(…, doppler, tx, rx, range)`` complex64."""
    x = check_iq(iq, cfg)
    if spec.dc_removal:
        x = x - x.mean(axis=-4, keepdims=True)
    if spec.range_window:
        x = x * hann(x.shape[-1])
    if spec.doppler_window:
        x = x * hann(x.shape[-4])[:, None, None, None]
    x = np.fft.fft(x, axis=-1)
    x = np.fft.fftshift(np.fft.fft(x, axis=-4), axes=-4)
    if spec.tdm_compensation:
        x = x * tdm_phase(cfg)
    return x.astype(np.complex64, copy=False)


class FastRangeDoppler:
    """Steps 1–5 of :func:`range_doppler` as a reusable callable: the same result (to complex64 rounding,
    parity-tested) with every constant factor precomputed and ``scipy.fft`` in place, for per-frame use (CFAR).

    DC removal and TDM compensation are always applied (``spec``'s windows are honoured); the fftshift of the
    Doppler axis is folded into the windows as ``(−1)^l`` when the chirp count is even. ``dc`` holds the
    chirp mean ``(1, tx, rx, sample)`` of the last frame (the zero-Doppler content DC removal took out).
    """

    def __init__(self, cfg: RadarConfig, spec: SpectrumConfig = SpectrumConfig()) -> None:
        self.cfg = cfg
        n_d, _, _, n_s = cfg.iq_shape
        w = np.ones((n_d, 1, 1, n_s), np.complex64)
        if spec.range_window:
            w = w * hann(n_s)
        if spec.doppler_window:
            w = w * hann(n_d)[:, None, None, None]
        if n_d % 2 == 0:
            w = w * ((-1.0) ** np.arange(n_d))[:, None, None, None]
        self._w_all = w.astype(np.complex64)
        self._shift_by_sign = n_d % 2 == 0
        self._tdm = tdm_phase(cfg)
        self.dc: np.ndarray | None = None

    def __call__(self, iq: np.ndarray) -> np.ndarray:
        """``(chirp, tx, rx, sample)`` → ``(doppler, tx, rx, range)`` complex64."""
        x = check_iq(iq, self.cfg)
        self.dc = x.mean(axis=0, keepdims=True)
        x = (x - self.dc) * self._w_all
        x = sfft.fft(x, axis=-1, overwrite_x=True)
        x = sfft.fft(x, axis=0, overwrite_x=True)
        if not self._shift_by_sign:
            x = sfft.fftshift(x, axes=0)
        x *= self._tdm
        return x.astype(np.complex64, copy=False)


def tdm_phase(cfg: RadarConfig) -> np.ndarray:
    """TDM-MIMO compensation factors ``(doppler, tx, 1, 1)``.

    The chirp of TX slot ``m`` fires ``m·(idle + ramp_end)`` after slot 0, so a target in (signed) Doppler
    bin ``k`` carries an extra phase ``2π k m / (N_loops · N_tx)``; multiplying by the conjugate aligns the
    TX slots before beamforming. Indexed by the tx axis of the IQ (the physical TX), via ``tx_order``.
    """
    n_d = cfg.chirp_loops
    k = np.arange(n_d) - n_d // 2
    ph = np.exp(-2j * np.pi * k[:, None] * cfg.tx_slot[None, :] / (n_d * cfg.n_tx))
    return ph[:, :, None, None].astype(np.complex64)


def virtual_array(rd: np.ndarray, antenna: AntennaArray) -> np.ndarray:
    """Step 6: ``(…, doppler, tx, rx, range)`` → ``(…, doppler, rows, cols, range)`` on the virtual grid."""
    row, col, n_rows, n_cols = antenna.grid_indices
    out = np.zeros(rd.shape[:-3] + (n_rows, n_cols, rd.shape[-1]), dtype=rd.dtype)
    for t in range(antenna.n_tx):
        for r in range(antenna.n_rx):
            out[..., row[t, r], col[t, r], :] = rd[..., t, r, :]
    return out


def angle_fft(va: np.ndarray, elevation_size: int, azimuth_size: int) -> np.ndarray:
    """Step 7: zero-padded, fftshifted elevation and azimuth FFTs of ``(…, doppler, rows, cols, range)``."""
    if va.shape[-3] > elevation_size or va.shape[-2] > azimuth_size:
        raise FormatError(f"angle_fft: expected padding ≥ array size {va.shape[-3:-1]}, found "
                          f"({elevation_size}, {azimuth_size})")
    x = np.fft.fft(va, n=azimuth_size, axis=-2)
    x = np.fft.fft(x, n=elevation_size, axis=-3)
    return np.fft.fftshift(x, axes=(-3, -2)).astype(np.complex64, copy=False)


def spectrum_cube(iq: np.ndarray, cfg: RadarConfig, spec: SpectrumConfig = SpectrumConfig()) -> np.ndarray:
    """The full reference pipeline: IQ ``(…, chirp, tx, rx, sample)`` → cube ``(…, D, E, A, R)`` complex64."""
    rd = range_doppler(iq, cfg, spec)
    if spec.range_crop is not None:
        rd = rd[..., : spec.range_crop]
    return angle_fft(virtual_array(rd, cfg.antenna), spec.elevation_size, spec.azimuth_size)


def range_doppler_power(iq: np.ndarray, cfg: RadarConfig, spec: SpectrumConfig = SpectrumConfig()) -> np.ndarray:
    """Non-coherent range–Doppler map ``(…, doppler, range)``: Σ |X|² over virtual channels (for CFAR)."""
    rd = range_doppler(iq, cfg, spec)
    return (np.abs(rd) ** 2).sum(axis=(-3, -2))


# ---- bin helpers -------------------------------------------------------------------------------------
def range_bins_m(cfg: RadarConfig, n: int | None = None) -> np.ndarray:
    """Range (m) of the first ``n`` range bins (all by default): ``k · Δr``."""
    n = cfg.samples_per_chirp if n is None else n
    return np.arange(n) * cfg.range_resolution_m


def doppler_bins_mps(cfg: RadarConfig) -> np.ndarray:
    """Radial velocity (m/s) of each fftshifted Doppler bin: ``(k − N/2) · Δv``, spanning [−v_max, v_max)."""
    n = cfg.chirp_loops
    return (np.arange(n) - n // 2) * cfg.velocity_resolution_mps


# ---- encodings ---------------------------------------------------------------------------------------
def encode_log_phase(cube: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Paper encoding: ``(log10|X|, sin∠X, cos∠X)`` as a trailing channel axis, float32."""
    mag = np.abs(cube)
    ang = np.angle(cube)
    return np.stack([np.log10(mag + eps), np.sin(ang), np.cos(ang)], axis=-1).astype(np.float32)


def encode_grt(cube: np.ndarray, scale: float = 1e-6) -> np.ndarray:
    """GRT encoding: ``(sqrt(scale·|X|), ∠X mod 2π)`` as a trailing channel axis, float32."""
    return np.stack([np.sqrt(scale * np.abs(cube)), np.mod(np.angle(cube), 2 * np.pi)], axis=-1).astype(np.float32)
