"""The typer commands as fusepose.cli registers them: train, resume, eval, a clear error exit."""

from __future__ import annotations

import json

import typer
from typer.testing import CliRunner

from fusepose.engine.cli import evaluate, presets, train

app = typer.Typer()
app.command("train")(train)
app.command("eval")(evaluate)
app.command("presets")(presets)

SETS = [
    "--set",
    "progress=false",
    "--set",
    "data.source=synthetic",
    "--set",
    "optim.steps=4",
    "--set",
    "data.num_train=128",
    "--set",
    "data.num_test=32",
    "--set",
    "optim.batch_size=32",
    "--set",
    "model.fuse_hidden=16",
    "--set",
    "checkpoint_every=2",
]


def test_train_resume_and_eval(tmp_path):
    runner = CliRunner()
    out = tmp_path / "run"
    r = runner.invoke(
        app, ["train", "-p", "studio-quick", "-o", str(out), *SETS, "--stop-after", "2"]
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(
        app, ["train", "-p", "studio-quick", "-o", str(out), *SETS, "--resume", "auto"]
    )
    assert r.exit_code == 0, r.output
    trained = json.loads(r.stdout[r.stdout.index("{") :])
    assert trained["step"] == 4
    r = runner.invoke(
        app, ["eval", str(out / "checkpoints" / "ckpt-00000004.pt"), "--device", "cpu"]
    )
    assert r.exit_code == 0, r.output
    evaluated = json.loads(r.stdout[r.stdout.index("{") :])
    assert evaluated["mpjpe_adadeepfuse"] == trained["mpjpe_adadeepfuse"]
    (out / "checkpoints" / "ckpt-00000004.pt").write_bytes(b"garbage")
    r = runner.invoke(app, ["eval", str(out / "checkpoints" / "ckpt-00000004.pt")])
    assert r.exit_code == 2 and "not a fusepose checkpoint" in r.output
    r = runner.invoke(app, ["presets"])
    assert "studio-quick" in r.output and "human36m" in r.output
