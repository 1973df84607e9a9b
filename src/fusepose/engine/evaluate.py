"""Evaluation: MPJPE of the fused pose, of the vision pose and (fusion mode) of KineFuse.

Each rank evaluates its share of the test set (indices ``rank::world_size``); sums are
all-reduced, so the figures are those of the whole set.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.data import Dataset

from fusepose.engine import distributed as D
from fusepose.fusion import kine_fuse
from fusepose.skeleton import Skeleton


def forward_batch(
    model: nn.Module, batch: dict[str, torch.Tensor], mode: str
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Run a model on a batch: ``(fused pose (B, J, 3), fused local rotations (B, J, 4),
    vision pose (B, J, 3))``."""
    if mode == "fusion":
        r = model(batch["pose_vis"], batch["imu_rotations"], batch["imu_valid"], batch["rest_pose"])
        return r.pose, r.local_rotations, batch["pose_vis"]
    o = model(
        batch["images"], batch["projections"], batch["imu_rotations"], batch["imu_valid"],
        batch["rest_pose"],
    )
    return o.pose, o.local_rotations, o.pose_vis


def _error_sums(pred: torch.Tensor, gt: torch.Tensor) -> tuple[float, float]:
    d = (pred - gt).norm(dim=-1)
    ok = torch.isfinite(d)
    return float(d[ok].sum()), float(ok.sum())


@torch.no_grad()
def evaluate_model(
    model: nn.Module, dataset: Dataset, cfg, skeleton: Skeleton, info: D.DistInfo | None = None,
    batch_size: int | None = None,
) -> dict[str, float]:
    """MPJPE in mm on ``dataset``: ``mpjpe_adadeepfuse``, ``mpjpe_vision`` and, in fusion mode,
    ``mpjpe_kinefuse`` (threshold 0.25 rad); ``num_samples``."""
    info = info or D.DistInfo()
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    bs = batch_size or max(cfg.optim.batch_size, 64 if cfg.mode == "fusion" else 4)
    indices = list(range(info.rank, len(dataset), info.world_size))
    sums = {"adf": 0.0, "adf_n": 0.0, "vis": 0.0, "vis_n": 0.0, "kf": 0.0, "kf_n": 0.0, "samples": 0.0}
    for i in range(0, len(indices), bs):
        batch = {k: v.to(device) for k, v in dataset.__getitems__(indices[i:i + bs]).items()}
        pose, _, vis = forward_batch(model, batch, cfg.mode)
        for key, pred in (("adf", pose), ("vis", vis)):
            s, n = _error_sums(pred, batch["pose_gt"])
            sums[key] += s
            sums[key + "_n"] += n
        if cfg.mode == "fusion":
            kf = kine_fuse(
                batch["pose_vis"], batch["imu_rotations"], cfg.data.imu_set, batch["rest_pose"],
                skeleton, imu_valid=batch["imu_valid"],
            )
            s, n = _error_sums(kf.pose, batch["pose_gt"])
            sums["kf"] += s
            sums["kf_n"] += n
        sums["samples"] += float(pose.shape[0])
    sums = D.reduce_sums(sums, info)
    model.train(was_training)
    out = {
        "mpjpe_adadeepfuse": sums["adf"] / max(sums["adf_n"], 1),
        "mpjpe_vision": sums["vis"] / max(sums["vis_n"], 1),
        "num_samples": sums["samples"],
    }
    if cfg.mode == "fusion":
        out["mpjpe_kinefuse"] = sums["kf"] / max(sums["kf_n"], 1)
    return out
