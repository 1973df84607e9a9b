"""The result object of the fusions, and the argument checks they share."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from fusepose._checks import check_floating, check_last_dims
from fusepose.imu import normalize_readings, readings_mask_to_nan, resolve_imu_joints
from fusepose.kinematics import working_dtype
from fusepose.skeleton import Skeleton


@dataclass
class FusionResult:
    """What a fusion returns.

    Attributes:
        pose: ``(..., J, 3)`` the fused pose in mm.
        replaced: ``(..., K)`` bool, the IMU bones whose vision estimate was replaced (hard switch)
            or blended with a weight > 0.5 (soft blend).
        angles: ``(..., K)`` radians between the IMU bone and the vision bone (NaN where either is
            missing).
        weights: ``(..., K)`` the IMU's weight per bone in [0, 1] (0 or 1 for the hard switch).
        local_rotations: ``(..., J, 4)`` fused local rotations (KineFuse only, else None).
        global_rotations: ``(..., J, 4)`` fused global rotations (KineFuse only, else None).
        imu_joints: the K joint indices owning the IMU bones.
    """

    pose: torch.Tensor
    replaced: torch.Tensor
    angles: torch.Tensor
    weights: torch.Tensor
    imu_joints: tuple[int, ...]
    local_rotations: torch.Tensor | None = None
    global_rotations: torch.Tensor | None = None


_JOINT_INDEX: dict[tuple[tuple[int, ...], torch.device], torch.Tensor] = {}


def joint_index(joints: tuple[int, ...], device: torch.device) -> torch.Tensor:
    """The joint indices as a long tensor on ``device`` (made once per joint set and device)."""
    key = (joints, device)
    if key not in _JOINT_INDEX:
        _JOINT_INDEX[key] = torch.tensor(joints, dtype=torch.long, device=device)
    return _JOINT_INDEX[key]


def prepare_inputs(
    pose_vis: torch.Tensor,
    imu_rotations: torch.Tensor,
    imu_joints: str | Sequence[str | int],
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    imu_valid: torch.Tensor | None,
    threshold: float,
) -> tuple[torch.Tensor, torch.Tensor, tuple[int, ...], torch.Tensor, float]:
    """Check the shared arguments; returns (the vision pose, the normalised IMU rotations, NaN
    where missing or not finite, the joint indices, the rest pose, the threshold as a float),
    the tensors in the dtype the fusions compute in (float32 for float16 / bfloat16 vision
    poses, else the vision pose's)."""
    check_last_dims(pose_vis, "pose_vis", (skeleton.num_joints, 3))
    check_floating(pose_vis, "pose_vis")
    check_last_dims(rest_pose, "rest_pose", (skeleton.num_joints, 3))
    joints = resolve_imu_joints(skeleton, imu_joints)
    check_last_dims(imu_rotations, "imu_rotations", (len(joints), 4))
    threshold = check_threshold(threshold)
    dtype = working_dtype(pose_vis.dtype)
    q = readings_mask_to_nan(imu_rotations.to(dtype), imu_valid)
    if q.requires_grad:  # a reading with a non-finite component: NaN, so a zero gradient
        q = torch.where(all_finite(q, -1)[..., None], q, torch.nan)
    q = normalize_readings(q, "imu_rotations")
    pose_vis = pose_vis if pose_vis.dtype == dtype else pose_vis.to(dtype)
    return pose_vis, q, joints, rest_pose.to(dtype), threshold


def all_finite(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Whether every component along ``dim`` is finite (a bool tensor without ``dim``): ``0 x``
    is NaN exactly for NaN and infinite ``x``, and one sum covers the components."""
    return (x.sum(dim) * 0) == 0


def check_threshold(threshold: float) -> float:
    """The screening angle as a float; a ``ValueError`` unless it is a number >= 0 (radians)."""
    value = float(threshold)
    if not value >= 0:  # NaN too
        raise ValueError(f"threshold must be an angle >= 0 in radians, got {threshold!r}")
    return value


def screening_weights(angles: torch.Tensor, threshold: float, soft: float | None) -> torch.Tensor:
    """The IMU's weight from the angle between IMU and vision bones (Eq. 7 screening).

    Hard switch (``soft=None``): 1 where ``angle > threshold``. Soft blend: a logistic ramp
    ``sigmoid((angle - threshold) / soft)`` that grows with the angle. Missing (NaN) angles give 0.
    """
    if soft is None:
        return (angles > threshold).to(angles.dtype)  # NaN > t is False: weight 0
    ok = torch.isfinite(angles)  # NaN kept out of the sigmoid: no NaN gradient either
    w = torch.sigmoid((torch.where(ok, angles, torch.zeros_like(angles)) - threshold) / soft)
    return torch.where(ok, w, torch.zeros_like(w))
