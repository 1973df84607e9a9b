"""The training loop: AdaDeepFuse beats KineFuse, resume is bit-for-bit, fixed seed repeats,
the end-to-end mode runs, outputs are written."""

from __future__ import annotations

import csv
import json

import pytest
import torch

from fusepose.engine import preset, run_training
from fusepose.engine.config import load_config, override

TINY = [
    "progress=false",
    "data.source=synthetic",
    "optim.steps=10",
    "data.num_train=256",
    "data.num_test=64",
    "optim.batch_size=32",
    "log_every=2",
    "checkpoint_every=3",
    "optim.warmup_steps=2",
    "model.fuse_hidden=32",
]


def _cfg(tmp_path, name, extra=()):
    return override(preset("studio-quick"), [*TINY, f"output_dir={tmp_path / name}", *extra])


def _same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def _rows(path):
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k != "samples_per_s"} for r in csv.DictReader(fh)]


def test_adadeepfuse_beats_kinefuse_on_the_studio_test_split(tmp_path, record_property):
    """Fusion-only AdaDeepFuse trained on the (quick) studio's training split, evaluated on its
    test split (seen and unseen subjects, estimated bone lengths) against KineFuse."""
    cfg = override(
        preset("studio-quick"),
        [
            "progress=false",
            f"output_dir={tmp_path / 'adf'}",
            "data.source=studio",
            "optim.steps=400",
            "optim.lr=2e-3",
            "checkpoint_every=0",
            "log_every=100",
        ],
    )
    result = run_training(cfg)
    m = result.metrics
    record_property("mpjpe", m)
    print(
        f"studio test split MPJPE: vision {m['mpjpe_vision']:.2f} mm, KineFuse "
        f"{m['mpjpe_kinefuse']:.2f} mm, AdaDeepFuse {m['mpjpe_adadeepfuse']:.2f} mm"
    )
    assert m["num_samples"] > 2000
    assert m["mpjpe_adadeepfuse"] < m["mpjpe_kinefuse"] - 1.0
    assert m["mpjpe_adadeepfuse"] < m["mpjpe_vision"]
    assert json.loads((tmp_path / "adf" / "eval.json").read_text()) == pytest.approx(m)


def test_kill_and_resume_equals_an_uninterrupted_run(tmp_path):
    full = run_training(_cfg(tmp_path, "full"))
    killed = run_training(_cfg(tmp_path, "resumed"), stop_after=7)  # last checkpoint: step 6
    assert killed.step == 7 and not killed.metrics
    resumed = run_training(_cfg(tmp_path, "resumed"), resume="auto")
    assert resumed.step == full.step == 10
    assert _same_weights(full.model, resumed.model)
    assert _rows(tmp_path / "full" / "metrics.csv") == _rows(tmp_path / "resumed" / "metrics.csv")
    assert resumed.metrics == full.metrics


def test_fixed_seed_gives_the_same_result_twice(tmp_path):
    a = run_training(_cfg(tmp_path, "a", ["optim.steps=4"]))
    b = run_training(_cfg(tmp_path, "b", ["optim.steps=4"]))
    c = run_training(_cfg(tmp_path, "c", ["optim.steps=4", "seed=1"]))
    assert _same_weights(a.model, b.model)
    assert not _same_weights(a.model, c.model)


def test_outputs_and_resolved_config(tmp_path):
    cfg = _cfg(tmp_path, "out", ["optim.steps=4"])
    run_training(cfg)
    out = tmp_path / "out"
    assert load_config(out / "config.json") == cfg
    rows = _rows(out / "metrics.csv")
    assert [int(r["step"]) for r in rows] == [2, 4]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "ckpt-00000003.pt",
        "ckpt-00000004.pt",
    ]


def test_end_to_end_mode_trains_from_crops(tmp_path):
    cfg = override(
        preset("studio"),
        [
            "progress=false",
            "data.source=synthetic",
            f"output_dir={tmp_path / 'e2e'}",
            "data.num_train=24",
            "data.num_test=4",
            "data.num_views=2",
            "data.image_size=64",
            "model.depth=18",
            "model.deconv_layers=2",
            "model.deconv_channels=32",
            "model.pretrained=none",
            "model.fuse_hidden=32",
            "optim.batch_size=4",
            "optim.steps=3",
            "optim.warmup_steps=1",
            "log_every=1",
            "optim.vision_weight=1.0",
            "checkpoint_every=0",
        ],
    )
    result = run_training(cfg)
    assert result.step == 3
    assert set(result.metrics) == {"mpjpe_adadeepfuse", "mpjpe_vision", "num_samples"}
    assert len(_rows(tmp_path / "e2e" / "metrics.csv")) == 3
