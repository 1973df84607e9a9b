import math

import pytest
import torch

from fusepose import (
    KineFuse,
    NaiveFuse,
    forward_kinematics,
    inverse_kinematics,
    kine_fuse,
    naive_fuse,
)
from fusepose.rotations import quat_geodesic, quat_mul, rotvec_to_quat
from fusion_test_data import fusion_case
from helpers import assert_close


def test_kinefuse_with_perfect_imus_recovers_ground_truth():
    s, rest, P, G, P_vis, joints = fusion_case()
    out = kine_fuse(P_vis, G[:, list(joints)], "limbs8", rest, s, threshold=0.0)
    assert_close(out.pose, P, 1e-6, "KineFuse vs GT")
    assert out.replaced.all()
    # The fused rotations carry the IMU's twist: equal to the ground truth's, twist included.
    assert quat_geodesic(out.global_rotations[:, list(joints)], G[:, list(joints)]).max() < 1e-9
    # ... which canonical IK of the ground truth alone cannot see.
    _, G_ik = inverse_kinematics(P, rest, s, return_global=True)
    assert quat_geodesic(G_ik[:, list(joints)], G[:, list(joints)]).max() > 0.1


def test_kinefuse_threshold_pi_is_fk_of_ik_of_vision():
    s, rest, P, G, P_vis, joints = fusion_case()
    out = kine_fuse(P_vis, G[:, list(joints)], joints, rest, s, threshold=math.pi)
    expected = forward_kinematics(inverse_kinematics(P_vis, rest, s), rest, s, P_vis[:, 0])
    assert_close(out.pose, expected, 1e-9, "threshold pi")
    assert not out.replaced.any()


def test_naivefuse_moves_only_imu_chains_and_kinefuse_keeps_rest_lengths():
    s, rest, P, G, P_vis, joints = fusion_case()
    P_vis = P_vis + torch.randn_like(P_vis) * 10  # every joint noisy, bones stretched
    naive = naive_fuse(P_vis, G[:, list(joints)], "limbs8", rest, s, threshold=0.25)
    chains = {k for j in joints for k in (j, *s.descendants(j))}
    others = [k for k in range(16) if k not in chains]
    assert torch.equal(naive.pose[:, others], P_vis[:, others])  # bit-identical
    assert naive.replaced.any() and not naive.replaced.all()
    kine = kine_fuse(P_vis, G[:, list(joints)], "limbs8", rest, s, threshold=0.25)
    assert_close(s.bone_lengths(kine.pose), s.bone_lengths(rest).expand(20, -1), 1e-9, "lengths")
    err = lambda x: (x - P).norm(dim=-1).mean()  # noqa: E731
    assert err(kine.pose) < err(naive.pose) < err(P_vis)
    assert torch.equal(kine.replaced, naive.replaced)


def test_naivefuse_with_perfect_imus_and_threshold_zero_recovers_bones():
    s, rest, P, G, P_vis, joints = fusion_case()
    out = naive_fuse(P_vis, G[:, list(joints)], "limbs8", rest, s, threshold=0.0)
    assert_close(out.pose, P, 1e-6, "NaiveFuse vs GT")


def _bent_twisted_leg():
    """GT with a twisted right thigh and a bent knee; vision sees the thigh untwisted."""
    s, rest, *_ = fusion_case(frames=1)
    L = torch.zeros(4, 16, 4, dtype=torch.float64)
    L[..., 3] = 1.0
    knee, ankle = s.index("rkne"), s.index("rank")
    swing = rotvec_to_quat(torch.tensor([0.6, 0.0, 0.0], dtype=torch.float64))  # hip flexion
    twists = torch.tensor([0.3, 0.6, 0.9, 1.2], dtype=torch.float64)
    twist = rotvec_to_quat(twists[:, None] * torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64))
    L[:, knee] = quat_mul(swing.expand(4, 4), twist)  # the thigh turns about itself
    L[:, ankle] = rotvec_to_quat(torch.tensor([-1.2, 0.0, 0.0], dtype=torch.float64))  # knee bent
    P, G = forward_kinematics(L, rest, s, return_global=True)
    L_vis = L.clone()
    L_vis[:, knee] = swing
    P_vis = forward_kinematics(L_vis, rest, s)  # same knee, ankle where an untwisted thigh puts it
    return s, rest, P, G, P_vis, knee, ankle


def test_keep_local_carries_the_ankle_through_the_thigh_twist():
    s, rest, P, G, P_vis, knee, ankle = _bent_twisted_leg()
    assert (P_vis[:, ankle] - P[:, ankle]).norm(dim=-1).min() > 50  # vision misses the ankle
    plain = kine_fuse(P_vis, G[:, [knee]], ["rkne"], rest, s, imu_twist=True)
    assert_close(plain.pose[:, ankle], P_vis[:, ankle], 1e-6, "paper: the ankle stays at vision")
    assert quat_geodesic(plain.global_rotations[:, knee], G[:, knee]).max() < 1e-9  # twist from IMU
    carried = kine_fuse(P_vis, G[:, [knee]], ["rkne"], rest, s, imu_twist=True, keep_local=["rank"])
    assert_close(carried.pose, P, 1e-6, "ankle follows the twisted thigh")


def test_missing_readings_fall_back_to_vision_without_leaking_nan():
    s, rest, P, G, P_vis, joints = fusion_case()
    G_imu = G[:, list(joints)].clone()
    G_imu[3, 2] = torch.nan  # dropped packet: left knee IMU, frame 3
    valid = torch.ones(20, 8, dtype=torch.bool)
    valid[5, 0] = False
    ref = kine_fuse(P_vis, G[:, list(joints)], "limbs8", rest, s, threshold=0.0)
    for fuse in (kine_fuse, naive_fuse):
        out = fuse(P_vis, G_imu, "limbs8", rest, s, threshold=0.0, imu_valid=valid)
        assert torch.isfinite(out.pose).all()
        assert (
            not out.replaced[3, 2] and not out.replaced[5, 0] and out.replaced.sum() == 20 * 8 - 2
        )
    out = kine_fuse(P_vis, G_imu, "limbs8", rest, s, threshold=0.0, imu_valid=valid)
    other_frames = [f for f in range(20) if f not in (3, 5)]
    assert_close(out.pose[other_frames], ref.pose[other_frames], 1e-9, "other frames untouched")


def test_missing_vision_bone_is_filled_by_the_imu():
    s, rest, P, G, P_vis, joints = fusion_case()
    P_vis = P_vis.clone()
    P_vis[0, s.index("lelb")] = torch.nan
    out = kine_fuse(P_vis, G[:, list(joints)], "limbs8", rest, s, threshold=0.0)
    assert_close(out.pose[0], P[0], 1e-6, "IMU bridges the missing elbow")


def test_soft_blend_grows_with_the_angle_and_is_differentiable():
    s, rest, P, G, P_vis, joints = fusion_case()
    pose = P_vis.clone().requires_grad_(True)
    imu = G[:, list(joints)].clone().requires_grad_(True)
    out = kine_fuse(pose, imu, "limbs8", rest, s, soft=0.05)
    a, w = out.angles.flatten().detach(), out.weights.flatten().detach()
    order = torch.argsort(a)
    assert (torch.diff(w[order]) >= 0).all() and (w > 0).all() and (w < 1).all()
    out.pose.sum().backward()
    assert (
        torch.isfinite(pose.grad).all()
        and torch.isfinite(imu.grad).all()
        and imu.grad.abs().sum() > 0
    )
    nearly_hard = kine_fuse(P_vis, G[:, list(joints)], "limbs8", rest, s, soft=1e-6)
    hard = kine_fuse(P_vis, G[:, list(joints)], "limbs8", rest, s)
    assert_close(nearly_hard.pose, hard.pose, 1e-3, "soft -> hard")


def test_bad_arguments():
    s, rest, P, G, P_vis, joints = fusion_case()
    with pytest.raises(ValueError, match=r"imu_rotations must have shape \(\.\.\., 8, 4\)"):
        kine_fuse(P_vis, G[:, :7], "limbs8", rest, s)
    with pytest.raises(ValueError, match="IMU bone 'tail'"):
        naive_fuse(P_vis, G[:, :1], ["tail"], rest, s)
    with pytest.raises(ValueError, match="imu_valid must have shape"):
        kine_fuse(
            P_vis,
            G[:, list(joints)],
            "limbs8",
            rest,
            s,
            imu_valid=torch.ones(20, 7, dtype=torch.bool),
        )
    with pytest.warns(UserWarning, match="not unit"):
        kine_fuse(P_vis, 2 * G[:, list(joints)], "limbs8", rest, s)


def test_modules_match_functions_and_batch_dims():
    s, rest, P, G, P_vis, joints = fusion_case()
    imu = G[:, list(joints)]
    kf, nf = KineFuse(s, rest, imu_twist=True), NaiveFuse(s, rest)
    assert torch.equal(
        kf(P_vis, imu).pose, kine_fuse(P_vis, imu, "limbs8", rest, s, imu_twist=True).pose
    )
    assert torch.equal(nf(P_vis, imu).pose, naive_fuse(P_vis, imu, "limbs8", rest, s).pose)
    batched = kf(P_vis.reshape(4, 5, 16, 3), imu.reshape(4, 5, 8, 4))
    assert_close(batched.pose.reshape(20, 16, 3), kf(P_vis, imu).pose, 1e-9, "batch dims")
