"""Human3.6M sequences on ``human36m17`` with virtual IMUs, as the paper evaluates them (Table V).

Human3.6M has no IMUs. As in the paper, the 8 limb IMUs are *virtual*: the exact rotations of the
ground-truth bones relative to the rest pose (canonical IK of the ground truth, so ``G_j r_j`` is
the true bone direction). Beyond the paper, ``imu_noise=True`` reads them through the studio's
simulated suit (:func:`fusepose.data.synthetic.imu_sim.simulate_imus`: noise, heading drift,
calibration error) instead. A subject's known rest pose has the median bone lengths of its
ground truth.

The ground truth comes from the learnable-triangulation labels when the root holds them (any
``*labels*.npy``), else from VideoPose3D's ``data_3d_h36m.npz``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from fusepose.data.benchmark import BenchmarkSequence
from fusepose.data.human36m.files import read_labels, read_videopose3d
from fusepose.data.protocols import HUMAN36M, Protocol
from fusepose.imu import resolve_imu_joints
from fusepose.kinematics import inverse_kinematics
from fusepose.skeleton import Skeleton

__all__ = [
    "image_path",
    "find_sources",
    "load_ground_truth",
    "eval_sequences",
    "load_split",
    "virtual_imus",
]

FPS = 50.0


def image_path(root, subject: str, action: str, camera: str, frame: int) -> Path:
    """The image of ``frame`` (0-based) of a view:
    ``processed/<S>/<action>/imageSequence[-undistorted]/<camera>/img_%06d.jpg`` numbered
    ``frame + 1``, the undistorted one when both exist.

    Raises:
        FileNotFoundError: neither exists, naming both.
    """
    base = Path(root) / "processed" / subject / action
    name = f"img_{frame + 1:06d}.jpg"
    for folder in ("imageSequence-undistorted", "imageSequence"):
        path = base / folder / camera / name
        if path.is_file():
            return path
    raise FileNotFoundError(
        f"Human3.6M {root}: no image of {subject} {action} camera {camera} frame {frame}: looked "
        f"for processed/{subject}/{action}/imageSequence[-undistorted]/{camera}/{name}"
    )


def find_sources(root: str | os.PathLike) -> tuple[Path | None, Path | None]:
    """``(labels .npy, data_3d_h36m.npz)`` under ``root`` (case-insensitive names; None: absent).

    Raises:
        FileNotFoundError: neither is there.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"Human3.6M root {root} is not a folder")
    labels, npz = [], []
    for folder, _, files in os.walk(root, followlinks=True):
        for name in files:
            low = name.lower()
            if low.endswith(".npy") and "labels" in low:
                labels.append(Path(folder) / name)
            elif low == "data_3d_h36m.npz":
                npz.append(Path(folder) / name)
    if not labels and not npz:
        raise FileNotFoundError(
            f"Human3.6M {root}: no ground truth: looked for the learnable-triangulation labels "
            "(a '*labels*.npy', e.g. human36m-multiview-labels-GTbboxes.npy) or VideoPose3D's "
            "'data_3d_h36m.npz' (any capitalisation); see DATASETS.md"
        )
    for found, what in ((labels, "labels files"), (npz, "data_3d_h36m.npz files")):
        if len(found) > 1:
            raise FileNotFoundError(
                f"Human3.6M {root}: several {what}: " + ", ".join(str(p) for p in sorted(found)[:4])
            )
    return (labels[0] if labels else None), (npz[0] if npz else None)


def load_ground_truth(
    root,
) -> tuple[dict[tuple[str, str], tuple[torch.Tensor, torch.Tensor]], dict]:
    """``(subject, action) -> (frames (N,), poses (N, 17, 3) mm)``, sorted by frame, and the
    provenance (which file; the cameras and the ``(N, V, 4)`` top-left-bottom-right boxes when
    the labels hold them)."""
    labels_path, npz_path = find_sources(root)
    out: dict[tuple[str, str], tuple[torch.Tensor, torch.Tensor]] = {}
    boxes: dict[tuple[str, str], torch.Tensor] = {}
    if labels_path is not None:
        lab = read_labels(labels_path)
        keys = lab.subject_idx * len(lab.actions) + lab.action_idx
        for key in np.unique(keys):
            rows = np.nonzero(keys == key)[0]
            rows = rows[np.argsort(lab.frame_idx[rows], kind="stable")]
            s, a = lab.subjects[key // len(lab.actions)], lab.actions[key % len(lab.actions)]
            out[(s, a)] = (
                torch.from_numpy(lab.frame_idx[rows]),
                torch.from_numpy(np.ascontiguousarray(lab.keypoints[rows])),
            )
            boxes[(s, a)] = torch.from_numpy(np.ascontiguousarray(lab.boxes[rows]))
        return out, {
            "boxes": boxes,
            "source": str(labels_path),
            "cameras": lab.cameras,
            "camera_names": lab.camera_names,
        }
    for s, actions in read_videopose3d(npz_path).items():
        for a, pos in actions.items():
            out[(s, a)] = (torch.arange(pos.shape[0]), pos)
    return out, {"source": str(npz_path), "cameras": None, "boxes": {}}


def virtual_imus(
    gt: torch.Tensor,
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    noise: bool = False,
    seed: int = 0,
    fps: float = FPS,
) -> torch.Tensor:
    """``(T, 8, 4)`` the limb IMUs' ``G_j`` from the ground truth ``(T, J, 3)``: exact (canonical
    IK), or through the studio's simulated suit when ``noise``."""
    joints = resolve_imu_joints(skeleton, "limbs8")
    _, G = inverse_kinematics(gt.double(), rest_pose.double(), skeleton, return_global=True)
    if not noise:
        return G[:, list(joints)]
    from fusepose.data.motion import MotionSequence
    from fusepose.data.synthetic.imu_sim import simulate_imus

    lengths = skeleton.bone_lengths(rest_pose.double())
    motion = MotionSequence(skeleton, gt.double(), G, lengths, fps)
    return simulate_imus(motion, "limbs8", seed=seed).read()


def load_split(
    root,
    subjects,
    protocol: Protocol = HUMAN36M,
    skeleton: Skeleton | None = None,
    stride: int | None = None,
    imu_noise: bool = False,
    seed: int = 0,
) -> tuple[list[BenchmarkSequence], list[str]]:
    """The sequences of ``subjects`` (every ``stride``-th frame), and notes on skipped ones."""
    skeleton = skeleton or Skeleton.preset("human36m17")
    gt_all, source = load_ground_truth(root)
    step = protocol.stride if stride is None else int(stride)
    joints = resolve_imu_joints(skeleton, "limbs8")
    notes, seqs = [], []
    available = {s for s, _ in gt_all}
    missing = [s for s in subjects if s not in available]
    if missing:
        raise FileNotFoundError(
            f"{source['source']}: no ground truth for the subjects {missing}; "
            f"it has {sorted(available)}"
        )
    for k, subject in enumerate(subjects):
        keys = sorted(a for s, a in gt_all if s == subject)
        all_poses = torch.cat([gt_all[(subject, a)][1] for a in keys]).double()
        rest = skeleton.rest_pose(skeleton.estimate_bone_lengths(all_poses))
        cams = (source["cameras"] or {}).get(subject)
        for i, action in enumerate(keys):
            why = protocol.skip_reason(subject, action)
            if why:
                notes.append(f"{subject} {action} skipped: {why}")
                continue
            frames, poses = gt_all[(subject, action)]
            sel = torch.arange(0, len(frames), step)
            gt = poses[sel].double()
            imu = virtual_imus(gt, rest, skeleton, imu_noise, seed=seed + 1000 * k + i)
            seqs.append(
                BenchmarkSequence(
                    dataset="human36m",
                    subject=subject,
                    sequence=action,
                    name=action.split("-")[0].split(" ")[0],
                    seen=protocol.is_seen(subject),
                    fps=FPS,
                    frames=frames[sel],
                    gt=gt,
                    imu_rotations=imu,
                    imu_joints=joints,
                    rest_pose=rest,
                    cameras=cams,
                    info={
                        "source": source["source"],
                        "imu_noise": imu_noise,
                        "boxes": source["boxes"][(subject, action)][sel]
                        if (subject, action) in source["boxes"]
                        else None,
                    },
                )
            )
    return seqs, notes


def eval_sequences(
    root, protocol: Protocol = HUMAN36M, skeleton: Skeleton | None = None, imu_noise: bool = False
) -> list[BenchmarkSequence]:
    """The protocol's test sequences (S9, S11 less the damaged ones)."""
    seqs, _ = load_split(root, protocol.test_subjects, protocol, skeleton, imu_noise=imu_noise)
    return seqs
