"""The AdaDeepFuse training loss (paper Eq. 8): ``L = L_pose + alpha * L_params``.

- ``L_pose``: smooth L1 between the fused pose and the ground truth (mm).
- ``L_params``: smooth L1 between the fused local rotations ``Q^ADF`` and ``Q^GT = IK(P^GT)``,
  sign-invariant: for each quaternion the smaller of the distances to ``q`` and to ``-q``.
- ``alpha``: 0.01 in the paper.

Both terms ignore non-finite ground truth (a joint the capture lost) and average over the
remaining entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from fusepose._checks import check_last_dims
from fusepose.kinematics import inverse_kinematics
from fusepose.skeleton import Skeleton


@dataclass
class LossTerms:
    """The loss and its parts (each a scalar tensor)."""

    total: torch.Tensor
    pose: torch.Tensor
    params: torch.Tensor


def _masked_mean(x: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
    x = torch.where(ok, x, 0.0)
    return x.sum() / ok.sum().clamp_min(1)


def pose_loss(pred: torch.Tensor, target: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """Smooth L1 between poses ``(..., J, 3)``, averaged over the finite entries of ``target``."""
    check_last_dims(pred, "pred", (None, 3))
    check_last_dims(target, "target", (pred.shape[-2], 3))
    ok = torch.isfinite(target) & torch.isfinite(pred)
    safe = torch.where(ok, target, pred.detach())
    return _masked_mean(F.smooth_l1_loss(pred, safe, reduction="none", beta=beta), ok)


def quaternion_loss(pred: torch.Tensor, target: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """Sign-invariant smooth L1 between quaternions ``(..., 4)``: ``min(sl1(p, q), sl1(p, -q))``
    per quaternion (summed over its 4 components), averaged over the finite quaternions."""
    check_last_dims(pred, "pred", (4,))
    check_last_dims(target, "target", (4,))
    ok = torch.isfinite(target).all(-1) & torch.isfinite(pred).all(-1)
    safe = torch.where(ok[..., None], target, pred.detach())
    plus = F.smooth_l1_loss(pred, safe, reduction="none", beta=beta).sum(-1)
    minus = F.smooth_l1_loss(pred, -safe, reduction="none", beta=beta).sum(-1)
    return _masked_mean(torch.minimum(plus, minus), ok)


def adadeepfuse_loss(
    pose: torch.Tensor,
    local_rotations: torch.Tensor,
    pose_gt: torch.Tensor,
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    alpha: float = 0.01,
    params_gt: torch.Tensor | None = None,
    beta: float = 1.0,
) -> LossTerms:
    """Eq. 8.

    Args:
        pose: ``(..., J, 3)`` fused pose ``P^ADF`` (mm).
        local_rotations: ``(..., J, 4)`` fused parameters ``Q^ADF``.
        pose_gt: ``(..., J, 3)`` ground truth (mm).
        rest_pose: ``(..., J, 3)`` the rest pose used by the FK layer.
        skeleton: the kinematic tree.
        alpha: weight of the parameter term (paper: 0.01).
        params_gt: ``(..., J, 4)`` ground-truth parameters; ``IK(pose_gt)`` when None.
        beta: smooth-L1 transition point (same units as each term).
    """
    check_last_dims(local_rotations, "local_rotations", (skeleton.num_joints, 4))
    if params_gt is None:
        with torch.no_grad():
            params_gt = inverse_kinematics(pose_gt.to(pose.dtype), rest_pose.to(pose.dtype), skeleton)
    lp = pose_loss(pose, pose_gt.to(pose.dtype), beta)
    lq = quaternion_loss(local_rotations, params_gt.to(local_rotations.dtype), beta)
    return LossTerms(total=lp + alpha * lq, pose=lp, params=lq)
