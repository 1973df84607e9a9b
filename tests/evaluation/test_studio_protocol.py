from types import SimpleNamespace

import pytest
import torch

from fusepose import Skeleton
from fusepose.evaluation.results import ExperimentResult, SequenceResult, compute_metrics
from fusepose.evaluation.studio import subject_rest_poses


def _sequence(subject, split, vision, bone_lengths, skeleton):
    motion = SimpleNamespace(skeleton=skeleton, bone_lengths=bone_lengths)
    return SimpleNamespace(subject=subject, split=split, vision=vision, motion=motion)


def test_rest_poses_are_estimated_per_subject_from_all_its_frames_left_and_right_apart():
    sk = Skeleton.preset("totalcapture16")
    g = torch.Generator().manual_seed(0)
    lengths = sk.rest_pose(torch.ones(sk.num_joints, dtype=torch.float64)).new_zeros(sk.num_joints)
    lengths[1:] = 100.0 + 300.0 * torch.rand(sk.num_joints - 1, generator=g, dtype=torch.float64)
    left, right = sk.index("lelb"), sk.index("relb")
    lengths[left], lengths[right] = 281.0, 296.0  # an asymmetric body (CMU 01_01's upper arms)
    rest = sk.rest_pose(lengths)

    def noisy(n):
        return rest + 2.0 * torch.randn(n, sk.num_joints, 3, generator=g, dtype=torch.float64)

    # The subject's frames are split between a training and a test sequence; B is someone else.
    a_train, a_test = noisy(400), noisy(40)
    studio = SimpleNamespace(
        sequences=[
            _sequence("A", "train", a_train, lengths, sk),
            _sequence("A", "test", a_test, lengths, sk),
            _sequence("B", "test", 1.2 * noisy(50), 1.2 * lengths, sk),
        ]
    )
    rests = subject_rest_poses(studio)
    assert set(rests) == {"A", "B"}
    estimated = sk.bone_lengths(rests["A"])
    pooled = sk.bone_lengths(torch.cat([a_train, a_test])).median(dim=0).values
    torch.testing.assert_close(estimated[1:], pooled[1:])  # the median over both sequences
    assert abs(float(estimated[left]) - 281.0) < 1.0 and abs(float(estimated[right]) - 296.0) < 1.0
    assert float(sk.bone_lengths(rests["B"])[right]) > 1.15 * 296.0
    known = subject_rest_poses(studio, "known")
    torch.testing.assert_close(sk.bone_lengths(known["A"]), lengths)
    with pytest.raises(ValueError, match="'estimated' or 'known'"):
        subject_rest_poses(studio, "guessed")


def test_parts_of_one_performance_are_one_sequence_in_the_metrics():
    """A clip filmed at several headings gives several sequences of one subject and name; the
    per-sequence figure is over all their frames, not the last part's."""
    sk = Skeleton.preset("totalcapture16")
    gt = torch.zeros(4, sk.num_joints, 3, dtype=torch.float64)

    def part(offset_mm, frames=4):
        pose = gt[:frames] + torch.tensor([offset_mm, 0.0, 0.0], dtype=torch.float64)
        return SequenceResult(
            name="clip",
            subject="S",
            seen=True,
            fps=60.0,
            gt=gt[:frames],
            poses={"baseline": pose},
            imu_rotations=torch.zeros(frames, 8, 4),
            rest_pose=gt[0],
        )

    result = ExperimentResult(
        skeleton=sk, imu_joints=(2, 3), sequences=[part(10.0), part(40.0, frames=2)]
    )
    m = compute_metrics(result)["baseline"]
    assert m["per_sequence"] == {"S/clip": pytest.approx(20.0)}  # (4 x 10 + 2 x 40) / 6
    assert m["seen"]["clip"] == pytest.approx(20.0) and m["mpjpe_mm"] == pytest.approx(20.0)
    assert result.describe() == "1 test sequence in 2 parts, 6 frames"
