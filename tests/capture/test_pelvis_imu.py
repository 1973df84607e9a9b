"""A pelvis IMU as the root's orientation in ``fuse_capture`` (synthetic capture)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from synthetic_capture import FPS, SKEL, make_capture, motion

from fusepose.capture.imu_files import (
    ImuCalibration,
    read_imu_calibration,
    read_imu_csv,
    write_imu_calibration,
    write_imu_csv,
)
from fusepose.capture.pipeline import fuse_capture
from fusepose.rotations import quat_apply, quat_conj, quat_mul, vector_angle
from helpers import random_quats


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> dict:
    c = make_capture(tmp_path_factory.mktemp("pelvis"))
    root = c["root"]
    s = read_imu_csv(root / "imu.csv")
    L, _ = motion(s.times)
    pelvis = L[:, SKEL.root]  # the root's rotation relative to rest (q_rest: identity)
    q_ref, q_bone = random_quats((1,), seed=20), random_quats((1,), seed=21)
    q = quat_mul(quat_mul(quat_conj(q_ref), pelvis[:, None]), q_bone)
    write_imu_csv(
        root / "imu_pelvis.csv", s.times, (*s.bones, "pelvis"), torch.cat([s.quaternions, q], 1)
    )
    cal = read_imu_calibration(root / "imu_calibration.toml")
    write_imu_calibration(
        root / "cal_pelvis.toml",
        ImuCalibration(
            (*cal.bones, "pelvis"), torch.cat([cal.q_ref, q_ref]), torch.cat([cal.q_bone, q_bone])
        ),
    )
    return c


def run(c: dict, csv: str, cal: str, **kw):
    root = c["root"]
    with pytest.warns(UserWarning):
        return fuse_capture(
            root / "rig.toml",
            sorted((root / "pose").iterdir()),
            root / csv,
            root / cal,
            layout=SKEL.names,
            fps=FPS,
            **kw,
        )


def test_pelvis_imu_turns_the_hip_bones(capture) -> None:
    r = run(capture, "imu_pelvis.csv", "cal_pelvis.toml", pelvis_imu="pelvis", threshold=0.0)
    assert r.imu_bones[-2:] == ("pelvis:rhip", "pelvis:lhip") and len(r.imu_bones) == 10
    L, _ = motion(r.times)
    pelvis = L[:, SKEL.root]  # what the sensor measured, through Eq. 5 and its offsets
    for j in (SKEL.index("rhip"), SKEL.index("lhip")):
        k = r.imu_joints.index(j)
        assert r.replaced[r.valid, k].all()  # threshold 0: the IMU's direction always
        got = r.fused[:, j] - r.fused[:, SKEL.root]
        want = quat_apply(pelvis, (r.rest_pose[j] - r.rest_pose[SKEL.root]).expand_as(got))
        assert float(vector_angle(got, want)[r.valid].max()) < 1e-3  # the IMU slerped on frames
    with pytest.raises(ValueError, match="no columns for the pelvis sensor 'sacrum'"):
        run(capture, "imu_pelvis.csv", "cal_pelvis.toml", pelvis_imu="sacrum")


def test_pelvis_imu_alone(capture, tmp_path: Path) -> None:
    r = run(capture, "imu_pelvis.csv", "cal_pelvis.toml", pelvis_imu="pelvis", imus=[])
    assert r.imu_bones == ("pelvis:rhip", "pelvis:lhip")
