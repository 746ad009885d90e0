"""A tiny closed-form FMCW TDM-MIMO point-target IQ generator (for examples and quick checks).

It follows the project's beat-signal convention (DESIGN.md / ``unrio.radar.config``): for a scatterer at
range ``r(t)`` (radar → scatterer at the start time ``t`` of the chirp, so range migrates over the frame)
in unit direction ``u`` (radar frame, FLU), sample ``s`` of loop ``l``, TX slot ``m`` and virtual element
``(a, e) = tx + rx`` (half-wavelength units, ``a`` toward the radar's right, ``e`` up) is

``A · exp(j·[2π(f0·τ + S·τ·t_s) + π(a·u_y − e·u_z)])``, ``τ = 2r/c``, ``t_s = adc_start + s/fs``,

with chirp start time ``l·T_c + m·(idle + ramp_end)``. Positive velocity = range increasing. No antenna
pattern, no path loss, no multipath — the full scene simulator lives in ``unrio.sim``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from unrio.errors import ConfigError
from unrio.radar.config import C_MPS, RadarConfig

_TARGET_KEYS = ("range_m", "velocity_mps", "azimuth_rad", "elevation_rad", "amplitude")


def direction(azimuth_rad: float, elevation_rad: float) -> np.ndarray:
    """Unit direction ``(cosφ cosθ, cosφ sinθ, sinφ)`` (azimuth θ left-positive, elevation φ up-positive)."""
    return np.array([np.cos(elevation_rad) * np.cos(azimuth_rad),
                     np.cos(elevation_rad) * np.sin(azimuth_rad), np.sin(elevation_rad)])


def point_targets_iq(cfg: RadarConfig, targets: Sequence[Mapping[str, float]], noise_std: float = 0.0,
                     seed: int = 0) -> np.ndarray:
    """Complex64 IQ ``(chirp, tx, rx, sample)`` of ideal point scatterers plus complex white noise.

    Each target is a mapping with ``range_m`` (at the frame start), ``velocity_mps`` (radial, + = receding),
    ``azimuth_rad``, ``elevation_rad`` (default 0) and ``amplitude`` (default 1; complex allowed).
    ``noise_std`` is the standard deviation of each of I and Q. The tx axis is the physical TX.
    """
    n_c, _, n_r, n_s = cfg.iq_shape
    t_s = cfg.adc_start_time_s + np.arange(n_s) / cfg.adc_sample_rate_hz            # (sample,)
    t_chirp = np.arange(n_c)[:, None] * cfg.chirp_period_s + cfg.tx_slot[None, :] * cfg.single_chirp_time_s
    virt = cfg.antenna.virtual_positions()                                           # (tx, rx, 2)
    iq = np.zeros(cfg.iq_shape, dtype=np.complex128)
    for i, tgt in enumerate(targets):
        unknown = set(tgt) - set(_TARGET_KEYS)
        if unknown or "range_m" not in tgt:
            raise ConfigError(f"point_targets_iq: target {i}: expected keys {list(_TARGET_KEYS)} (range_m "
                              f"required), found {sorted(tgt)}")
        u = direction(tgt.get("azimuth_rad", 0.0), tgt.get("elevation_rad", 0.0))
        tau = 2.0 * (tgt["range_m"] + tgt.get("velocity_mps", 0.0) * t_chirp) / C_MPS  # (chirp, tx)
        tau = tau[:, :, None, None]
        spatial = np.pi * (virt[..., 0] * u[1] - virt[..., 1] * u[2])                # (tx, rx)
        phase = 2 * np.pi * (cfg.start_frequency_hz * tau + cfg.frequency_slope_hz_per_s * tau * t_s)
        iq += tgt.get("amplitude", 1.0) * np.exp(1j * (phase + spatial[None, :, :, None]))
    if noise_std > 0:
        rng = np.random.default_rng(seed)
        iq += noise_std * (rng.standard_normal(iq.shape) + 1j * rng.standard_normal(iq.shape))
    return iq.astype(np.complex64)


def example_targets(cfg: RadarConfig) -> list[dict[str, float]]:
    """A small scene for pictures and the README: three moving targets spread in range, velocity and angle
    (all moving, so the default DC removal keeps them)."""
    r_max, v_max = cfg.max_range_m, cfg.max_velocity_mps
    return [
        {"range_m": 0.25 * r_max, "velocity_mps": 0.5 * v_max, "azimuth_rad": np.deg2rad(20.0),
         "elevation_rad": 0.0, "amplitude": 200.0},
        {"range_m": 0.5 * r_max, "velocity_mps": -0.3 * v_max, "azimuth_rad": np.deg2rad(-35.0),
         "elevation_rad": np.deg2rad(10.0), "amplitude": 120.0},
            {"range_m": 0.7 * r_max, "velocity_mps": 0.1 * v_max, "azimuth_rad": 0.0, "elevation_rad": 0.0,
         "amplitude": 80.0},
    ]


def static_scene_targets(n: int, seed: int, v_radar, az_deg: float = 60.0, el_deg: float = 20.0,
                         range_m: tuple[float, float] = (1.0, 9.0)) -> list[dict[str, float]]:
    """``n`` static point scatterers (uniform range and angles, amplitude ∝ 1/r) as seen by a radar moving
    with ``v_radar`` (m/s, radar frame): each has radial velocity ``−u·v_radar`` (DESIGN.md sign)."""
    rng = np.random.default_rng(seed)
    rr = rng.uniform(*range_m, n)
    az = np.radians(rng.uniform(-az_deg, az_deg, n))
    el = np.radians(rng.uniform(-el_deg, el_deg, n))
    u = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    vel = -(u @ np.asarray(v_radar, float))
    amp = rng.uniform(0.3, 1.5, n) * 3.0 / rr
    return [dict(range_m=float(a), velocity_mps=float(b), azimuth_rad=float(c), elevation_rad=float(d),
                 amplitude=float(e)) for a, b, c, d, e in zip(rr, vel, az, el, amp, strict=True)]
