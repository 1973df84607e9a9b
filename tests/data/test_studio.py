import torch

from fusepose.data.synthetic.motion import generate_sequence, make_subject
from fusepose.data.synthetic.studio import (
    TEST_SEQUENCES,
    TRAIN_SEQUENCES,
    StudioConfig,
    build_studio,
    studio_size,
)
from fusepose.metrics import mpjpe


def _tiny(**kw) -> StudioConfig:
    return StudioConfig(seen_subjects=1, unseen_subjects=1, train_seconds=2.0, test_seconds=4.0, **kw)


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
    clip = generate_sequence("walking", subject, 480, 60.0, seed=1, dtype=torch.float64, name="clip")
    clip = clip.__class__(**{**clip.__dict__, "positions": clip.positions + torch.tensor([3000.0, -2000.0, 0.0], dtype=torch.float64)})
    labels = []
    studio = build_studio(_tiny(), motions=[clip], progress=labels.append)
    assert len(labels) == studio_size(_tiny(), [clip]) == 1
    tests = studio.split("test")
    assert [s.name for s in tests] == ["clip"] and tests[0].seen
    # The training split is the clip's own first half, every frame (the paper's protocol:
    # the dataset's own training split, all its frames), no procedural performance.
    clip_train = studio.split("train")
    assert [s.name for s in clip_train] == ["clip"] and clip_train[0].motion.num_frames == 240
    assert tests[0].motion.num_frames == 240 // _tiny().test_stride
    # The former protocol on request: the procedural training performances join it.
    both = _tiny(procedural_training_with_clips=True)
    mixed = build_studio(both, motions=[clip])
    assert [s.name for s in mixed.split("train")] == [n for n, _ in TRAIN_SEQUENCES] + ["clip"]
    assert len(mixed.sequences) == studio_size(both, [clip]) + 1  # the clip: two sequences
    # Centred in the capture volume (the clip was 3.6 m off centre), feet on the floor.
    halves = [clip_train[0].motion.positions, tests[0].motion.positions]  # equal spans of time
    assert (sum(h[:, 0, :2].mean(0) for h in halves) / 2).abs().max() < 300.0
    assert abs(float(tests[0].motion.positions[..., 2].min())) < 60.0
