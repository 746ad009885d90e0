"""RunConfig: one validated tree, presets, overrides, and no silent override of ``mode``."""

from __future__ import annotations

import pytest
import yaml

from unrio.errors import ConfigError
from unrio.runner.config import RunConfig, load_run_config, run_config_presets
from unrio.runner.methods import METHODS, color, label, sort_methods


def test_mode_is_set_once_and_reaches_both_back_ends():
    cfg = RunConfig(mode="3d")
    assert cfg.backends.pgo.mode == "3d" and cfg.backends.ekf.mode == "3d"
    with pytest.raises(ValueError, match="contradicts mode"):
        RunConfig.model_validate({"mode": "2d", "backends": {"pgo": {"mode": "3d"}}})


def test_unknown_keys_and_choices_name_the_file_and_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"runner": {"max_frame": 10}}))
    with pytest.raises(ConfigError, match=r"bad\.yaml.*runner\.max_frame"):
        load_run_config(bad)
    bad.write_text(yaml.safe_dump({"frontends": {"network": {"dtype": "fp8"}}}))
    with pytest.raises(ConfigError, match=r"frontends\.network\.dtype"):
        load_run_config(bad)
    bad.write_text(yaml.safe_dump({"methods": ["pc", "nope"]}))
    with pytest.raises(ConfigError, match="nope"):
        load_run_config(bad)
    with pytest.raises(ConfigError, match="presets"):
        load_run_config("no-such-preset")


@pytest.mark.parametrize("name", run_config_presets())
def test_every_preset_loads_and_round_trips(name, tmp_path):
    cfg = load_run_config(name)
    dumped = tmp_path / "resolved.yaml"
    dumped.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    assert load_run_config(dumped) == cfg


def test_overrides_win_over_the_preset_and_are_the_only_way_in():
    cfg = load_run_config("smoke", {"runner": {"max_frames": 7}, "mode": "3d"})
    assert cfg.runner.max_frames == 7 and cfg.mode == "3d" and cfg.backends.ekf.mode == "3d"
    assert cfg.frontends.network.weights == "random"  # untouched preset value kept
    assert {"default", "baselines", "smoke", "rosbag-3d"} <= set(run_config_presets())


def test_methods_table_is_the_one_source_of_names_labels_colours_and_order():
    assert list(METHODS) == sort_methods(METHODS)
    assert label("unrio-doppler@uniform") == "UNRIO Doppler (uniform)"
    assert len({color(m) for m in METHODS}) == len(METHODS)
    assert color("pc@x") == color("pc@x") and sort_methods(["gt-velocity", "zzz", "pc"]) == ["pc", "gt-velocity", "zzz"]
    assert [m.name for m in RunConfig().resolved_methods()] == list(METHODS)


def test_resolved_config_survives_json(tmp_path):
    """What run directories and worker processes carry (JSON) validates back to the same tree."""
    cfg = load_run_config("smoke")
    assert RunConfig.model_validate_json(cfg.model_dump_json()) == cfg
