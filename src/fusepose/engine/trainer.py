"""The training loop of both modes, single process or under ``torchrun`` (DDP).

Per step: a batch from :class:`~fusepose.engine.data.ResumableBatches`, forward, Eq. 8 loss
(plus, end-to-end and only when ``optim.vision_weight > 0``, a smooth L1 on the vision pose),
backward (gradients all-reduced by DDP), gradient clipping, Adam, the LR schedule (linear
warm-up, cosine decay). A step whose gradient norm is not finite is skipped (on every rank alike:
the norm is computed from the reduced gradients). Rank 0 writes the CSV metrics, the progress
bar, the resolved ``config.json`` and the checkpoints; every rank loads the same checkpoint on
resume. Checkpoints hold the model, optimiser, schedule, AMP scaler, batch-order position and RNG
states, so a resumed run takes the same next batch and ends with bit-identical weights on CPU.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset

from fusepose.engine import distributed as D
from fusepose.engine.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from fusepose.engine.config import TrainConfig, save_config, to_dict
from fusepose.engine.data import ResumableBatches, build_datasets
from fusepose.engine.evaluate import evaluate_model, forward_batch
from fusepose.engine.logger import MetricLogger, Progress
from fusepose.losses import adadeepfuse_loss, pose_loss
from fusepose.models import AdaDeepFuse, FusePoseNet
from fusepose.skeleton import Skeleton


@dataclass
class TrainResult:
    """What :func:`run_training` returns: the trained (unwrapped) model, its step, the test
    metrics (empty when stopped early) and the output folder."""

    model: nn.Module
    step: int
    metrics: dict[str, float]
    output_dir: Path


def build_model(cfg: TrainConfig, skeleton: Skeleton, amp: bool = False) -> nn.Module:
    """The model of ``cfg.mode``: :class:`AdaDeepFuse` (fusion) or :class:`FusePoseNet` (end2end)."""
    rest = skeleton.rest_pose()
    m = cfg.model
    if cfg.mode == "fusion":
        return AdaDeepFuse(skeleton, rest, cfg.data.imu_set, m.fuse_hidden, m.fuse_layers)
    return FusePoseNet(
        skeleton, rest, cfg.data.imu_set, m.depth, m.deconv_layers, m.deconv_channels,
        m.pretrained, m.temperature, m.fuse_hidden, m.fuse_layers, amp=amp,
    )


def lr_factor(step: int, cfg: TrainConfig) -> float:
    """Multiplier of the base LR at ``step`` (0-based): linear warm-up, then cosine to ``min_lr_ratio``."""
    o = cfg.optim
    if step < o.warmup_steps:
        return (step + 1) / o.warmup_steps
    t = min(1.0, (step - o.warmup_steps) / max(1, o.steps - o.warmup_steps))
    return o.min_lr_ratio + (1 - o.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t))


def _identity(batch):
    return batch


def _stream(dataset: Dataset, batches: ResumableBatches, workers: int):
    """Batches from the current position on, forever; ``batches.position`` counts consumed ones."""
    while True:
        remaining = batches.remaining_in_epoch()
        if workers > 0:
            it = iter(DataLoader(dataset, batch_sampler=remaining, num_workers=workers,
                                 collate_fn=_identity))
        else:
            it = (dataset.__getitems__(b) for b in remaining)
        for batch in it:
            batches.position += 1
            yield batch
        batches.epoch, batches.position = batches.epoch + 1, 0


def _rng_state() -> dict:
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _resolve_resume(resume: str | bool | None, out: Path) -> Path | None:
    if resume in (None, False, ""):
        return None
    if resume is True or resume == "auto":
        found = latest_checkpoint(out / "checkpoints")
        if found is None:
            raise FileNotFoundError(f"--resume: no checkpoint in {out / 'checkpoints'}")
        return found
    return Path(str(resume))


def run_training(
    cfg: TrainConfig,
    resume: str | bool | None = None,
    stop_after: int | None = None,
    datasets: tuple[Dataset, Dataset | None, Skeleton] | None = None,
    on_step: Callable[[int], None] | None = None,
) -> TrainResult:
    """Train ``cfg`` (see the module docstring).

    Args:
        cfg: the resolved config (saved as ``<output_dir>/config.json`` by rank 0).
        resume: None, ``"auto"``/True (the newest checkpoint in ``<output_dir>/checkpoints``) or
            a checkpoint path; a corrupted file raises
            :class:`~fusepose.engine.checkpoint.CheckpointError`.
        stop_after: stop after this global step without the final checkpoint or evaluation, as a
            killed run would (the regular checkpoints are written).
        datasets: ``(train, test or None, skeleton)`` instead of ``cfg.data`` (e.g. an already
            built studio); no evaluation when test is None.
        on_step: called with the global step after each optimiser step (rank 0 only).
    """
    info = D.setup(cfg.device)
    try:
        return _train(cfg, info, resume, stop_after, datasets, on_step)
    finally:
        D.teardown(info)


def _train(cfg, info: D.DistInfo, resume, stop_after, datasets, on_step) -> TrainResult:
    out = Path(cfg.output_dir)
    if cfg.optim.batch_size % info.world_size:
        raise ValueError(
            f"optim.batch_size {cfg.optim.batch_size} must divide by the {info.world_size} processes"
        )
    amp = cfg.optim.amp and info.device.type == "cuda"
    torch.manual_seed(cfg.seed)
    train_set, test_set, skeleton = datasets or build_datasets(cfg.data, cfg.mode)
    model = build_model(cfg, skeleton, amp).to(info.device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, cfg))
    scaler = torch.amp.GradScaler("cuda", enabled=amp)
    batches = ResumableBatches(
        len(train_set), cfg.optim.batch_size // info.world_size, cfg.seed, info.rank, info.world_size
    )
    step = 0
    ckpt = _resolve_resume(resume, out)
    if ckpt is not None:
        state = load_checkpoint(ckpt, map_location="cpu")  # RNG states must stay CPU tensors
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        schedule.load_state_dict(state["schedule"])
        scaler.load_state_dict(state["scaler"])
        batches.load_state(state["batches"][info.rank] if info.rank < len(state["batches"]) else state["batches"][0])
        _set_rng_state(state["rng"])
        step = int(state["step"])
    if info.is_main:
        out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out / "config.json")
    logger = MetricLogger(out, step if ckpt is not None else None, info.is_main)
    progress = Progress(cfg.optim.steps, step, info.is_main and cfg.progress)
    net = DistributedDataParallel(model, device_ids=[info.local_rank] if info.device.type == "cuda" else None) if info.distributed else model
    params = [p for p in model.parameters() if p.requires_grad]

    def checkpoint() -> None:
        all_states = [batches.state()]
        if info.distributed:  # every rank's position (they move in lock-step, kept for clarity)
            gathered: list = [None] * info.world_size
            torch.distributed.all_gather_object(gathered, batches.state())
            all_states = gathered
        if info.is_main:
            save_checkpoint({
                "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                "schedule": schedule.state_dict(), "scaler": scaler.state_dict(),
                "batches": all_states, "rng": _rng_state(), "step": step, "config": to_dict(cfg),
            }, out / "checkpoints", step, cfg.keep_checkpoints)
        D.barrier(info)

    sums = {"loss": 0.0, "loss_pose": 0.0, "loss_params": 0.0, "mpjpe": 0.0, "n": 0.0}
    tick, stopped = time.perf_counter(), False
    model.train()
    stream = _stream(train_set, batches, cfg.num_workers)
    while step < cfg.optim.steps:
        batch = {k: v.to(info.device, non_blocking=True) for k, v in next(stream).items()}
        pose, local, vis = forward_batch(net, batch, cfg.mode)
        terms = adadeepfuse_loss(pose, local, batch["pose_gt"], batch["rest_pose"], skeleton, cfg.optim.alpha)
        total = terms.total
        if cfg.optim.vision_weight > 0 and cfg.mode == "end2end":
            total = total + cfg.optim.vision_weight * pose_loss(vis, batch["pose_gt"])
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(total).backward()
        scaler.unscale_(optimizer)
        norm = torch.nn.utils.clip_grad_norm_(params, cfg.optim.grad_clip)
        if amp or torch.isfinite(norm):
            scaler.step(optimizer)
        scaler.update()
        schedule.step()
        step += 1
        with torch.no_grad():
            n = float(pose.shape[0])
            err = (pose - batch["pose_gt"]).norm(dim=-1).nanmean()
            for k, v in (("loss", terms.total), ("loss_pose", terms.pose), ("loss_params", terms.params), ("mpjpe", err)):
                sums[k] += float(v) * n
            sums["n"] += n
        if step % cfg.log_every == 0 or step == cfg.optim.steps:
            red = D.reduce_sums(sums, info)
            elapsed = time.perf_counter() - tick
            row = {k: red[k] / max(red["n"], 1) for k in ("loss", "loss_pose", "loss_params", "mpjpe")}
            row.update(step=step, epoch=batches.epoch, lr=schedule.get_last_lr()[0],
                       samples_per_s=red["n"] / max(elapsed, 1e-9))
            logger.log(row)
            progress.update(step, f"loss {row['loss']:.3f}  mpjpe {row['mpjpe']:.1f} mm  {row['samples_per_s']:.0f} samples/s")
            sums = dict.fromkeys(sums, 0.0)
            tick = time.perf_counter()
        else:
            progress.update(step)
        if on_step is not None and info.is_main:
            on_step(step)
        if cfg.checkpoint_every and step % cfg.checkpoint_every == 0:
            checkpoint()
        if stop_after is not None and step >= stop_after:
            stopped = True
            break
    progress.close()
    metrics: dict[str, float] = {}
    if not stopped:
        if not (cfg.checkpoint_every and step % cfg.checkpoint_every == 0):
            checkpoint()
        metrics = evaluate_model(model, test_set, cfg, skeleton, info) if test_set is not None else {}
        if info.is_main and metrics:
            import json

            (out / "eval.json").write_text(json.dumps(metrics, indent=2) + "\n")
    logger.close()
    return TrainResult(model=model, step=step, metrics=metrics, output_dir=out)
