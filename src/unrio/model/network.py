"""The UNRIO spectrum transformer (paper §III-B): tokenizer → pre-norm encoder → dense decoders + heads.

Dict in, dict out. Input ``{"spectrum": (B, D, E, A, R, 2)}`` (real, imaginary of the cube). Outputs, all
float32 and in *normalised* units (multiply by :class:`~unrio.model.config.InputGeometry` scales for SI):

========================  ==============  =====================================================================
key                       shape           meaning
========================  ==============  =====================================================================
``depth``                 (B, O_E, O_A)   depth / depth_max (1 = end of the cropped range)
``doppler``               (B, O_E, O_A)   radial velocity / v_max of each angle bin (ego-motion projection)
``depth_logvar``          (B, O_E, O_A)   ln σ² of ``depth`` (normalised units), soft-clamped
``doppler_logvar``        (B, O_E, O_A)   ln σ² of ``doppler`` (normalised units), soft-clamped (optional)
``velocity``              (B, 3)          radar-frame velocity / v_max, ``= speed · direction``
``speed``, ``direction``  (B,), (B, 3)    the velocity head's positive speed and unit direction
``velocity_logvar``       (B, 3)          per-axis ln σ² of ``velocity`` (normalised units), soft-clamped
========================  ==============  =====================================================================

``heads`` selects what to compute (``dense``, ``dense_unc``, ``velocity``, ``velocity_unc``) so training
stages skip decoders they do not use.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

from unrio.errors import ModelError
from unrio.model.config import ModelConfig
from unrio.model.heads import LogVarHead, VelocityHead, soft_clamp
from unrio.model.tokenizer import SpectrumTokenizer

ALL_HEADS = ("dense", "dense_unc", "velocity", "velocity_unc")
#: modules that hold the uncertainty model (frozen in stage 2, the only trainable part in stage 3)
UNCERTAINTY_MODULES = ("unc_decoder", "logvar_head")


def _encoder_layer(cfg: ModelConfig) -> nn.TransformerEncoderLayer:
    return nn.TransformerEncoderLayer(cfg.d_model, cfg.n_heads, cfg.ffn_mult * cfg.d_model, cfg.dropout,
                                      activation="gelu", batch_first=True, norm_first=True)


class TensorDecoder(nn.Module):
    """Learned query grid of the output angle shape → pre-norm transformer decoder → linear unpatch.

    ``n_queries = (O_E/p_E)·(O_A/p_A)`` learned queries cross-attend to the encoder tokens; each query's
    output is projected to ``out_channels · p_E · p_A`` values and scattered back onto its output patch.
    Returns ``(B, out_channels, O_E, O_A)``.
    """

    def __init__(self, cfg: ModelConfig, out_channels: int):
        super().__init__()
        self.grid = cfg.output_grid
        self.patch = cfg.output_patch
        self.out_channels = out_channels
        self.queries = nn.Parameter(torch.randn(cfg.n_queries, cfg.d_model) * 0.02)
        layer = nn.TransformerDecoderLayer(cfg.d_model, cfg.n_heads, cfg.ffn_mult * cfg.d_model, cfg.dropout,
                                           activation="gelu", batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, cfg.decoder_layers)
        self.norm = nn.LayerNorm(cfg.d_model)
        self.out = nn.Linear(cfg.d_model, out_channels * self.patch[0] * self.patch[1])

    def forward(self, memory: torch.Tensor) -> torch.Tensor:
        b = memory.shape[0]
        q = self.queries.unsqueeze(0).expand(b, -1, -1).to(memory.dtype)
        y = self.out(self.norm(self.decoder(q, memory))).float()  # (B, nq, C·pE·pA)
        ge, ga = self.grid[0] // self.patch[0], self.grid[1] // self.patch[1]
        y = y.reshape(b, ge, ga, self.out_channels, self.patch[0], self.patch[1])
        return y.permute(0, 3, 1, 4, 2, 5).reshape(b, self.out_channels, self.grid[0], self.grid[1])


class UnrioNet(nn.Module):
    """Spectrum transformer with depth/Doppler decoder, uncertainty decoder, velocity and log-variance heads."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.tokenizer = SpectrumTokenizer(cfg.in_channels, cfg.patch, cfg.d_model, cfg.encoding, cfg.pos_octaves)
        self.encoder = nn.TransformerEncoder(_encoder_layer(cfg), cfg.encoder_layers, enable_nested_tensor=False)
        self.encoder_norm = nn.LayerNorm(cfg.d_model)
        self.decoder = TensorDecoder(cfg, 2)
        self.velocity_head = VelocityHead(cfg.d_model, cfg.head_hidden, cfg.speed, cfg.dropout)
        if cfg.uncertainty:
            self.unc_decoder = TensorDecoder(cfg, 2 if cfg.doppler_uncertainty else 1)
            self.logvar_head = LogVarHead(cfg.d_model, cfg.head_hidden, cfg.log_var_min, cfg.log_var_max,
                                          cfg.dropout)

    @property
    def available_heads(self) -> tuple[str, ...]:
        return ALL_HEADS if self.cfg.uncertainty else ("dense", "velocity")

    def uncertainty_parameters(self) -> list[nn.Parameter]:
        return [p for name in UNCERTAINTY_MODULES if hasattr(self, name) for p in getattr(self, name).parameters()]

    def encode(self, spectrum: torch.Tensor) -> torch.Tensor:
        """Encoder tokens ``(B, n_tokens + 1, d_model)``, readout last."""
        return self.encoder_norm(self.encoder(self.tokenizer(spectrum)))

    def forward(self, inputs: dict[str, torch.Tensor], heads: Iterable[str] | None = None) -> dict[str, torch.Tensor]:
        want = set(self.available_heads if heads is None else heads)
        unknown = want - set(self.available_heads)
        if unknown:
            raise ModelError(f"UnrioNet '{self.cfg.name}': field 'heads': expected a subset of "
                             f"{self.available_heads}, found {sorted(unknown)}")
        mem = self.encode(inputs["spectrum"])
        out: dict[str, torch.Tensor] = {}
        lo, hi = self.cfg.log_var_min, self.cfg.log_var_max
        if "dense" in want:
            y = self.decoder(mem)
            out["depth"], out["doppler"] = y[:, 0], y[:, 1]
        if "dense_unc" in want:
            u = soft_clamp(self.unc_decoder(mem), lo, hi)
            out["depth_logvar"] = u[:, 0]
            if self.cfg.doppler_uncertainty:
                out["doppler_logvar"] = u[:, 1]
        readout = mem[:, -1]
        if "velocity" in want:
            out["velocity"], out["speed"], out["direction"] = self.velocity_head(readout)
        if "velocity_unc" in want:
            out["velocity_logvar"] = self.logvar_head(readout)
        return out


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
