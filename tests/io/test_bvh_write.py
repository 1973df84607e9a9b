"""BVH of a fused skeleton: back through ``read_bvh`` to 1e-3 mm, loads with the ``bvh`` package,
Blender's importer axes (Y up), units, held frames where a rotation is missing."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fusepose.data.bvh import read_bvh
from fusepose.io.bvh_write import write_bvh
from fusepose.kinematics import forward_kinematics
from fusepose.rotations import quat_mul
from fusepose.skeleton import Skeleton
from helpers import assert_close, quat_equal_up_to_sign, random_quats


def motion(name: str = "totalcapture16", T: int = 6):
    skel = Skeleton.preset(name)
    rest = skel.rest_pose(torch.tensor(skel.default_lengths, dtype=torch.float64))
    L = random_quats((T, skel.num_joints), seed=3)
    root = torch.randn(T, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1)) * 800
    P, G = forward_kinematics(L, rest, skel, root_position=root, return_global=True)
    return skel, rest, P, G


@pytest.mark.parametrize("unit", ["cm", "m", "mm"])
@pytest.mark.parametrize("name", ["totalcapture16", "human36m17"])
def test_read_bvh_gives_the_positions_back(tmp_path: Path, unit: str, name: str) -> None:
    skel, rest, P, G = motion(name)
    path = write_bvh(tmp_path / "a.bvh", P, rest, skel, fps=60.0, unit=unit)
    back = read_bvh(path, scale_to_mm=unit, up="+y", forward="-z", dtype=torch.float64)
    idx = [back.names.index(n) for n in skel.names]
    assert_close(back.positions[:, idx], P, 1e-3, f"positions ({unit})")
    assert back.fps == 60.0 and back.num_frames == 6
    # the rest pose is the subject's T-pose
    assert_close(back.rest_positions()[idx], rest - rest[skel.root], 1e-3, "rest pose")


def test_given_rotations_are_the_segment_rotations(tmp_path: Path) -> None:
    skel, rest, P, G = motion()
    path = write_bvh(tmp_path / "a.bvh", P, rest, skel, fps=30.0, global_rotations=G)
    back = read_bvh(path, scale_to_mm="cm", up="+y", forward="-z", dtype=torch.float64)
    assert_close(back.positions[:, [back.names.index(n) for n in skel.names]], P, 1e-3, "pos")
    # a joint's node turns its (main) child's bone: rkne's node carries G of rank; read_bvh's
    # segment frames are the file's axes, world_from_file = G_segment C^-1
    for node, bone in (("rkne", "rank"), ("lsho", "lelb"), ("neck_to_rsho", "rsho")):
        err = quat_equal_up_to_sign(
            back.rotations[:, back.names.index(node)],
            quat_mul(G[:, skel.index(bone)], back.world_from_file),
        )
        assert float(err.max()) < 1e-7, node


def test_blender_axes_units_and_the_bvh_package(tmp_path: Path) -> None:
    bvh = pytest.importorskip("bvh")
    skel, rest, P, _ = motion()
    path = write_bvh(tmp_path / "a.bvh", P, rest, skel, fps=50.0, unit="m")
    mocap = bvh.Bvh(path.read_text())
    assert mocap.nframes == 6 and abs(mocap.frame_time - 0.02) < 1e-9
    joints = mocap.get_joints_names()
    assert joints[0] == "root" and set(skel.names) <= set(joints)
    assert mocap.joint_channels("root") == [
        "Xposition",
        "Yposition",
        "Zposition",
        "Zrotation",
        "Xrotation",
        "Yrotation",
    ]
    # Y up, metres: BVH (X, Y, Z) = world (x, z, -y) / 1000
    xyz = torch.tensor(
        [
            [
                float(v)
                for v in mocap.frame_joint_channels(
                    f, "root", ["Xposition", "Yposition", "Zposition"]
                )
            ]
            for f in range(6)
        ],
        dtype=torch.float64,
    )
    root = P[:, skel.root]
    assert_close(xyz, torch.stack([root[:, 0], root[:, 2], -root[:, 1]], -1) / 1000.0, 1e-8, "root")
    # rest offsets: the left thigh hangs down -Y
    assert [float(v) for v in mocap.joint_offset("lkne")] == pytest.approx([0.0, -0.43, 0.0])
    # the world's own axes on request
    path = write_bvh(tmp_path / "z.bvh", P, rest, skel, fps=50.0, unit="mm", y_up=False)
    back = read_bvh(path, scale_to_mm="mm", up="+z", forward="+y", dtype=torch.float64)
    assert_close(back.positions[:, [back.names.index(n) for n in skel.names]], P, 1e-3, "z up")


def test_missing_frames_are_held_and_errors(tmp_path: Path) -> None:
    skel, rest, P, _ = motion()
    Q = P.clone()
    Q[2] = torch.nan  # a lost frame
    Q[4, skel.index("lwri")] = torch.nan  # a lost wrist
    path = write_bvh(tmp_path / "a.bvh", Q, rest, skel, fps=60.0)
    back = read_bvh(path, scale_to_mm="cm", up="+y", forward="-z", dtype=torch.float64)
    pos = back.positions[:, [back.names.index(n) for n in skel.names]]
    assert bool(torch.isfinite(pos).all())
    assert_close(pos[2], P[1], 1e-3, "held frame")
    assert_close(pos[4, skel.index("lelb")], P[4, skel.index("lelb")], 1e-3, "elbow")
    assert_close(
        pos[4, skel.index("lwri")] - pos[4, skel.index("lelb")],
        P[3, skel.index("lwri")] - P[3, skel.index("lelb")],
        1e-3,
        "held forearm",
    )
    with pytest.raises(ValueError, match="unit must be"):
        write_bvh(tmp_path / "b.bvh", P, rest, skel, fps=60.0, unit="inch")
    with pytest.raises(ValueError, match="positions must be"):
        write_bvh(tmp_path / "b.bvh", P[..., :2], rest, skel, fps=60.0)
