"""The end-to-end FusePose network (paper Fig. 3, AdaDeepFuse trained from images).

images ``(B, V, 3, H, W)`` -> :class:`~fusepose.models.backbone.PoseBackbone` (heatmaps and
confidences per view) -> soft-argmax -> crop pixels -> confidence-weighted algebraic
triangulation with the crop cameras -> ``P^vis`` -> IK layer -> AdaFuse (with the IMUs) -> FK
layer -> ``P^ADF``. Every step is differentiable, so the pose loss reaches the encoder through
triangulation and IK.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from fusepose._checks import check_last_dims
from fusepose.heatmaps import heatmap_to_image, soft_argmax
from fusepose.models.adafuse import AdaDeepFuse
from fusepose.models.backbone import PoseBackbone
from fusepose.skeleton import Skeleton
from fusepose.triangulation import triangulate


@dataclass
class NetworkOutput:
    """What :class:`FusePoseNet` returns.

    Attributes:
        pose: ``(B, J, 3)`` fused pose ``P^ADF`` (mm).
        pose_vis: ``(B, J, 3)`` triangulated vision pose ``P^vis`` (NaN where triangulation failed).
        joints2d: ``(B, V, J, 2)`` 2D joints in crop pixels.
        confidences: ``(B, V, J)`` per-view joint confidences (the triangulation weights).
        local_rotations: ``(B, J, 4)`` fused parameters ``Q^ADF`` (xyzw).
        global_rotations: ``(B, J, 4)`` fused rotations relative to rest.
        imu_weights: ``(B, K)`` the AdaFuse IMU gates.
        heatmaps: ``(B, V, J, h, w)`` the raw heatmaps.
    """

    pose: torch.Tensor
    pose_vis: torch.Tensor
    joints2d: torch.Tensor
    confidences: torch.Tensor
    local_rotations: torch.Tensor
    global_rotations: torch.Tensor
    imu_weights: torch.Tensor
    heatmaps: torch.Tensor


class FusePoseNet(nn.Module):
    """End-to-end network: multi-view crops + crop cameras + IMUs -> fused 3D pose.

    Args:
        skeleton: the kinematic tree (J joints).
        rest_pose: ``(J, 3)`` default rest pose (mm); a per-sample one may be given to forward.
        imu_joints: IMU set name or joints.
        depth: ResNet depth (18, 34, 50, 101, 152).
        deconv_layers, deconv_channels: heatmap head shape.
        pretrained: None, ``"imagenet"`` (local cache only) or a weights file.
        temperature: soft-argmax temperature.
        fuse_hidden, fuse_layers: AdaFuse MLP shape.
        amp: run the encoder under CUDA autocast (float16); geometry stays float32/64.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        rest_pose: torch.Tensor,
        imu_joints: str | Sequence[str | int] = "limbs8",
        depth: int = 50,
        deconv_layers: int = 3,
        deconv_channels: int = 256,
        pretrained: str | os.PathLike | None = None,
        temperature: float = 0.05,
        fuse_hidden: int = 256,
        fuse_layers: int = 2,
        amp: bool = False,
    ) -> None:
        super().__init__()
        self.skeleton, self.temperature, self.amp = skeleton, temperature, amp
        self.backbone = PoseBackbone(
            skeleton.num_joints, depth, deconv_layers, deconv_channels, pretrained
        )
        self.fusion = AdaDeepFuse(skeleton, rest_pose, imu_joints, fuse_hidden, fuse_layers)

    def forward(
        self,
        images: torch.Tensor,
        projections: torch.Tensor,
        imu_rotations: torch.Tensor,
        imu_valid: torch.Tensor | None = None,
        rest_pose: torch.Tensor | None = None,
    ) -> NetworkOutput:
        """Args:
            images: ``(B, V, 3, H, W)`` normalised crops.
            projections: ``(B, V, 3, 4)`` or ``(V, 3, 4)`` the crop cameras (crop pixels, mm).
            imu_rotations: ``(B, K, 4)`` IMU rotations relative to rest (xyzw), NaN = missing.
            imu_valid: optional ``(B, K)`` mask of readings present.
            rest_pose: optional ``(B, J, 3)`` per-sample rest poses.
        """
        if images.ndim != 5 or images.shape[2] != 3:
            raise ValueError(f"images must have shape (B, V, 3, H, W), got {tuple(images.shape)}")
        B, V, _, H, W = images.shape
        check_last_dims(projections, "projections", (V, 3, 4))
        with torch.autocast("cuda", enabled=self.amp and images.is_cuda):
            heatmaps, conf = self.backbone(images.flatten(0, 1))
        heatmaps = heatmaps.float().unflatten(0, (B, V))
        conf = conf.float().unflatten(0, (B, V))
        h, w = heatmaps.shape[-2:]
        coords = soft_argmax(heatmaps, self.temperature)
        joints2d = heatmap_to_image(coords, (w, h), (-0.5, -0.5, W - 0.5, H - 0.5))
        pose_vis = triangulate(joints2d, projections.to(joints2d.dtype), conf)
        fused = self.fusion(pose_vis, imu_rotations.to(pose_vis.dtype), imu_valid, rest_pose)
        return NetworkOutput(
            pose=fused.pose, pose_vis=pose_vis, joints2d=joints2d, confidences=conf,
            local_rotations=fused.local_rotations, global_rotations=fused.global_rotations,
            imu_weights=fused.weights, heatmaps=heatmaps,
        )
