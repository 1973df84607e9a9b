"""Numeric edge cases of the fusions and IK: half-precision inputs, invalid thresholds,
infinite IMU components, and the gradients around a missing vision joint."""

import pytest
import torch

import fusepose._tuning as tuning
from fusepose import (
    KineFuse,
    NaiveFuse,
    Skeleton,
    forward_kinematics,
    inverse_kinematics,
    kine_fuse,
    naive_fuse,
)
from helpers import assert_close, quat_equal_up_to_sign, random_quats

JOINTS = ["rkne", "rank", "lkne", "lank", "lelb", "lwri", "relb", "rwri"]


def _scene(frames=4, seed=1):
    s = Skeleton.preset("totalcapture16")
    rest = s.rest_pose(s.default_bone_lengths(torch.float64))
    P, G = forward_kinematics(
        random_quats((frames, s.num_joints), seed), rest, s, return_global=True
    )
    g = torch.Generator().manual_seed(seed)
    P_vis = P + 1000.0 + 30 * torch.randn(P.shape, generator=g, dtype=P.dtype)  # 1 m from 0
    return s, rest, P_vis, G[:, list(s.indices(JOINTS))].clone()


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_inputs_are_computed_in_float32(dtype):
    """Squared millimetres overflow float16 (IK and KineFuse were off by over a metre): half
    inputs give what float64 gives on the same (rounded) inputs, up to the output's rounding."""
    s, rest, P_vis, imu = _scene()
    P_vis, rest, imu = P_vis.to(dtype), rest.to(dtype), imu.to(dtype)
    exact = lambda x: x.double()  # noqa: E731  the same rounded inputs, in float64
    L = inverse_kinematics(P_vis, rest, s)
    assert L.dtype == dtype
    L64 = inverse_kinematics(exact(P_vis), exact(rest), s)
    assert float(quat_equal_up_to_sign(L.double(), L64).max()) < 1e-2
    fused = kine_fuse(P_vis, imu, JOINTS, rest, s)
    fused64 = kine_fuse(exact(P_vis), exact(imu), JOINTS, exact(rest), s)
    assert fused.pose.dtype == dtype and fused.local_rotations.dtype == dtype
    mm = 1.0 if dtype == torch.float16 else 8.0  # the output's rounding at about 1 m
    assert_close(fused.pose.double(), fused64.pose, mm, "fused pose")
    naive, naive64 = (
        naive_fuse(P_vis, imu, JOINTS, rest, s),
        naive_fuse(exact(P_vis), exact(imu), JOINTS, exact(rest), s),
    )
    assert_close(naive.pose.double(), naive64.pose, mm, "NaiveFuse pose")
    root = P_vis[:, s.root]
    P = forward_kinematics(L64.to(dtype), rest, s, root)
    assert_close(
        P.double(), forward_kinematics(exact(L64.to(dtype)), exact(rest), s, exact(root)), mm, "FK"
    )


@pytest.mark.parametrize("threshold", [-0.1, float("nan")])
def test_negative_or_nan_threshold_is_rejected(threshold):
    s, rest, P_vis, imu = _scene()
    for fuse in (kine_fuse, naive_fuse):
        with pytest.raises(ValueError, match="threshold"):
            fuse(P_vis, imu, JOINTS, rest, s, threshold=threshold)
    for module in (KineFuse, NaiveFuse):
        with pytest.raises(ValueError, match="threshold"):
            module(s, rest, JOINTS, threshold=threshold)(P_vis, imu)


@pytest.mark.parametrize("large_min", [10**9, 1])  # batch-first, batch-last
def test_an_infinite_imu_component_is_a_missing_reading(monkeypatch, large_min):
    monkeypatch.setattr(tuning, "LARGE_MIN", large_min)
    s, rest, P_vis, imu = _scene()
    with_inf, missing = imu.clone(), imu.clone()
    with_inf[1, 2, 0] = float("inf")
    missing[1, 2] = float("nan")
    for fuse in (kine_fuse, naive_fuse):
        got, expected = (
            fuse(P_vis, with_inf, JOINTS, rest, s),
            fuse(P_vis, missing, JOINTS, rest, s),
        )
        assert torch.isfinite(got.pose).all(), fuse.__name__
        assert_close(got.pose, expected.pose, 0.0, fuse.__name__)
        assert not bool(got.replaced[1, 2])


@pytest.mark.parametrize(
    "large_min, options",
    [
        (10**9, {}),
        (1, {}),
        (10**9, {"soft": 0.05}),
        (1, {"imu_twist": True}),
        (10**9, {"keep_local": ["lwri", "rank"]}),
    ],
)
def test_a_nan_vision_joint_sends_no_nan_gradient(monkeypatch, large_min, options):
    monkeypatch.setattr(tuning, "LARGE_MIN", large_min)
    s, rest, P_vis, imu = _scene()
    P_vis[0, s.index("lelb")] = float("nan")  # its bone and the forearm's are missing
    P_vis[2, s.index("rsho")] = float("nan")  # no IMU there: the NaN reaches the pose
    imu[0, JOINTS.index("lwri")] = float("nan")  # the forearm's reading is missing too
    P_vis.requires_grad_()
    rest = rest.clone().requires_grad_()
    imu.requires_grad_()
    out = kine_fuse(P_vis, imu, JOINTS, rest, s, threshold=0.1, **options)
    assert out.pose.isnan().any() and torch.isfinite(out.pose[1]).all()
    loss = sum(
        torch.nan_to_num(x).square().sum()
        for x in (
            out.pose * 1e-3,
            out.local_rotations,
            out.global_rotations,
            out.angles,
            out.weights,
        )
    )
    grads = torch.autograd.grad(loss, (P_vis, rest, imu))
    for name, g in zip(("pose_vis", "rest_pose", "imu"), grads, strict=True):
        assert torch.isfinite(g).all(), name
    assert (grads[0][0, s.index("lelb")] == 0).all()
    assert (grads[0][2, s.index("rsho")] == 0).all()
    assert (grads[2][0, JOINTS.index("lwri")] == 0).all()
    assert (grads[0][1] != 0).any()


@pytest.mark.parametrize(
    "large_min, options",
    [(10**9, {}), (1, {}), (10**9, {"soft": 0.05}), (10**9, {"keep_local": ["lwri", "rank"]})],
)
def test_missing_inputs_give_the_same_outputs_with_and_without_autograd(
    monkeypatch, large_min, options
):
    """With inputs that need gradients the kernel computes on finite stand-ins and masks the
    outputs at the end; without, NaN propagates by itself: the same outputs."""
    monkeypatch.setattr(tuning, "LARGE_MIN", large_min)
    s, rest, P_vis, imu = _scene()
    P_vis[0, s.index("lelb")] = float("nan")
    P_vis[2, s.index("rsho")] = float("inf")
    imu[0, JOINTS.index("lwri")] = float("nan")
    imu[3, JOINTS.index("rkne"), 1] = float("inf")
    with torch.no_grad():
        plain = kine_fuse(P_vis, imu, JOINTS, rest, s, threshold=0.1, **options)
    safe = kine_fuse(P_vis.requires_grad_(), imu, JOINTS, rest, s, threshold=0.1, **options)
    for name in ("pose", "local_rotations", "global_rotations", "angles", "weights"):
        a, b = getattr(safe, name).detach(), getattr(plain, name)
        assert torch.equal(a.isnan(), b.isnan()), name
        assert_close(torch.nan_to_num(a), torch.nan_to_num(b), 1e-12, name)
    assert safe.pose.isnan().any() and not safe.pose[1].isnan().any()
