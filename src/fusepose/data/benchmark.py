"""One evaluated sequence of a benchmark dataset, in fusepose's conventions, whatever its source.

The Total Capture and Human3.6M loaders both produce :class:`BenchmarkSequence` objects: the
ground truth on the evaluation skeleton (mm, fusepose world), the IMU bones' rotations relative to
the rest pose, the subject's known rest pose, and the frame numbers into the ground-truth file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

__all__ = ["BenchmarkSequence", "index_frames"]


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
            self.dataset, self.subject, self.sequence, self.name, self.seen, self.fps,
            self.frames[index], self.gt[index], self.imu_rotations[index], self.imu_joints,
            self.rest_pose, self.cameras, dict(self.info),
        )


def index_frames(frames: torch.Tensor, wanted: torch.Tensor) -> torch.Tensor:
    """Positions in ``frames`` ``(T,)`` of the frame numbers ``wanted`` ``(N,)``; -1 where absent."""
    order = torch.argsort(frames)
    sorted_frames = frames[order]
    pos = torch.searchsorted(sorted_frames, wanted).clamp(max=max(len(frames) - 1, 0))
    if len(frames) == 0:
        return torch.full_like(wanted, -1)
    found = sorted_frames[pos] == wanted
    return torch.where(found, order[pos], torch.full_like(pos, -1))
