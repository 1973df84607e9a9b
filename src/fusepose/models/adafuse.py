"""AdaDeepFuse (paper III-C): an MLP fuses vision and IMU rotations, then the FK layer.

Design (a choice beyond the paper, which only says "an MLP on the concatenated quaternions"):
the module is *residual around its inputs* so that an untrained one already behaves like
KineFuse and training only has to learn corrections.

- Parameters fused: the bones' rotations relative to rest ``G_j`` (what an IMU measures, Eq. 5);
  the paper's local parameters ``Q = L_j = G_pa(j)^-1 G_j`` (Eq. 6) follow from them in one gather
  and are what the FK layer and the parameter loss see.
- Input of the MLP: the vision rotations ``G^vis`` of every joint (canonical, ``w >= 0``), the IMU
  rotations ``G^imu`` of the K IMU bones (sign-aligned with the vision ones, zero where missing)
  and the K-entry mask of readings present, plus what they imply and an MLP would otherwise have
  to learn: the relative rotations ``G^vis^-1 G^imu`` of the IMU bones (heading-invariant) and
  their angles: ``J*4 + K*10`` numbers.
- Output: K gate logits and ``J*4`` quaternion residuals. The IMU weight of bone k is a learnable
  soft version of KineFuse's screening plus the MLP's say,
  ``w = f_k + (1 - f_k) sigmoid((angle - theta_k) / s_k + gate_k)`` with ``angle`` the vision-IMU
  bone angle, ``theta_k`` (init 0.25 rad), ``s_k`` (init 0.03 rad) and the floor ``f_k`` (init 0.0025)
  learnable per bone. The base rotation of an IMU bone is ``nlerp(G^vis, G^imu, w)`` (vision
  alone where the reading is missing), of any other bone ``G^vis``; the fused rotation is
  ``normalize(base + residual)``. The last layer starts at zero, so an untrained module is a soft
  KineFuse (same switch at 0.25 rad, a 0.03 rad ramp); training moves the screening, mixes in
  the IMU below it (the floor) and learns the corrections.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from fusepose._checks import check_floating, check_last_dims
from fusepose.fusion.result import FusionResult
from fusepose.imu import resolve_imu_joints
from fusepose.kinematics import forward_kinematics, inverse_kinematics, local_from_global
from fusepose.rotations import (
    quat_apply,
    quat_canonical,
    quat_conj,
    quat_mul,
    vector_angle,
)
from fusepose.skeleton import Skeleton


def _nlerp(p: torch.Tensor, q: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Normalised lerp of unit quaternions ``(..., 4)`` by ``w (...)``, along the shorter arc."""
    q = torch.where((p * q).sum(-1, keepdim=True) < 0, -q, q)
    out = p + w[..., None] * (q - p)
    return out * torch.rsqrt((out * out).sum(-1, keepdim=True).clamp_min(1e-12))


class AdaFuse(nn.Module):
    """The AdaFuse MLP: vision and IMU rotations -> fused unit rotations (see the module docstring).

    Args:
        num_joints: J.
        imu_joints: the K joint indices owning IMU bones.
        hidden: width of the hidden layers.
        layers: number of hidden layers (>= 1).
        threshold: initial screening angle of the IMU gate (radians, KineFuse's 0.25).
        width: initial width of the gate's logistic ramp (radians).
        dropout: dropout after each hidden layer.

    ``forward(G_vis (..., J, 4), G_imu (..., K, 4), imu_valid (..., K) bool, angles (..., K)) ->
    (G_fused (..., J, 4), imu_weights (..., K))``, ``angles`` the vision-IMU bone angles in
    radians (KineFuse's screening quantity); missing readings may hold anything (NaN too).
    """

    def __init__(
        self,
        num_joints: int,
        imu_joints: Sequence[int],
        hidden: int = 256,
        layers: int = 2,
        threshold: float = 0.25,
        width: float = 0.03,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if layers < 1:
            raise ValueError(f"layers must be >= 1, got {layers}")
        self.num_joints, self.imu_joints = num_joints, tuple(int(j) for j in imu_joints)
        K = len(self.imu_joints)
        self.register_buffer("imu_index", torch.tensor(self.imu_joints, dtype=torch.long))
        blocks: list[nn.Module] = []
        size = num_joints * 4 + K * 9
        for _ in range(layers):
            blocks += [nn.Linear(size, hidden), nn.LayerNorm(hidden), nn.GELU()]
            if dropout > 0:
                blocks.append(nn.Dropout(dropout))
            size = hidden
        self.body = nn.Sequential(*blocks)
        self.head = nn.Linear(hidden, K + num_joints * 4)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        self.threshold = nn.Parameter(torch.full((K,), float(threshold)))
        self.log_width = nn.Parameter(torch.full((K,), math.log(width)))
        self.floor_logit = nn.Parameter(torch.full((K,), -6.0))  # floor sigmoid(-6) = 0.0025

    def forward(
        self, G_vis: torch.Tensor, G_imu: torch.Tensor, imu_valid: torch.Tensor,
        angles: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        J, K = self.num_joints, len(self.imu_joints)
        check_last_dims(G_vis, "G_vis", (J, 4))
        check_last_dims(G_imu, "G_imu", (K, 4))
        batch = torch.broadcast_shapes(G_vis.shape[:-2], G_imu.shape[:-2], imu_valid.shape[:-1])
        G_vis, G_imu = G_vis.expand(*batch, J, 4), G_imu.expand(*batch, K, 4)
        valid = imu_valid.expand(*batch, K) & torch.isfinite(G_imu).all(-1)
        angle = torch.where(valid & torch.isfinite(angles), angles, 0.0).expand(*batch, K)
        G_vis_k = G_vis.index_select(-2, self.imu_index)
        G_imu = torch.where(valid[..., None], G_imu, G_vis_k)
        G_imu = torch.where((G_imu * G_vis_k).sum(-1, keepdim=True) < 0, -G_imu, G_imu)
        rel = quat_canonical(quat_mul(quat_conj(G_vis_k), G_imu))  # identity where missing
        features = torch.cat(
            [
                quat_canonical(G_vis).flatten(-2),
                torch.where(valid[..., None], G_imu, 0.0).flatten(-2),
                valid.to(G_vis.dtype),
                10.0 * rel[..., :3].flatten(-2),  # small angles: scaled to order 1
                10.0 * angle,
            ],
            dim=-1,
        )
        out = self.head(self.body(features.to(self.head.weight.dtype))).to(G_vis.dtype)
        gate, residual = out[..., :K], out[..., K:].unflatten(-1, (J, 4))
        floor = torch.sigmoid(self.floor_logit.to(gate))
        ramp = torch.sigmoid((angle - self.threshold.to(gate)) / self.log_width.to(gate).exp() + gate)
        weights = torch.where(valid, floor + (1 - floor) * ramp, 0.0)
        base = G_vis.index_copy(-2, self.imu_index, _nlerp(G_vis_k, G_imu, weights))
        fused = base + residual
        fused = fused * torch.rsqrt((fused * fused).sum(-1, keepdim=True).clamp_min(1e-12))
        return fused, weights


def global_to_local(G: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """``L_j = G_pa(j)^-1 G_j``, the root's entry its global rotation: ``(..., J, 4) -> (..., J, 4)``."""
    tree = skeleton.level_index(G.device)
    L = local_from_global(G, skeleton)
    return L.index_copy(-2, tree.root_index, G[..., tree.root_index, :])


class AdaDeepFuse(nn.Module):
    """Fusion-only AdaDeepFuse: vision pose + IMU rotations -> fused pose (IK, AdaFuse, FK).

    Usable on top of any 3D pose estimator. Holds the skeleton, the default rest pose and the IMU
    set; a per-sample rest pose can be given at call time.

    ``forward(pose_vis (..., J, 3), imu_rotations (..., K, 4), imu_valid (..., K) | None,
    rest_pose (..., J, 3) | None) -> FusionResult`` with ``pose``, ``local_rotations`` (the
    fused parameters ``Q^ADF``), ``global_rotations``, ``weights`` (the IMU gates) and ``angles``
    (vision-IMU bone angles, for diagnostics).
    """

    def __init__(
        self,
        skeleton: Skeleton,
        rest_pose: torch.Tensor,
        imu_joints: str | Sequence[str | int] = "limbs8",
        hidden: int = 256,
        layers: int = 2,
        threshold: float = 0.25,
        width: float = 0.03,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        check_last_dims(rest_pose, "rest_pose", (skeleton.num_joints, 3))
        self.skeleton = skeleton
        self.imu_joints = resolve_imu_joints(skeleton, imu_joints)
        self.register_buffer("rest_pose", rest_pose.detach().clone().float())
        self.adafuse = AdaFuse(
            skeleton.num_joints, self.imu_joints, hidden, layers, threshold, width, dropout
        )

    def forward(
        self,
        pose_vis: torch.Tensor,
        imu_rotations: torch.Tensor,
        imu_valid: torch.Tensor | None = None,
        rest_pose: torch.Tensor | None = None,
    ) -> FusionResult:
        check_last_dims(pose_vis, "pose_vis", (self.skeleton.num_joints, 3))
        check_floating(pose_vis, "pose_vis")
        K = len(self.imu_joints)
        check_last_dims(imu_rotations, "imu_rotations", (K, 4))
        rest = (self.rest_pose if rest_pose is None else rest_pose).to(pose_vis.dtype)
        q_imu = imu_rotations.to(pose_vis.dtype)
        valid = torch.isfinite(q_imu).all(-1)
        if imu_valid is not None:
            if imu_valid.shape[-1] != K:
                raise ValueError(f"imu_valid must have shape (..., {K}), got {tuple(imu_valid.shape)}")
            valid = valid & imu_valid.to(torch.bool)
        norm = torch.linalg.vector_norm(q_imu, dim=-1, keepdim=True)
        q_imu = torch.where(valid[..., None], q_imu / norm.clamp_min(1e-12), 0.0)
        _, G_vis = inverse_kinematics(pose_vis, rest, self.skeleton, return_global=True)
        G_vis = torch.where(torch.isfinite(G_vis), G_vis, G_vis.new_tensor([0.0, 0.0, 0.0, 1.0]))
        index = self.adafuse.imu_index
        rest_bones = self.skeleton.bone_vectors(rest)[..., index, :]
        b_vis = self.skeleton.bone_vectors(pose_vis)[..., index, :]
        angles = vector_angle(quat_apply(q_imu, rest_bones.expand_as(q_imu[..., :3])), b_vis)
        angles = torch.where(valid, angles, torch.nan)
        G, weights = self.adafuse(G_vis, q_imu, valid, angles)
        L = global_to_local(G, self.skeleton)
        pose = forward_kinematics(L, rest, self.skeleton, pose_vis[..., self.skeleton.root, :])
        return FusionResult(
            pose=pose, replaced=weights > 0.5, angles=angles, weights=weights,
            imu_joints=self.imu_joints, local_rotations=L, global_rotations=G,
        )
