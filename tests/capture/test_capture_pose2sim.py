"""``fuse_capture`` on the real Pose2Sim demo (4 cameras, OpenPose BODY_25B, no IMUs there).

The IMUs are made in the test from the triangulated capture itself (a temporally smoothed IK,
through Eq. 5 with random offsets), so KineFuse has something to fuse. Run with ``-s`` for the
measured figures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from fusepose.capture.export import read_pose_csv
from fusepose.capture.imu_files import (
    ImuCalibration,
    default_rest_frames,
    write_imu_calibration,
    write_imu_csv,
)
from fusepose.capture.pipeline import fuse_capture
from fusepose.evaluation.metrics import bone_length_std
from fusepose.imu import IMU_SETS, resolve_imu_joints
from fusepose.io.trc import read_trc
from fusepose.kinematics import inverse_kinematics
from fusepose.rotations import quat_conj, quat_mul
from helpers import random_quats

FPS = 60.0  # the demo's rate (its TRC header)


@pytest.fixture
def demo(pose2sim_demo: Path) -> Path:
    return pose2sim_demo


def smoothed(poses: torch.Tensor, width: int = 5) -> torch.Tensor:
    """NaN-aware moving average over frames ``(T, J, 3)``."""
    ok = torch.isfinite(poses).all(-1, keepdim=True)
    x = torch.where(ok, poses, 0.0)
    kernel = torch.ones(1, 1, width, dtype=poses.dtype) / width

    def run(a: torch.Tensor) -> torch.Tensor:
        flat = a.permute(1, 2, 0).reshape(-1, 1, a.shape[0])
        out = torch.nn.functional.conv1d(flat, kernel, padding=width // 2)
        return out.reshape(a.shape[1], a.shape[2], -1).permute(2, 0, 1)

    n = run(ok.to(poses.dtype))
    return torch.where(n > 0.5, run(x) / n.clamp_min(1e-9), torch.nan)


def test_pose2sim_demo_end_to_end(demo: Path, tmp_path: Path) -> None:
    rig = demo / "calibration" / "Calib_qualisys.toml"
    dirs = [demo / "pose" / f"cam{v}_json" for v in range(1, 5)]
    plain = fuse_capture(rig, dirs, method="none", fps=FPS)
    skel, rest = plain.skeleton, plain.rest_pose
    d = plain.diagnostics
    assert plain.triangulated.shape == (100, 16, 3) and plain.frames.tolist() == list(range(100))
    # measured: 89 % of the frames have all 16 joints, 99 % of the joints are there
    assert d["valid_fraction"] > 0.8 and d["joint_valid_fraction"] > 0.97
    assert d["reprojection_median_px"] < 10.0  # measured 6.0 px
    # the lab's z is up: the subject's legs say so (measured 6.6 deg: the subject bends over)
    print(f"\nthe subject's up {d['world_up']['subject_tilt_deg']:.1f} deg from the rig's z")
    assert d["world_up"]["subject_tilt_deg"] < 15.0
    assert not any("stands along" in w for w in d.get("warnings", []))
    # plausible adult bone lengths (mm), left/right pooled
    for j, lo, hi in (
        ("rkne", 350, 480),
        ("rank", 340, 470),
        ("lelb", 230, 340),
        ("lwri", 200, 300),
    ):
        assert lo < float(plain.bone_lengths[skel.index(j)]) < hi, j
    # Pose2Sim's own triangulation of the same detections: the same joints within a few cm
    trc = read_trc(demo / "pose3d_triangulated" / "Balancing_for_IK.trc")
    ref = trc.positions[..., [2, 0, 1]] * 1000.0
    pairs = {"rank": "RAnkle", "lank": "LAnkle", "rkne": "RKnee", "neck": "Neck", "lelb": "LElbow"}
    dist = {
        j: float(
            (plain.triangulated[:, skel.index(j)] - ref[:, trc.names.index(n)])
            .norm(dim=-1)
            .nanmedian()
        )
        for j, n in pairs.items()
    }
    # measured 10-22 mm, left ankle 36 mm: robust=True (the default) drops a view there that
    # Pose2Sim keeps; robust=False measured 5.6 mm for it (and 11.7 mm bone std instead of 19.8)
    assert max(dist.values()) < 45.0, dist

    # IMUs from the capture itself: smoothed IK rotations, then Eq. 5 inverted with random offsets
    bones = IMU_SETS["limbs8"]
    joints = resolve_imu_joints(skel, bones)
    _, G = inverse_kinematics(smoothed(plain.triangulated), rest, skel, return_global=True)
    q_rest = default_rest_frames(skel, rest, joints)
    q_ref, q_bone = random_quats((8,), seed=1), random_quats((8,), seed=2)
    q_sensor = quat_mul(quat_mul(quat_conj(q_ref), quat_mul(G[:, list(joints)], q_rest)), q_bone)
    write_imu_csv(tmp_path / "imu.csv", plain.times, bones, q_sensor)
    write_imu_calibration(tmp_path / "cal.toml", ImuCalibration(bones, q_ref, q_bone))

    fused = fuse_capture(rig, dirs, tmp_path / "imu.csv", tmp_path / "cal.toml", fps=FPS)
    ok = fused.valid
    before = bone_length_std(plain.triangulated[ok], skel)[1:]
    after = bone_length_std(fused.fused[ok], skel)[1:]
    print(
        f"\nPose2Sim demo: {int(ok.sum())} complete frames, reprojection median "
        f"{d['reprojection_median_px']:.1f} px, distance to Pose2Sim's TRC {dist} mm; bone-length "
        f"std triangulated mean {before.mean():.1f} mm (max {before.max():.1f}), after KineFuse "
        f"{after.mean():.2g} mm; IMU bones replaced "
        f"{fused.diagnostics['imu_replaced_fraction']:.2f}"
    )
    assert float(before.mean()) > 5.0  # measured ~20 mm: triangulated bones stretch
    assert float(after.max()) < 1e-6  # FK on the rest pose: constant bone lengths
    assert torch.equal(fused.valid, plain.valid)
    assert float((fused.fused[ok] - plain.triangulated[ok]).norm(dim=-1).median()) < 60.0

    written = fused.save(tmp_path / "out", fps=FPS)
    poses, names, frames = read_pose_csv(written["csv"])
    assert names == skel.names and torch.equal(torch.isnan(poses), torch.isnan(fused.fused))
    assert float((poses - fused.fused).nan_to_num().abs().max()) < 1e-9
    back = read_trc(written["trc"])
    assert back.units == "m" and back.positions.shape == (100, 16, 3)
    # our TRC is in Pose2Sim's axes and units: it overlays Pose2Sim's own file (measured 32 mm for
    # the fused right ankle, 10.5 mm before fusion: the rest-length chain moves the ankle)
    ank = back.positions[:, back.names.index("rank")] * 1000.0
    assert (
        float((ank - trc.positions[:, trc.names.index("RAnkle")] * 1000.0).norm(dim=-1).nanmedian())
        < 50.0
    )
    npz = np.load(written["npz"])
    assert np.allclose(npz["fused"], fused.fused.numpy(), equal_nan=True)
    js = json.loads(written["json"].read_text())
    assert js["units"] == "mm" and len(js["fused"]) == 100 and js["imu_bones"] == list(bones)
