"""Physics-respecting augmentations of one training sample (applied to the complex cube and its labels).

A sample holds ``spectrum (D, E, A, R, 2)`` (re, im of the fftshifted cube), ``v_radar (3,)`` m/s,
``depth_m`` and ``doppler_true_mps`` ``(O_E, O_A)`` on the fftshifted output angle grid.

* **Azimuth flip** = the scene mirrored left↔right (u_y → −u_y): angle bin ``k → −k`` on the cube and the
  label grids, ``v_y → −v_y``. For a ``N``-column array zero-padded to ``K`` bins the mirrored scene's
  spectrum is ``c·exp(−j2πk(N−1)/K)·X[−k]`` (k signed), ``|c| = 1`` a per-scatterer constant (absorbed
  like a scatterer's own phase); we apply that phase ramp, so magnitudes are exact and phases physical.
  Needs the array to be mirror-symmetric (the AWR1843 2 × 8 grid is: its raised row spans columns 2..5).
* **Doppler flip** = the motion reversed: Doppler bin ``k → −k`` with the same ramp over the ``N_c``
  chirps, ``v → −v``, the true Doppler image negated, depth unchanged.
* **Amplitude scale** ``exp(σ·n)``, n ~ N(0, 1), the factor clipped to [½, 2], and a **global phase rotation**
  ``exp(jφ)``, φ ~ U(−π, π): both leave every label unchanged.

Each call takes a numpy ``Generator`` so an epoch's augmentations are reproducible on every DDP rank.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch


def flip_bins(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Reindex fftshifted bins ``k → −k`` (index ``i → (K − i) mod K``) along ``dim``."""
    return torch.roll(torch.flip(x, [dim]), 1, dim)


def _rotate(x: torch.Tensor, phase: torch.Tensor) -> torch.Tensor:
    """Multiply the complex ``(…, 2)`` tensor by ``exp(j·phase)`` (phase broadcast against ``x[..., 0]``)."""
    c, s = torch.cos(phase), torch.sin(phase)
    re, im = x[..., 0], x[..., 1]
    return torch.stack([re * c - im * s, re * s + im * c], dim=-1)


def mirror_spectrum(x: torch.Tensor, dim: int, n_elements: int) -> torch.Tensor:
    """Spectrum of the mirrored aperture along ``dim`` (of ``x[..., 0]``): ``exp(−j2πk(N−1)/K)·X[−k]``."""
    k_bins = x.shape[dim]
    k = torch.arange(k_bins, dtype=torch.float32) - k_bins // 2
    ramp = -2.0 * math.pi * k * (n_elements - 1) / k_bins
    shape = [1] * (x.dim() - 1)
    shape[dim] = k_bins
    return _rotate(flip_bins(x, dim), ramp.reshape(shape))


def _flip_index(n: int) -> torch.Tensor:
    """Gather index of :func:`flip_bins`: ``i → (n − i) mod n``."""
    return (-torch.arange(n)) % n


def _ramp(n_bins: int, n_elements: int) -> torch.Tensor:
    """``exp(−j2πk(N−1)/K)`` over fftshifted bins (complex64 ``(K,)``), the phase of :func:`mirror_spectrum`."""
    k = torch.arange(n_bins, dtype=torch.float64) - n_bins // 2
    return torch.polar(torch.ones(n_bins, dtype=torch.float64), -2.0 * math.pi * k * (n_elements - 1) / n_bins
                       ).to(torch.complex64)


@dataclass(frozen=True)
class Augment:
    """Probabilities / spreads of the augmentations; ``n_azimuth_elements`` = virtual-array columns.

    One call costs one gather per flipped axis and one complex multiply by a small broadcast factor
    (amplitude × global phase × mirror ramps), so it stays cheap next to the network step.
    """

    azimuth_flip: float = 0.5
    doppler_flip: float = 0.5
    amplitude_sigma: float = 0.2
    phase_rotation: bool = True
    n_azimuth_elements: int = 8

    def __call__(self, sample: dict, rng: np.random.Generator) -> dict:
        s = dict(sample)
        z = torch.view_as_complex(s["spectrum"].contiguous())  # (D, E, A, R)
        n_d, _, n_a, _ = z.shape
        flip_a = rng.random() < self.azimuth_flip
        flip_d = rng.random() < self.doppler_flip
        gain = float(np.exp(np.clip(rng.normal() * self.amplitude_sigma, -math.log(2), math.log(2)))) \
            if self.amplitude_sigma > 0 else 1.0
        phi = float(rng.uniform(-math.pi, math.pi)) if self.phase_rotation else 0.0
        factor = torch.full((1, 1, 1, 1), complex(gain * math.cos(phi), gain * math.sin(phi)), dtype=torch.complex64)
        if flip_a:
            z = z.index_select(2, _flip_index(n_a))
            factor = factor * _ramp(n_a, self.n_azimuth_elements).reshape(1, 1, n_a, 1)
            v = s["v_radar"].clone()
            v[1] = -v[1]
            s["v_radar"] = v
            for key in ("depth_m", "doppler_true_mps"):
                if key in s:
                    s[key] = flip_bins(s[key], -1)
        if flip_d:
            z = z.index_select(0, _flip_index(n_d))
            factor = factor * _ramp(n_d, n_d).reshape(n_d, 1, 1, 1)
            s["v_radar"] = -s["v_radar"]
            if "doppler_true_mps" in s:
                s["doppler_true_mps"] = -s["doppler_true_mps"]
        s["spectrum"] = torch.view_as_real(z * factor)
        return s
