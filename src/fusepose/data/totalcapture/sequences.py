"""A Total Capture sequence on the ``totalcapture16`` skeleton: ground truth, IMUs, rest pose.

- Joints (the evaluation skeleton, from the Vicon joints): root=Hips, belly=Spine,
  neck=Neck, nose=Head, the hips/knees/ankles = UpLeg/Leg/Foot, the shoulders/elbows/wrists =
  Arm/ForeArm/Hand (the shoulders are the ``Arm`` joints, not the ``Shoulder`` ones).
- IMUs: the limb sensors on the bones they move: ``R_UpLeg`` on ``rhip -> rkne``, ``R_LowLeg`` on
  ``rkne -> rank``, ``L_UpArm`` on ``lsho -> lelb``, ``L_LowArm`` on ``lelb -> lwri``... Each
  reading becomes the segment's world orientation by Eq. 5 (:func:`fusepose.imu.calibrate` with
  the ``calib_imu_ref`` / ``calib_imu_bone`` offsets), then a rotation relative to fusepose's rest
  T-pose: ``G_j = q_bw (x) S_j`` with ``S_j`` the least rotation taking the rest bone's direction
  onto the bone's direction *in its segment frame*, measured on the ground truth (the mean over
  frames of ``R_seg(t)^T (p_child(t) - p_parent(t))``), so ``G_j r_j`` follows the bone.
- Rest pose: the subject's bone lengths from the BVH's OFFSETs (inches; the paper's known
  lengths), the distance between the two Vicon joints of each bone in the BVH rest pose.
- Synchronisation: ground truth and IMU streams are cut to a common length by
  :func:`fusepose.data.protocols.align_streams` (``align="start"`` or ``"end"``).
"""

from __future__ import annotations

import torch

from fusepose.data.benchmark import BenchmarkSequence
from fusepose.data.protocols import TOTALCAPTURE, Protocol, align_streams, tc_short_name
from fusepose.data.totalcapture.files import (
    read_cameras,
    read_gt_orientations,
    read_gt_positions,
    read_imu_offsets,
    read_sensors,
)
from fusepose.data.totalcapture.layout import TotalCaptureTree
from fusepose.imu import calibrate, relative_to_rest, resolve_imu_joints
from fusepose.io.errors import FormatError
from fusepose.rotations import quat_apply, quat_between, quat_conj
from fusepose.skeleton import Skeleton

__all__ = ["JOINT_MAP", "IMU_SENSORS", "load_sequence", "bvh_rest_pose", "imu_rest_alignment"]

#: totalcapture16 joint -> Vicon joint.
JOINT_MAP = {
    "root": "Hips",
    "rhip": "RightUpLeg",
    "rkne": "RightLeg",
    "rank": "RightFoot",
    "lhip": "LeftUpLeg",
    "lkne": "LeftLeg",
    "lank": "LeftFoot",
    "belly": "Spine",
    "neck": "Neck",
    "nose": "Head",
    "lsho": "LeftArm",
    "lelb": "LeftForeArm",
    "lwri": "LeftHand",
    "rsho": "RightArm",
    "relb": "RightForeArm",
    "rwri": "RightHand",
}

#: Joint owning an IMU bone -> (Xsens sensor, Vicon joint whose frame is the bone's segment).
IMU_SENSORS = {
    "rkne": ("R_UpLeg", "RightUpLeg"),
    "rank": ("R_LowLeg", "RightLeg"),
    "lkne": ("L_UpLeg", "LeftUpLeg"),
    "lank": ("L_LowLeg", "LeftLeg"),
    "relb": ("R_UpArm", "RightArm"),
    "rwri": ("R_LowArm", "RightForeArm"),
    "lelb": ("L_UpArm", "LeftArm"),
    "lwri": ("L_LowArm", "LeftForeArm"),
}

FPS = 60.0


def _columns(names: tuple[str, ...], wanted: list[str], path) -> list[int]:
    low = [n.lower() for n in names]
    missing = [w for w in wanted if w.lower() not in low]
    if missing:
        raise FormatError(f"{path}:1: the header lacks the joints {missing}")
    return [low.index(w.lower()) for w in wanted]


def imu_rest_alignment(
    skeleton: Skeleton,
    joints: tuple[int, ...],
    positions: torch.Tensor,
    orientations: torch.Tensor,
    names: tuple[str, ...],
    path="ground truth",
) -> torch.Tensor:
    """``(K, 4)`` ``S_j``: the least rotation taking fusepose's rest direction of each IMU bone onto
    the bone's direction in its segment frame (mean over the ground-truth frames).

    Args:
        positions: ``(T, 21, 3)`` Vicon joints, fusepose world; orientations ``(T, 21, 4)``.
    """
    rest_dirs = skeleton.bone_vectors(skeleton.rest_pose().double())[list(joints)]
    out = []
    for j, d in zip(joints, rest_dirs, strict=True):
        name = skeleton.names[j]
        parent = skeleton.names[skeleton.parents[j]]
        seg, child, par = _columns(
            names, [IMU_SENSORS[name][1], JOINT_MAP[name], JOINT_MAP[parent]], path
        )
        bone = positions[:, child] - positions[:, par]
        local = quat_apply(quat_conj(orientations[:, seg]), bone)
        local = local / local.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        v = torch.nanmean(local, dim=0)
        out.append(quat_between(d / d.norm(), v / v.norm()))
    return torch.stack(out)


def bvh_rest_pose(path, skeleton: Skeleton) -> torch.Tensor:
    """The ``(J, 3)`` rest pose with the subject's bone lengths from a Total Capture BVH
    (inches)."""
    from fusepose.data.bvh import read_bvh

    motion = read_bvh(path, scale_to_mm=25.4, up="+y", forward="+z", dtype=torch.float64)
    rest = motion.rest_positions()
    idx = [motion.index(JOINT_MAP[n]) for n in skeleton.names]
    pts = rest[idx]
    lengths = torch.zeros(skeleton.num_joints, dtype=torch.float64)
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            lengths[j] = (pts[j] - pts[p]).norm()
    return skeleton.rest_pose(lengths)


def _imu_rotations(
    tree: TotalCaptureTree, subject: int, sequence: str, skeleton: Skeleton, joints: tuple[int, ...]
) -> tuple[torch.Tensor, dict]:
    """``(Ti, K, 4)`` world bone orientations ``q_bw`` of the IMU bones (Eq. 5)."""
    sensors_path = tree.sensors(subject, sequence)
    stream = read_sensors(sensors_path)
    ref_path, bone_path = tree.imu_ref(subject, sequence), tree.imu_bone(subject, sequence)
    ref = {k.lower(): v for k, v in read_imu_offsets(ref_path, to_world=True).items()}
    bone = {k.lower(): v for k, v in read_imu_offsets(bone_path).items()}
    sensors = [IMU_SENSORS[skeleton.names[j]][0] for j in joints]
    for table, path in ((ref, ref_path), (bone, bone_path)):
        missing = [s for s in sensors if s.lower() not in table]
        if missing:
            raise FormatError(f"{path}:1: no offsets for the sensors {missing}")
    q_ref = torch.stack([ref[s.lower()] for s in sensors])
    q_bone = torch.stack([bone[s.lower()] for s in sensors])
    q_bw = calibrate(stream.select(sensors), q_ref, q_bone)
    return q_bw, {"sensors": str(sensors_path), "imu_frames": stream.num_frames}


def load_sequence(
    root_or_tree: str | TotalCaptureTree,
    subject: int,
    sequence: str,
    skeleton: Skeleton | None = None,
    protocol: Protocol = TOTALCAPTURE,
    stride: int | None = None,
    rest: str = "bvh",
) -> BenchmarkSequence:
    """Load one sequence: aligned ground truth and IMUs, every ``stride``-th frame.

    Args:
        root_or_tree: the dataset root or a :class:`TotalCaptureTree` of it.
        subject: ``1`` .. ``5``; sequence: ``"walking2"`` (any case).
        skeleton: ``totalcapture16`` (the default).
        protocol: gives ``align`` and (when ``stride`` is None) the stride.
        stride: frame step; 1 for every frame.
        rest: ``"bvh"`` (the BVH's bone lengths; an error without a BVH), ``"gt"`` (the median
            ground-truth lengths), or ``"auto"`` (the BVH when present, else ``"gt"``).

    Returns:
        :class:`~fusepose.data.benchmark.BenchmarkSequence` with the 8 limb IMUs; ``frames`` index
        the ground-truth file.
    """
    tree = (
        root_or_tree
        if isinstance(root_or_tree, TotalCaptureTree)
        else TotalCaptureTree(root_or_tree)
    )
    skeleton = skeleton or Skeleton.preset("totalcapture16")
    sequence = sequence.lower()
    joints = resolve_imu_joints(skeleton, "limbs8")
    pos_path = tree.gt_positions(subject, sequence)
    ori_path = tree.gt_orientations(subject, sequence)
    names, positions = read_gt_positions(pos_path)
    names_o, orientations = read_gt_orientations(ori_path)
    if len(names_o) != len(names) or positions.shape[0] != orientations.shape[0]:
        raise FormatError(
            f"{ori_path}:1: {orientations.shape[0]} frames of {len(names_o)} joints, but "
            f"{pos_path} has {positions.shape[0]} frames of {len(names)} joints"
        )
    # Reorder the orientation columns like the positions'.
    orientations = orientations[:, _columns(names_o, list(names), ori_path)]
    q_bw, imu_info = _imu_rotations(tree, subject, sequence, skeleton, joints)
    n, offsets = align_streams({"gt": positions.shape[0], "imu": q_bw.shape[0]}, protocol.align)
    step = protocol.stride if stride is None else int(stride)
    k = torch.arange(0, n, step)
    gt_frames = k + offsets["gt"]
    S = imu_rest_alignment(skeleton, joints, positions, orientations, names, pos_path)
    G = relative_to_rest(q_bw[k + offsets["imu"]], quat_conj(S))
    cols = _columns(names, [JOINT_MAP[n_] for n_ in skeleton.names], pos_path)
    gt = positions[gt_frames][:, cols]
    rest_pose, rest_source = None, None
    bvh = tree.bvh(subject, sequence, required=False) or tree.any_bvh(subject)
    if rest in ("bvh", "auto") and bvh is not None:
        rest_pose, rest_source = bvh_rest_pose(bvh, skeleton), str(bvh)
    elif rest == "bvh":
        tree.bvh(subject, sequence)  # raises the clear missing-file error
    if rest_pose is None and rest in ("gt", "auto"):
        rest_pose = skeleton.rest_pose(skeleton.estimate_bone_lengths(positions[:, cols]))
        rest_source = "ground-truth median"
    subject_name = f"S{subject}"
    info = {
        "gt_frames": int(positions.shape[0]),
        **imu_info,
        "align": protocol.align,
        "common_frames": n,
        "offsets": offsets,
        "rest": rest_source,
    }
    return BenchmarkSequence(
        dataset="totalcapture",
        subject=subject_name,
        sequence=sequence,
        name=tc_short_name(sequence),
        seen=protocol.is_seen(subject_name),
        fps=FPS,
        frames=gt_frames,
        gt=gt,
        imu_rotations=G,
        imu_joints=joints,
        rest_pose=rest_pose,
        info=info,
    )


def load_cameras(root_or_tree, protocol: Protocol = TOTALCAPTURE) -> list:
    """The protocol's cameras (``cam1``, ``cam3``...) of ``calibration.cal``, fusepose world."""
    tree = (
        root_or_tree
        if isinstance(root_or_tree, TotalCaptureTree)
        else TotalCaptureTree(root_or_tree)
    )
    path = tree.calibration()
    cams = read_cameras(path)
    out = []
    for c in protocol.cameras:
        if not 1 <= int(c) <= len(cams):
            raise FormatError(f"{path}:1: the protocol uses camera {c}, the file has {len(cams)}")
        out.append(cams[int(c) - 1])
    return out
