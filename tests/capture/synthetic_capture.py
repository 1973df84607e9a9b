"""A synthetic capture on disk for the capture tests: a rig file, OpenPose-like JSON folders
projected from a known motion (one frame seen by one camera only, forearms corrupted every third
frame), an IMU CSV and its calibration made from the ground truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from fusepose.capture.imu_files import (
    ImuCalibration,
    default_rest_frames,
    write_imu_calibration,
    write_imu_csv,
)
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.imu import IMU_SETS, resolve_imu_joints
from fusepose.io.rigs import write_toml_rig
from fusepose.kinematics import forward_kinematics
from fusepose.rotations import quat_apply, quat_conj, quat_mul, rotvec_to_quat
from fusepose.skeleton import Skeleton
from helpers import random_quats

SKEL = Skeleton.preset("totalcapture16")
FPS, IMU_RATE, FRAMES = 25.0, 100.0, 40
BLIND = 7  # the frame only one camera sees: nothing can be triangulated


def motion(t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Smooth local rotations ``(N, J, 4)`` and root positions ``(N, 3)`` at times ``t (N,)``."""
    J = SKEL.num_joints
    g = torch.Generator().manual_seed(3)
    amp = torch.rand(J, 3, generator=g, dtype=torch.float64) * 0.8
    freq = 0.3 + torch.rand(J, 3, generator=g, dtype=torch.float64)
    phase = torch.rand(J, 3, generator=g, dtype=torch.float64) * 6.0
    rv = amp * torch.sin(2 * math.pi * freq * t[:, None, None] + phase)
    rv[:, SKEL.root] = torch.stack([torch.zeros_like(t), torch.zeros_like(t), 0.5 * t], -1)
    root = torch.stack([200 * torch.sin(t), 100 * torch.cos(t), torch.full_like(t, 950.0)], -1)
    return rotvec_to_quat(rv), root


def make_capture(root: Path) -> dict:
    """Write the capture into ``root``; returns its ground truth and masks."""
    rest = SKEL.rest_pose(SKEL.default_bone_lengths(torch.float64))
    cams = ring_rig(RingRigConfig(num_cameras=4, dist_k1=-0.05), seed=1)
    write_toml_rig(cams, root / "rig.toml")
    t = torch.arange(FRAMES, dtype=torch.float64) / FPS
    L, root_pos = motion(t)
    truth = forward_kinematics(L, rest, SKEL, root_position=root_pos)
    seen = truth.clone()
    bad = torch.arange(FRAMES) % 3 == 0  # the detector swings both forearms 0.5 rad, in every view
    for j in (SKEL.index("lwri"), SKEL.index("rwri")):
        elbow = truth[bad, SKEL.parents[j]]
        forearm = truth[bad, j] - elbow
        axis = torch.linalg.cross(
            forearm, torch.tensor([0.3, 0.4, 1.0], dtype=torch.float64).expand_as(forearm)
        )
        turn = rotvec_to_quat(0.5 * axis / axis.norm(dim=-1, keepdim=True))
        seen[bad, j] = elbow + quat_apply(turn, forearm)
    g = torch.Generator().manual_seed(0)
    for v, cam in enumerate(cams):
        uv = (
            cam.project(seen)
            + torch.randn(FRAMES, SKEL.num_joints, 2, generator=g, dtype=torch.float64) * 1.0
        )
        folder = root / "pose" / f"cam{v + 1}_json"
        folder.mkdir(parents=True)
        for f in range(FRAMES):
            kp = torch.cat([uv[f], torch.full((SKEL.num_joints, 1), 0.9, dtype=torch.float64)], -1)
            people = [] if f == BLIND and v > 0 else [{"pose_keypoints_2d": kp.flatten().tolist()}]
            (folder / f"cam{v + 1:02d}.{f:04d}.json").write_text(json.dumps({"people": people}))
    # IMUs: Eq. 5 inverted from the ground truth, at their own rate, one sensor with a gap
    bones = IMU_SETS["limbs8"]
    joints = resolve_imu_joints(SKEL, bones)
    ti = torch.arange(-0.2, FRAMES / FPS + 0.2, 1 / IMU_RATE, dtype=torch.float64)
    L_imu, root_imu = motion(ti)
    _, G = forward_kinematics(L_imu, rest, SKEL, root_position=root_imu, return_global=True)
    q_rest = default_rest_frames(SKEL, rest, joints)
    q_ref, q_bone = random_quats((8,), seed=10), random_quats((8,), seed=11)
    q_bw = quat_mul(G[:, list(joints)], q_rest)
    q_sensor = quat_mul(quat_mul(quat_conj(q_ref), q_bw), q_bone)
    gap = (ti > 0.5) & (ti < 0.7)
    q_sensor[gap, bones.index("left_forearm")] = torch.nan
    write_imu_csv(root / "imu.csv", ti, bones, q_sensor)
    write_imu_calibration(root / "imu_calibration.toml", ImuCalibration(bones, q_ref, q_bone))
    return {"root": root, "truth": truth, "bad": bad, "gap_frames": (t > 0.5) & (t < 0.7)}


def capture_root(tmp_path: Path) -> Path:
    """:func:`make_capture` into ``tmp_path / "c"``: the capture's folder (its IMU CSV is 100 Hz
    from -0.2 s)."""
    (tmp_path / "c").mkdir()
    return make_capture(tmp_path / "c")["root"]


def fuse_args(root: Path, out: Path, *more: str) -> list[str]:
    """The ``fusepose fuse`` arguments of the capture under ``root`` (rig, one folder a view, its
    layout and rate) writing into ``out``, then ``more``."""
    return [
        str(root / "rig.toml"),
        *map(str, sorted((root / "pose").iterdir())),
        "--layout",
        ",".join(SKEL.names),
        "--fps",
        str(FPS),
        "--out",
        str(out),
        *more,
    ]


#: Each detector keypoint from the skeleton's joints (the others placed near them).
_ONE_TO_ONE = {
    "Nose": "nose", "Neck": "neck", "LShoulder": "lsho", "RShoulder": "rsho",
    "LElbow": "lelb", "RElbow": "relb", "LWrist": "lwri", "RWrist": "rwri",
    "LHip": "lhip", "RHip": "rhip", "LKnee": "lkne", "RKnee": "rkne",
    "LAnkle": "lank", "RAnkle": "rank", "MidHip": "root", "Hip": "root",
}  # fmt: skip
_NEAR = {"Eye": ("nose", 30.0), "Ear": ("nose", 60.0), "Head": ("nose", 120.0)}
_FEET = ("BigToe", "SmallToe", "Heel")


def keypoints_3d(truth: torch.Tensor, names: tuple[str, ...]) -> torch.Tensor:
    """``(T, K, 3)`` mm: the named detector keypoints of the skeleton poses ``truth``."""
    at = {n: truth[:, SKEL.index(j)] for n, j in _ONE_TO_ONE.items()}
    out = []
    for i, n in enumerate(names):
        if n in at:
            out.append(at[n])
            continue
        side = n[0] if n[0] in "LR" and n[1:2].isupper() else ""
        part = n[len(side) :]
        sign = -1.0 if side == "R" else 1.0
        if part in _FEET:
            ankle = truth[:, SKEL.index(f"{side.lower()}ank")]
            out.append(ankle + torch.tensor([40.0 + 20 * _FEET.index(part), 0.0, -60.0]).double())
        else:
            joint, dz = _NEAR.get(part, ("nose", 10.0 * i))
            shift = torch.tensor([0.0, 25.0 * sign, dz], dtype=torch.float64)
            out.append(truth[:, SKEL.index(joint)] + shift)
    return torch.stack(out, 1)
