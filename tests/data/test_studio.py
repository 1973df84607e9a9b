import math

import pytest
import torch

from fusepose.data.synthetic.procedural import generate_sequence, make_subject
from fusepose.data.synthetic.studio import (
    TEST_SEQUENCES,
    TRAIN_SEQUENCES,
    StudioConfig,
    build_studio,
    centred,
    studio_size,
    turned,
)
from fusepose.evaluation.metrics import mpjpe
from fusepose.rotations import quat_apply


def _tiny(**kw) -> StudioConfig:
    return StudioConfig(
        seen_subjects=1, unseen_subjects=1, train_seconds=2.0, test_seconds=4.0, **kw
    )


def test_protocol_splits_strides_and_shapes():
    cfg = _tiny()
    labels = []
    studio = build_studio(cfg, progress=labels.append)
    assert len(labels) == studio_size(cfg) == len(studio.sequences)
    train, test = studio.split("train"), studio.split("test")
    assert [s.name for s in train] == [n for n, _ in TRAIN_SEQUENCES]
    assert len(test) == 2 * len(TEST_SEQUENCES)
    assert {s.seen for s in test} == {True, False} and all(s.seen for s in train)
    seq = test[0]
    T = int(cfg.test_seconds * cfg.fps) // cfg.test_stride
    assert seq.motion.positions.shape == (T, 16, 3) and seq.vision.shape == (T, 16, 3)
    assert seq.detections.points.shape == (T, 4, 16, 2) and seq.imu_rotations.shape == (T, 8, 4)
    assert seq.motion.fps == cfg.fps / cfg.test_stride
    # The baseline is a real triangulation: close to, but not equal to, the ground truth.
    err = float(mpjpe(seq.vision, seq.motion.positions))
    assert 5.0 < err < 80.0


def test_seeded_and_imus_read_through_calibration():
    a, b = build_studio(_tiny(seed=3)), build_studio(_tiny(seed=3))
    assert torch.equal(a.sequences[-1].vision, b.sequences[-1].vision)
    c = build_studio(_tiny(seed=4))
    assert not torch.equal(a.sequences[-1].vision, c.sequences[-1].vision)
    seq = a.sequences[-1]
    torch.testing.assert_close(seq.imu.read(), seq.imu_rotations)


def test_real_clips_are_split_between_train_and_test():
    subject = make_subject(1)
    clip = generate_sequence(
        "walking", subject, 480, 60.0, seed=1, dtype=torch.float64, name="clip"
    )
    clip = clip.__class__(
        **{
            **clip.__dict__,
            "positions": clip.positions + torch.tensor([3000.0, -2000.0, 0.0], dtype=torch.float64),
        }
    )
    labels = []
    studio = build_studio(_tiny(clip_headings=1), motions=[clip], progress=labels.append)
    assert len(labels) == studio_size(_tiny(), [clip]) == 1
    tests = studio.split("test")
    assert [s.name for s in tests] == ["clip"] and tests[0].seen
    # The training split is the clip's own first half, every frame (the paper's protocol:
    # the dataset's own training split, all its frames), no procedural performance.
    clip_train = studio.split("train")
    assert [s.name for s in clip_train] == ["clip"] and clip_train[0].motion.num_frames == 240
    assert tests[0].motion.num_frames == 240 // _tiny().test_stride
    # The former protocol on request: the procedural training performances join it.
    both = _tiny(procedural_training_with_clips=True, clip_headings=1)
    mixed = build_studio(both, motions=[clip])
    assert [s.name for s in mixed.split("train")] == [n for n, _ in TRAIN_SEQUENCES] + ["clip"]
    assert len(mixed.sequences) == studio_size(both, [clip]) + 1  # the clip: two sequences
    # Centred in the capture volume (the clip was 3.6 m off centre), feet on the floor.
    halves = [clip_train[0].motion.positions, tests[0].motion.positions]  # equal spans of time
    assert (sum(h[:, 0, :2].mean(0) for h in halves) / 2).abs().max() < 300.0
    assert abs(float(tests[0].motion.positions[..., 2].min())) < 60.0


def _bone_residual(motion) -> float:
    """Largest distance (mm) between a bone and its rest bone rotated by ``G_j``."""
    sk, pos = motion.skeleton, motion.positions
    rest = sk.rest_pose(motion.bone_lengths)
    j = [k for k in range(sk.num_joints) if k != sk.root]
    p = [sk.parents[k] for k in j]
    rest_bones = (rest[j] - rest[p]).expand(pos.shape[0], -1, -1)
    return float(
        (quat_apply(motion.global_rotations[:, j], rest_bones) - (pos[:, j] - pos[:, p]))
        .abs()
        .max()
    )


def test_turned_rotates_positions_and_rotations_together():
    clip = generate_sequence("acting", make_subject(2), 60, 60.0, seed=2, dtype=torch.float64)
    assert _bone_residual(clip) < 1e-6
    quarter = turned(clip, 90.0)
    # A quarter turn counter-clockwise seen from above: +x -> +y, +y -> -x, heights kept.
    x, y, z = clip.positions.unbind(-1)
    torch.testing.assert_close(quarter.positions, torch.stack([-y, x, z], dim=-1))
    assert _bone_residual(quarter) < 1e-6  # G_j still carries the rest bones onto the bones
    torch.testing.assert_close(quarter.bone_lengths, clip.bone_lengths)
    torch.testing.assert_close(turned(quarter, -90.0).positions, clip.positions)


def test_each_clip_is_filmed_at_headings_over_the_rings_period():
    """A clip is filmed at ``clip_headings`` headings spread evenly over a quarter turn (the
    period of the 4-view ring), both halves; the placements keep its name and subject."""
    clip = generate_sequence(
        "walking", make_subject(1), 240, 60.0, seed=1, dtype=torch.float64, name="clip"
    )
    cfg = _tiny(clip_headings=3, clip_heading_deg=10.0)
    studio = build_studio(cfg, motions=[clip])
    tests, train = studio.split("test"), studio.split("train")
    assert len(tests) == len(train) == 3 and {(s.name, s.subject) for s in tests} == {
        ("clip", clip.subject)
    }
    assert [s.part for s in tests] == ["heading 10 deg", "heading 40 deg", "heading 70 deg"]
    half = centred(clip).slice(120, None, cfg.test_stride)
    for h, seq in enumerate(tests):
        expected = turned(half, 10.0 + 30.0 * h)
        torch.testing.assert_close(seq.motion.positions, expected.positions)
        torch.testing.assert_close(seq.motion.global_rotations, expected.global_rotations)
    # Different placements are filmed with their own noise; the same config films the same.
    assert not torch.equal(tests[0].detections.points, tests[1].detections.points)
    again = build_studio(cfg, motions=[clip]).split("test")
    torch.testing.assert_close(again[2].vision, tests[2].vision, equal_nan=True)
    # Without a given heading, the first one is drawn per clip within the period, from the seed.
    drawn = build_studio(_tiny(clip_headings=1), motions=[clip, clip]).split("test")
    angles = []
    for seq in drawn:
        hips = seq.motion.positions[:, 1] - seq.motion.positions[:, 4]  # rhip - lhip
        ref = half.positions[:, 1] - half.positions[:, 4]
        turn = torch.atan2(hips[:, 1], hips[:, 0]) - torch.atan2(ref[:, 1], ref[:, 0])
        angles.append(math.degrees(float(torch.remainder(turn, 2 * math.pi).mean())))
    assert all(0.0 <= a < 90.0 for a in angles) and abs(angles[0] - angles[1]) > 1e-3
    with pytest.raises(ValueError, match="clip_headings"):
        StudioConfig(clip_headings=0)
