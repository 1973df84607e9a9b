"""Ground truth, corrupted vision and perfect IMUs for the fusion tests."""

from __future__ import annotations

import torch

from fusepose import Skeleton, forward_kinematics
from fusepose.imu import resolve_imu_joints
from helpers import random_quats


def fusion_case(seed: int = 0, frames: int = 20, noise_mm: float = 80.0):
    """(skeleton, rest, gt pose, gt G, vision pose with IMU-chain joints corrupted, imu joints)."""
    s = Skeleton.preset("totalcapture16")
    rest = s.rest_pose(s.default_bone_lengths(torch.float64))
    L = random_quats((frames, 16), seed)
    root = torch.randn(
        frames, 3, generator=torch.Generator().manual_seed(seed), dtype=torch.float64
    )
    P, G = forward_kinematics(L, rest, s, root * 300, return_global=True)
    joints = resolve_imu_joints(s, "limbs8")
    g = torch.Generator().manual_seed(seed + 1)
    P_vis = P.clone()
    P_vis[:, list(joints)] += (
        torch.randn(frames, len(joints), 3, generator=g, dtype=torch.float64) * noise_mm
    )
    return s, rest, P, G, P_vis, joints
