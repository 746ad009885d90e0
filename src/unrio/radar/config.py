"""Radar waveform, antenna array and the shipped presets.

Every derived quantity (bandwidth, wavelength, resolutions, unambiguous limits) is computed here and
only here; everyone else reads it from :class:`RadarConfig`.

Timing model (TI xWR TDM-MIMO): a frame is ``chirp_loops`` loops; each loop fires one chirp per TX in
``tx_order``; a chirp lasts ``idle_time_s + ramp_end_time_s``; ADC sampling starts ``adc_start_time_s``
after the ramp starts. The chirp period per TX cycle is ``T_c = n_tx · (idle + ramp_end)``.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from unrio.errors import ConfigError, FormatError

C_MPS = 299_792_458.0  #: speed of light (m/s)


class AntennaArray(BaseModel):
    """Physical TX and RX positions in half-wavelength units (at the design frequency).

    Coordinates are ``(az, el)``: ``az`` grows toward the radar's right (−y in the FLU radar frame),
    ``el`` grows upward (+z). The virtual element of (tx, rx) sits at ``tx + rx``. With this convention a
    scatterer in direction ``u`` adds the phase ``exp(jπ(az·u_y − el·u_z))`` to that virtual element, so
    after the azimuth FFT and fftshift the azimuth bin index grows with ``u_y`` (toward the left) and,
    with rows ordered top-first, the elevation bin index grows with ``u_z`` (upward). See DESIGN.md.
    """

    model_config = ConfigDict(frozen=True)

    tx: tuple[tuple[float, float], ...]
    rx: tuple[tuple[float, float], ...]
    name: str = "custom"

    @model_validator(mode="after")
    def _check(self) -> AntennaArray:
        if not self.tx or not self.rx:
            raise ConfigError(f"AntennaArray '{self.name}': expected ≥1 tx and ≥1 rx, found "
                              f"{len(self.tx)} tx / {len(self.rx)} rx")
        return self

    @property
    def n_tx(self) -> int:
        return len(self.tx)

    @property
    def n_rx(self) -> int:
        return len(self.rx)

    def virtual_positions(self) -> np.ndarray:
        """``(n_tx, n_rx, 2)`` virtual-element positions ``(az, el)`` in half-wavelength units."""
        tx = np.asarray(self.tx, dtype=np.float64)
        rx = np.asarray(self.rx, dtype=np.float64)
        return tx[:, None, :] + rx[None, :, :]

    @cached_property
    def grid_indices(self) -> tuple[np.ndarray, np.ndarray, int, int]:
        """Map each (tx, rx) to a cell of the uniform virtual grid.

        Returns ``(row, col, n_rows, n_cols)`` with ``row``/``col`` of shape ``(n_tx, n_rx)``; row 0 is the
        highest element row (largest ``el``), column 0 the smallest ``az``. Positions must lie on the
        half-wavelength grid (integers); duplicates are allowed (the later one wins in assembly).
        """
        v = self.virtual_positions()
        if not np.allclose(v, np.round(v), atol=1e-6):
            raise ConfigError(f"AntennaArray '{self.name}': virtual positions must be integer multiples of "
                              f"λ/2 for FFT beamforming, found {v.reshape(-1, 2).tolist()}")
        v = np.round(v).astype(int)
        az, el = v[..., 0], v[..., 1]
        col = az - az.min()
        row = el.max() - el
        return row, col, int(row.max()) + 1, int(col.max()) + 1

    @classmethod
    def awr1843boost(cls) -> AntennaArray:
        """TI AWR1843Boost: 3 TX × 4 RX → 2 × 8 virtual array (DESIGN.md).

        RX1..4 at az 0..3; TX1 at az 0, TX3 at az 4 (lower row), TX2 at az 2 raised by λ/2 — so the elevated
        row is TX2 × RX1..4 at columns 2..5 and the lower row TX1 at 0..3, TX3 at 4..7.
        """
        return cls(tx=((0, 0), (2, 1), (4, 0)), rx=((0, 0), (1, 0), (2, 0), (3, 0)), name="awr1843boost")

    @classmethod
    def from_coloradar_cfg(cls, path: str | Path) -> tuple[AntennaArray, float]:
        """Parse ColoRadar ``antenna_cfg.txt``; returns the array and ``F_design`` in Hz.

        Lines: ``num_rx N``, ``num_tx N``, ``F_design <GHz>``, then ``rx i az el`` / ``tx i az el`` in
        half-wavelength units. ColoRadar's azimuth sign is taken as ours (grows to the right); this could not
        be confirmed from public code.
        """
        path = Path(path)
        if not path.is_file():
            raise FormatError(f"{path}: antenna config not found (expected ColoRadar antenna_cfg.txt)")
        n_rx = n_tx = None
        f_design = None
        rx: dict[int, tuple[float, float]] = {}
        tx: dict[int, tuple[float, float]] = {}
        for lineno, raw in enumerate(path.read_text().splitlines(), 1):
            parts = raw.replace(":", " ").split()
            if not parts:
                continue
            key = parts[0]
            try:
                if key == "num_rx":
                    n_rx = int(parts[1])
                elif key == "num_tx":
                    n_tx = int(parts[1])
                elif key == "F_design":
                    f_design = float(parts[1]) * 1e9
                elif key in ("rx", "tx"):
                    idx, az, el = int(parts[1]), float(parts[2]), float(parts[3])
                    (rx if key == "rx" else tx)[idx] = (az, el)
            except (IndexError, ValueError) as exc:
                raise FormatError(f"{path}:{lineno}: field '{key}': expected numbers, found {raw!r}") from exc
        if n_rx is None or n_tx is None or f_design is None:
            raise FormatError(f"{path}: expected keys num_rx, num_tx, F_design; found "
                              f"num_rx={n_rx}, num_tx={n_tx}, F_design={f_design}")
        if len(rx) != n_rx or len(tx) != n_tx:
            raise FormatError(f"{path}: field 'rx'/'tx': expected {n_rx} rx and {n_tx} tx lines, "
                              f"found {len(rx)} rx and {len(tx)} tx")
        arr = cls(tx=tuple(tx[i] for i in sorted(tx)), rx=tuple(rx[i] for i in sorted(rx)), name="coloradar")
        return arr, f_design


class RadarConfig(BaseModel):
    """FMCW TDM-MIMO waveform + antenna array. SI units throughout; derived values are properties."""

    model_config = ConfigDict(frozen=True)

    name: str = "custom"
    start_frequency_hz: float = Field(gt=0)
    frequency_slope_hz_per_s: float = Field(gt=0)
    adc_sample_rate_hz: float = Field(gt=0)
    samples_per_chirp: int = Field(gt=0)
    chirp_loops: int = Field(gt=0)
    tx_order: tuple[int, ...] = (0, 1, 2)
    rx_count: int = 4
    idle_time_s: float = Field(ge=0)
    ramp_end_time_s: float = Field(gt=0)
    adc_start_time_s: float = Field(ge=0)
    frame_period_s: float = Field(gt=0)
    antenna: AntennaArray = Field(default_factory=AntennaArray.awr1843boost)

    @model_validator(mode="after")
    def _check(self) -> RadarConfig:
        if self.adc_start_time_s + self.sampling_time_s > self.ramp_end_time_s + 1e-12:
            raise ConfigError(f"RadarConfig '{self.name}': ADC window ends at "
                              f"{(self.adc_start_time_s + self.sampling_time_s) * 1e6:.2f} µs, after ramp end "
                              f"{self.ramp_end_time_s * 1e6:.2f} µs")
        if sorted(self.tx_order) != list(range(self.antenna.n_tx)):
            raise ConfigError(f"RadarConfig '{self.name}': field 'tx_order': expected a permutation of "
                              f"0..{self.antenna.n_tx - 1}, found {self.tx_order}")
        if self.rx_count != self.antenna.n_rx:
            raise ConfigError(f"RadarConfig '{self.name}': field 'rx_count': expected {self.antenna.n_rx} "
                              f"(antenna array), found {self.rx_count}")
        if self.chirp_period_s * self.chirp_loops > self.frame_period_s + 1e-12:
            raise ConfigError(f"RadarConfig '{self.name}': active frame time "
                              f"{self.chirp_period_s * self.chirp_loops * 1e3:.2f} ms exceeds the frame period "
                              f"{self.frame_period_s * 1e3:.2f} ms")
        return self

    # ---- shapes -------------------------------------------------------------------------------------
    @property
    def n_tx(self) -> int:
        return len(self.tx_order)

    @property
    def tx_slot(self) -> np.ndarray:
        """``(n_tx,)`` int: the TDM slot in which each PHYSICAL tx (the IQ tx axis) fires (inverse of
        ``tx_order``)."""
        slot = np.empty(self.n_tx, dtype=np.int64)
        slot[list(self.tx_order)] = np.arange(self.n_tx)
        return slot

    @property
    def n_rx(self) -> int:
        return self.rx_count

    @property
    def iq_shape(self) -> tuple[int, int, int, int]:
        """Complex IQ frame shape ``(chirp, tx, rx, sample)``."""
        return (self.chirp_loops, self.n_tx, self.n_rx, self.samples_per_chirp)

    # ---- timing -------------------------------------------------------------------------------------
    @property
    def sampling_time_s(self) -> float:
        return self.samples_per_chirp / self.adc_sample_rate_hz

    @property
    def single_chirp_time_s(self) -> float:
        """Time from one TX slot's chirp start to the next: idle + ramp end."""
        return self.idle_time_s + self.ramp_end_time_s

    @property
    def chirp_period_s(self) -> float:
        """T_c: the period of one TX cycle (one chirp per TX)."""
        return self.n_tx * self.single_chirp_time_s

    @property
    def frame_rate_hz(self) -> float:
        return 1.0 / self.frame_period_s

    # ---- derived radar quantities -------------------------------------------------------------------
    @property
    def bandwidth_hz(self) -> float:
        """Sampled bandwidth: slope × ADC sampling time."""
        return self.frequency_slope_hz_per_s * self.sampling_time_s

    @property
    def center_frequency_hz(self) -> float:
        """Carrier at the centre of the ADC window."""
        return self.start_frequency_hz + self.frequency_slope_hz_per_s * (
            self.adc_start_time_s + 0.5 * self.sampling_time_s)

    @property
    def wavelength_m(self) -> float:
        return C_MPS / self.center_frequency_hz

    @property
    def range_resolution_m(self) -> float:
        """Δr = c / (2 B) with B the sampled bandwidth (complex sampling: one bin per sample)."""
        return C_MPS / (2.0 * self.bandwidth_hz)

    @property
    def max_range_m(self) -> float:
        """Complex baseband: ``samples_per_chirp`` bins of Δr."""
        return self.range_resolution_m * self.samples_per_chirp

    @property
    def max_velocity_mps(self) -> float:
        """Unambiguous radial velocity v_max = λ / (4 T_c); Doppler spans [−v_max, v_max)."""
        return self.wavelength_m / (4.0 * self.chirp_period_s)

    @property
    def velocity_resolution_mps(self) -> float:
        """Δv = λ / (2 N_loops T_c) = 2 v_max / N_loops."""
        return self.wavelength_m / (2.0 * self.chirp_loops * self.chirp_period_s)

    @property
    def antenna_spacing_wavelengths(self) -> float:
        """Element spacing d/λ at the centre frequency (0.5 for a λ/2 array designed at this carrier)."""
        return 0.5

    def summary(self) -> dict[str, float]:
        """Derived values, for logs and run directories."""
        return {
            "bandwidth_hz": self.bandwidth_hz,
            "wavelength_m": self.wavelength_m,
            "range_resolution_m": self.range_resolution_m,
            "max_range_m": self.max_range_m,
            "chirp_period_s": self.chirp_period_s,
            "velocity_resolution_mps": self.velocity_resolution_mps,
            "max_velocity_mps": self.max_velocity_mps,
            "frame_rate_hz": self.frame_rate_hz,
        }

    @classmethod
    def from_coloradar_waveform(cls, path: str | Path, antenna: AntennaArray | None = None,
                                frame_period_s: float = 0.1) -> RadarConfig:
        """Build from ColoRadar ``waveform_cfg.txt`` (``key value`` lines, SI units)."""
        path = Path(path)
        if not path.is_file():
            raise FormatError(f"{path}: waveform config not found (expected ColoRadar waveform_cfg.txt)")
        vals: dict[str, float] = {}
        for raw in path.read_text().splitlines():
            parts = raw.replace(":", " ").split()
            if len(parts) >= 2:
                try:
                    vals[parts[0]] = float(parts[1])
                except ValueError as exc:
                    raise FormatError(f"{path}: field '{parts[0]}': expected a number, found {parts[1]!r}") from exc
        need = ["num_rx", "num_tx", "num_adc_samples_per_chirp", "num_chirps_per_frame", "adc_sample_frequency",
                "start_frequency", "idle_time", "adc_start_time", "ramp_end_time", "frequency_slope"]
        missing = [k for k in need if k not in vals]
        if missing:
            raise FormatError(f"{path}: expected keys {need}, missing {missing}")
        antenna = antenna or AntennaArray.awr1843boost()
        n_tx = int(vals["num_tx"])
        if n_tx != antenna.n_tx or int(vals["num_rx"]) != antenna.n_rx:
            raise FormatError(f"{path}: field 'num_tx/num_rx': expected {antenna.n_tx}/{antenna.n_rx} "
                              f"(antenna array), found {n_tx}/{int(vals['num_rx'])}")
        return cls(
            name="coloradar", start_frequency_hz=vals["start_frequency"],
            frequency_slope_hz_per_s=vals["frequency_slope"], adc_sample_rate_hz=vals["adc_sample_frequency"],
            samples_per_chirp=int(vals["num_adc_samples_per_chirp"]),
            chirp_loops=int(vals["num_chirps_per_frame"]), tx_order=tuple(range(n_tx)),
            rx_count=int(vals["num_rx"]), idle_time_s=vals["idle_time"], ramp_end_time_s=vals["ramp_end_time"],
            adc_start_time_s=vals["adc_start_time"], frame_period_s=frame_period_s, antenna=antenna)


def _iq1m(name: str, slope_mhz_us: float, fs_ksps: float, idle_us: float, ramp_us: float) -> RadarConfig:
    return RadarConfig(
        name=name, start_frequency_hz=77e9, frequency_slope_hz_per_s=slope_mhz_us * 1e12,
        adc_sample_rate_hz=fs_ksps * 1e3, samples_per_chirp=256, chirp_loops=64, tx_order=(0, 1, 2),
        rx_count=4, idle_time_s=idle_us * 1e-6, ramp_end_time_s=ramp_us * 1e-6, adc_start_time_s=5.7e-6,
        frame_period_s=0.05, antenna=AntennaArray.awr1843boost())


def _coloradar() -> RadarConfig:
    # Stand-in until a sequence's waveform_cfg.txt is read: 128 × 3 × 4 × 128, Δr 0.125 m, r_max 16 m,
    # v_max ≈ 2.5 m/s, 10 Hz (ColoRadar paper / devkit notebooks; exact timings are in calib.zip only).
    return RadarConfig(
        name="coloradar", start_frequency_hz=77e9, frequency_slope_hz_per_s=30e12, adc_sample_rate_hz=3.2e6,
        samples_per_chirp=128, chirp_loops=128, tx_order=(0, 1, 2), rx_count=4, idle_time_s=78e-6,
        ramp_end_time_s=50e-6, adc_start_time_s=5e-6, frame_period_s=0.1, antenna=AntennaArray.awr1843boost())


PRESETS: dict[str, RadarConfig] = {
    "iq1m-indoor": _iq1m("iq1m-indoor", 67.012, 5000, 200, 59),
    "iq1m-outdoor": _iq1m("iq1m-outdoor", 33.506, 5000, 120, 59),
    "iq1m-bike": _iq1m("iq1m-bike", 67.012, 10000, 6, 34),
    "coloradar": _coloradar(),
}


def preset(name: str) -> RadarConfig:
    """Look up a radar preset by name (``iq1m-indoor``, ``iq1m-outdoor``, ``iq1m-bike``, ``coloradar``)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"radar preset: expected one of {sorted(PRESETS)}, found {name!r}") from None
