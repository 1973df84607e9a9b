"""The paper's experiment on a studio: the AlgTri baseline and the fusions on the test split.

:func:`evaluate_studio` runs NaiveFuse, KineFuse and (given a trained model) AdaDeepFuse on every
test performance of a :class:`~fusepose.data.synthetic.studio.Studio` and collects an
:class:`~fusepose.evaluation.ExperimentResult` for the report.

The kinematic fusions need the subject's rest pose. The paper uses known bone lengths; by default
we estimate them from the capture itself: per bone, the median over every frame filmed of the
subject (all its performances, both splits) of the triangulated length, which is what a user
without a body scan has. Left and right are estimated apart: real bodies are not symmetric (the
CMU clips' skeletons differ left to right by up to 15 mm in the upper arm and thigh), and a
symmetric estimate puts that difference into every frame that KineFuse rebuilds.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from fusepose.data.synthetic.studio import Studio, StudioSequence
from fusepose.evaluation import ExperimentResult, SequenceResult
from fusepose.fusion import kine_fuse, naive_fuse

#: ``fn(pose_vis (T, J, 3), imu_rotations (T, K, 4), rest_pose (J, 3)) -> (T, J, 3)``
PoseFusion = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def subject_rest_poses(studio: Studio, lengths: str = "estimated") -> dict[str, torch.Tensor]:
    """Subject name -> the ``(J, 3)`` rest pose given to the kinematic fusions.

    Args:
        studio: the studio; every sequence of a subject (training and test) is pooled.
        lengths: ``"estimated"`` (per bone, the median of the AlgTri lengths over all the
            subject's frames, left and right apart) or ``"known"`` (the subject's true lengths,
            as in the paper).
    """
    if lengths not in ("estimated", "known"):
        raise ValueError(f"lengths must be 'estimated' or 'known', got {lengths!r}")
    by_subject: dict[str, list[StudioSequence]] = {}
    for seq in studio.sequences:
        by_subject.setdefault(seq.subject, []).append(seq)
    out = {}
    for subject, seqs in by_subject.items():
        skeleton = seqs[0].motion.skeleton
        if lengths == "known":
            bone_lengths = seqs[0].motion.bone_lengths.to(seqs[0].vision)
        else:
            bone_lengths = skeleton.estimate_bone_lengths(torch.cat([s.vision for s in seqs]))
        out[subject] = skeleton.rest_pose(bone_lengths)
    return out


def evaluate_studio(
    studio: Studio,
    threshold: float = 0.25,
    lengths: str = "estimated",
    adadeepfuse: PoseFusion | None = None,
    split: str = "test",
) -> ExperimentResult:
    """Baseline and fusions on every performance of ``split``.

    Returns:
        :class:`ExperimentResult` with method keys ``baseline``, ``naivefuse``, ``kinefuse`` and,
        when ``adadeepfuse`` is given, ``adadeepfuse``.
    """
    results = []
    skeleton = studio.sequences[0].motion.skeleton
    joints = studio.imu_joints
    rests = subject_rest_poses(studio, lengths)
    for seq in studio.split(split):
        rest = rests[seq.subject]
        poses = {
            "baseline": seq.vision,
            "naivefuse": naive_fuse(seq.vision, seq.imu_rotations, joints, rest, skeleton, threshold).pose,
            "kinefuse": kine_fuse(seq.vision, seq.imu_rotations, joints, rest, skeleton, threshold).pose,
        }
        if adadeepfuse is not None:
            with torch.no_grad():
                poses["adadeepfuse"] = adadeepfuse(seq.vision, seq.imu_rotations, rest)
        results.append(
            SequenceResult(
                name=seq.name, subject=seq.subject, seen=seq.seen, fps=seq.motion.fps,
                gt=seq.motion.positions, poses=poses, imu_rotations=seq.imu_rotations,
                rest_pose=rest, detections=seq.detections.points, cameras=studio.cameras,
                part=seq.part,
            )
        )
    info = {
        "threshold_rad": threshold,
        "bone_lengths": lengths,
        "imu_set": studio.config.imus if isinstance(studio.config.imus, str) else list(studio.config.imus),
        "views": len(studio.cameras),
        "seed": studio.config.seed,
        "test_frames": sum(int(s.gt.shape[0]) for s in results),
    }
    return ExperimentResult(skeleton=skeleton, imu_joints=joints, sequences=results, info=info)
