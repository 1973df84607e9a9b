"""Joint rotations of a capture: local rotations ``L_j`` and their Euler angles.

Rotations are those of the kinematic model (docs/conventions.md): ``G_j`` the rotation of bone
``pa(j) -> j`` relative to the rest T-pose, ``L_j = G_pa(j)^-1 G_j``; the rest pose stands in the
world facing ``+y`` with ``+x`` its right and ``+z`` up, so the axes of ``L_j`` are those body
axes carried along by the parent bone. :func:`joint_angles` decomposes ``L_j`` into intrinsic
``X, Y, Z`` Euler angles (radians): for a vertical bone in the rest pose (legs, spine) ``X`` is
flexion/extension, ``Y`` ab/adduction and ``Z`` axial rotation; for the horizontal arm bones
``X`` is the axial one.

Rotations from positions (:func:`rotations_from_poses`) are canonical IK, twist-free
(docs/conventions.md); the IMU twist of a KineFuse bone is not in the positions.
"""

from __future__ import annotations

from collections.abc import Sequence

import roma
import torch

from fusepose.kinematics import inverse_kinematics
from fusepose.skeleton import Skeleton

#: The Euler decomposition of :func:`joint_angles`: intrinsic, about x, then y, then z.
EULER_ORDER = "XYZ"


def rotations_from_poses(
    poses: torch.Tensor, rest_pose: torch.Tensor, skeleton: Skeleton
) -> tuple[torch.Tensor, torch.Tensor]:
    """``poses (T, J, 3)`` mm -> local ``L (T, J, 4)`` and global ``G (T, J, 4)`` (xyzw).

    A missing joint (NaN) makes NaN only the rotations it determines.
    """
    L, G = inverse_kinematics(poses, rest_pose.to(poses), skeleton, return_global=True)
    return L, G


def joint_angles(local_rotations: torch.Tensor) -> torch.Tensor:
    """``(..., J, 4)`` local rotations -> ``(..., J, 3)`` intrinsic XYZ Euler angles, radians.

    NaN rotations give NaN angles.
    """
    q = local_rotations
    ok = torch.isfinite(q).all(-1)
    safe = torch.where(ok[..., None], q, torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=q.dtype))
    safe = safe / safe.norm(dim=-1, keepdim=True)
    angles = roma.unitquat_to_euler(EULER_ORDER, safe.reshape(-1, 4)).reshape(*q.shape[:-1], 3)
    return torch.where(ok[..., None], angles, torch.nan)


def angle_columns(skeleton: Skeleton, joints: Sequence[int] | None = None) -> list[str]:
    """Column names ``<joint>_x, <joint>_y, <joint>_z`` of the non-root joints (or ``joints``)."""
    joints = _bones(skeleton) if joints is None else list(joints)
    return [f"{skeleton.names[j]}_{a}" for j in joints for a in "xyz"]


def _bones(skeleton: Skeleton) -> list[int]:
    return [j for j in range(skeleton.num_joints) if skeleton.parents[j] >= 0]


def angle_table(
    poses: torch.Tensor, rest_pose: torch.Tensor, skeleton: Skeleton
) -> dict[str, torch.Tensor]:
    """The arrays a capture exports: ``local_rotations``, ``global_rotations`` ``(T, J, 4)`` and
    ``joint_angles`` ``(T, J, 3)`` rad (root row zero: its rotation is the identity)."""
    L, G = rotations_from_poses(poses, rest_pose, skeleton)
    return {"local_rotations": L, "global_rotations": G, "joint_angles": joint_angles(L)}


def mot_columns(
    poses: torch.Tensor, rest_pose: torch.Tensor, skeleton: Skeleton
) -> tuple[list[str], torch.Tensor]:
    """The OpenSim ``.mot`` columns of a capture: root translation (m, world axes) then each
    bone's XYZ angles in degrees -> ``(names, (T, C) values)``."""
    angles = angle_table(poses, rest_pose, skeleton)["joint_angles"]
    bones = _bones(skeleton)
    root = poses[:, skeleton.root] / 1000.0
    values = torch.cat([root, torch.rad2deg(angles[:, bones]).reshape(len(poses), -1)], dim=-1)
    names = [f"{skeleton.names[skeleton.root]}_t{a}" for a in "xyz"] + angle_columns(skeleton)
    return names, values
