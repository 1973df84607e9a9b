"""``fusepose eval --dataset`` and ``fusepose prepare``: the paper's tables on Total Capture and
Human3.6M (see DATASETS.md).

Every figure is computed before anything is written; the report files are then written
atomically, so an error (a malformed dataset file, missing predictions) leaves nothing
half-written in ``--out``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from fusepose.skeleton import Skeleton

DATASETS = ("totalcapture", "human36m")


@dataclass
class DatasetEvalOptions:
    """The options of ``fusepose eval --dataset`` (see the CLI's help)."""

    dataset: str
    root: Path
    out: Path
    checkpoint: Path | None = None
    predictions: Path | None = None
    methods: str = "naivefuse,kinefuse"
    imu_set: str = "limbs8"
    thresholds: str = "0.25"
    stride: int | None = None
    align: str = "start"
    lengths: str = "known"
    imu_noise: bool = False
    device: str = "auto"


def _floats(text: str, what: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{what} must be comma-separated numbers, got {text!r}") from None
    if not values:
        raise ValueError(f"{what} is empty")
    return values


def dataset_sequences(opt: DatasetEvalOptions):
    """``(skeleton, protocol, test sequences, predictions-to-world map, notes)`` of
    ``opt.dataset``; ``notes`` say which sequences were skipped and why."""
    from fusepose.evaluation.protocols import HUMAN36M, TOTALCAPTURE

    if opt.dataset == "totalcapture":
        from fusepose.data.totalcapture import eval_sequences, vicon_to_world

        if opt.imu_noise:
            raise ValueError(
                "--imu-noise applies to Human3.6M's virtual IMUs; Total Capture has real ones"
            )
        protocol = TOTALCAPTURE.with_options(opt.stride, opt.align)
        skeleton = Skeleton.preset("totalcapture16")
        rest = "bvh" if opt.lengths == "known" else "auto"
        seqs = eval_sequences(opt.root, protocol, skeleton, rest=rest)
        return skeleton, protocol, seqs, vicon_to_world, []
    if opt.dataset == "human36m":
        from fusepose.data.human36m import load_split

        if opt.align != "start":
            raise ValueError("--align applies to Total Capture only (Human3.6M's streams are one)")
        protocol = HUMAN36M.with_options(opt.stride, None)
        skeleton = Skeleton.preset("human36m17")
        seqs, notes = load_split(
            opt.root, protocol.test_subjects, protocol, skeleton, imu_noise=opt.imu_noise
        )
        return skeleton, protocol, seqs, lambda x: x, notes
    raise ValueError(f"unknown dataset {opt.dataset!r}; choose {' or '.join(DATASETS)}")


def adadeepfuse_from_checkpoint(
    path: Path, skeleton: Skeleton, device: str = "auto"
) -> tuple[Callable, str]:
    """A fusion-mode checkpoint as ``fn(pose_vis, imu_rotations, rest_pose) -> pose``, and the
    IMU set it was trained with."""
    from fusepose.engine import distributed as D
    from fusepose.engine.checkpoint import load_checkpoint
    from fusepose.engine.config import from_dict
    from fusepose.engine.trainer import build_model

    state = load_checkpoint(path)
    cfg = from_dict(state["config"])
    if cfg.mode != "fusion":
        raise ValueError(
            f"{path}: an end-to-end checkpoint needs the images; evaluate it with its own "
            "vision output (fusepose eval CKPT --set data.root=...) or give --predictions with a "
            "fusion-mode checkpoint"
        )
    if cfg.data.skeleton != "" and Skeleton.preset(cfg.data.skeleton).names != skeleton.names:
        raise ValueError(
            f"{path}: trained on {cfg.data.skeleton}, the dataset uses another skeleton"
        )
    info = D.setup(device)
    model = build_model(cfg, skeleton).to(info.device)
    model.load_state_dict(state["model"])
    model.eval()

    def fuse(pose_vis: torch.Tensor, imu: torch.Tensor, rest: torch.Tensor) -> torch.Tensor:
        dev = info.device
        out = model(
            pose_vis.float().to(dev),
            imu.float().to(dev),
            torch.isfinite(imu).all(-1).to(dev),
            rest.float().to(dev),
        )
        return out.pose.double().cpu()

    return fuse, cfg.data.imu_set


def run_dataset_eval(opt: DatasetEvalOptions, console=None) -> dict:
    """Evaluate, print Tables I-V, write the report; returns the metrics."""
    from rich.console import Console

    from fusepose.evaluation.benchmark import FUSIONS, load_predictions, run_benchmark
    from fusepose.viz.benchmark_tables import print_benchmark_tables, write_benchmark_report

    console = console or Console()
    started = time.perf_counter()
    if opt.predictions is None:
        raise ValueError(
            "--predictions FILE.npz is needed: the baseline 3D poses the IMUs are fused with "
            "(DATASETS.md says how to make them); --checkpoint adds AdaDeepFuse on top"
        )
    methods = [m.strip().lower() for m in opt.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in FUSIONS]
    if bad:
        raise ValueError(f"--methods: unknown {bad}; choose among {', '.join(FUSIONS)}")
    if opt.checkpoint is not None and "adadeepfuse" not in methods:
        methods.append("adadeepfuse")
    thresholds = _floats(opt.thresholds, "--thresholds")
    if opt.lengths not in ("known", "estimated"):
        raise ValueError(f"--lengths must be known or estimated, got {opt.lengths!r}")
    skeleton, protocol, seqs, to_world, notes = dataset_sequences(opt)
    for note in notes:
        console.print(f"[yellow]note:[/] {note}")
    preds = load_predictions(opt.predictions, skeleton, to_world)
    ada, ada_set = (None, None)
    if "adadeepfuse" in methods:
        if opt.checkpoint is None:
            raise ValueError("--methods adadeepfuse needs --checkpoint (a fusion-mode checkpoint)")
        ada, ada_set = adadeepfuse_from_checkpoint(opt.checkpoint, skeleton, opt.device)
    info = {
        "dataset": opt.dataset,
        "root": str(opt.root),
        "predictions": str(opt.predictions),
        "align": protocol.align,
        "stride": protocol.stride,
        "imu_noise": opt.imu_noise,
        "protocol": protocol.describe(),
        "skipped": notes,
    }
    if opt.checkpoint is not None:
        info["checkpoint"] = str(opt.checkpoint)
    metrics, _ = run_benchmark(
        seqs, preds, skeleton, methods, opt.imu_set, thresholds, opt.lengths, ada, ada_set, info
    )
    metrics["info"]["seconds"] = round(time.perf_counter() - started, 2)
    print_benchmark_tables(metrics, console)
    paths = write_benchmark_report(metrics, opt.out)
    console.print(f"Report written to [bold]{opt.out}[/] ({len(paths)} files).")
    return metrics
