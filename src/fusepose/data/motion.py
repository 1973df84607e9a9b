"""A motion sequence on a fusepose skeleton: what every motion source (BVH files, the procedural
generator) hands to the rest of the library.

Conventions (docs/conventions.md): millimetres, a z-up world, xyzw unit quaternions.
``global_rotations`` holds each bone's rotation *relative to the skeleton's rest pose* ``G_j``
**with twist**, so that ``G_j r_j`` is parallel to the bone ``p_j - p_pa(j)`` (``r_j`` the rest
bone of ``skeleton.rest_pose(bone_lengths)``) and ``G_j`` also says how the segment is turned
about the bone, which is what an IMU on that segment measures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import torch

from fusepose.rotations import (
    quat_angle,
    quat_apply,
    quat_conj,
    quat_mul,
    quat_slerp,
    vector_angle,
)
from fusepose.skeleton import Skeleton


@dataclass(frozen=True)
class MotionSequence:
    """``T`` frames of one subject on a :class:`fusepose.Skeleton` of ``J`` joints.

    Attributes:
        skeleton: the joint tree (a preset such as ``totalcapture16``, or any skeleton).
        positions: ``(T, J, 3)`` joint positions, mm, z-up world.
        global_rotations: ``(T, J, 4)`` xyzw, ``G_j``: bone ``j``'s rotation relative to the rest
            pose, twist included. The root's entry is the pelvis orientation relative to rest
            (the paper's canonical IK sets it to the identity).
        bone_lengths: ``(J,)`` mm, root 0, of the subject (the rest pose is
            ``skeleton.rest_pose(bone_lengths)``).
        fps: frames per second.
        name: the sequence's name (e.g. the file stem).
        subject: the subject's identifier.
        meta: free-form provenance (source file, units, joint map, ...), carried unchanged
            by :meth:`to`, :meth:`slice` and :meth:`resample`.
    """

    skeleton: Skeleton
    positions: torch.Tensor
    global_rotations: torch.Tensor
    bone_lengths: torch.Tensor
    fps: float
    name: str = ""
    subject: str = ""
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        j = self.skeleton.num_joints
        if self.positions.ndim != 3 or self.positions.shape[1:] != (j, 3):
            raise ValueError(
                f"positions must have shape (T, {j}, 3), got {tuple(self.positions.shape)}"
            )
        t = self.positions.shape[0]
        if tuple(self.global_rotations.shape) != (t, j, 4):
            raise ValueError(
                f"global_rotations must have shape ({t}, {j}, 4), got "
                f"{tuple(self.global_rotations.shape)}"
            )
        if tuple(self.bone_lengths.shape) != (j,):
            raise ValueError(
                f"bone_lengths must have shape ({j},), got {tuple(self.bone_lengths.shape)}"
            )
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")

    # -- facts --------------------------------------------------------------------------------

    @property
    def num_frames(self) -> int:
        return self.positions.shape[0]

    def __len__(self) -> int:
        return self.num_frames

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def rest_pose(self) -> torch.Tensor:
        """The subject's rest T-pose ``(J, 3)`` mm in the body frame (z up, facing +y)."""
        return self.skeleton.rest_pose(self.bone_lengths)

    def rest_bones(self) -> torch.Tensor:
        """Rest bone vectors ``r_j`` ``(J, 3)`` mm (root 0)."""
        return self.skeleton.bone_vectors(self.rest_pose())

    def rotation_residual(self) -> torch.Tensor:
        """Angle in radians between ``G_j r_j`` and the observed bone, ``(T, J)`` (root 0).

        Zero for a rigid bone whose rotation was measured on the segment carrying it.
        """
        rest = self.rest_bones().to(self.positions).expand_as(self.positions)
        rotated = quat_apply(self.global_rotations, rest)
        res = vector_angle(rotated, self.skeleton.bone_vectors(self.positions))
        res[:, self.skeleton.root] = 0.0
        return res

    # -- transforms ---------------------------------------------------------------------------

    def to(
        self, dtype: torch.dtype | None = None, device: torch.device | str | None = None
    ) -> MotionSequence:
        """The same sequence with its tensors in ``dtype`` and/or on ``device``."""
        return replace(
            self,
            positions=self.positions.to(device=device, dtype=dtype),
            global_rotations=self.global_rotations.to(device=device, dtype=dtype),
            bone_lengths=self.bone_lengths.to(device=device, dtype=dtype),
        )

    def slice(self, start: int = 0, stop: int | None = None, step: int = 1) -> MotionSequence:
        """Frames ``start:stop:step`` (Python slice rules); ``fps`` is divided by ``step``."""
        if step < 1:
            raise ValueError(f"step must be a positive integer, got {step}")
        sl = slice(start, stop, step)
        out = replace(
            self,
            positions=self.positions[sl],
            global_rotations=self.global_rotations[sl],
            fps=self.fps / step,
        )
        if out.num_frames == 0:
            raise ValueError(f"slice({start}, {stop}, {step}) of {self.num_frames} frames is empty")
        return out

    def resample(self, fps: float) -> MotionSequence:
        """The sequence at another frame rate, over the same time span.

        Frame ``k`` is at ``k / fps`` seconds; there are ``floor(duration * fps) + 1`` of them.
        Positions are interpolated linearly, rotations by slerp (shorter arc), between the two
        nearest source frames; vectorised over frames and joints.
        """
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        n = math.floor(self.duration * fps + 1e-6) + 1
        src = torch.arange(n, dtype=torch.float64) * (self.fps / fps)
        src = src.clamp(max=self.num_frames - 1)
        lo = src.floor().long().clamp(max=max(self.num_frames - 2, 0))
        hi = (lo + 1).clamp(max=self.num_frames - 1)
        w = (src - lo).to(self.positions)
        dev = self.positions.device
        lo, hi, w = lo.to(dev), hi.to(dev), w.to(dev)
        pos = torch.lerp(self.positions[lo], self.positions[hi], w[:, None, None])
        rot = quat_slerp(self.global_rotations[lo], self.global_rotations[hi], w[:, None])
        return replace(self, positions=pos, global_rotations=rot, fps=float(fps))

    def bone_length_std(self) -> torch.Tensor:
        """Standard deviation over frames of each bone's length ``(J,)`` mm (0 for rigid)."""
        return self.skeleton.bone_lengths(self.positions).std(dim=0, correction=0)

    def angular_speed(self) -> torch.Tensor:
        """Angle per second between consecutive frames of each ``G_j``, ``(T - 1, J)`` rad/s."""
        delta = quat_mul(quat_conj(self.global_rotations[:-1]), self.global_rotations[1:])
        return quat_angle(delta) * self.fps
