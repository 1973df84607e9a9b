"""Random single-frame poses with simulated vision and IMU errors: the fast data source.

The engine's ``synthetic`` source (``data.source=synthetic``) trains and tests on these: it needs
no studio build, so smoke trainings and unit tests start at once. Sequences with real temporal
structure, a camera rig and its detection model are the studio's
(:mod:`fusepose.data.synthetic.studio`); end-to-end crops of both sources come from the studio
renderer (:func:`fusepose.data.synthetic.render.render_crops`). Everything is drawn from a seed
with a private ``torch.Generator``.

- Poses: per-sample subjects (bone lengths scaled 0.9-1.1 around the preset's), random local
  rotations (about 0.5 rad per joint, a full turn of heading at the root), FK.
- IMUs: the true ``G_j`` of the IMU bones times a per-sample noise rotation (``imu_noise_deg``),
  a reading dropped with probability ``imu_drop``.
- Vision: the true joints plus Gaussian noise (``vision_noise_mm``) and, with probability
  ``occlusion``, a large error (``occlusion_mm``) on each IMU bone's end joint (elbows, wrists,
  knees, ankles), as an occluded joint from a triangulation.
"""

from __future__ import annotations

import math

import torch

from fusepose.imu import resolve_imu_joints
from fusepose.kinematics import forward_kinematics
from fusepose.rotations import quat_mul, rotvec_to_quat
from fusepose.skeleton import Skeleton


def synthetic_poses(
    num: int, skeleton: Skeleton, generator: torch.Generator, amplitude: float = 0.5
) -> dict[str, torch.Tensor]:
    """Random FK poses: ``pose (N, J, 3)``, ``global_rotations (N, J, 4)``,
    ``rest_pose (N, J, 3)``."""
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
        [
            300 * torch.randn(num, 2, generator=generator),
            950 + 30 * torch.randn(num, 1, generator=generator),
        ],
        dim=-1,
    )
    pose, G = forward_kinematics(
        rotvec_to_quat(rotvec), rest, skeleton, root_pos, return_global=True
    )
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
    vis = vis + torch.where(
        hit[..., None], occlusion_mm * torch.randn(N, J, 3, generator=generator), 0.0
    )
    noise = rotvec_to_quat(
        math.radians(imu_noise_deg) * torch.randn(N, len(joints), 3, generator=generator)
    )
    imu = quat_mul(poses["global_rotations"][:, joints], noise)
    valid = torch.rand(N, len(joints), generator=generator) >= imu_drop
    imu = torch.where(valid[..., None], imu, torch.nan)
    return {**poses, "pose_vis": vis, "imu_rotations": imu, "imu_valid": valid}
