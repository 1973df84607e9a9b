"""Built-in synthetic training data: FK poses with realistic vision and IMU errors, and crops.

Used by the ``synthetic`` data source (and the studio presets until the studio's renderer is
available). Everything is generated from a seed with a private ``torch.Generator``.

- Poses: per-sample subjects (bone lengths scaled 0.9-1.1 around the preset's), random local
  rotations (about 0.5 rad per joint, a full turn of heading at the root), FK.
- IMUs: the true ``G_j`` of the IMU bones times a per-sample noise rotation (``imu_noise_deg``),
  a reading dropped with probability ``imu_drop``.
- Vision: the true joints plus Gaussian noise (``vision_noise_mm``) and, with probability
  ``occlusion``, a large error (``occlusion_mm``) on each IMU bone's end joint (elbows, wrists, knees, ankles), as an occluded joint
  from a triangulation.
- Crops (end-to-end mode): V look-at pinhole cameras on a circle around the subject; each crop
  shows one coloured Gaussian blob per joint, rendered on the fly (deterministic).
"""

from __future__ import annotations

import math

import torch

from fusepose.imu import resolve_imu_joints
from fusepose.kinematics import forward_kinematics
from fusepose.rotations import quat_mul, rotvec_to_quat
from fusepose.skeleton import Skeleton

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def synthetic_poses(
    num: int, skeleton: Skeleton, generator: torch.Generator, amplitude: float = 0.5
) -> dict[str, torch.Tensor]:
    """Random FK poses: ``pose (N, J, 3)``, ``global_rotations (N, J, 4)``, ``rest_pose (N, J, 3)``."""
    J = skeleton.num_joints
    lengths = skeleton.default_bone_lengths()
    scale = 0.9 + 0.2 * torch.rand(num, 1, generator=generator)
    rest = skeleton.rest_pose(lengths * scale)
    rotvec = amplitude * torch.randn(num, J, 3, generator=generator)
    heading = 2 * math.pi * torch.rand(num, generator=generator)
    root = torch.zeros(num, 3)
    root[:, 2] = heading
    rotvec[:, skeleton.root] = root + 0.1 * torch.randn(num, 3, generator=generator)
    root_pos = torch.cat(
        [300 * torch.randn(num, 2, generator=generator), 950 + 30 * torch.randn(num, 1, generator=generator)],
        dim=-1,
    )
    pose, G = forward_kinematics(rotvec_to_quat(rotvec), rest, skeleton, root_pos, return_global=True)
    return {"pose_gt": pose, "global_rotations": G, "rest_pose": rest}


def corrupt(
    poses: dict[str, torch.Tensor],
    skeleton: Skeleton,
    generator: torch.Generator,
    imu_joints: str = "limbs8",
    vision_noise_mm: float = 8.0,
    occlusion: float = 0.2,
    occlusion_mm: float = 100.0,
    imu_noise_deg: float = 2.0,
    imu_drop: float = 0.02,
) -> dict[str, torch.Tensor]:
    """Vision pose and IMU readings from true poses: adds ``pose_vis (N, J, 3)``,
    ``imu_rotations (N, K, 4)`` and ``imu_valid (N, K)`` to a copy of ``poses``."""
    pose = poses["pose_gt"]
    N, J = pose.shape[:2]
    joints = torch.tensor(resolve_imu_joints(skeleton, imu_joints))
    vis = pose + vision_noise_mm * torch.randn(N, J, 3, generator=generator)
    hit = torch.zeros(N, J, dtype=torch.bool)
    hit[:, joints] = torch.rand(N, len(joints), generator=generator) < occlusion
    vis = vis + torch.where(hit[..., None], occlusion_mm * torch.randn(N, J, 3, generator=generator), 0.0)
    noise = rotvec_to_quat(math.radians(imu_noise_deg) * torch.randn(N, len(joints), 3, generator=generator))
    imu = quat_mul(poses["global_rotations"][:, joints], noise)
    valid = torch.rand(N, len(joints), generator=generator) >= imu_drop
    imu = torch.where(valid[..., None], imu, torch.nan)
    return {**poses, "pose_vis": vis, "imu_rotations": imu, "imu_valid": valid}


def look_at_projections(
    num_views: int, size: int, distance: float = 3500.0, height: float = 1000.0, fov_deg: float = 50.0
) -> torch.Tensor:
    """``(V, 3, 4)`` pinhole cameras on a circle looking at ``(0, 0, height)``, ``size``-pixel crops
    (evenly spread; two views 90 degrees apart, since opposite ones share their central ray).

    Camera frame: x right, y down, z forward; pixel centres at integers (image spans
    ``[-0.5, size - 0.5]``).
    """
    spacing = 2 * math.pi / num_views if num_views > 2 else math.pi / 2  # 2 views: not opposite
    angles = spacing * torch.arange(num_views, dtype=torch.float64) + 0.3
    centers = torch.stack(
        [distance * torch.cos(angles), distance * torch.sin(angles),
         torch.full_like(angles, height + 400.0)], dim=-1,
    )
    target = torch.tensor([0.0, 0.0, height], dtype=torch.float64)
    forward = target - centers
    forward = forward / forward.norm(dim=-1, keepdim=True)
    up = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand_as(forward)
    right = torch.linalg.cross(forward, up, dim=-1)
    right = right / right.norm(dim=-1, keepdim=True)
    down = torch.linalg.cross(forward, right, dim=-1)
    R = torch.stack([right, down, forward], dim=-2)
    t = -(R @ centers[..., None])
    f = 0.5 * size / math.tan(math.radians(fov_deg) / 2)
    c = (size - 1) / 2
    K = torch.tensor([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return (K @ torch.cat([R, t], dim=-1)).float()


def joint_colours(num_joints: int) -> torch.Tensor:
    """``(J, 3)`` distinct RGB colours in [0, 1] (hues around the circle, two brightness levels)."""
    hue = torch.arange(num_joints, dtype=torch.float32) / num_joints * 2 * math.pi
    phase = torch.tensor([0.0, 2 * math.pi / 3, 4 * math.pi / 3])
    rgb = 0.5 + 0.5 * torch.cos(hue[:, None] - phase)
    level = torch.where(torch.arange(num_joints) % 2 == 0, 1.0, 0.6)
    return rgb * level[:, None]


def render_blobs(
    pose: torch.Tensor, projections: torch.Tensor, size: int, sigma: float | None = None
) -> torch.Tensor:
    """Crops with one coloured Gaussian blob per joint, ImageNet-normalised.

    Args:
        pose: ``(B, J, 3)`` joints (mm).
        projections: ``(V, 3, 4)`` the crop cameras.
        size: crop side in pixels.
        sigma: blob radius in pixels (``size / 40``, at least 1, when None).

    Returns:
        ``(B, V, 3, size, size)`` float32 images.
    """
    sigma = sigma if sigma is not None else max(1.0, size / 40)
    X = torch.cat([pose, torch.ones_like(pose[..., :1])], dim=-1).float()
    x = torch.einsum("vij,bkj->bvki", projections.float(), X)
    uv = x[..., :2] / x[..., 2:].clamp_min(1e-6)
    grid = torch.arange(size, dtype=torch.float32)
    gx = torch.exp(-((grid - uv[..., 0:1]) ** 2) / (2 * sigma**2))  # (B, V, J, W)
    gy = torch.exp(-((grid - uv[..., 1:2]) ** 2) / (2 * sigma**2))  # (B, V, J, H)
    colours = joint_colours(pose.shape[-2])
    img = torch.einsum("bvjh,bvjw,jc->bvchw", gy, gx, colours).clamp(max=1.0) + 0.1
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return (img - mean) / std
