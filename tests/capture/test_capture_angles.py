"""Joint rotations and angles of a capture: known bends come out as known Euler angles."""

from __future__ import annotations

import math

import torch

from fusepose.capture.angles import angle_columns, angle_table, joint_angles, mot_columns
from fusepose.kinematics import forward_kinematics
from fusepose.rotations import quat_identity
from fusepose.skeleton import Skeleton
from helpers import assert_close, quat_equal_up_to_sign


def axis_turn(axis: int, angle: float) -> torch.Tensor:
    q = torch.zeros(4, dtype=torch.float64)
    q[axis], q[3] = math.sin(angle / 2), math.cos(angle / 2)
    return q


def test_known_bends_give_their_angles() -> None:
    skel = Skeleton.preset("totalcapture16")
    rest = skel.rest_pose(torch.tensor(skel.default_lengths, dtype=torch.float64))
    L = quat_identity((3, 16), dtype=torch.float64).clone()
    L[:, skel.index("rkne")] = axis_turn(0, 0.7)  # knee flexion about x (right)
    L[1, skel.index("lhip")] = axis_turn(1, -0.3)  # the left thigh bone about y (forward)
    L[2, skel.index("lelb")] = axis_turn(2, 0.5)  # the left upper arm about z (up)
    root = torch.tensor([[0.0, 0.0, 900.0]], dtype=torch.float64).expand(3, 3)
    P = forward_kinematics(L, rest, skel, root_position=root)
    table = angle_table(P, rest, skel)
    # canonical IK recovers these twist-free rotations
    err = quat_equal_up_to_sign(table["local_rotations"], L)
    assert float(err.max()) < 1e-7
    a = table["joint_angles"]
    assert_close(
        a[:, skel.index("rkne")], torch.tensor([0.7, 0.0, 0.0]).expand(3, 3).double(), 1e-7, "knee"
    )
    assert_close(a[1, skel.index("lhip")], torch.tensor([0.0, -0.3, 0.0]).double(), 1e-7, "hip")
    assert_close(a[2, skel.index("lelb")], torch.tensor([0.0, 0.0, 0.5]).double(), 1e-7, "arm")
    names, values = mot_columns(P, rest, skel)
    assert names[:3] == ["root_tx", "root_ty", "root_tz"] and names[3:] == angle_columns(skel)
    assert len(names) == 3 + 3 * 15 and values.shape == (3, 48)
    assert_close(
        values[:, names.index("rkne_x")],
        torch.full((3,), math.degrees(0.7), dtype=torch.float64),
        1e-5,
        "degrees",
    )
    assert_close(values[:, 2], torch.full((3,), 0.9, dtype=torch.float64), 1e-12, "root in metres")


def test_missing_joints_give_nan_angles_only_where_they_matter() -> None:
    skel = Skeleton.preset("totalcapture16")
    rest = skel.rest_pose(torch.tensor(skel.default_lengths, dtype=torch.float64))
    P = rest.clone()[None]
    P[0, skel.index("lwri")] = torch.nan
    a = joint_angles(angle_table(P, rest, skel)["local_rotations"])
    bad = torch.isnan(a).any(-1)[0]
    assert bad[skel.index("lwri")] and int(bad.sum()) == 1
