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
from fusepose.evaluation.results import ExperimentResult, SequenceResult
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
            "naivefuse": naive_fuse(
                seq.vision, seq.imu_rotations, joints, rest, skeleton, threshold
            ).pose,
            "kinefuse": kine_fuse(
                seq.vision, seq.imu_rotations, joints, rest, skeleton, threshold
            ).pose,
        }
        if adadeepfuse is not None:
            with torch.no_grad():
                poses["adadeepfuse"] = adadeepfuse(seq.vision, seq.imu_rotations, rest)
        results.append(
            SequenceResult(
                name=seq.name,
                subject=seq.subject,
                seen=seq.seen,
                fps=seq.motion.fps,
                gt=seq.motion.positions,
                poses=poses,
                imu_rotations=seq.imu_rotations,
                rest_pose=rest,
                detections=seq.detections.points,
                cameras=studio.cameras,
                part=seq.part,
            )
        )
    info = {
        "threshold_rad": threshold,
        "bone_lengths": lengths,
        "imu_set": studio.config.imus
        if isinstance(studio.config.imus, str)
        else list(studio.config.imus),
        "views": len(studio.cameras),
        "seed": studio.config.seed,
        "test_frames": sum(int(s.gt.shape[0]) for s in results),
    }
    return ExperimentResult(skeleton=skeleton, imu_joints=joints, sequences=results, info=info)


def film_whole_clips(config, clips, progress: Callable[[str], None] | None = None) -> Studio:
    """A studio of real clips, each filmed whole (not halved) at ``config.clip_headings``
    headings: a ``train`` sequence (every ``clip_train_stride``-th frame) and a ``test`` one
    (every ``test_stride``-th) per heading, named after the clip (the subject: the clip too).
    What :func:`leave_one_clip_out` trains on (the other clips) and tests on (the held-out one).
    """
    from fusepose.data.synthetic.rig import studio_rig
    from fusepose.data.synthetic.studio import centred, observe, turned
    from fusepose.imu import resolve_imu_joints

    cameras = studio_rig(seed=config.seed)
    headings = torch.Generator().manual_seed(config.seed * 1000 + 899)
    period, n = 360.0 / len(cameras), config.clip_headings
    sequences = []
    for k, clip in enumerate(clips):
        clip = centred(clip.resample(config.fps) if clip.fps != config.fps else clip)
        name = clip.name or f"clip{k}"
        drawn = float(torch.rand((), generator=headings, dtype=torch.float64)) * period
        first = drawn if config.clip_heading_deg is None else config.clip_heading_deg
        for h in range(n):
            heading = first + period * h / n
            placed = turned(clip, heading)
            parts = (
                ("train", placed.slice(0, None, config.clip_train_stride)),
                ("test", placed.slice(0, None, config.test_stride)),
            )
            for j, (split, part) in enumerate(parts):
                seed = config.seed * 1000 + 900 + 2 * (k * n + h) + j
                seq = observe(part, cameras, config, seed, name, name, False, split)
                seq.part = f"heading {heading:.0f} deg" if n > 1 else ""
                sequences.append(seq)
        if progress:
            progress(name)
    joints = resolve_imu_joints(sequences[0].motion.skeleton, config.imus)
    return Studio(config, cameras, [], sequences, joints)


def leave_one_clip_out(
    clip_studio: Studio,
    train_fold: Callable[[Studio, list[str]], PoseFusion],
    threshold: float = 0.25,
    lengths: str = "estimated",
    progress: Callable[[str], None] | None = None,
) -> tuple[ExperimentResult, dict[str, dict]]:
    """Each clip in turn held out: ``train_fold(clip_studio, training clip names)`` gives the
    fold's AdaDeepFuse, evaluated (with the baseline and the fusions) on the held-out clip only.

    Returns:
        ``(result, per_clip)``: every clip's test sequences, each fused by its own fold's model,
        as one :class:`ExperimentResult`, and per clip name the :func:`compute_metrics` dict of
        that clip alone.
    """
    from fusepose.evaluation.results import compute_metrics

    names = list(dict.fromkeys(s.name for s in clip_studio.sequences))
    if len(names) < 2:
        raise ValueError(f"leave-one-clip-out needs at least 2 clips, got {len(names)}")
    sequences, per_clip = [], {}
    for name in names:
        others = [n for n in names if n != name]
        fusion = train_fold(clip_studio, others)
        fold = evaluate_studio(_only(clip_studio, name), threshold, lengths, fusion)
        per_clip[name] = compute_metrics(fold)
        sequences.extend(fold.sequences)
        if progress:
            progress(name)
    info = dict(
        fold.info,
        test_frames=sum(int(s.gt.shape[0]) for s in sequences),
        protocol="leave-one-clip-out",
    )
    return ExperimentResult(fold.skeleton, fold.imu_joints, sequences, info=info), per_clip


def _only(studio: Studio, name: str) -> Studio:
    return clips_of(studio, [name])


def clips_of(studio: Studio, names: list[str]) -> Studio:
    """The studio with only the sequences of clips ``names`` (rest poses pooled from them)."""
    from dataclasses import replace

    return replace(studio, sequences=[s for s in studio.sequences if s.name in names])
