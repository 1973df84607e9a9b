"""``torchrun --nproc_per_node 2`` (gloo, CPU): DDP trains and both ranks end identical."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SCRIPT = textwrap.dedent(
    """
    import hashlib, os, sys
    import torch
    torch.set_num_threads(1)
    from fusepose.engine import preset, override, run_training
    out = sys.argv[1]
    cfg = override(preset("studio-quick"), [
        "progress=false", "data.source=synthetic", "optim.steps=4", "data.num_train=256",
        "data.num_test=64", "optim.batch_size=32", "log_every=2", "checkpoint_every=2",
        "model.fuse_hidden=32", "device=cpu", f"output_dir={out}",
    ])
    r = run_training(cfg)
    blob = b"".join(v.detach().cpu().numpy().tobytes() for v in r.model.state_dict().values())
    rank = os.environ["RANK"]
    with open(os.path.join(out, f"rank{rank}.sha256"), "w") as fh:
        fh.write(hashlib.sha256(blob).hexdigest())
    with open(os.path.join(out, f"rank{rank}.eval"), "w") as fh:
        fh.write(repr(sorted(r.metrics.items())))
    """
)


def _torchrun() -> list[str]:
    exe = Path(sys.executable).with_name("torchrun")
    if exe.exists():
        return [str(exe)]
    if shutil.which("torchrun"):
        return ["torchrun"]
    pytest.skip("torchrun is not installed next to this Python")


def test_two_process_gloo_training_keeps_ranks_identical(tmp_path):
    script = tmp_path / "job.py"
    script.write_text(SCRIPT)
    out = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [*_torchrun(), "--standalone", "--nproc_per_node", "2", str(script), str(out)],
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    h0, h1 = ((out / f"rank{r}.sha256").read_text() for r in (0, 1))
    assert h0 == h1
    assert (out / "rank0.eval").read_text() == (out / "rank1.eval").read_text()
    # rank 0 alone wrote the logs and checkpoints
    assert (out / "metrics.csv").is_file() and (out / "config.json").is_file()
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "ckpt-00000002.pt",
        "ckpt-00000004.pt",
    ]
