"""Typer commands ``train``, ``evaluate`` and ``prepare`` (registered by :mod:`fusepose.cli` as
``fusepose train``, ``fusepose eval`` and ``fusepose prepare``). The same ``train`` runs under
``torchrun --nproc_per_node N $(which fusepose) train ...`` as DistributedDataParallel.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

from fusepose.engine.config import PRESETS, from_dict, load_config, override, preset


def _resolve(
    preset_name: str, config: Path | None, overrides: list[str] | None, output: Path | None
):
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
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="replace an earlier run in the output folder")
    ] = False,
) -> None:
    """Train AdaDeepFuse (fusion-only or end-to-end); writes config.json, metrics.csv,
    checkpoints/ and eval.json into the output folder (which must be new or empty, unless
    --resume or --overwrite)."""
    from fusepose._cli_errors import user_errors
    from fusepose.engine.checkpoint import CheckpointError
    from fusepose.engine.trainer import run_training

    with user_errors(CheckpointError, RuntimeError):
        cfg = _resolve(preset_name, config, overrides, output)
        result = run_training(cfg, resume=resume, stop_after=stop_after, overwrite=overwrite)
    if result.metrics and os.environ.get("RANK", "0") == "0":  # rank 0 speaks under torchrun
        typer.echo(json.dumps({"step": result.step, **result.metrics}, indent=2))


def evaluate(
    checkpoint: Annotated[
        Path | None, typer.Argument(help="a checkpoint file (ckpt-*.pt): its config's test split")
    ] = None,
    overrides: Annotated[
        list[str] | None, typer.Option("--set", "-s", help="override the saved config's data")
    ] = None,
    device: Annotated[str, typer.Option(help="auto, cpu or cuda")] = "auto",
    dataset: Annotated[
        str | None,
        typer.Option(help="totalcapture or human36m: the paper's Tables I-V (DATASETS.md)"),
    ] = None,
    root: Annotated[Path | None, typer.Option(help="the dataset folder (with --dataset)")] = None,
    checkpoint_opt: Annotated[
        Path | None,
        typer.Option(
            "--checkpoint", help="a fusion-mode checkpoint: adds AdaDeepFuse (with --dataset)"
        ),
    ] = None,
    predictions: Annotated[
        Path | None,
        typer.Option(help="FILE.npz of baseline 3D poses: subject, sequence, frame, pose3d (mm)"),
    ] = None,
    methods: Annotated[
        str, typer.Option(help="fusions: naivefuse,kinefuse,adadeepfuse")
    ] = "naivefuse,kinefuse",
    imu_set: Annotated[
        str, typer.Option(help="limbs8, upper4 or lower4 (Table IV runs all)")
    ] = "limbs8",
    thresholds: Annotated[
        str,
        typer.Option(
            help="screening angles (rad) of Table II; the others use 0.25 if listed, else the first"
        ),
    ] = "0.1,0.2,0.25,0.3,0.4,0.5",
    stride: Annotated[
        int | None, typer.Option(help="evaluate every N-th test frame (default 8)")
    ] = None,
    align: Annotated[str, typer.Option(help="Total Capture stream sync: start or end")] = "start",
    lengths: Annotated[
        str, typer.Option(help="bone lengths: known (the dataset's) or estimated")
    ] = "known",
    imu_noise: Annotated[
        bool,
        typer.Option("--imu-noise", help="Human3.6M: virtual IMUs with the studio's error model"),
    ] = False,
    out: Annotated[Path | None, typer.Option(help="report folder (with --dataset)")] = None,
) -> None:
    """Evaluate a checkpoint on its config's test split (MPJPE of AdaDeepFuse, of the vision pose
    and, in fusion mode, of KineFuse), or with --dataset the paper's Tables I-V on Total Capture
    or Human3.6M from --predictions (writes metrics.json, tables.md and CSVs into --out)."""
    if dataset is not None:
        from fusepose.engine.benchmark_cli import DatasetEvalOptions

        if root is None or out is None:
            typer.echo("error: --dataset needs --root DIR and --out DIR", err=True)
            raise typer.Exit(code=2)
        _evaluate_dataset(
            DatasetEvalOptions(
                dataset=dataset,
                root=root,
                out=out,
                checkpoint=checkpoint_opt or checkpoint,
                predictions=predictions,
                methods=methods,
                imu_set=imu_set,
                thresholds=thresholds,
                stride=stride,
                align=align,
                lengths=lengths,
                imu_noise=imu_noise,
                device=device,
            )
        )
        return
    if checkpoint is None:
        typer.echo("error: give a checkpoint, or --dataset with --root and --predictions", err=True)
        raise typer.Exit(code=2)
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
    typer.echo(
        json.dumps({"checkpoint": str(checkpoint), "step": state["step"], **metrics}, indent=2)
    )


def _evaluate_dataset(opt) -> None:
    """Run ``fusepose eval --dataset`` with ``opt`` (a ``DatasetEvalOptions``)."""
    from fusepose.engine.benchmark_cli import run_dataset_eval
    from fusepose.engine.checkpoint import CheckpointError

    try:
        run_dataset_eval(opt)
    except (CheckpointError, FileNotFoundError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(code=2) from None


def prepare(
    dataset: Annotated[str, typer.Argument(help="totalcapture or human36m")],
    root: Annotated[Path, typer.Option(help="the dataset folder")],
    out: Annotated[Path, typer.Option(help="the cache folder (resumable)")],
    stride: Annotated[
        int, typer.Option(help="keep every N-th frame of the training sequences")
    ] = 1,
    crops: Annotated[
        bool, typer.Option(help="also cut the image crops (needs the videos/images)")
    ] = False,
    image_size: Annotated[int, typer.Option(help="crop side in pixels")] = 256,
    split: Annotated[str, typer.Option(help="train, test or all (the protocol's splits)")] = "all",
    align: Annotated[str, typer.Option(help="Total Capture stream sync: start or end")] = "start",
) -> None:
    """Convert a dataset into a compact cache (annotations in one file per split, crops as JPEG),
    with a progress bar; an interrupted run resumes, and what was written is verified."""
    from fusepose.data.prepare import prepare_dataset

    try:
        splits = ("train", "test") if split == "all" else (split,)
        prepare_dataset(
            dataset,
            root,
            out,
            stride=stride,
            crops=crops,
            image_size=image_size,
            splits=splits,
            align=align,
        )
    except (FileNotFoundError, ValueError, RuntimeError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(code=2) from None


def presets() -> None:
    """List the training presets."""
    for name, cfg in PRESETS.items():
        typer.echo(
            f"{name:14s} mode={cfg.mode:8s} source={cfg.data.source:13s} steps={cfg.optim.steps}"
        )
