"""The one KineFuse kernel, in each layout it runs on, against Alg. 1 written as per-frame,
per-joint loops over ``fusepose.kinematics.reference`` and scipy's ``Rotation``."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

import fusepose._tuning as tuning
from fusepose import Skeleton, kine_fuse
from fusepose.kinematics import reference
from helpers import assert_close, random_quats

JOINTS = ["rkne", "rank", "lkne", "lank", "lelb", "lwri", "relb", "rwri"]


def _alg1_loop(P_vis, imu, rest, s, joints, threshold):
    """Alg. 1 frame by frame: reference IK; each IMU bone more than ``threshold`` from the vision
    bone takes the IMU rotation; positions ``p_j = p_pa + G_j r_j`` joint by joint."""
    poses, Gs, angles = [], [], []
    for f in range(P_vis.shape[0]):
        _, G_vis = reference.inverse_kinematics(P_vis[f], rest, s)
        G = [Rotation.from_matrix(G_vis[j].numpy()) for j in range(s.num_joints)]
        frame_angles = []
        for k, j in enumerate(joints):
            pa = s.parents[j]
            R_imu = Rotation.from_quat(imu[f, k].numpy())
            b_imu = R_imu.apply((rest[j] - rest[pa]).numpy())
            b_vis = (P_vis[f, j] - P_vis[f, pa]).numpy()
            cos = b_imu @ b_vis / (np.linalg.norm(b_imu) * np.linalg.norm(b_vis))
            frame_angles.append(np.arccos(np.clip(cos, -1, 1)))
            if frame_angles[-1] > threshold:
                G[j] = R_imu
        p = [None] * s.num_joints
        for j in s.topological_order:
            pa = s.parents[j]
            p[j] = (
                P_vis[f, j].numpy() if pa < 0 else p[pa] + G[j].apply((rest[j] - rest[pa]).numpy())
            )
        poses.append(np.stack(p))
        Gs.append(np.stack([g.as_quat() for g in G]))
        angles.append(frame_angles)
    return torch.from_numpy(np.stack(poses)), torch.from_numpy(np.stack(Gs)), torch.tensor(angles)


@pytest.mark.parametrize("layout", ["batch-first", "batch-last"])
def test_kine_fuse_kernel_matches_alg1_loop_and_scipy(monkeypatch, layout):
    s = Skeleton.preset("totalcapture16")
    rest = s.rest_pose(s.default_bone_lengths(torch.float64))
    joints = s.indices(JOINTS)
    P, G = reference.forward_kinematics(random_quats((6, s.num_joints), 1), rest, s)
    g = torch.Generator().manual_seed(2)
    P_vis = P + 40 * torch.randn(P.shape, generator=g, dtype=P.dtype)
    imu = torch.from_numpy(
        Rotation.from_matrix(G[:, list(joints)].reshape(-1, 3, 3).numpy()).as_quat()
    )
    imu = imu.view(6, len(joints), 4)
    monkeypatch.setattr(tuning, "LARGE_MIN", 10**9 if layout == "batch-first" else 1)
    out = kine_fuse(P_vis, imu, JOINTS, rest, s, threshold=0.2)
    pose_ref, G_ref, angles_ref = _alg1_loop(P_vis, imu, rest, s, joints, 0.2)
    assert 0 < int(out.replaced.sum()) < out.replaced.numel()  # both branches are exercised
    assert_close(out.angles, angles_ref, 1e-9, "angles")
    assert torch.equal(out.replaced, angles_ref > 0.2)
    assert_close(out.pose, pose_ref, 1e-8, "fused pose")
    sign = torch.where((out.global_rotations * G_ref).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    assert_close(out.global_rotations * sign, G_ref, 1e-10, "fused G")
