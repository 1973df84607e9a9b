import warnings

import pytest
import torch

from fusepose import Skeleton, forward_kinematics
from fusepose.imu import (
    average_quaternions,
    calibrate,
    imu_bone_vectors,
    imu_local_rotations,
    relative_to_rest,
    resolve_imu_joints,
    sensor_to_bone_offsets,
)
from fusepose.rotations import quat_conj, quat_mul
from helpers import assert_close, quat_equal_up_to_sign, random_quats


def test_imu_sets_by_name():
    tc = Skeleton.preset("totalcapture16")
    assert [tc.names[j] for j in resolve_imu_joints(tc, "limbs8")] == [
        "rkne",
        "rank",
        "lkne",
        "lank",
        "lelb",
        "lwri",
        "relb",
        "rwri",
    ]
    assert {tc.names[j] for j in resolve_imu_joints(tc, "upper4")} == {
        "rkne",
        "lkne",
        "lelb",
        "relb",
    }
    assert {tc.names[j] for j in resolve_imu_joints(tc, "lower4")} == {
        "rank",
        "lank",
        "lwri",
        "rwri",
    }
    h36 = Skeleton.preset("human36m17")
    assert h36.names[resolve_imu_joints(h36, ["left_forearm"])[0]] == "LWri"
    assert resolve_imu_joints(tc, ["lwri", 3]) == (tc.index("lwri"), 3)


def test_imu_set_errors():
    tc = Skeleton.preset("totalcapture16")
    with pytest.raises(ValueError, match="IMU bone 'left_tail'"):
        resolve_imu_joints(tc, ["left_tail"])
    with pytest.raises(ValueError, match="root joint owns no bone"):
        resolve_imu_joints(tc, ["root"])
    with pytest.raises(ValueError, match="unknown IMU set"):
        resolve_imu_joints(tc, "limbs9")
    with pytest.raises(ValueError, match="repeat"):
        resolve_imu_joints(tc, ["lwri", "left_forearm"])
    custom = Skeleton.from_parent_names(["a", "b"], [None, "a"])
    with pytest.raises(ValueError, match="custom skeleton"):
        resolve_imu_joints(custom, "limbs8")


def test_calibration_round_trip_is_exact():
    q_bw = random_quats((50, 8), 0)
    q_ref, q_bone = random_quats((8,), 1), random_quats((8,), 2)
    q_sensor = quat_mul(quat_mul(quat_conj(q_ref), q_bw), q_bone)  # inverse of Eq. 5
    assert quat_equal_up_to_sign(calibrate(q_sensor, q_ref, q_bone), q_bw).max() < 1e-12
    q_rest_w = random_quats((8,), 3)
    G = relative_to_rest(calibrate(q_sensor, q_ref, q_bone), q_rest_w)
    assert quat_equal_up_to_sign(quat_mul(G, q_rest_w), q_bw).max() < 1e-12


def test_missing_and_non_unit_readings():
    q = random_quats((4, 8), 0)
    q[2, 5] = torch.nan
    ident = torch.tensor([0, 0, 0, 1.0], dtype=torch.float64).expand(8, 4)
    out = calibrate(q * 1.001, ident, ident)  # close to unit: normalised silently
    assert torch.isnan(out[2, 5]).all() and torch.isfinite(out[~torch.isnan(q).any(-1)]).all()
    with pytest.warns(UserWarning, match="not unit quaternions"):
        calibrate(q * 2.0, ident, ident)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        calibrate(q, ident, ident)
    q[0, 0] = 0.0
    with pytest.raises(ValueError, match="zero quaternion"):
        calibrate(q, ident, ident)


def test_static_pose_offsets_recover_the_sensor_to_bone_offsets():
    q_bone = random_quats((8,), 4)
    q_rest_w = random_quats((8,), 5)
    G_static = random_quats((8,), 6)  # any known calibration pose
    q_bw = quat_mul(G_static, q_rest_w)
    g = torch.Generator().manual_seed(0)
    noise = torch.cat(
        [
            torch.randn(100, 8, 3, generator=g, dtype=torch.float64) * 0.005,
            torch.ones(100, 8, 1, dtype=torch.float64),
        ],
        -1,
    )
    q_sensor = quat_mul(quat_mul(q_bw, q_bone), noise / noise.norm(dim=-1, keepdim=True))
    est = sensor_to_bone_offsets(q_sensor, G_static, q_rest_w)
    assert quat_equal_up_to_sign(est, q_bone).max() < 3e-3
    ident = torch.tensor([0, 0, 0, 1.0], dtype=torch.float64).expand(8, 4)
    G = relative_to_rest(calibrate(q_sensor, ident, est), q_rest_w)  # the static frames back
    assert quat_equal_up_to_sign(average_quaternions(G), G_static).max() < 3e-3


def test_average_quaternions_sign_invariant_and_ignores_nan():
    q = random_quats((1,), 0).expand(10, 4).clone()
    q[::2] *= -1
    q[3] = torch.nan
    assert quat_equal_up_to_sign(average_quaternions(q), q[0]).max() < 1e-12


def test_alignment_bone_vectors_and_local_rotations():
    s = Skeleton.preset("totalcapture16")
    rest = s.rest_pose(s.default_bone_lengths(torch.float64))
    L = random_quats((3, 16), 7)
    P, G = forward_kinematics(L, rest, s, return_global=True)
    joints = resolve_imu_joints(s, "limbs8")
    b = imu_bone_vectors(G[:, list(joints)], rest, s, joints)
    assert_close(b, s.bone_vectors(P)[:, list(joints)], 1e-9, "b_imu")
    parents = [s.parents[j] for j in joints]
    local = imu_local_rotations(G[:, list(joints)], G[:, parents])
    assert quat_equal_up_to_sign(local, L[:, list(joints)]).max() < 1e-12
