"""Eq. 8 loss: zero at the truth, sign-invariant parameters, the 0.01 weight, NaN ground truth."""

from __future__ import annotations

import pytest
import torch

from fusepose.data.synthetic.random_poses import synthetic_poses
from fusepose.kinematics import inverse_kinematics
from fusepose.models.losses import adadeepfuse_loss, pose_loss, quaternion_loss
from fusepose.skeleton import Skeleton


@pytest.fixture(scope="module")
def truth():
    sk = Skeleton.preset("totalcapture16")
    d = synthetic_poses(6, sk, torch.Generator().manual_seed(0))
    d = {k: v.double() for k, v in d.items()}
    return sk, d, inverse_kinematics(d["pose_gt"], d["rest_pose"], sk)


def test_zero_at_the_truth(truth):
    sk, d, q = truth
    terms = adadeepfuse_loss(d["pose_gt"], q, d["pose_gt"], d["rest_pose"], sk)
    assert float(terms.total) == pytest.approx(0.0, abs=1e-12)


def test_sign_invariant(truth):
    sk, d, q = truth
    flip = torch.where(
        torch.rand(q.shape[:-1], generator=torch.Generator().manual_seed(1)) < 0.5, -1.0, 1.0
    )
    noisy = q + 0.05 * torch.randn(
        q.shape, generator=torch.Generator().manual_seed(2), dtype=q.dtype
    )
    a = quaternion_loss(noisy, q)
    b = quaternion_loss(noisy * flip[..., None].to(q), q)
    torch.testing.assert_close(a, b)
    assert float(quaternion_loss(-q, q)) == pytest.approx(0.0, abs=1e-12)


def test_weighting_and_default_params_from_ik(truth):
    sk, d, q = truth
    pose = d["pose_gt"] + 3.0
    params = q.flip(-1)  # wrong parameters
    t = adadeepfuse_loss(pose, params, d["pose_gt"], d["rest_pose"], sk, alpha=0.01)
    torch.testing.assert_close(t.pose, pose_loss(pose, d["pose_gt"]))
    torch.testing.assert_close(t.params, quaternion_loss(params, q))
    torch.testing.assert_close(t.total, t.pose + 0.01 * t.params)
    assert float(t.pose) == pytest.approx(2.5)  # smooth L1 (beta 1) of a 3 mm error


def test_nan_ground_truth_is_ignored(truth):
    sk, d, q = truth
    gt = d["pose_gt"].clone()
    gt[0, 5] = torch.nan
    pred = d["pose_gt"].clone().requires_grad_(True)
    loss = adadeepfuse_loss(pred, q, gt, d["rest_pose"], sk).total
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(pred.grad).all()


def test_shape_errors(truth):
    sk, d, q = truth
    with pytest.raises(ValueError, match="local_rotations"):
        adadeepfuse_loss(d["pose_gt"], q[..., :3], d["pose_gt"], d["rest_pose"], sk)
    with pytest.raises(ValueError, match="target"):
        pose_loss(d["pose_gt"], d["pose_gt"][..., :5, :])
