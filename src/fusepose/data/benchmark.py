"""One evaluated sequence of a benchmark dataset, in fusepose's conventions, whatever its source.

The Total Capture and Human3.6M loaders both produce :class:`BenchmarkSequence` objects: the
ground truth on the evaluation skeleton (mm, fusepose world), the IMU bones' rotations relative to
the rest pose, the subject's known rest pose, and the frame numbers into the ground-truth file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from fusepose.data.samples import TensorSamples
from fusepose.imu import resolve_imu_joints
from fusepose.skeleton import Skeleton

__all__ = [
    "BenchmarkSequence",
    "fusion_datasets",
    "index_frames",
    "samples_of",
    "stack_samples",
]


@dataclass
class BenchmarkSequence:
    """``T`` frames of one subject's sequence.

    Attributes:
        dataset: ``"totalcapture"`` or ``"human36m"``.
        subject: ``"S1"``...
        sequence: the dataset's sequence name (``"walking2"``, ``"Directions-1"``).
        name: the tables' column name (``"W2"``, ``"Directions"``).
        seen: whether the subject is in the training split.
        fps: frame rate of the ground truth.
        frames: ``(T,)`` 0-based frame numbers into the ground-truth file.
        gt: ``(T, J, 3)`` ground truth on the evaluation skeleton, mm, fusepose world.
        imu_rotations: ``(T, K, 4)`` xyzw, ``G_j^imu`` of the bones ``imu_joints`` (NaN: missing).
        imu_joints: the ``K`` joints owning the IMU bones.
        rest_pose: ``(J, 3)`` the subject's known rest pose (mm), or None when unknown.
        cameras: the protocol's cameras (fusepose world), when known.
        info: provenance: stream lengths, alignment offsets, files.
    """

    dataset: str
    subject: str
    sequence: str
    name: str
    seen: bool
    fps: float
    frames: torch.Tensor
    gt: torch.Tensor
    imu_rotations: torch.Tensor
    imu_joints: tuple[int, ...]
    rest_pose: torch.Tensor | None = None
    cameras: list | None = None
    info: dict = field(default_factory=dict)

    def take(self, index: torch.Tensor) -> BenchmarkSequence:
        """The frames at positions ``index`` ``(N,)``."""
        return BenchmarkSequence(
            self.dataset,
            self.subject,
            self.sequence,
            self.name,
            self.seen,
            self.fps,
            self.frames[index],
            self.gt[index],
            self.imu_rotations[index],
            self.imu_joints,
            self.rest_pose,
            self.cameras,
            dict(self.info),
        )


def index_frames(frames: torch.Tensor, wanted: torch.Tensor) -> torch.Tensor:
    """Positions in ``frames`` ``(T,)`` of the frame numbers ``wanted`` ``(N,)``; -1 where
    absent."""
    order = torch.argsort(frames)
    sorted_frames = frames[order]
    pos = torch.searchsorted(sorted_frames, wanted).clamp(max=max(len(frames) - 1, 0))
    if len(frames) == 0:
        return torch.full_like(wanted, -1)
    found = sorted_frames[pos] == wanted
    return torch.where(found, order[pos], torch.full_like(pos, -1))


def samples_of(
    sequences: list[BenchmarkSequence],
    skeleton: Skeleton,
    imu_set: str,
    vision_noise_mm: float,
    occlusion: float,
    seed: int,
) -> dict[str, torch.Tensor]:
    """Stacked float32 samples of ``sequences`` (see :func:`stack_samples`)."""
    if not sequences:
        raise ValueError("no sequences to make samples of")
    return stack_samples(
        torch.cat([s.gt for s in sequences]),
        torch.cat([s.imu_rotations for s in sequences]),
        torch.cat([s.rest_pose.double().expand(len(s.gt), -1, -1) for s in sequences]),
        sequences[0].imu_joints,
        skeleton,
        imu_set,
        vision_noise_mm,
        occlusion,
        seed,
    )


def fusion_datasets(
    train: list[BenchmarkSequence], test: list[BenchmarkSequence], cfg, skeleton: Skeleton
) -> tuple[TensorSamples, TensorSamples]:
    """The engine's fusion-mode ``(train, test)`` datasets of a benchmark protocol:
    :func:`samples_of` with ``cfg``'s ``imu_set``, ``vision_noise_mm`` and ``occlusion``, the
    vision errors seeded ``cfg.seed`` for ``train`` and ``cfg.seed + 1`` for ``test``."""
    train_set, test_set = (
        TensorSamples(
            samples_of(
                seqs, skeleton, cfg.imu_set, cfg.vision_noise_mm, cfg.occlusion, cfg.seed + k
            )
        )
        for k, seqs in enumerate((train, test))
    )
    return train_set, test_set


def stack_samples(
    gt: torch.Tensor,
    imu: torch.Tensor,
    rest: torch.Tensor,
    imu_joints: tuple[int, ...],
    skeleton: Skeleton,
    imu_set: str,
    vision_noise_mm: float,
    occlusion: float,
    seed: int,
) -> dict[str, torch.Tensor]:
    """The engine's float32 samples: ``pose_gt``, ``rest_pose``, ``imu_rotations`` and
    ``imu_valid`` of ``imu_set``, and ``pose_vis``, the ground truth with the synthetic source's
    vision errors (:func:`fusepose.data.synthetic.random_poses.corrupt`: noise, occluded limb
    joints).

    Args:
        gt: ``(N, J, 3)``; imu: ``(N, K, 4)`` for the bones ``imu_joints``; rest: ``(N, J, 3)``.
    """
    from fusepose.data.synthetic.random_poses import corrupt

    joints = resolve_imu_joints(skeleton, imu_set)
    missing = [skeleton.names[j] for j in joints if j not in imu_joints]
    if missing:
        raise ValueError(f"IMU set {imu_set!r} needs IMUs on {missing}, which the data lacks")
    cols = [list(imu_joints).index(j) for j in joints]
    gt, imu, rest = gt.double(), imu[:, cols].double(), rest.double()
    keep = torch.isfinite(gt).all(-1).all(-1)
    gt, imu, rest = gt[keep], imu[keep], rest[keep]
    g = torch.Generator().manual_seed(seed)
    dummy = torch.zeros(*gt.shape[:-1], 4, dtype=torch.float32)
    dummy[..., 3] = 1.0
    noisy = corrupt(
        {"pose_gt": gt.float(), "global_rotations": dummy},
        skeleton,
        g,
        imu_set,
        vision_noise_mm=vision_noise_mm,
        occlusion=occlusion,
    )
    return {
        "pose_gt": gt.float(),
        "rest_pose": rest.float(),
        "imu_rotations": imu.float(),
        "imu_valid": torch.isfinite(imu).all(-1),
        "pose_vis": noisy["pose_vis"],
    }
