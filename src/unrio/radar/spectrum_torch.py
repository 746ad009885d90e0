"""Batched torch fast path of the radar spectrum: IQ → cube ``(doppler, elevation, azimuth, range)``.

:class:`TorchSpectrum` equals the numpy reference :func:`unrio.radar.spectrum.spectrum_cube` to float32
rounding (``tests/radar/test_spectrum_torch.py``); the encodings have torch twins here. The constant factors
(windows, TDM phase, virtual-array placement, fftshifts) are built in numpy from the same
:mod:`unrio.radar.spectrum` helpers as the reference, so there is one definition of each step.
"""

from __future__ import annotations

import numpy as np
import torch

from unrio.errors import FormatError
from unrio.radar.config import AntennaArray, RadarConfig
from unrio.radar.spectrum import SpectrumConfig, hann, tdm_phase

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


class TorchSpectrum(torch.nn.Module):
    """Batched fast path of :func:`unrio.radar.spectrum.spectrum_cube` (CPU, or CUDA after ``.to(device)``); plain torch ops.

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


def spectrum_cube_torch(iq, cfg: RadarConfig, spec: SpectrumConfig = SpectrumConfig(), device=None):
    """One-shot torch cube (builds a :class:`TorchSpectrum`; keep the module yourself in a loop)."""
    mod = TorchSpectrum(cfg, spec)
    if device is not None:
        mod = mod.to(device)
    return mod(iq)


def encode_log_phase_torch(cube, eps: float = 1e-6):
    """Torch twin of :func:`unrio.radar.spectrum.encode_log_phase`: complex ``(…)`` → float32 ``(…, 3)`` ``(log10|X|, sin∠X, cos∠X)``."""
    ang = torch.angle(cube)
    return torch.stack([torch.log10(cube.abs() + eps), torch.sin(ang), torch.cos(ang)], dim=-1).float()


def encode_grt_torch(cube, scale: float = 1e-6):
    """Torch twin of :func:`unrio.radar.spectrum.encode_grt`: complex ``(…)`` → float32 ``(…, 2)`` ``(sqrt(scale·|X|), ∠X mod 2π)``."""
    ang = torch.remainder(torch.angle(cube), 2 * np.pi)
    return torch.stack([torch.sqrt(scale * cube.abs()), ang], dim=-1).float()
