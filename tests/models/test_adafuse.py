"""AdaFuse / AdaDeepFuse: shapes, unit outputs, KineFuse-like start, missing IMUs, gradients."""

from __future__ import annotations

import pytest
import torch

from fusepose.data.synthetic.random_poses import corrupt, synthetic_poses
from fusepose.fusion import kine_fuse
from fusepose.models import AdaDeepFuse, AdaFuse
from fusepose.skeleton import Skeleton


@pytest.fixture(scope="module")
def sample():
    sk = Skeleton.preset("totalcapture16")
    g = torch.Generator().manual_seed(3)
    d = corrupt(synthetic_poses(400, sk, g), sk, g)
    return sk, {k: v.double() if v.is_floating_point() else v for k, v in d.items()}


def _mpjpe(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm(dim=-1).mean())


def test_shapes_and_unit_rotations(sample):
    sk, d = sample
    model = AdaDeepFuse(sk, sk.rest_pose(), "limbs8", hidden=32).double()
    r = model(d["pose_vis"][:5], d["imu_rotations"][:5], d["imu_valid"][:5], d["rest_pose"][:5])
    assert r.pose.shape == (5, 16, 3) and r.pose.dtype == torch.float64
    assert r.local_rotations.shape == (5, 16, 4) and r.weights.shape == (5, 8)
    torch.testing.assert_close(r.local_rotations.norm(dim=-1), torch.ones(5, 16, dtype=torch.float64))
    # rest bone lengths are kept
    torch.testing.assert_close(sk.bone_lengths(r.pose), sk.bone_lengths(d["rest_pose"][:5]))


def test_untrained_module_behaves_like_kinefuse(sample):
    sk, d = sample
    model = AdaDeepFuse(sk, sk.rest_pose(), "limbs8").double()
    with torch.no_grad():
        r = model(d["pose_vis"], d["imu_rotations"], d["imu_valid"], d["rest_pose"])
    kf = kine_fuse(d["pose_vis"], d["imu_rotations"], "limbs8", d["rest_pose"], sk)
    gt = d["pose_gt"]
    assert abs(_mpjpe(r.pose, gt) - _mpjpe(kf.pose, gt)) < 1.0
    assert _mpjpe(r.pose, gt) < _mpjpe(d["pose_vis"], gt)
    assert float((r.replaced == kf.replaced).double().mean()) > 0.95


def test_missing_readings_use_vision(sample):
    sk, d = sample
    model = AdaDeepFuse(sk, sk.rest_pose(), "limbs8").double()
    imu = d["imu_rotations"][:20].clone()
    valid = torch.ones(20, 8, dtype=torch.bool)
    valid[:, 3] = False
    imu[:, 5] = torch.nan  # a NaN reading is missing too
    r = model(d["pose_vis"][:20], imu, valid, d["rest_pose"][:20])
    assert torch.isfinite(r.pose).all()
    assert (r.weights[:, 3] == 0).all() and (r.weights[:, 5] == 0).all()
    with pytest.raises(ValueError, match="imu_valid"):
        model(d["pose_vis"][:20], imu, valid[:, :4])
    with pytest.raises(ValueError, match="imu_rotations"):
        model(d["pose_vis"][:20], imu[:, :4])


def test_gradients_reach_every_parameter(sample):
    sk, d = sample
    model = AdaDeepFuse(sk, sk.rest_pose(), "limbs8", hidden=32).double()
    pose_vis = d["pose_vis"][:8].clone().requires_grad_(True)
    model.adafuse.head.weight.data.normal_(0, 1e-3)  # away from the zero init
    r = model(pose_vis, d["imu_rotations"][:8], d["imu_valid"][:8], d["rest_pose"][:8])
    (r.pose - d["pose_gt"][:8]).abs().mean().backward()
    assert torch.isfinite(pose_vis.grad).all() and pose_vis.grad.abs().sum() > 0
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


def test_adafuse_rejects_bad_layers():
    with pytest.raises(ValueError, match="layers"):
        AdaFuse(16, (2, 3), layers=0)
