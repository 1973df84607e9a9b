"""Total Capture readers on fixture trees written in the exact formats
(tests/benchmark_fixtures.py)."""

from __future__ import annotations

import shutil

import pytest
import torch

from benchmark_fixtures import NAMES, SENSORS, write_tc_tree
from fusepose.data.protocols import TOTALCAPTURE
from fusepose.data.totalcapture import (
    JOINT_MAP,
    MissingFileError,
    TotalCaptureTree,
    eval_sequences,
    load_cameras,
    load_sequence,
    read_gt_orientations,
    read_gt_positions,
    read_imu_offsets,
    read_sensors,
    vicon_to_world,
    world_to_vicon,
)
from fusepose.data.totalcapture.files import rotation_to_world
from fusepose.fusion import kine_fuse
from fusepose.imu import calibrate
from fusepose.io.errors import FormatError
from fusepose.rotations import quat_apply
from fusepose.skeleton import Skeleton
from helpers import assert_close, quat_equal_up_to_sign

SK = Skeleton.preset("totalcapture16")


@pytest.fixture(scope="module")
def tc(tmp_path_factory):
    return write_tc_tree(tmp_path_factory.mktemp("tc") / "root")


@pytest.fixture
def tc_copy(tc, tmp_path):
    root = tmp_path / "root"
    shutil.copytree(tc.root, root)
    return root


def test_positions_are_mm_in_the_z_up_world(tc):
    tree = TotalCaptureTree(tc.root)
    names, pos = read_gt_positions(tree.gt_positions(1, "walking2"))
    truth = tc.truth[(1, "walking2")].positions[: tc.gt_frames[(1, "walking2")]]
    assert names == tuple(NAMES)
    # Vicon (x, y, z) inches -> fusepose (x, -z, y) mm, written out component by component.
    assert_close(pos[..., 0], truth[..., 0] * 25.4, 1e-6, "x")
    assert_close(pos[..., 1], -truth[..., 2] * 25.4, 1e-6, "y = -z_vicon")
    assert_close(pos[..., 2], truth[..., 1] * 25.4, 1e-6, "z = y_vicon (up)")
    assert_close(world_to_vicon(vicon_to_world(truth)), truth, 1e-12, "round trip")
    head, foot = NAMES.index("Head"), NAMES.index("LeftFoot")
    assert bool((pos[:, head, 2] > pos[:, foot, 2]).all())  # up is +z


def test_orientations_scalar_last_to_world(tc):
    tree = TotalCaptureTree(tc.root)
    _, ori = read_gt_orientations(tree.gt_orientations(2, "acting3"))
    truth = tc.truth[(2, "acting3")].orientations[: ori.shape[0]]
    v = torch.tensor([0.3, -1.0, 2.0], dtype=torch.float64).expand(*truth.shape[:-1], 3)
    # Local to world: a joint-frame vector v lands at A R_vicon v (scalar-last read as xyzw).
    assert_close(
        quat_apply(ori, v), vicon_to_world(quat_apply(truth, v)), 1e-9, "orientation action"
    )


def test_sensors_one_based_scalar_first_both_variants(tc):
    tree = TotalCaptureTree(tc.root)
    kinds = set()
    for s, seq in ((1, "walking2"), (1, "acting3")):
        path = tree.sensors(s, seq)
        stream = read_sensors(path)
        m = tc.truth[(s, seq)]
        assert stream.names == tuple(SENSORS)
        assert stream.frames.tolist() == list(range(1, m.q_sensor.shape[0] + 1))
        assert float(quat_equal_up_to_sign(stream.quaternions, m.q_sensor).max()) < 1e-9
        assert_close(stream.acceleration, m.acc, 1e-9, "acceleration")
        kinds.add(stream.gyroscope is None)
    assert kinds == {True, False}  # one _Xsens (7 values), one _AuxFields (13)


def test_eq5_reproduces_the_segment_orientations(tc):
    tree = TotalCaptureTree(tc.root)
    m = tc.truth[(3, "freestyle3")]
    stream = read_sensors(tree.sensors(3, "freestyle3"))
    names = list(SENSORS)
    seg = m.orientations[:, [NAMES.index(SENSORS[n]) for n in names]]
    for to_world, expected in ((False, seg), (True, rotation_to_world(seg))):
        ref = read_imu_offsets(tree.imu_ref(3, "freestyle3"), to_world=to_world)
        bone = read_imu_offsets(tree.imu_bone(3, "freestyle3"))
        q = calibrate(
            stream.select(names),
            torch.stack([ref[n] for n in names]),
            torch.stack([bone[n] for n in names]),
        )
        assert float(quat_equal_up_to_sign(q, expected).max()) < 1e-6


def test_cameras_project_like_the_vicon_calibration(tc):
    cams = load_cameras(tc.root)
    assert [c.name for c in cams] == ["cam1", "cam3", "cam5", "cam7"]
    text = (tc.root / "calibration.cal").read_text().split("\n")
    rows = [[float(v) for v in line.split()] for line in text[1 + 7 * 2 : 1 + 7 * 3]]  # camera 3
    R = torch.tensor(rows[3:6], dtype=torch.float64)
    t = torch.tensor(rows[6], dtype=torch.float64)
    X_vicon_m = torch.tensor([[0.2, 1.1, -0.3]], dtype=torch.float64)
    x_cam = X_vicon_m @ R.T + t
    xn = x_cam[:, :2] / x_cam[:, 2:]
    xn = xn * (1 + rows[2][0] * (xn**2).sum(-1, keepdim=True))
    uv = xn * torch.tensor(rows[1][:2], dtype=torch.float64) + torch.tensor(rows[1][2:])
    world = vicon_to_world(X_vicon_m * 1000.0)
    assert_close(cams[1].project(world), uv, 1e-6, "pixels")


def test_sequence_joints_imus_and_rest(tc):
    seq = load_sequence(tc.root, 4, "walking2")
    truth = tc.truth[(4, "walking2")]
    idx = [NAMES.index(JOINT_MAP[n]) for n in SK.names]
    assert seq.frames.tolist() == list(range(0, tc.gt_frames[(4, "walking2")], 8))
    assert_close(seq.gt, vicon_to_world(truth.positions[seq.frames][:, idx] * 25.4), 1e-6, "gt")
    assert seq.seen is False and seq.name == "W2" and seq.subject == "S4"
    # BVH rest bones = the (rigid) ground-truth bones.
    assert_close(
        SK.bone_lengths(seq.rest_pose).expand(len(seq.gt), -1),
        SK.bone_lengths(seq.gt),
        1e-6,
        "bone lengths",
    )
    # IMU bones follow the true bones: G_j r_j parallel to p_j - p_pa(j).
    rest = SK.bone_vectors(seq.rest_pose)[list(seq.imu_joints)]
    bones = SK.bone_vectors(seq.gt)[:, list(seq.imu_joints)]
    pred = quat_apply(seq.imu_rotations, rest.expand_as(bones))
    assert_close(pred, bones, 1e-6, "IMU bones")


def test_kinefuse_threshold_zero_with_perfect_imus_is_the_ground_truth(tc):
    seq = load_sequence(tc.root, 1, "acting3", stride=1)
    g = torch.Generator().manual_seed(0)
    noisy = seq.gt.clone()
    limbs = list(seq.imu_joints)
    noisy[:, limbs] += 40 * torch.randn(
        len(seq.gt), len(limbs), 3, generator=g, dtype=torch.float64
    )
    out = kine_fuse(noisy, seq.imu_rotations, "limbs8", seq.rest_pose, SK, 0.0).pose
    assert float((out - seq.gt).norm(dim=-1).max()) < 1e-3


def test_protocol_selects_sequences_frames_and_alignment(tc):
    seqs = eval_sequences(tc.root)
    assert [(s.subject, s.sequence) for s in seqs] == [
        (f"S{n}", q) for n in range(1, 6) for q in ("walking2", "acting3", "freestyle3")
    ]
    assert [s.seen for s in seqs[::3]] == [True, True, True, False, False]
    end = load_sequence(tc.root, 1, "walking2", protocol=TOTALCAPTURE.with_options(align="end"))
    start = load_sequence(tc.root, 1, "walking2")
    assert start.info["offsets"] == {"gt": 0, "imu": 0}
    assert end.info["offsets"] == {"gt": 0, "imu": 3}  # the IMU stream is 3 frames longer
    assert float((end.imu_rotations - start.imu_rotations).abs().max()) > 1e-3
    stride4 = load_sequence(tc.root, 1, "walking2", stride=4)
    assert stride4.frames.tolist() == list(range(0, 40, 4))


def test_missing_file_names_the_file_and_sequence(tc_copy):
    (tc_copy / "imu" / "s2" / "s2_acting3_calib_imu_bone.txt").unlink()
    with pytest.raises(
        MissingFileError, match=r"IMU bone calibration of S2 acting3.*s2_acting3_calib_imu_bone"
    ):
        load_sequence(tc_copy, 2, "acting3")


def _line_of(path, startswith: str) -> int:
    return next(
        i
        for i, line in enumerate(path.read_text().split("\n"), start=1)
        if line.startswith(startswith)
    )


def test_truncated_sensors_names_file_and_line(tc_copy):
    path = TotalCaptureTree(tc_copy).sensors(1, "walking2")
    lines = path.read_text().split("\n")
    path.write_text("\n".join(lines[: 1 + 14 * 5 + 3]) + "\n")  # 5 frames and 2 sensors of a 6th
    with pytest.raises(
        FormatError, match=rf"{path.name}:{1 + 14 * 5 + 4}: file ends inside frame 6"
    ):
        read_sensors(path)


def test_non_numeric_cell_names_file_and_line(tc_copy):
    path = TotalCaptureTree(tc_copy).gt_positions(1, "walking2")
    lines = path.read_text().split("\n")
    cells = lines[5].split("\t")
    cells[3] = "1.0 abc 2.0"
    lines[5] = "\t".join(cells)
    path.write_text("\n".join(lines))
    with pytest.raises(FormatError, match=rf"{path.name}:6: joint Spine2: 'abc' is not a number"):
        read_gt_positions(path)


def test_bad_sensor_line(tc_copy):
    path = TotalCaptureTree(tc_copy).sensors(1, "acting3")
    lines = path.read_text().split("\n")
    lines[3] = lines[3].replace("Sternum", "Chest")
    path.write_text("\n".join(lines))
    with pytest.raises(FormatError, match=rf"{path.name}:4: "):
        read_sensors(path)


def test_file_preference_and_ambiguity(tc_copy):
    aux = tc_copy / "imu" / "s1" / "acting3_Xsens_AuxFields.sensors"
    (tc_copy / "imu" / "s1" / "S1_Acting3_Xsens.sensors").write_text(aux.read_text())
    assert TotalCaptureTree(tc_copy).sensors(1, "acting3").name == "S1_Acting3_Xsens.sensors"
    twin = tc_copy / "other" / "S1" / "acting3"
    twin.mkdir(parents=True)
    (twin / "GT_SKEL_GBL_POS.TXT").write_text("x")
    with pytest.raises(MissingFileError, match="several ground-truth positions of S1 acting3"):
        TotalCaptureTree(tc_copy).gt_positions(1, "acting3")
