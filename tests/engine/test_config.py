"""Configs: presets, overrides, JSON round trip, clear failures for missing loaders."""

from __future__ import annotations

import pytest

from fusepose.engine import PRESETS, preset, run_training
from fusepose.engine.config import from_dict, load_config, override, save_config, to_dict


def test_presets_exist_and_round_trip(tmp_path):
    assert set(PRESETS) == {
        "studio-quick",
        "studio",
        "totalcapture",
        "human36m",
        "adafuse-pretrain",
    }
    for cfg in PRESETS.values():
        save_config(cfg, tmp_path / "c.json")
        assert load_config(tmp_path / "c.json") == cfg
        assert from_dict(to_dict(cfg)) == cfg


def test_override_types_and_errors():
    cfg = override(
        preset("studio-quick"),
        [
            "optim.lr=0.5",
            "progress=false",
            "model.pretrained=none",
            "data.source=synthetic",
            "seed=3",
        ],
    )
    assert cfg.optim.lr == 0.5 and cfg.progress is False and cfg.model.pretrained is None
    assert cfg.seed == 3 and preset("studio-quick").seed == 0  # presets are not mutated
    with pytest.raises(ValueError, match="unknown field"):
        override(cfg, ["optim.nope=1"])
    with pytest.raises(ValueError, match="section"):
        override(cfg, ["foo.bar=1"])
    with pytest.raises(ValueError, match="boolean"):
        override(cfg, ["progress=maybe"])
    with pytest.raises(ValueError, match="unknown preset"):
        preset("nope")
    with pytest.raises(ValueError, match="invalid config"):
        from_dict({"nope": 1})


@pytest.mark.parametrize("name", ["totalcapture", "human36m"])
def test_dataset_presets_fail_clearly_without_a_loader(tmp_path, name):
    cfg = override(preset(name), [f"output_dir={tmp_path}", "progress=false", "device=cpu"])
    with pytest.raises((RuntimeError, ValueError), match=r"training_splits|data\.root"):
        run_training(cfg)
