"""Pose metrics named after the protocols (millimetres).

- :func:`mpjpe`: mean per-joint position error (absolute, the Total Capture protocol of the paper).
- :func:`mpjpe_root_relative`: after subtracting the root joint of each pose.
- :func:`pa_mpjpe`: after a per-frame similarity Procrustes alignment.
- :func:`per_joint_error`: ``(..., J)`` distances, to average as the caller needs.
- :func:`bone_length_std`: the bone-stretch measure: std over frames of each bone's length.

NaN joints (missing estimates) are left out of means: a missing joint is reported, not averaged
in as zero.
"""

from __future__ import annotations

import torch

from fusepose._checks import check_last_dims
from fusepose.skeleton import Skeleton


def per_joint_error(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Euclidean distance per joint: ``(..., J, 3), (..., J, 3) -> (..., J)``."""
    check_last_dims(pred, "pred", (None, 3))
    check_last_dims(target, "target", (pred.shape[-2], 3))
    return torch.linalg.vector_norm(pred - target, dim=-1)


def mpjpe(pred: torch.Tensor, target: torch.Tensor, joints=None) -> torch.Tensor:
    """Mean per-joint position error over every frame and joint (NaN joints skipped); scalar.

    Args:
        pred, target: ``(..., J, 3)`` mm.
        joints: optional joint indices to average over.
    """
    err = per_joint_error(pred, target)
    if joints is not None:
        err = err[..., list(joints)]
    return torch.nanmean(err)


def mpjpe_sum_count(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The sum of the finite per-joint errors and their count (scalars), for MPJPE summed over
    batches or ranks: ``mpjpe(pred, target) == sum / count``."""
    err = per_joint_error(pred, target)
    ok = torch.isfinite(err)
    return torch.where(ok, err, 0.0).sum(), ok.sum()


def mpjpe_root_relative(pred: torch.Tensor, target: torch.Tensor, root: int = 0) -> torch.Tensor:
    """MPJPE after moving both poses' ``root`` joint to the origin; scalar."""
    return mpjpe(pred - pred[..., root : root + 1, :], target - target[..., root : root + 1, :])


def pa_mpjpe(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """MPJPE after the best similarity transform (rotation, translation, scale) per pose; scalar.

    Poses with a NaN joint are skipped.
    """
    check_last_dims(pred, "pred", (None, 3))
    p, t = pred.reshape(-1, *pred.shape[-2:]), target.reshape(-1, *target.shape[-2:])
    ok = torch.isfinite(p).all(-1).all(-1) & torch.isfinite(t).all(-1).all(-1)
    p, t = p[ok], t[ok]
    mp, mt = p.mean(-2, keepdim=True), t.mean(-2, keepdim=True)
    p0, t0 = p - mp, t - mt
    U, S, Vh = torch.linalg.svd(p0.transpose(-1, -2) @ t0)
    d = torch.sign(torch.linalg.det(U @ Vh))
    D = torch.ones_like(S)
    D[..., -1] = d
    R = U @ torch.diag_embed(D) @ Vh
    scale = (S * D).sum(-1) / (p0 * p0).sum((-1, -2))
    aligned = scale[:, None, None] * p0 @ R + mt
    return per_joint_error(aligned, t).mean()


def bone_length_std(poses: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """Std over frames of each bone's length: ``(T, J, 3) -> (J,)`` mm (root 0)."""
    lengths = skeleton.bone_lengths(poses).reshape(-1, skeleton.num_joints)
    mean = torch.nanmean(lengths, dim=0)
    return torch.sqrt(torch.nanmean((lengths - mean) ** 2, dim=0))
