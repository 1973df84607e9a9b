import math

import torch

from fusepose import Skeleton
from fusepose.evaluation.metrics import (
    bone_length_std,
    mpjpe,
    mpjpe_root_relative,
    mpjpe_sum_count,
    pa_mpjpe,
    per_joint_error,
)
from fusepose.rotations import quat_apply
from helpers import random_quats


def test_mpjpe_known_values_and_nan_skipped():
    target = torch.zeros(2, 3, 3, dtype=torch.float64)
    pred = target.clone()
    pred[..., 0] = torch.tensor([3.0, 4.0, 5.0])
    assert math.isclose(float(mpjpe(pred, target)), 4.0)
    assert math.isclose(float(mpjpe(pred, target, joints=[2])), 5.0)
    pred[0, 0] = torch.nan
    assert math.isclose(float(mpjpe(pred, target)), (4 + 5 + 3 + 4 + 5) / 5)
    assert per_joint_error(pred, target).shape == (2, 3)


def test_root_relative_and_procrustes_remove_what_they_should():
    g = torch.Generator().manual_seed(0)
    target = torch.randn(5, 16, 3, generator=g, dtype=torch.float64) * 300
    shifted = target + torch.tensor([100.0, -50, 20], dtype=torch.float64)
    assert float(mpjpe_root_relative(shifted, target)) < 1e-9
    q = random_quats((5, 1), 1).expand(5, 16, 4)
    similar = 1.3 * quat_apply(q, target) + 7.0
    assert float(mpjpe(similar, target)) > 100
    assert float(pa_mpjpe(similar, target)) < 1e-6
    noisy = target + torch.randn(5, 16, 3, generator=g, dtype=torch.float64)
    assert 0.5 < float(pa_mpjpe(noisy, target)) < float(mpjpe(noisy, target)) + 1e-9


def test_bone_length_std_zero_for_rigid_motion():
    s = Skeleton.preset("totalcapture16")
    rest = s.rest_pose(s.default_bone_lengths(torch.float64))
    rigid = rest.expand(10, 16, 3) + torch.arange(10.0, dtype=torch.float64)[:, None, None]
    assert float(bone_length_std(rigid, s).max()) < 1e-9
    stretched = rigid.clone()
    stretched[::2, s.index("lwri")] += torch.tensor(
        [-30.0, 0.0, 0.0], dtype=torch.float64
    )  # along the bone
    assert float(bone_length_std(stretched, s)[s.index("lwri")]) > 5


def test_mpjpe_sum_count_adds_up_over_batches_to_mpjpe():
    g = torch.Generator().manual_seed(1)
    pred, gt = torch.randn(2, 6, 5, 3, generator=g), torch.randn(2, 6, 5, 3, generator=g)
    pred[0, 1, 2] = float("nan")
    parts = [mpjpe_sum_count(p, t) for p, t in zip(pred, gt, strict=True)]
    total, count = sum(p[0] for p in parts), sum(p[1] for p in parts)
    assert int(count) == 2 * 6 * 5 - 1
    assert torch.allclose(total / count, mpjpe(pred, gt))
    flat = zip(pred.reshape(-1, 3), gt.reshape(-1, 3), strict=True)
    plain = torch.stack([(p - t).norm() for p, t in flat])
    assert torch.allclose(total / count, plain[plain.isfinite()].mean())
