"""The synthetic capture studio: subjects, sequences and splits in the shape of Total Capture.

The paper's Total Capture protocol (IV-A): train on subjects 1-3, performances ROM, Walking 1/3,
Freestyle 1/2, Acting 1/2, Running 1; test on Walking 2, Acting 3, Freestyle 3 of all subjects
(1-3 "seen", 4-5 "unseen"), every eighth frame. The studio mirrors that with procedural motion
(:mod:`.motion`, or real BVH clips), the ring rig (:mod:`.rig`), simulated detections
(:mod:`.detections`) triangulated into the AlgTri baseline, and a simulated IMU suit
(:mod:`.imu_sim`) read back through the real calibration path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import torch

from fusepose.cameras import Camera, stack_projections
from fusepose.data.motion import MotionSequence
from fusepose.data.synthetic.detections import DetectionConfig, Detections, simulate_detections
from fusepose.data.synthetic.imu_sim import ImuRecording, ImuSuitConfig, simulate_imus
from fusepose.data.synthetic.motion import Subject, generate_sequence, make_subjects
from fusepose.data.synthetic.rig import studio_rig
from fusepose.imu import resolve_imu_joints
from fusepose.rotations import quat_apply, quat_mul, rotvec_to_quat
from fusepose.triangulation import triangulate

#: (sequence name, motion kind) of the training and test performances.
TRAIN_SEQUENCES = (
    ("W1", "walking"), ("W3", "walking"), ("A1", "acting"), ("A2", "acting"),
    ("FS1", "freestyle"), ("FS2", "freestyle"), ("R1", "running"),
)
TEST_SEQUENCES = (("W2", "walking"), ("A3", "acting"), ("FS3", "freestyle"))


@dataclass(frozen=True)
class StudioConfig:
    """What the studio generates (defaults: the demo's default size).

    Attributes:
        seen_subjects / unseen_subjects: subjects in train+test / test only.
        train_seconds / test_seconds: length of each training / test performance.
        fps: frame rate of the motion (Total Capture: 60).
        test_stride: evaluate every n-th test frame (the paper: 8); only those frames are filmed.
        train_stride: film every n-th training frame (the paper trains on all; fewer frames keep
            the CPU demo short, and consecutive frames at 60 Hz add little).
        clip_train_stride: the same for the first halves of real clips (default every frame, as
            the paper: the clips are short, their training halves 24 s in all for the five
            shared ones).
        procedural_training_with_clips: with real clips, also film the procedural training
            performances (off: the training split is the clips' own first halves, the paper's
            protocol of training on the dataset's own training split).
        clip_headings: each real clip is filmed at this many headings (turned about the
            vertical through its centre), evenly over the ring's period (360 degrees / views: a
            quarter turn for the 4 views), both halves. A file's forward axis is arbitrary, and a
            clip performed on the spot keeps one heading: at the file's own, two of the four
            cameras may see it exactly side-on throughout. The figures are then the average over
            headings (and the test split has ``clip_headings`` times the frames).
        clip_heading_deg: heading of a clip's first placement, degrees counter-clockwise from
            the file's own (0: the file's heading); None draws it per clip from the seed, within
            the period.
        imus: the IMU set (``limbs8``, ``upper4``, ``lower4`` or bones).
        imu: the simulated suit's error model; detections: the 2D error model.
        seed: seed of everything (subjects, motion, rig jitter, detections, IMUs).
    """

    seen_subjects: int = 3
    unseen_subjects: int = 2
    train_seconds: float = 30.0
    test_seconds: float = 60.0
    fps: float = 60.0
    test_stride: int = 8
    train_stride: int = 4
    clip_train_stride: int = 1
    procedural_training_with_clips: bool = False
    clip_headings: int = 4
    clip_heading_deg: float | None = None
    imus: str | tuple = "limbs8"
    imu: ImuSuitConfig = field(default_factory=ImuSuitConfig)
    detections: DetectionConfig = field(default_factory=DetectionConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.clip_headings < 1:
            raise ValueError(f"clip_headings must be >= 1, got {self.clip_headings}")

    @classmethod
    def quick(cls, **overrides) -> StudioConfig:
        """A small studio for ``fusepose demo --quick``."""
        return replace(cls(train_seconds=10.0, test_seconds=20.0, train_stride=8), **overrides)


@dataclass
class StudioSequence:
    """One performance: ground truth, what the cameras and the IMUs saw, and the AlgTri baseline.

    Attributes:
        name: performance name (``W2``...), subject: the performer, seen: subject in training,
        split: ``"train"`` or ``"test"``; motion: ground truth (``positions (T, J, 3)`` mm);
        detections: 2D joints in every view; vision: ``(T, J, 3)`` confidence-weighted
        triangulation (NaN where < 2 usable views); imu: the raw recording;
        imu_rotations: ``(T, K, 4)`` ``G^imu`` read back through :func:`fusepose.imu.calibrate`;
        part: for a clip filmed at several headings, which one (``"heading 17 deg"``), else "".
    """

    name: str
    subject: str
    seen: bool
    split: str
    motion: MotionSequence
    detections: Detections
    vision: torch.Tensor
    imu: ImuRecording
    imu_rotations: torch.Tensor
    part: str = ""


@dataclass
class Studio:
    """A generated studio: rig, subjects, sequences."""

    config: StudioConfig
    cameras: list[Camera]
    subjects: list[Subject]
    sequences: list[StudioSequence]
    imu_joints: tuple[int, ...]

    def split(self, split: str) -> list[StudioSequence]:
        return [s for s in self.sequences if s.split == split]


def observe(
    motion: MotionSequence,
    cameras: Sequence[Camera],
    config: StudioConfig,
    seed: int,
    name: str,
    subject: str,
    seen: bool,
    split: str,
) -> StudioSequence:
    """Film ``motion`` with the rig and the IMU suit and triangulate the AlgTri baseline."""
    positions = motion.positions.to(torch.float64)
    det = simulate_detections(positions, motion.skeleton, cameras, config.detections, seed, motion.fps)
    undistorted = torch.stack(
        [cam.undistort_points(det.points[:, v]) for v, cam in enumerate(cameras)], dim=1
    )
    vision = triangulate(undistorted, stack_projections(cameras).to(positions), det.confidences)
    imu = simulate_imus(motion.to(torch.float64), config.imus, config.imu, seed)
    return StudioSequence(name, subject, seen, split, motion, det, vision, imu, imu.read())


def _tasks(config: StudioConfig, subjects: list[Subject]):
    seen = config.seen_subjects
    for i, subject in enumerate(subjects):
        if i < seen:
            for name, kind in TRAIN_SEQUENCES:
                yield subject, i < seen, "train", name, kind, config.train_seconds
        for name, kind in TEST_SEQUENCES:
            yield subject, i < seen, "test", name, kind, config.test_seconds


def build_studio(
    config: StudioConfig | None = None,
    motions: Sequence[MotionSequence] | None = None,
    progress: Callable[[str], None] | None = None,
) -> Studio:
    """Generate the studio.

    Args:
        config: sizes, error models, seed.
        motions: optional real clips (e.g. from :func:`fusepose.data.load_bvh`), centred in the
            capture volume, replacing the procedural performances: the second half of each clip
            is a test performance (every ``test_stride``-th frame), its first half the training
            split (every ``clip_train_stride``-th frame), each filmed at ``clip_headings``
            headings (sequences of the same name and subject). The procedural training performances
            join it only with ``config.procedural_training_with_clips`` (they are another
            dataset: other performers, a generator's motion).
        progress: called with a short label after each sequence (for a progress bar).

    Returns:
        :class:`Studio`; each sequence holds only its filmed frames (``*_stride``).
    """
    config = config or StudioConfig()
    cameras = studio_rig(seed=config.seed)
    subjects = make_subjects(config.seen_subjects + config.unseen_subjects, seed=config.seed)
    sequences = []
    for k, (subject, seen, split, name, kind, seconds) in enumerate(_tasks(config, subjects)):
        if motions is not None and (split == "test" or not config.procedural_training_with_clips):
            continue
        seed = config.seed * 1000 + k
        motion = generate_sequence(
            kind, subject, max(2, int(seconds * config.fps)), config.fps, seed, torch.float64,
            name=f"{subject.name}/{name}",
        ).slice(step=config.test_stride if split == "test" else config.train_stride)
        sequences.append(observe(motion, cameras, config, seed, name, subject.name, seen, split))
        if progress:
            progress(f"{subject.name}/{name}")
    headings = torch.Generator().manual_seed(config.seed * 1000 + 899)
    period, n = 360.0 / len(cameras), config.clip_headings
    for k, clip in enumerate(motions or ()):
        # First half of each clip is the training split (AdaDeepFuse sees the clip's subject and
        # style, as the paper's seen subjects), the second half is the test performance; both
        # filmed at every heading. The placements keep the clip's name and subject.
        clip = centred(clip.resample(config.fps) if clip.fps != config.fps else clip)
        name, half = clip.name or f"clip{k}", clip.num_frames // 2
        drawn = float(torch.rand((), generator=headings, dtype=torch.float64)) * period  # every clip
        first = drawn if config.clip_heading_deg is None else config.clip_heading_deg
        for h in range(n):
            heading = first + period * h / n
            placed = turned(clip, heading)
            parts = (("train", placed.slice(0, half, config.clip_train_stride)),
                     ("test", placed.slice(half, None, config.test_stride)))
            for j, (split, part) in enumerate(parts):
                seed = config.seed * 1000 + 900 + 2 * (k * n + h) + j
                seq = observe(part, cameras, config, seed, name, clip.subject or name, True, split)
                sequences.append(replace(seq, part=f"heading {heading:.0f} deg" if n > 1 else ""))
        if progress:
            progress(name)
    joints = resolve_imu_joints(sequences[0].motion.skeleton, config.imus)
    return Studio(config, cameras, subjects, sequences, joints)


def centred(motion: MotionSequence) -> MotionSequence:
    """``motion`` moved so that its mean root lies over the volume centre, feet on the floor."""
    pos = motion.positions.to(torch.float64)
    shift = torch.zeros(3, dtype=torch.float64)
    shift[:2] = -pos[:, motion.skeleton.root, :2].mean(0)
    shift[2] = -torch.nan_to_num(pos[..., 2], nan=0.0).amin()
    return replace(motion, positions=pos + shift, global_rotations=motion.global_rotations.to(torch.float64),
                   bone_lengths=motion.bone_lengths.to(torch.float64))


def turned(motion: MotionSequence, yaw_deg: float) -> MotionSequence:
    """``motion`` turned by ``yaw_deg`` degrees counter-clockwise (seen from above) about the
    vertical axis through the origin: positions rotated, every ``G_j`` left-multiplied by the turn
    (bone lengths, and so the rest pose, unchanged)."""
    pos, G = motion.positions, motion.global_rotations
    q = rotvec_to_quat(torch.tensor([0.0, 0.0, math.radians(yaw_deg)], dtype=pos.dtype, device=pos.device))
    return replace(
        motion,
        positions=quat_apply(q.expand(*pos.shape[:-1], 4), pos),
        global_rotations=quat_mul(q.to(G.dtype).expand_as(G), G),
    )


def studio_size(config: StudioConfig, motions: Sequence[MotionSequence] | None = None) -> int:
    """Number of sequences :func:`build_studio` films (for progress bars)."""
    subjects = config.seen_subjects + config.unseen_subjects
    tasks = sum(1 for _ in _tasks(config, [None] * subjects))  # type: ignore[list-item]
    if motions is not None:
        tasks = tasks - subjects * len(TEST_SEQUENCES) if config.procedural_training_with_clips else 0
        tasks += len(motions)
    return tasks
