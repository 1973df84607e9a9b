"""The engine's ``totalcapture`` data source: the paper's train and test splits as samples.

Fusion mode (``fusepose train -p totalcapture --set mode=fusion --set data.root=DIR``): each frame
is a sample with the real IMUs (Eq. 5 on the ``.sensors`` files), the ground truth, the subject's
rest pose (the BVH's bone lengths, else the ground truth's median) and a vision pose made from the
ground truth with the synthetic source's error model (``data.vision_noise_mm``, ``data.occlusion``:
Gaussian noise and occluded limb joints), since the dataset ships no 3D estimate. End-to-end mode
reads the videos' crops (:mod:`fusepose.data.crops`).
"""

from __future__ import annotations

import torch

from fusepose.data.benchmark import BenchmarkSequence
from fusepose.data.totalcapture.layout import TotalCaptureTree
from fusepose.data.totalcapture.sequences import load_sequence
from fusepose.evaluation.protocols import TOTALCAPTURE, Protocol
from fusepose.imu import resolve_imu_joints
from fusepose.skeleton import Skeleton

__all__ = ["training_splits", "test_sequences", "train_sequences", "samples_of"]


def _subject_number(name: str) -> int:
    return int(name.lstrip("Ss"))


def test_sequences(root, protocol: Protocol = TOTALCAPTURE, skeleton: Skeleton | None = None,
                   rest: str = "bvh") -> list[BenchmarkSequence]:
    """Every test sequence of the protocol (every ``protocol.stride``-th frame)."""
    tree = TotalCaptureTree(root) if not isinstance(root, TotalCaptureTree) else root
    return [load_sequence(tree, _subject_number(s), q, skeleton, protocol, rest=rest)
            for s in protocol.test_subjects for q in protocol.test_sequences]


def train_sequences(root, protocol: Protocol = TOTALCAPTURE, skeleton: Skeleton | None = None,
                    rest: str = "auto") -> list[BenchmarkSequence]:
    """Every training sequence of the protocol, all frames."""
    tree = TotalCaptureTree(root) if not isinstance(root, TotalCaptureTree) else root
    return [load_sequence(tree, _subject_number(s), q, skeleton, protocol, stride=1, rest=rest)
            for s in protocol.train_subjects for q in protocol.train_sequences]


def samples_of(sequences: list[BenchmarkSequence], skeleton: Skeleton, imu_set: str,
               vision_noise_mm: float, occlusion: float, seed: int) -> dict[str, torch.Tensor]:
    """Stacked float32 samples: ``pose_gt``, ``rest_pose``, ``imu_rotations``, ``imu_valid``,
    ``pose_vis`` (ground truth with the synthetic source's vision errors)."""
    from fusepose.engine.synthetic import corrupt

    if not sequences:
        raise ValueError("no sequences to make samples of")
    joints = resolve_imu_joints(skeleton, imu_set)
    all_joints = sequences[0].imu_joints
    missing = [skeleton.names[j] for j in joints if j not in all_joints]
    if missing:
        raise ValueError(f"IMU set {imu_set!r} needs IMUs on {missing}, which the data lacks")
    cols = [all_joints.index(j) for j in joints]
    gt = torch.cat([s.gt for s in sequences]).double()
    imu = torch.cat([s.imu_rotations[:, cols] for s in sequences]).double()
    rest = torch.cat([s.rest_pose.double().expand(len(s.gt), -1, -1) for s in sequences])
    keep = torch.isfinite(gt).all(-1).all(-1)
    gt, imu, rest = gt[keep], imu[keep], rest[keep]
    g = torch.Generator().manual_seed(seed)
    dummy = torch.zeros(*gt.shape[:-1], 4, dtype=gt.dtype)
    dummy[..., 3] = 1.0
    noisy = corrupt({"pose_gt": gt.float(), "global_rotations": dummy.float()}, skeleton, g,
                    imu_set, vision_noise_mm=vision_noise_mm, occlusion=occlusion)
    valid = torch.isfinite(imu).all(-1)
    return {"pose_gt": gt.float(), "rest_pose": rest.float(), "imu_rotations": imu.float(),
            "imu_valid": valid, "pose_vis": noisy["pose_vis"]}


def training_splits(cfg, mode: str, skeleton: Skeleton):
    """``(train, test)`` datasets of the paper's Total Capture protocol for the engine."""
    from fusepose.engine.data import TensorSamples

    if cfg.skeleton != "totalcapture16":
        raise ValueError("Total Capture is evaluated on totalcapture16; set data.skeleton=totalcapture16")
    tree = TotalCaptureTree(cfg.root)
    train = train_sequences(tree, skeleton=skeleton)
    test = test_sequences(tree, skeleton=skeleton, rest="auto")
    if mode == "fusion":
        return tuple(
            TensorSamples(samples_of(seqs, skeleton, cfg.imu_set, cfg.vision_noise_mm,
                                     cfg.occlusion, cfg.seed + k))
            for k, seqs in enumerate((train, test))
        )
    from fusepose.data.crops import video_crop_splits

    return video_crop_splits("totalcapture", tree, train, test, cfg, skeleton)
