"""FK and canonical IK as plain loops over the joints: the maths of :mod:`fusepose.kinematics`,
written to be read (and to test the fast kernels against), not to be fast.

Rotations are 3x3 matrices here; joints are visited one by one in topological order, the way
body-model libraries chain them. Joint ``j`` owns the bone ``pa(j) -> j`` with rest vector
``r_j = rest_j - rest_pa(j)`` (``docs/conventions.md``):

- FK: ``G_root = L_root``, ``p_root = T_1``; ``G_j = G_pa(j) L_j``, ``p_j = p_pa(j) + G_j r_j``.
- Canonical IK: ``G_j`` is the minimal rotation taking ``r_j`` onto the observed bone
  ``b_j = p_j - p_pa(j)`` (Rodrigues' formula about the axis ``r_j x b_j``), ``G_root = I``, and
  ``L_j = G_pa(j)^T G_j``.

Leading batch dims broadcast. The degenerate cases the fast kernels handle (a zero-length or an
antiparallel bone) are left out: here they give NaN or the identity.
"""

from __future__ import annotations

import roma
import torch

from fusepose.skeleton import Skeleton


def _bones(pose: torch.Tensor, skeleton: Skeleton) -> list[torch.Tensor]:
    """``[p_j - p_pa(j)]`` for every joint ``(..., 3)`` (the root's zero)."""
    return [
        pose[..., j, :] - pose[..., pa if pa >= 0 else j, :]
        for j, pa in enumerate(skeleton.parents)
    ]


def _stack(xs: list[torch.Tensor], dim: int) -> torch.Tensor:
    return torch.stack(torch.broadcast_tensors(*xs), dim=dim)


def forward_kinematics(
    local_rotations: torch.Tensor,
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    root_position: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """FK, one joint at a time: ``(..., J, 4)`` unit local rotations (xyzw), ``(..., J, 3)`` rest
    pose, ``(..., 3)`` root position (the rest pose's root when None) -> positions
    ``(..., J, 3)`` and global rotations as matrices ``(..., J, 3, 3)``."""
    R = roma.unitquat_to_rotmat(local_rotations)
    rest_bones = _bones(rest_pose, skeleton)
    if root_position is None:
        root_position = rest_pose[..., skeleton.root, :]
    G: list = [None] * skeleton.num_joints
    P: list = [None] * skeleton.num_joints
    for j in skeleton.topological_order:
        pa = skeleton.parents[j]
        if pa < 0:
            G[j], P[j] = R[..., j, :, :], root_position
        else:
            G[j] = G[pa] @ R[..., j, :, :]
            P[j] = P[pa] + (G[j] @ rest_bones[j][..., None])[..., 0]
    return _stack(P, -2), _stack(G, -3)


def forward_kinematics_rigid(
    local_rotations: torch.Tensor,
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    root_position: torch.Tensor,
) -> torch.Tensor:
    """FK as SMPL-family body models chain it: one 4x4 rigid transform per joint, one matrix
    product per joint. The transform of joint ``j`` is ``[L_j | L_j r_j]`` (it owns the bone
    ``pa(j) -> j``), so ``T_j = T_pa(j) [L_j | L_j r_j]`` holds ``G_j`` and ``p_j``.
    ``(B, J, 4)``, ``(J, 3)``, ``(B, 3)`` -> positions ``(B, J, 3)``."""
    B, J = local_rotations.shape[:2]
    R = roma.unitquat_to_rotmat(local_rotations)
    bones = torch.stack(_bones(rest_pose, skeleton), dim=-2)
    T = torch.zeros(B, J, 4, 4, dtype=R.dtype, device=R.device)
    T[..., :3, :3] = R
    T[..., :3, 3] = (R @ bones[..., None])[..., 0]
    T[:, skeleton.root, :3, 3] = root_position
    T[..., 3, 3] = 1.0
    chain: list = [None] * J
    for j in skeleton.topological_order:
        pa = skeleton.parents[j]
        chain[j] = T[:, j] if pa < 0 else chain[pa] @ T[:, j]
    return torch.stack(chain, 1)[..., :3, 3]


def inverse_kinematics(
    pose: torch.Tensor, rest_pose: torch.Tensor, skeleton: Skeleton
) -> tuple[torch.Tensor, torch.Tensor]:
    """Canonical IK, one bone at a time: ``(..., J, 3)`` observed joints and rest pose -> local
    and global rotations as matrices ``(..., J, 3, 3)`` (the root's the identity)."""
    bones, rest_bones = _bones(pose, skeleton), _bones(rest_pose, skeleton)
    eye = torch.eye(3, dtype=pose.dtype, device=pose.device)
    G: list = [None] * skeleton.num_joints
    L: list = [None] * skeleton.num_joints
    for j in skeleton.topological_order:
        pa = skeleton.parents[j]
        if pa < 0:
            G[j] = L[j] = eye
            continue
        r = rest_bones[j] / rest_bones[j].norm(dim=-1, keepdim=True)
        b = bones[j] / bones[j].norm(dim=-1, keepdim=True)
        r, b = torch.broadcast_tensors(r, b)
        axis = torch.linalg.cross(r, b, dim=-1)
        sin, cos = axis.norm(dim=-1), (r * b).sum(-1)
        k = axis / sin.clamp_min(1e-12)[..., None]
        zero = torch.zeros_like(k[..., 0])
        K = torch.stack(
            [
                torch.stack([zero, -k[..., 2], k[..., 1]], -1),
                torch.stack([k[..., 2], zero, -k[..., 0]], -1),
                torch.stack([-k[..., 1], k[..., 0], zero], -1),
            ],
            dim=-2,
        )
        G[j] = eye + sin[..., None, None] * K + (1 - cos)[..., None, None] * (K @ K)
        L[j] = G[pa].transpose(-1, -2) @ G[j]
    return _stack(L, -3), _stack(G, -3)
