"""Checkpoints: atomic write, pruning, truncated/corrupted files refused, the previous one kept."""

from __future__ import annotations

import pytest
import torch

from fusepose.engine import preset, run_training
from fusepose.engine.checkpoint import (
    CheckpointError,
    list_checkpoints,
    load_checkpoint,
    save_checkpoint,
)
from fusepose.engine.config import override


def test_round_trip_and_pruning(tmp_path):
    for step in (1, 2, 3):
        save_checkpoint({"step": step, "w": torch.arange(step)}, tmp_path, step, keep=2)
    files = list_checkpoints(tmp_path)
    assert [p.name for p in files] == ["ckpt-00000002.pt", "ckpt-00000003.pt"]
    state = load_checkpoint(files[-1])
    assert state["step"] == 3 and torch.equal(state["w"], torch.arange(3))
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


@pytest.mark.parametrize("damage", ["truncate", "flip", "header", "empty"])
def test_damaged_checkpoint_is_refused(tmp_path, damage):
    good = save_checkpoint({"w": torch.ones(100)}, tmp_path, 1)
    bad = save_checkpoint({"w": torch.zeros(100)}, tmp_path, 2)
    data = bytearray(bad.read_bytes())
    if damage == "truncate":
        data = data[: len(data) - 50]
    elif damage == "flip":
        data[-10] ^= 0xFF
    elif damage == "header":
        data[:5] = b"XXXXX"
    else:
        data = bytearray()
    bad.write_bytes(bytes(data))
    with pytest.raises(
        CheckpointError, match=r"ckpt-00000002\.pt.*(truncated|corrupted|not a fusepose)"
    ):
        load_checkpoint(bad)
    assert torch.equal(load_checkpoint(good)["w"], torch.ones(100))
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.pt")


def test_resume_refuses_a_corrupted_named_checkpoint_and_keeps_the_previous(tmp_path):
    cfg = override(
        preset("studio-quick"),
        [
            "progress=false",
            "data.source=synthetic",
            "optim.steps=6",
            "data.num_train=128",
            "data.num_test=32",
            "optim.batch_size=32",
            "checkpoint_every=2",
            "model.fuse_hidden=16",
            f"output_dir={tmp_path}",
        ],
    )
    run_training(cfg, stop_after=4)
    previous, latest = list_checkpoints(tmp_path / "checkpoints")
    latest.write_bytes(latest.read_bytes()[:-100])
    with pytest.raises(CheckpointError, match="truncated"):
        run_training(cfg, resume=latest)  # an explicit checkpoint is never replaced
    assert load_checkpoint(previous)["step"] == 2
    resumed = run_training(cfg, resume=previous)  # the good one still works
    assert resumed.step == 6
    for p in list_checkpoints(tmp_path / "checkpoints"):
        p.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="verifies"):
        run_training(cfg, resume="auto")  # nothing to fall back on
