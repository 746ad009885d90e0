"""The radar config of a roverd trace: ``radar/radar.json`` (simulated: a ``config`` key), a red-rover
collection ``config.yaml``, or the preset matching the IQ1M ``radar.json`` intrinsics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from unrio.datasets.roverd.channels import read_json_object
from unrio.errors import DatasetError
from unrio.radar.config import PRESETS, RadarConfig


def radar_config_from_collect_yaml(path: str | Path) -> RadarConfig | None:
    """Build the radar config from a red-rover collection ``config.yaml`` (``radar.args.radar``: frequency GHz,
    idle/adc_start/ramp_end µs, freq_slope MHz/µs, adc_samples, sample_rate ksps, frame_length chirp loops,
    frame_period ms). Returns None if the file has no such section."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise DatasetError(f"{path}: expected YAML (red-rover collection config), found invalid content "
                           f"({exc})") from exc
    try:
        r = doc["radar"]["args"]["radar"]
    except (KeyError, TypeError):
        return None
    try:
        cfg = RadarConfig(
            name="iq1m-config.yaml", start_frequency_hz=float(r["frequency"]) * 1e9,
            frequency_slope_hz_per_s=float(r["freq_slope"]) * 1e12,
            adc_sample_rate_hz=float(r["sample_rate"]) * 1e3, samples_per_chirp=int(r["adc_samples"]),
            chirp_loops=int(r["frame_length"]), tx_order=(0, 1, 2), rx_count=4,
            idle_time_s=float(r["idle_time"]) * 1e-6, ramp_end_time_s=float(r["ramp_end_time"]) * 1e-6,
            adc_start_time_s=float(r["adc_start_time"]) * 1e-6, frame_period_s=float(r["frame_period"]) * 1e-3)
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: section 'radar.args.radar': expected frequency, freq_slope, sample_rate, "
                           f"adc_samples, frame_length, idle_time, ramp_end_time, adc_start_time, "
                           f"frame_period; found {sorted(r) if isinstance(r, dict) else r} ({exc})") from exc
    # give it the preset's name when it is one of them
    for p in PRESETS.values():
        if all(np.isclose(getattr(p, f), getattr(cfg, f), rtol=1e-4) for f in
               ("frequency_slope_hz_per_s", "adc_sample_rate_hz", "idle_time_s", "ramp_end_time_s")) \
                and p.iq_shape == cfg.iq_shape:
            return p
    return cfg


def match_radar_preset(shape: list[int], range_resolution: float, doppler_resolution: float,
                       where: object = "radar.json", rtol: float = 0.02) -> RadarConfig:
    """Find the preset whose IQ shape, Δr and Δv match IQ1M ``radar.json`` intrinsics (``rtol`` relative)."""
    for p in PRESETS.values():
        if (tuple(int(s) for s in shape) == p.iq_shape
                and np.isclose(range_resolution, p.range_resolution_m, rtol=rtol)
                and np.isclose(doppler_resolution, p.velocity_resolution_mps, rtol=rtol)):
            return p
    known = {k: (list(p.iq_shape), round(p.range_resolution_m, 4), round(p.velocity_resolution_mps, 4))
             for k, p in PRESETS.items()}
    raise DatasetError(f"{where}: radar intrinsics shape={list(shape)}, range_resolution={range_resolution}, "
                       f"doppler_resolution={doppler_resolution} match no preset; expected one of {known} "
                       f"(or a 'config' key / a config.yaml with radar.args.radar)")


def load_radar_config(trace_dir: str | Path) -> RadarConfig:
    """The radar config of a roverd trace: ``radar/radar.json`` ``config`` key (simulated traces), else
    ``config.yaml`` ``radar.args.radar`` (red-rover collection config), else the preset matching the
    ``radar.json`` intrinsics ``shape / range_resolution / doppler_resolution``."""
    trace_dir = Path(trace_dir)
    rj_path = trace_dir / "radar" / "radar.json"
    rj = read_json_object(rj_path, "radar intrinsics (keys shape, range_resolution, doppler_resolution)") \
        if rj_path.is_file() else None
    if rj is not None and "config" in rj:
        try:
            return RadarConfig(**rj["config"])
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"{rj_path}: field 'config': expected a RadarConfig, found invalid ({exc})") from exc
    yaml_path = trace_dir / "config.yaml"
    if yaml_path.is_file():
        cfg = radar_config_from_collect_yaml(yaml_path)
        if cfg is not None:
            if rj is not None and "shape" in rj and tuple(rj["shape"]) != cfg.iq_shape:
                raise DatasetError(f"{yaml_path}: radar shape {list(cfg.iq_shape)} disagrees with {rj_path} "
                                   f"shape {rj['shape']}")
            return cfg
    if rj is None:
        raise DatasetError(f"{rj_path}: radar intrinsics not found (expected radar/radar.json with keys shape, "
                           f"range_resolution, doppler_resolution[, config], or {yaml_path} with radar.args.radar)")
    try:
        return match_radar_preset(rj["shape"], float(rj["range_resolution"]), float(rj["doppler_resolution"]),
                                  where=rj_path)
    except KeyError as exc:
        raise DatasetError(f"{rj_path}: expected keys shape, range_resolution, doppler_resolution, found "
                           f"{sorted(rj)}") from exc
