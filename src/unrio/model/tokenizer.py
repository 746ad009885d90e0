"""GRT-style spectrum tokenizer (paper §III-B "Tokenizer").

``spectrum (B, D, E, A, R, 2)`` (real, imaginary) → per-bin encoding ``(B, D, E, A, R, C)`` → elevation,
azimuth and encoding channels folded into ``E·A·C`` channels → non-overlapping ``(p_D, p_R)`` patches over
(Doppler, range) projected linearly (no bias) to ``d_model`` → + 2-D sinusoidal positional encoding of the
patch centre → a learned readout token appended last: tokens ``(B, n_D·n_R + 1, d_model)``.

The encodings normalise each frame by its mean magnitude, so the model is invariant to receiver gain (and
an amplitude-scale augmentation only exercises that invariance).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from unrio.errors import ModelError

#: magnitude floor of the log encoding, relative to the frame's mean magnitude
LOG_FLOOR = 1e-3


def encode_spectrum(spectrum: torch.Tensor, encoding: str) -> torch.Tensor:
    """Per-bin real features of a complex cube given as ``(…, 2)`` (re, im) → ``(…, C)`` float.

    ``log_phase`` (paper, C=3): ``(log10(|X|/m + 1e-3), sin∠X, cos∠X)``; ``grt`` (GRT, C=2):
    ``(sqrt(|X|/m), (∠X mod 2π) − π)``; ``m`` = mean |X| over the frame's ``(D, E, A, R)`` bins.

    The GRT phase keeps GRT's cut at ∠X = 0 (the discontinuity the paper avoids) but is shifted to zero
    mean: with GRT's bias-free patch projection the raw [0, 2π) channel adds the same large vector to every
    token, and at CPU training budgets the readout token then attends uniformly and the velocity head
    collapses to a constant (measured: readout spread 0.03 vs 0.76 for log_phase). The shift equals a
    fixed token bias, i.e. GRT's encoding with a bias term.
    """
    if spectrum.shape[-1] != 2 or spectrum.dim() < 5:
        raise ModelError(f"encode_spectrum: field 'spectrum': expected (B, D, E, A, R, 2) (re, im), found "
                         f"{tuple(spectrum.shape)}")
    x = spectrum.float()
    re, im = x[..., 0], x[..., 1]
    mag = torch.sqrt(re * re + im * im)
    m = mag.mean(dim=tuple(range(1, mag.dim())), keepdim=True).clamp_min(1e-20)
    mag_n = mag / m
    if encoding == "log_phase":
        safe = mag.clamp_min(1e-20)
        return torch.stack([torch.log10(mag_n + LOG_FLOOR), im / safe, re / safe], dim=-1)
    if encoding == "grt":
        ang = torch.remainder(torch.atan2(im, re), 2 * math.pi) - math.pi
        return torch.stack([torch.sqrt(mag_n), ang], dim=-1)
    raise ModelError(f"encode_spectrum: field 'encoding': expected 'log_phase' or 'grt', found {encoding!r}")


def encode_patches(spectrum: torch.Tensor, encoding: str, patch: tuple[int, int]) -> torch.Tensor:
    """:func:`encode_spectrum` already cut into ``patch = (p_D, p_R)`` patches: ``(B, n_D·n_R, E·A·C·p_D·p_R)``
    with the values of each patch in the order of a ``Conv2d`` weight ``(E·A·C, p_D, p_R)`` (channel = (e, a, c)).

    The log-phase features are written straight into that layout (no stacked intermediate, no second
    permuted copy: ≈ 1.6× faster on CPU than encode + permute); the GRT encoding goes through
    :func:`encode_spectrum`. Both agree with ``encode_spectrum`` + permute to float rounding (tested)."""
    b, d, e, a, r, _ = spectrum.shape
    p0, p1 = patch
    n0, n1 = d // p0, r // p1
    if encoding != "log_phase":
        x = encode_spectrum(spectrum, encoding)
        c = x.shape[-1]
        return x.reshape(b, n0, p0, e, a, n1, p1, c).permute(0, 1, 5, 3, 4, 7, 2, 6).reshape(b, n0 * n1, -1)
    if spectrum.shape[-1] != 2:
        raise ModelError(f"encode_patches: field 'spectrum': expected (B, D, E, A, R, 2) (re, im), found "
                         f"{tuple(spectrum.shape)}")
    x = spectrum.float()
    re, im = x[..., 0], x[..., 1]
    mag = torch.sqrt(re * re + im * im)
    m = mag.mean(dim=(1, 2, 3, 4), keepdim=True).clamp_min(1e-20)
    inv = 1.0 / mag.clamp_min(1e-20)
    out = torch.empty((b, n0, n1, e, a, 3, p0, p1), dtype=x.dtype, device=x.device)
    for k, f in enumerate((torch.log10(mag * (1.0 / m) + LOG_FLOOR), im * inv, re * inv)):
        out[:, :, :, :, :, k] = f.reshape(b, n0, p0, e, a, n1, p1).permute(0, 1, 5, 3, 4, 2, 6)
    return out.reshape(b, n0 * n1, -1)


def sinusoid_2d(n0: int, n1: int, dim: int, octaves: int, device=None) -> torch.Tensor:
    """Positional encoding ``(n0·n1, dim)`` of a grid whose cell centres span [−1, 1] on both axes.

    Half the channels encode axis 0, half axis 1, each as sin/cos pairs at ``dim/4`` geometric frequencies
    from π to π·2^(octaves−1). Positions are normalised, so the same physical Doppler (in units of v_max)
    or relative range gets the same code on any grid size — what lets a model move to another chirp config.
    """
    if dim % 4:
        raise ModelError(f"sinusoid_2d: field 'dim': expected a multiple of 4, found {dim}")
    nf = dim // 4
    freqs = math.pi * 2.0 ** torch.linspace(0, octaves - 1, nf, device=device)

    def axis(n: int) -> torch.Tensor:
        pos = torch.linspace(-1.0, 1.0, n, device=device) if n > 1 else torch.zeros(1, device=device)
        a = pos[:, None] * freqs[None, :]
        return torch.cat([torch.sin(a), torch.cos(a)], dim=-1)  # (n, dim/2)

    e0 = axis(n0)[:, None, :].expand(n0, n1, dim // 2)
    e1 = axis(n1)[None, :, :].expand(n0, n1, dim // 2)
    return torch.cat([e0, e1], dim=-1).reshape(n0 * n1, dim)


class SpectrumTokenizer(nn.Module):
    """Encode, fold angles into channels, patchify (Doppler, range), project, add position, append readout.

    Works on any ``(D, R)`` that the patch tiles: the projection sees only one patch, and the positional
    encoding is computed for the actual patch grid.
    """

    def __init__(self, in_channels: int, patch: tuple[int, int], d_model: int, encoding: str,
                 pos_octaves: int):
        super().__init__()
        self.encoding = encoding
        self.patch = tuple(patch)
        self.d_model = d_model
        self.pos_octaves = pos_octaves
        self.in_channels = in_channels
        self.proj = nn.Conv2d(in_channels, d_model, kernel_size=self.patch, stride=self.patch, bias=False)
        self.readout = nn.Parameter(torch.randn(1, 1, d_model) * 0.02)
        self._pos_cache: dict[tuple, torch.Tensor] = {}

    def grid(self, n_doppler: int, n_range: int) -> tuple[int, int]:
        if n_doppler % self.patch[0] or n_range % self.patch[1]:
            raise ModelError(f"SpectrumTokenizer: field 'spectrum': expected (D, R) divisible by the patch "
                             f"{self.patch}, found ({n_doppler}, {n_range})")
        return n_doppler // self.patch[0], n_range // self.patch[1]

    def position(self, n0: int, n1: int, device) -> torch.Tensor:
        key = (n0, n1, str(device))
        if key not in self._pos_cache:
            self._pos_cache[key] = sinusoid_2d(n0, n1, self.d_model, self.pos_octaves, device=device)
        return self._pos_cache[key]

    def forward(self, spectrum: torch.Tensor) -> torch.Tensor:
        """``spectrum (B, D, E, A, R, 2)`` → tokens ``(B, n_D·n_R + 1, d_model)`` (readout last).

        The patch projection is a strided convolution written as one matrix product: the (encoded, folded)
        cube is cut into ``(p_D, p_R)`` patches by a reshape/permute and multiplied by the convolution weight
        ``proj.weight (d_model, E·A·C, p_D, p_R)`` flattened — the same operator (parity-tested against
        :meth:`torch.nn.Conv2d.forward`), ≈ 3× faster on CPU for these large, non-overlapping kernels."""
        if spectrum.dim() != 6:
            raise ModelError(f"SpectrumTokenizer: field 'spectrum': expected (B, D, E, A, R, 2), found "
                             f"{tuple(spectrum.shape)}")
        b, d, e, a, r, _ = spectrum.shape
        c = 3 if self.encoding == "log_phase" else 2
        if e * a * c != self.in_channels:
            raise ModelError(f"SpectrumTokenizer: field 'spectrum': expected E·A·C = {self.in_channels} "
                             f"channels, found E={e}, A={a}, C={c}")
        n0, n1 = self.grid(d, r)
        w = self.proj.weight
        tok = encode_patches(spectrum, self.encoding, self.patch).to(w.dtype) @ w.reshape(w.shape[0], -1).t()
        tok = tok + self.position(n0, n1, tok.device).to(tok.dtype)
        return torch.cat([tok, self.readout.expand(b, 1, -1).to(tok.dtype)], dim=1)
