"""Typer commands ``train`` and ``evaluate`` (registered by :mod:`fusepose.cli` as
``fusepose train`` and ``fusepose eval``). The same ``train`` runs under
``torchrun --nproc_per_node N $(which fusepose) train ...`` as DistributedDataParallel.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

from fusepose.engine.config import PRESETS, from_dict, load_config, override, preset


def _resolve(preset_name: str, config: Path | None, overrides: list[str] | None, output: Path | None):
    cfg = load_config(config) if config is not None else preset(preset_name)
    cfg = override(cfg, list(overrides or []))
    if output is not None:
        cfg = override(cfg, [f"output_dir={output}"])
    return cfg


def train(
    preset_name: Annotated[
        str, typer.Option("--preset", "-p", help=f"starting config: {', '.join(sorted(PRESETS))}")
    ] = "studio-quick",
    config: Annotated[
        Path | None, typer.Option("--config", "-c", help="a config.json (replaces the preset)")
    ] = None,
    overrides: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", help="override, e.g. --set optim.steps=200 --set mode=fusion"),
    ] = None,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="output folder")] = None,
    resume: Annotated[
        str | None,
        typer.Option("--resume", help="'auto' (newest checkpoint in the output folder) or a path"),
    ] = None,
    stop_after: Annotated[
        int | None, typer.Option(help="stop after this step, as a killed run would (testing)")
    ] = None,
) -> None:
    """Train AdaDeepFuse (fusion-only or end-to-end); writes config.json, metrics.csv,
    checkpoints/ and eval.json into the output folder."""
    from fusepose.engine.checkpoint import CheckpointError
    from fusepose.engine.trainer import run_training

    cfg = _resolve(preset_name, config, overrides, output)
    try:
        result = run_training(cfg, resume=resume, stop_after=stop_after)
    except (CheckpointError, RuntimeError, ValueError, FileNotFoundError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(code=2) from None
    if result.metrics and os.environ.get("RANK", "0") == "0":  # rank 0 speaks under torchrun
        typer.echo(json.dumps({"step": result.step, **result.metrics}, indent=2))


def evaluate(
    checkpoint: Annotated[Path, typer.Argument(help="a checkpoint file (ckpt-*.pt)")],
    overrides: Annotated[
        list[str] | None, typer.Option("--set", "-s", help="override the saved config's data")
    ] = None,
    device: Annotated[str, typer.Option(help="auto, cpu or cuda")] = "auto",
) -> None:
    """Evaluate a checkpoint on its config's test split: MPJPE of AdaDeepFuse, of the vision
    pose and (fusion mode) of KineFuse."""
    from fusepose.engine import distributed as D
    from fusepose.engine.checkpoint import CheckpointError, load_checkpoint
    from fusepose.engine.data import build_datasets
    from fusepose.engine.evaluate import evaluate_model
    from fusepose.engine.trainer import build_model

    try:
        state = load_checkpoint(checkpoint)
        cfg = override(from_dict(state["config"]), list(overrides or []))
        info = D.setup(device)
        _, test_set, skeleton = build_datasets(cfg.data, cfg.mode)
        model = build_model(cfg, skeleton).to(info.device)
        model.load_state_dict(state["model"])
        metrics = evaluate_model(model, test_set, cfg, skeleton, info)
    except (CheckpointError, RuntimeError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(code=2) from None
    typer.echo(json.dumps({"checkpoint": str(checkpoint), "step": state["step"], **metrics}, indent=2))


def presets() -> None:
    """List the training presets."""
    for name, cfg in PRESETS.items():
        typer.echo(f"{name:14s} mode={cfg.mode:8s} source={cfg.data.source:13s} steps={cfg.optim.steps}")
