"""IQ → 4-D radar spectrum ``(doppler, elevation, azimuth, range)`` and its encodings.

The numpy functions are the readable reference; :class:`TorchSpectrum` (built lazily — importing this module
does not import torch) is the batched fast path, equal to the reference to float32 rounding, with torch
twins of the encodings (:func:`encode_log_phase_torch`, :func:`encode_grt_torch`).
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
from pydantic import BaseModel, ConfigDict, Field

from unrio.errors import FormatError
from unrio.radar.config import AntennaArray, RadarConfig


class SpectrumConfig(BaseModel):
    """How to turn an IQ frame into the cube. Defaults follow the paper (DC removal on, 64 × 64 angles)."""

    model_config = ConfigDict(frozen=True)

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


def tdm_phase(cfg: RadarConfig) -> np.ndarray:
    """TDM-MIMO compensation factors ``(doppler, tx, 1, 1)``.

    The chirp of TX slot ``m`` fires ``m·(idle + ramp_end)`` after slot 0, so a target in (signed) Doppler
    bin ``k`` carries an extra phase ``2π k m / (N_loops · N_tx)``; multiplying by the conjugate aligns the
    TX slots before beamforming. Indexed by the tx axis of the IQ (the physical TX), via ``tx_order``.
    """
    n_d = cfg.chirp_loops
    k = np.arange(n_d) - n_d // 2
    slot = np.empty(cfg.n_tx)
    for s, tx in enumerate(cfg.tx_order):
        slot[tx] = s
    ph = np.exp(-2j * np.pi * k[:, None] * slot[None, :] / (n_d * cfg.n_tx))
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


# ---- batched torch path ------------------------------------------------------------------------------
# torch is imported lazily: numpy-only users of this module (CFAR, the simulator) never pay for it.
# ``TorchSpectrum`` is built on first access through the module ``__getattr__`` below.

#: angle transform used by :class:`TorchSpectrum` when ``angle_method="auto"``: a dense per-Doppler DFT
#: matmul (the 12 virtual channels → padded (E, A) grid, TDM phase and fftshift folded in) beat the
#: zero-padded FFT path at every paper size on 2 CPU cores (64 × 64: 153 ms vs 1.4 s per frame), because
#: only 12 of the E·A inputs are non-zero. The FFT path stays for grids larger than this.
AUTO_MATMUL_MAX_BINS = 16384


def _virtual_channel_map(antenna: AntennaArray) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Flat (tx·n_rx + rx) channel → flat grid cell (row·n_cols + col), duplicates resolved "later wins".

    Returns ``(channels, cells, n_rows, n_cols)``: the channels that survive and the cells they fill.
    """
    row, col, n_rows, n_cols = antenna.grid_indices
    winner: dict[int, int] = {}
    for t in range(antenna.n_tx):
        for r in range(antenna.n_rx):
            winner[int(row[t, r] * n_cols + col[t, r])] = t * antenna.n_rx + r
    cells = np.array(sorted(winner), dtype=np.int64)
    chans = np.array([winner[c] for c in cells], dtype=np.int64)
    return chans, cells, n_rows, n_cols


def _slow_fast_weights(cfg: RadarConfig, spec: SpectrumConfig) -> np.ndarray:
    """``(chirp, 1, 1, sample)`` weights: Hann windows times the ``exp(2πj·l·⌊N/2⌋/N)`` modulation that
    makes the Doppler FFT come out already fftshifted (bin ``k`` of the FFT ↔ fftshifted bin ``k``)."""
    n_d, n_s = cfg.chirp_loops, cfg.samples_per_chirp
    wd = hann(n_d).astype(np.complex128) if spec.doppler_window else np.ones(n_d, np.complex128)
    wr = hann(n_s).astype(np.float64) if spec.range_window else np.ones(n_s)
    wd = wd * np.exp(2j * np.pi * np.arange(n_d) * (n_d // 2) / n_d)
    return (wd[:, None, None, None] * wr[None, None, None, :]).astype(np.complex64)


def _angle_matrix(cfg: RadarConfig, spec: SpectrumConfig) -> np.ndarray:
    """``(doppler, E·A, tx·rx)`` complex64: the fftshifted, zero-padded 2-D angle DFT of the virtual array,
    with the TDM phase of each channel's TX folded in (and duplicate channels zeroed, "later wins")."""
    row, col, _, _ = cfg.antenna.grid_indices
    chans, _, _, _ = _virtual_channel_map(cfg.antenna)
    n_e, n_a = spec.elevation_size, spec.azimuth_size
    fe = (np.arange(n_e) - n_e // 2)[:, None, None]                      # fftshifted bin frequencies
    fa = (np.arange(n_a) - n_a // 2)[None, :, None]
    r = row.reshape(-1)[None, None, :]
    c = col.reshape(-1)[None, None, :]
    m = np.exp(-2j * np.pi * (fe * r / n_e + fa * c / n_a)).reshape(n_e * n_a, -1)
    keep = np.zeros(m.shape[1], dtype=bool)
    keep[chans] = True
    m = m * keep[None, :]
    if spec.tdm_compensation:
        ph = tdm_phase(cfg)[:, :, 0, 0]                                   # (doppler, tx)
        ph = np.repeat(ph, cfg.n_rx, axis=1)                              # (doppler, tx·rx)
        return (m[None, :, :] * ph[:, None, :]).astype(np.complex64)
    return np.broadcast_to(m[None], (cfg.chirp_loops,) + m.shape).astype(np.complex64)


def _fft_phase(cfg: RadarConfig, spec: SpectrumConfig) -> np.ndarray:
    """``(doppler, tx·rx, 1)`` complex64 for the FFT angle path: TDM phase times the modulation that makes
    the zero-padded angle FFTs come out fftshifted."""
    row, col, _, _ = cfg.antenna.grid_indices
    n_e, n_a = spec.elevation_size, spec.azimuth_size
    shift = np.exp(2j * np.pi * (row * (n_e // 2) / n_e + col * (n_a // 2) / n_a)).reshape(-1)
    ph = np.repeat(tdm_phase(cfg)[:, :, 0, 0], cfg.n_rx, axis=1) if spec.tdm_compensation else \
        np.ones((cfg.chirp_loops, cfg.n_tx * cfg.n_rx), np.complex64)
    return (ph * shift[None, :])[:, :, None].astype(np.complex64)


def _build_torch_spectrum():  # noqa: C901 - one class body
    import torch

    class TorchSpectrum(torch.nn.Module):
        """Batched fast path of :func:`spectrum_cube` (CPU, or CUDA after ``.to(device)``); plain torch ops.

        ``forward(iq)``: complex64 IQ ``(B, chirp, tx, rx, sample)`` (or one frame without ``B``; a numpy
        array is accepted and moved to the module's device) → cube ``(B, D, E, A, R)`` complex64, equal to
        the numpy reference to float32 rounding. All constant factors are precomputed buffers: the slow/
        fast-time weights (Hann windows and the Doppler fftshift as a modulation), and either

        * ``angle_method="matmul"``: one ``(D, E·A, tx·rx)`` matrix per Doppler bin holding the TDM phase,
          the virtual-array placement, zero padding and fftshift — the angle step is a single batched
          complex matmul writing the contiguous cube; or
        * ``angle_method="fft"``: a per-(Doppler, channel) phase (TDM × fftshift modulation), a scatter of
          the channels onto the virtual grid (``index_copy_``) and two zero-padded 1-D FFTs (azimuth on the
          occupied rows first, then elevation).

        ``"auto"`` picks matmul when ``E·A ≤ AUTO_MATMUL_MAX_BINS``.
        """

        def __init__(self, cfg: RadarConfig, spec: SpectrumConfig = SpectrumConfig(),
                     angle_method: str = "auto") -> None:
            super().__init__()
            if angle_method not in ("auto", "matmul", "fft"):
                raise ValueError(f"TorchSpectrum: angle_method: expected 'auto', 'matmul' or 'fft', "
                                 f"found {angle_method!r}")
            _, _, n_rows, n_cols = cfg.antenna.grid_indices
            if n_rows > spec.elevation_size or n_cols > spec.azimuth_size:
                raise FormatError(f"TorchSpectrum: expected padding ≥ array size ({n_rows}, {n_cols}), found "
                                  f"({spec.elevation_size}, {spec.azimuth_size})")
            if angle_method == "auto":
                n_bins = spec.elevation_size * spec.azimuth_size
                angle_method = "matmul" if n_bins <= AUTO_MATMUL_MAX_BINS else "fft"
            self.cfg, self.spec, self.angle_method = cfg, spec, angle_method
            self.n_range = cfg.samples_per_chirp if spec.range_crop is None else \
                min(spec.range_crop, cfg.samples_per_chirp)
            self.grid_shape = (n_rows, n_cols)
            self.register_buffer("weights", torch.from_numpy(_slow_fast_weights(cfg, spec)))
            if angle_method == "matmul":
                self.register_buffer("angle_matrix", torch.from_numpy(_angle_matrix(cfg, spec)))
            else:
                chans, cells, _, _ = _virtual_channel_map(cfg.antenna)
                self.register_buffer("phase", torch.from_numpy(_fft_phase(cfg, spec)))
                self.register_buffer("channels", torch.from_numpy(chans))
                self.register_buffer("cells", torch.from_numpy(cells))

        @property
        def out_shape(self) -> tuple[int, int, int, int]:
            """Cube shape of one frame ``(D, E, A, R)``."""
            return (self.cfg.chirp_loops, self.spec.elevation_size, self.spec.azimuth_size, self.n_range)

        def _as_tensor(self, iq) -> torch.Tensor:
            dev = self.weights.device
            if isinstance(iq, np.ndarray):
                if not np.iscomplexobj(iq):
                    self._bad(iq.dtype, iq.shape)
                iq = torch.from_numpy(np.ascontiguousarray(iq, dtype=np.complex64))
            elif not isinstance(iq, torch.Tensor):
                raise FormatError(f"TorchSpectrum: expected a complex tensor or array, found {type(iq).__name__}")
            if not iq.is_complex():
                self._bad(iq.dtype, tuple(iq.shape))
            return iq.to(device=dev, dtype=torch.complex64)

        def _bad(self, dtype, shape) -> None:
            raise FormatError(f"TorchSpectrum: expected complex (B, chirp, tx, rx, sample) = (B, "
                              f"{', '.join(map(str, self.cfg.iq_shape))}) for radar '{self.cfg.name}', found "
                              f"{dtype} {tuple(shape)}")

        def forward(self, iq) -> torch.Tensor:
            x = self._as_tensor(iq)
            single = x.dim() == 4
            if single:
                x = x.unsqueeze(0)
            if x.dim() != 5 or tuple(x.shape[1:]) != self.cfg.iq_shape:
                self._bad(x.dtype, tuple(x.shape[1:] if single else x.shape))
            b, n_d, n_t, n_r, n_s = x.shape
            if self.spec.dc_removal:
                x = x - x.mean(dim=1, keepdim=True)
            x = x * self.weights
            if self.n_range < n_s:
                x = torch.fft.fft(x, dim=-1)[..., : self.n_range]
                x = torch.fft.fft(x, dim=1)
            else:
                x = torch.fft.fft2(x, dim=(1, -1))
            x = x.reshape(b, n_d, n_t * n_r, self.n_range)
            n_e, n_a = self.spec.elevation_size, self.spec.azimuth_size
            if self.angle_method == "matmul":
                out = torch.matmul(self.angle_matrix, x)                    # (B, D, E·A, R)
                out = out.view(b, n_d, n_e, n_a, self.n_range)
            else:
                x = x * self.phase
                rows, cols = self.grid_shape
                grid = x.new_zeros((b, n_d, rows * cols, self.n_range))
                grid.index_copy_(2, self.cells, x.index_select(2, self.channels))
                grid = grid.view(b, n_d, rows, cols, self.n_range)
                out = torch.fft.fft(grid, n=n_a, dim=3)
                out = torch.fft.fft(out, n=n_e, dim=2).contiguous()
            return out[0] if single else out

    TorchSpectrum.__module__ = __name__
    TorchSpectrum.__qualname__ = "TorchSpectrum"
    return TorchSpectrum


_LAZY: dict[str, object] = {}


def __getattr__(name: str):
    if name == "TorchSpectrum":
        if name not in _LAZY:
            _LAZY[name] = _build_torch_spectrum()
        return _LAZY[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def spectrum_cube_torch(iq, cfg: RadarConfig, spec: SpectrumConfig = SpectrumConfig(), device=None):
    """One-shot torch cube (builds a :class:`TorchSpectrum`; keep the module yourself in a loop)."""
    mod = __getattr__("TorchSpectrum")(cfg, spec)
    if device is not None:
        mod = mod.to(device)
    return mod(iq)


def encode_log_phase_torch(cube, eps: float = 1e-6):
    """Torch twin of :func:`encode_log_phase`: complex ``(…)`` → float32 ``(…, 3)`` ``(log10|X|, sin∠X, cos∠X)``."""
    import torch

    ang = torch.angle(cube)
    return torch.stack([torch.log10(cube.abs() + eps), torch.sin(ang), torch.cos(ang)], dim=-1).float()


def encode_grt_torch(cube, scale: float = 1e-6):
    """Torch twin of :func:`encode_grt`: complex ``(…)`` → float32 ``(…, 2)`` ``(sqrt(scale·|X|), ∠X mod 2π)``."""
    import torch

    ang = torch.remainder(torch.angle(cube), 2 * np.pi)
    return torch.stack([torch.sqrt(scale * cube.abs()), ang], dim=-1).float()
