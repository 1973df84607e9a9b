"""NaiveFuse (paper Eq. 7): replace vision bone vectors by IMU bone vectors in hard cases."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from fusepose.fusion.result import (
    FusionResult,
    check_threshold,
    joint_index,
    prepare_inputs,
    screening_weights,
)
from fusepose.kinematics import rest_bones
from fusepose.rotations import quat_apply, vector_angle
from fusepose.skeleton import Skeleton


def naive_fuse(
    pose_vis: torch.Tensor,
    imu_rotations: torch.Tensor,
    imu_joints: str | Sequence[str | int],
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    threshold: float = 0.25,
    imu_valid: torch.Tensor | None = None,
    soft: float | None = None,
) -> FusionResult:
    """NaiveFuse: for each IMU bone whose angle to the vision bone exceeds ``threshold``, the bone
    vector becomes the IMU's ``G_j^imu r_j`` and every joint below it moves with it.

    Args:
        pose_vis: ``(..., J, 3)`` vision pose (e.g. AlgTri), mm.
        imu_rotations: ``(..., K, 4)`` the IMU bones' rotations relative to rest ``G_j^imu``.
        imu_joints: the K joints owning the IMU bones (an IMU set name, names or indices).
        rest_pose: ``(..., J, 3)`` the subject's rest pose (its bone lengths are used).
        skeleton: the kinematic tree.
        threshold: screening angle in radians (paper: 0.25); a negative or NaN one is a
            ``ValueError``.
        imu_valid: optional ``(..., K)`` bool mask of readings present; readings with a NaN or
            infinite component count as missing too. A missing reading leaves that bone to vision.
        soft: None for the paper's hard switch; a width in radians for a soft blend of the bone
            vectors with weight ``sigmoid((angle - threshold) / soft)``.

    Returns:
        :class:`FusionResult`; joints outside the chains of replaced bones are bit-identical to
        ``pose_vis``.
    """
    dtype = pose_vis.dtype
    pose_vis, q, joints, rest_pose, threshold = prepare_inputs(
        pose_vis, imu_rotations, imu_joints, rest_pose, skeleton, imu_valid, threshold
    )
    index = joint_index(joints, pose_vis.device)
    parents_k = joint_index(tuple(skeleton.parents[j] for j in joints), pose_vis.device)
    b_vis = pose_vis.index_select(-2, index) - pose_vis.index_select(-2, parents_k)
    rest_k = rest_bones(rest_pose, skeleton).index_select(-2, index)
    b_imu = quat_apply(q, rest_k.expand(*q.shape[:-1], 3))  # G_j^imu r_j
    angles = vector_angle(b_imu, b_vis)
    weights = screening_weights(angles, threshold, soft)
    w = weights[..., None]
    delta = torch.where(w > 0, w * (b_imu - b_vis), torch.zeros_like(b_vis))
    batch = torch.broadcast_shapes(pose_vis.shape[:-2], delta.shape[:-2])
    deltas = pose_vis.new_zeros(*batch, skeleton.num_joints, 3).index_copy(
        -2, index, delta.expand(*batch, len(joints), 3)
    )
    shift = skeleton.chain_sum(deltas)
    pose = torch.where(shift != 0, pose_vis + shift, pose_vis)
    if dtype != pose.dtype:  # half inputs, computed in float32
        pose, angles, weights = pose.to(dtype), angles.to(dtype), weights.to(dtype)
    return FusionResult(
        pose=pose, replaced=weights > 0.5, angles=angles, weights=weights, imu_joints=joints
    )


class NaiveFuse(nn.Module):
    """:func:`naive_fuse` as a module holding the skeleton, rest pose and IMU set.

    ``forward(pose_vis (..., J, 3), imu_rotations (..., K, 4), imu_valid=None) -> FusionResult``.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        rest_pose: torch.Tensor,
        imu_joints: str | Sequence[str | int] = "limbs8",
        threshold: float = 0.25,
        soft: float | None = None,
    ) -> None:
        super().__init__()
        self.skeleton = skeleton
        self.imu_joints = (
            skeleton.indices(imu_joints) if not isinstance(imu_joints, str) else imu_joints
        )
        self.threshold, self.soft = check_threshold(threshold), soft
        self.register_buffer("rest_pose", rest_pose.detach().clone())

    def forward(self, pose_vis, imu_rotations, imu_valid=None) -> FusionResult:
        return naive_fuse(
            pose_vis,
            imu_rotations,
            self.imu_joints,
            self.rest_pose,
            self.skeleton,
            self.threshold,
            imu_valid,
            self.soft,
        )
