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
    from fusepose.data.prepare import is_cache
    from fusepose.data.protocols import HUMAN36M, TOTALCAPTURE

    if opt.dataset in DATASETS and is_cache(opt.root):
        from fusepose.data.cache import cache_sequences
        from fusepose.data.totalcapture import vicon_to_world

        base = TOTALCAPTURE if opt.dataset == "totalcapture" else HUMAN36M
        protocol = base.with_options(
            opt.stride, opt.align if opt.dataset == "totalcapture" else None
        )
        skeleton = Skeleton.preset(
            "totalcapture16" if opt.dataset == "totalcapture" else "human36m17"
        )
        seqs = cache_sequences(opt.root, opt.dataset, protocol)
        to_world = vicon_to_world if opt.dataset == "totalcapture" else (lambda x: x)
        return skeleton, protocol, seqs, to_world, []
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


def end2end_outputs(opt: DatasetEvalOptions, skeleton: Skeleton, protocol):
    """Run an end-to-end checkpoint over the test crops: ``(vision poses, fused poses, IMU
    set)`` as :class:`~fusepose.evaluation.benchmark.Predictions` (fusepose world).

    The crops come from a ``fusepose prepare --crops`` cache given as ``--root``, or (Human3.6M)
    straight from the labels' images.
    """
    from dataclasses import replace

    import numpy as np

    from fusepose.data.prepare import is_cache, load_cache
    from fusepose.engine import distributed as D
    from fusepose.engine.checkpoint import load_checkpoint
    from fusepose.engine.config import from_dict
    from fusepose.engine.evaluate import forward_batch
    from fusepose.engine.trainer import build_model
    from fusepose.evaluation.benchmark import Predictions

    state = load_checkpoint(opt.checkpoint)
    cfg = from_dict(state["config"])
    if cfg.mode != "end2end":
        raise ValueError(
            f"{opt.checkpoint}: a fusion-mode checkpoint fuses given poses; add "
            "--predictions FILE.npz"
        )
    data_cfg = replace(cfg.data, root=str(opt.root), source=opt.dataset)
    if is_cache(opt.root):
        from fusepose.data.cache import split_dataset

        cache = load_cache(opt.root)
        dataset, keys = split_dataset(cache, opt.root, "test", data_cfg, skeleton, "end2end", 0)
        subjects, sequences, frames = (np.asarray(k) for k in keys)
    elif opt.dataset == "human36m":
        from fusepose.data.benchmark import samples_of
        from fusepose.data.crops import LiveCrops
        from fusepose.data.human36m import image_path, load_split

        seqs, _ = load_split(opt.root, protocol.test_subjects, protocol, skeleton)
        samples = samples_of(seqs, skeleton, cfg.data.imu_set, 0.0, 0.0, 0)
        dataset = LiveCrops(
            samples,
            seqs,
            lambda q, c, f: image_path(opt.root, q.subject, q.sequence, c.name, f),
            cfg.data.image_size,
        )
        subjects = np.concatenate([[q.subject] * len(q.frames) for q in seqs])
        sequences = np.concatenate([[q.sequence] * len(q.frames) for q in seqs])
        frames = np.concatenate([q.frames.numpy() for q in seqs])
    else:
        raise ValueError(
            "end-to-end evaluation on Total Capture reads the crops of a cache: "
            "fusepose prepare totalcapture --crops, then --root CACHE"
        )
    info = D.setup(opt.device)
    model = build_model(cfg, skeleton).to(info.device)
    model.load_state_dict(state["model"])
    model.eval()
    vis_all, fused_all = [], []
    with torch.no_grad():
        for start in range(0, len(dataset), 8):
            idx = list(range(start, min(start + 8, len(dataset))))
            batch = {k: v.to(info.device) for k, v in dataset.__getitems__(idx).items()}
            fused, _, vis = forward_batch(model, batch, "end2end")
            vis_all.append(vis.double().cpu())
            fused_all.append(fused.double().cpu())
    vis, fused = torch.cat(vis_all), torch.cat(fused_all)
    out = []
    for poses in (vis, fused):
        by: dict = {}
        keys = np.char.add(
            np.char.add(subjects.astype(str), "/"), np.char.lower(sequences.astype(str))
        )
        for key in np.unique(keys):
            rows = torch.from_numpy(np.nonzero(keys == key)[0])
            s, q = key.split("/", 1)
            by[(s, q)] = (torch.from_numpy(frames.astype(np.int64))[rows], poses[rows])
        out.append(Predictions(opt.checkpoint, by))
    return out[0], out[1], cfg.data.imu_set


def run_dataset_eval(opt: DatasetEvalOptions, console=None) -> dict:
    """Evaluate, print Tables I-V, write the report; returns the metrics."""
    from rich.console import Console

    from fusepose.evaluation.benchmark import FUSIONS, load_predictions, run_benchmark
    from fusepose.viz.benchmark_tables import print_benchmark_tables, write_benchmark_report

    console = console or Console()
    started = time.perf_counter()
    if opt.predictions is None and opt.checkpoint is None:
        raise ValueError(
            "give --predictions FILE.npz (the baseline 3D poses the IMUs are fused with; "
            "DATASETS.md says how to make them) or --checkpoint of an end-to-end model"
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
    ada, ada_set = (None, None)
    if opt.predictions is None:  # an end-to-end model: its own vision and fused poses
        preds, ada, ada_set = end2end_outputs(opt, skeleton, protocol)
    else:
        preds = load_predictions(opt.predictions, skeleton, to_world)
    if "adadeepfuse" in methods and ada is None:
        if opt.checkpoint is None:
            raise ValueError("--methods adadeepfuse needs --checkpoint (a fusion-mode checkpoint)")
        ada, ada_set = adadeepfuse_from_checkpoint(opt.checkpoint, skeleton, opt.device)
    info = {
        "dataset": opt.dataset,
        "root": str(opt.root),
        "predictions": str(opt.predictions) if opt.predictions else "the checkpoint's own vision",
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
