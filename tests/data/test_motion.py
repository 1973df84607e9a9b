"""MotionSequence: validation, resampling (lerp / slerp), slicing, dtype, residuals."""

from __future__ import annotations

import pytest
import torch

from fusepose.data.motion import MotionSequence
from fusepose.rotations import quat_apply, quat_geodesic, quat_normalize
from fusepose.skeleton import Skeleton


def _sequence(n: int = 11, fps: float = 10.0, seed: int = 0) -> MotionSequence:
    """Random twisting bone rotations posed consistently on the default totalcapture16 subject."""
    g = torch.Generator().manual_seed(seed)
    sk = Skeleton.preset("totalcapture16")
    lengths = sk.default_bone_lengths(torch.float64)
    rest = sk.bone_vectors(sk.rest_pose(lengths))
    rot = quat_normalize(torch.randn(n, len(sk), 4, generator=g, dtype=torch.float64))
    offsets = quat_apply(rot, rest.expand(n, -1, -1))
    offsets[:, sk.root] = torch.randn(n, 3, generator=g, dtype=torch.float64) * 100
    return MotionSequence(sk, sk.chain_sum(offsets), rot, lengths, fps, name="rand", subject="S1")


def test_validation_names_the_field():
    seq = _sequence()
    with pytest.raises(ValueError, match="positions must have shape"):
        MotionSequence(
            seq.skeleton, seq.positions[:, :3], seq.global_rotations, seq.bone_lengths, 1
        )
    with pytest.raises(ValueError, match="global_rotations must have shape"):
        MotionSequence(seq.skeleton, seq.positions, seq.global_rotations[1:], seq.bone_lengths, 1)
    with pytest.raises(ValueError, match="bone_lengths must have shape"):
        MotionSequence(seq.skeleton, seq.positions, seq.global_rotations, seq.bone_lengths[1:], 1)
    with pytest.raises(ValueError, match="fps must be positive"):
        MotionSequence(seq.skeleton, seq.positions, seq.global_rotations, seq.bone_lengths, 0)


def test_consistent_sequence_has_no_residual():
    seq = _sequence()
    assert seq.rotation_residual().max() < 1e-9
    assert seq.bone_length_std().max() < 1e-9
    assert len(seq) == 11 and seq.duration == pytest.approx(1.0)


def test_resample_same_rate_is_identity_and_halving_is_a_slice():
    seq = _sequence()
    same = seq.resample(10.0)
    torch.testing.assert_close(same.positions, seq.positions)
    assert quat_geodesic(same.global_rotations, seq.global_rotations).max() < 1e-7
    half = seq.resample(5.0)
    assert half.num_frames == 6 and half.fps == 5.0
    torch.testing.assert_close(half.positions, seq.positions[::2])
    sliced = seq.slice(step=2)
    assert sliced.fps == 5.0
    torch.testing.assert_close(sliced.positions, half.positions)


def test_upsampling_interpolates_between_frames():
    seq = _sequence()
    up = seq.resample(20.0)
    assert up.num_frames == 21
    mid_pos = 0.5 * (seq.positions[:-1] + seq.positions[1:])
    torch.testing.assert_close(up.positions[1::2], mid_pos)
    q0, q1, qm = seq.global_rotations[:-1], seq.global_rotations[1:], up.global_rotations[1::2]
    torch.testing.assert_close(quat_geodesic(q0, qm), quat_geodesic(qm, q1))
    torch.testing.assert_close(2 * quat_geodesic(q0, qm), quat_geodesic(q0, q1))
    # A rate that does not divide: frames at k / fps within the span, the count floored.
    odd = seq.resample(7.0)
    assert odd.num_frames == 8 and odd.duration <= seq.duration
    with pytest.raises(ValueError, match="fps must be positive"):
        seq.resample(-1.0)


def test_slice_and_to():
    seq = _sequence()
    part = seq.slice(2, 5)
    assert part.num_frames == 3 and part.fps == seq.fps and part.name == "rand"
    torch.testing.assert_close(part.positions, seq.positions[2:5])
    with pytest.raises(ValueError, match="empty"):
        seq.slice(5, 5)
    with pytest.raises(ValueError, match="step"):
        seq.slice(step=0)
    f32 = seq.to(torch.float32)
    assert (
        f32.positions.dtype == f32.global_rotations.dtype == f32.bone_lengths.dtype == torch.float32
    )
    assert f32.skeleton is seq.skeleton and f32.subject == "S1"
    assert seq.angular_speed().shape == (10, 16)
