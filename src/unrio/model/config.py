"""Model size presets (``configs/model/*.yaml``) and the input geometry a radar preset gives them.

The network never sees metres or m/s: depth is normalised by the range covered by the (cropped) input,
Doppler and velocity by the radar's unambiguous velocity ``v_max``. :class:`InputGeometry` holds those
per-radar numbers, so one set of weights can serve several radar presets (``iq1m-indoor`` and
``iq1m-outdoor``) and a model can be fine-tuned onto another chirp configuration (``coloradar``: 128 Doppler
× 128 range bins) without touching the architecture: the patch grid and its sinusoidal positional encoding
are recomputed for the new input shape, the learned parts (patch projection, query grid) keep their shapes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from unrio.errors import ConfigError, ModelError
from unrio.files import read_yaml_mapping
from unrio.radar.config import RadarConfig
from unrio.radar.spectrum import SpectrumConfig
from unrio.resources import configs_dir


class ModelConfig(BaseModel):
    """Architecture and input-size choices of the spectrum transformer (paper §III-B).

    Input: the 4-D cube ``(D, E, A, R)`` with angle FFTs padded to ``angle_padding = (E, A)`` and range
    cropped to the first ``range_crop`` bins, encoded per bin (``log_phase``: log10|X|, sin∠X, cos∠X;
    ``grt``: sqrt|X|, ∠X mod 2π). Tokens: ``(E·A·C)``-channel patches of ``patch = (Doppler, range)`` bins.
    Outputs on the ``output_grid = (O_E, O_A)`` angle grid of :func:`unrio.geometry.bin_directions`;
    each decoder query covers ``output_patch`` output pixels.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = "cpu"
    encoding: Literal["log_phase", "grt"] = "log_phase"
    angle_padding: tuple[int, int] = (2, 8)
    range_crop: int = Field(128, ge=1)
    patch: tuple[int, int] = (8, 16)
    d_model: int = Field(128, ge=8)
    n_heads: int = Field(4, ge=1)
    ffn_mult: int = Field(4, ge=1)
    encoder_layers: int = Field(2, ge=1)
    decoder_layers: int = Field(2, ge=1)
    output_grid: tuple[int, int] = (8, 32)
    output_patch: tuple[int, int] = (1, 4)
    head_hidden: int = Field(128, ge=4)
    dropout: float = Field(0.0, ge=0.0, lt=1.0)
    #: sinusoidal positional encoding: geometric frequencies π·2^k over positions in [−1, 1], k < pos_octaves
    pos_octaves: int = Field(6, ge=1)
    #: a per-axis log-variance head and a depth log-variance decoder (False for the GRT baseline)
    uncertainty: bool = True
    #: a dedicated Doppler log-variance channel in the uncertainty decoder ("beyond the paper")
    doppler_uncertainty: bool = True
    log_var_min: float = -12.0
    log_var_max: float = 6.0
    #: velocity-head speed parameterisation: ``abs`` (s = |y0|), ``square`` (GRT: s = y0²) or ``softplus``.
    #: softplus "dies": once a frame's y0 goes very negative (the speed is first pulled to 0 while the
    #: direction is still wrong) its gradient is exp(y0) ≈ 0 and that motion is never learned (measured: the
    #: cpu preset predicted 0 m/s on every lateral frame after stage 2); |y0| keeps a unit gradient.
    speed: Literal["abs", "square", "softplus"] = "abs"
    #: DC removal / TDM compensation / windows of the front end (angle sizes and crop come from above)
    dc_removal: bool = True
    tdm_compensation: bool = True
    range_window: bool = False
    doppler_window: bool = False

    @model_validator(mode="after")
    def _check(self) -> ModelConfig:
        if self.d_model % self.n_heads:
            raise ConfigError(f"ModelConfig '{self.name}': field 'd_model': expected a multiple of n_heads="
                              f"{self.n_heads}, found {self.d_model}")
        if self.d_model % 4:
            raise ConfigError(f"ModelConfig '{self.name}': field 'd_model': expected a multiple of 4 (sin/cos "
                              f"pairs on 2 axes), found {self.d_model}")
        for g, p, what in ((self.output_grid[0], self.output_patch[0], "elevation"),
                           (self.output_grid[1], self.output_patch[1], "azimuth")):
            if g % p:
                raise ConfigError(f"ModelConfig '{self.name}': field 'output_patch': expected the {what} patch "
                                  f"to divide the output grid {self.output_grid}, found {self.output_patch}")
        if not self.log_var_min < self.log_var_max:
            raise ConfigError(f"ModelConfig '{self.name}': field 'log_var_min/max': expected min < max, found "
                              f"({self.log_var_min}, {self.log_var_max})")
        return self

    @property
    def in_channels(self) -> int:
        """Channels per (Doppler, range) cell after folding: ``E · A · C``."""
        c = 3 if self.encoding == "log_phase" else 2
        return self.angle_padding[0] * self.angle_padding[1] * c

    @property
    def n_queries(self) -> int:
        return (self.output_grid[0] // self.output_patch[0]) * (self.output_grid[1] // self.output_patch[1])

    def spectrum_config(self, radar: RadarConfig) -> SpectrumConfig:
        """Front-end settings for ``radar``: angle padding and range crop from this preset."""
        return SpectrumConfig(dc_removal=self.dc_removal, range_window=self.range_window,
                              doppler_window=self.doppler_window, tdm_compensation=self.tdm_compensation,
                              elevation_size=self.angle_padding[0], azimuth_size=self.angle_padding[1],
                              range_crop=min(self.range_crop, radar.samples_per_chirp))

    def geometry(self, radar: RadarConfig) -> InputGeometry:
        """Input shape and normalisation for ``radar``; raises :class:`ModelError` if the patch does not tile it."""
        n_d = radar.chirp_loops
        n_r = min(self.range_crop, radar.samples_per_chirp)
        if n_d % self.patch[0] or n_r % self.patch[1]:
            raise ModelError(f"model '{self.name}' on radar '{radar.name}': field 'patch': expected "
                             f"(Doppler, range) patch {self.patch} to tile the input (D={n_d}, R={n_r}), found "
                             f"remainders ({n_d % self.patch[0]}, {n_r % self.patch[1]})")
        return InputGeometry(radar_name=radar.name, n_doppler=n_d, n_elevation=self.angle_padding[0],
                             n_azimuth=self.angle_padding[1], n_range=n_r,
                             depth_max_m=n_r * radar.range_resolution_m, v_max_mps=radar.max_velocity_mps)


@dataclass(frozen=True)
class InputGeometry:
    """What one radar preset gives a model: the cube shape ``(D, E, A, R)`` and the normalisers.

    ``depth_max_m`` = range covered by the cropped input (R · Δr): depth 1.0 ↔ this range; ``v_max_mps`` =
    unambiguous radial velocity of the waveform: Doppler / velocity 1.0 ↔ v_max.
    """

    radar_name: str
    n_doppler: int
    n_elevation: int
    n_azimuth: int
    n_range: int
    depth_max_m: float
    v_max_mps: float

    @property
    def cube_shape(self) -> tuple[int, int, int, int]:
        return (self.n_doppler, self.n_elevation, self.n_azimuth, self.n_range)

    @property
    def log_depth_scale(self) -> float:
        """ln(depth_max²): adds to a normalised depth log-variance to give it in m²."""
        return 2.0 * math.log(self.depth_max_m)

    @property
    def log_velocity_scale(self) -> float:
        """ln(v_max²): adds to a normalised velocity/Doppler log-variance to give it in (m/s)²."""
        return 2.0 * math.log(self.v_max_mps)


def load_model_config(name_or_path: str | Path, **overrides: object) -> ModelConfig:
    """A preset from ``configs/model/<name>.yaml`` (``cpu``, ``paper``, ``tiny``) or a YAML path, with overrides."""
    p = Path(name_or_path)
    if not p.suffix:
        p = configs_dir() / "model" / f"{name_or_path}.yaml"
    if not p.is_file():
        avail = sorted(q.stem for q in (configs_dir() / "model").glob("*.yaml"))
        raise ConfigError(f"model preset: expected one of {avail} or a YAML file, found {str(name_or_path)!r}")
    data = read_yaml_mapping(p, what="model config")
    data.update(overrides)
    try:
        return ModelConfig(**data)
    except ConfigError:
        raise
    except Exception as exc:  # pydantic ValidationError → our error naming the file
        raise ConfigError(f"{p}: invalid model config: {exc}") from exc
