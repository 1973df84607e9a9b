"""Retargeting BVH rigs onto totalcapture16 / human36m17: maps, detection, twist, real files."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fusepose.data.bvh import read_bvh
from fusepose.data.retarget import (
    PRESET_POINTS,
    RIG_MAPS,
    builtin_joint_map,
    detect_rig,
    load_bvh,
    retarget,
)
from fusepose.rotations import quat_angle, quat_conj, quat_geodesic, quat_mul, quat_to_rotvec
from fusepose.skeleton import Skeleton

LIMBS = {
    "totalcapture16": ("rkne", "rank", "lkne", "lank", "lelb", "lwri", "relb", "rwri"),
    "human36m17": ("RKnee", "RAnk", "LKnee", "LAnk", "LElb", "LWri", "RElb", "RWri", "Head"),
}

# (file, rig, frames at 60 Hz)
REAL_FILES = [
    ("mocap/cmu/01_01.bvh", "cmu_motionbuilder", 1376),
    ("mocap/cmu/131_01.bvh", "cmu_3dsmax", 497),
    ("mocap/cmu/jumping_jacks_30fps.bvh", "cmu_3dsmax", 249),
    ("mocap/fair/wave_hello.bvh", "fair", 420),
    ("mocap/fair/jumping.bvh", "fair", 327),
]


@pytest.fixture
def mvn_motion(bvh_kit):
    rig = bvh_kit.mvn_rig()
    path = bvh_kit.write("mvn.bvh", rig, bvh_kit.random_frames(rig, 30, seed=3))
    return read_bvh(path, dtype=torch.float64)


def test_builtin_maps_cover_both_presets():
    for rig in RIG_MAPS:
        for target, points in PRESET_POINTS.items():
            m = builtin_joint_map(rig, target)
            assert set(m) == set(Skeleton.preset(target).names)
            assert all(p in RIG_MAPS[rig] for p in points.values())
    with pytest.raises(ValueError, match="unknown rig"):
        builtin_joint_map("vicon", "totalcapture16")
    with pytest.raises(ValueError, match="no built-in map"):
        builtin_joint_map("fair", "coco17")


@pytest.mark.parametrize("target", ["totalcapture16", "human36m17"])
def test_synthetic_mvn_rig(mvn_motion, target):
    seq = retarget(mvn_motion, target, swing_correction=False)
    assert seq.meta["rig"] == "xsens_mvn" and seq.name == "mvn"
    m, sk = mvn_motion, seq.skeleton
    mapping = builtin_joint_map("xsens_mvn", target)
    for joint, source in mapping.items():
        names = (source,) if isinstance(source, str) else source
        expected = m.positions[:, [m.index(n) for n in names]].mean(dim=1)
        torch.testing.assert_close(seq.positions[:, sk.index(joint)], expected)
    limbs = sk.indices(LIMBS[target])
    assert seq.bone_length_std()[list(limbs)].max() < 1e-9
    residual = seq.rotation_residual()
    assert residual[:, limbs].max() < 1e-9  # rigid bones: G(t) r follows the bone exactly
    torch.testing.assert_close(seq.global_rotations.norm(dim=-1), torch.ones(30, len(sk)).double())


def test_twist_of_the_segment_is_carried(bvh_kit):
    rig = bvh_kit.mvn_rig()
    names = [r[0] for r in rig if r[0] is not None]
    frames = np.zeros((9, 6 + 3 * (len(names) - 1)))
    frames[:, 1] = 95.0  # pelvis height, cm
    twist = np.linspace(0.0, 80.0, 9)
    col = 6 + 3 * (names.index("RightForeArm") - 1) + 2  # its channels are Y Z X
    frames[:, col] = twist
    seq = retarget(read_bvh(bvh_kit.write("twist.bvh", rig, frames), dtype=torch.float64))
    sk = seq.skeleton
    torch.testing.assert_close(seq.positions, seq.positions[:1].expand_as(seq.positions))
    wri = sk.index("rwri")
    delta = quat_mul(seq.global_rotations[:, wri], quat_conj(seq.global_rotations[0, wri]))
    torch.testing.assert_close(
        quat_angle(delta), torch.tensor(np.deg2rad(twist)), atol=1e-9, rtol=0
    )
    axis = quat_to_rotvec(delta[-1])
    bone = seq.positions[0, wri] - seq.positions[0, sk.index("relb")]
    assert abs(torch.nn.functional.cosine_similarity(axis, bone, dim=0)) > 1 - 1e-9
    others = [j for j in range(len(sk)) if j != wri]
    torch.testing.assert_close(
        seq.global_rotations[:, others], seq.global_rotations[:1, others].expand(9, -1, -1)
    )


def test_rotations_are_relative_to_the_rest_pose_not_to_the_first_frame(bvh_kit):
    # A T-pose rig (fusepose's rest directions) whose clip starts turned half a turn about the
    # vertical with the right forearm twisted 60 degrees: G is the segment's rotation away from
    # the rest pose, so the legs' G is that half turn (not the identity, which the least
    # rotation of a straight-down leg at the first frame would give) and the forearm's twist
    # shows from the first frame on.
    rig = bvh_kit.mvn_rig()
    names = [r[0] for r in rig if r[0] is not None]
    frames = np.zeros((5, 6 + 3 * (len(names) - 1)))
    frames[:, 1] = 95.0  # pelvis height, cm
    frames[:, 4] = 180.0  # the root's Xrotation... (ZXY): column 3 Z, 4 X, 5 Y; Y is up
    frames[:, 4], frames[:, 5] = 0.0, 180.0
    frames[:, 6 + 3 * (names.index("RightForeArm") - 1) + 2] = 60.0  # its channels are Y Z X
    frames[1:, 6 + 3 * (names.index("LeftLowerLeg") - 1) + 1] = np.linspace(10.0, 80.0, 4)  # knee
    seq = retarget(read_bvh(bvh_kit.write("turned.bvh", rig, frames), dtype=torch.float64))
    sk = seq.skeleton
    half_turn = torch.tensor([0.0, 0.0, 1.0, 0.0], dtype=torch.float64)  # about world z
    for j in ("root", "rkne", "rank", "lkne", "relb"):
        assert quat_geodesic(seq.global_rotations[0, sk.index(j)], half_turn) < 1e-9, j
    twist = quat_mul(quat_conj(half_turn), seq.global_rotations[0, sk.index("rwri")])
    assert float(quat_angle(twist)) == pytest.approx(math.radians(60.0), abs=1e-9)
    assert abs(float(quat_to_rotvec(twist)[0])) == pytest.approx(math.radians(60.0), abs=1e-9)
    # The knee flexes about the subject's left-right axis (x) in the rest frame, as a
    # procedural subject's does, whatever the heading.
    knee = quat_mul(
        quat_conj(seq.global_rotations[:, sk.index("lkne")]),
        seq.global_rotations[:, sk.index("lank")],
    )
    axis = quat_to_rotvec(knee[-1])
    assert abs(float(axis[0])) == pytest.approx(math.radians(80.0), abs=1e-9)
    assert seq.rotation_residual().max() < 1e-9


def test_user_map_with_midpoint_and_custom_skeleton(mvn_motion):
    mapping = dict(builtin_joint_map("xsens_mvn", "totalcapture16"), belly=("L3", "T12"))
    seq = retarget(mvn_motion, "totalcapture16", joint_map=mapping, name="custom", subject="S9")
    assert seq.meta["rig"] == "custom" and (seq.name, seq.subject) == ("custom", "S9")
    m = mvn_motion
    mid = 0.5 * (m.positions[:, m.index("L3")] + m.positions[:, m.index("T12")])
    torch.testing.assert_close(seq.positions[:, seq.skeleton.index("belly")], mid)
    leg = Skeleton.from_parent_names(
        ["hip", "knee", "ankle"],
        [None, "hip", "knee"],
        rest_directions=[(0, 0, 0), (0, 0, -1), (0, 0, -1)],
    )
    seq = retarget(m, leg, {"hip": "RightUpperLeg", "knee": "RightLowerLeg", "ankle": "RightFoot"})
    torch.testing.assert_close(seq.bone_lengths, torch.tensor([0.0, 430.0, 420.0]).double())
    assert seq.rotation_residual().max() < 1e-9


def test_retarget_errors(mvn_motion, bvh_kit):
    mapping = builtin_joint_map("xsens_mvn", "totalcapture16")
    with pytest.raises(ValueError, match="no source for the target joints"):
        retarget(mvn_motion, joint_map={k: v for k, v in mapping.items() if k != "nose"})
    with pytest.raises(ValueError, match=r"mvn\.bvh: no joint 'Chin'"):
        retarget(mvn_motion, joint_map=dict(mapping, nose="Chin"))
    with pytest.raises(ValueError, match="explicit joint_map"):
        retarget(mvn_motion, Skeleton.preset("human36m17").__class__(names=("a",), parents=(-1,)))
    with pytest.raises(ValueError, match="no built-in rig matches"):
        detect_rig(["Hips", "Spine"])
    with pytest.raises(ValueError, match="unknown skeleton preset"):
        retarget(mvn_motion, "coco17")


@pytest.mark.parametrize("rel, rig, frames60", REAL_FILES)
def test_real_files(shared_data, rel, rig, frames60):
    seq = load_bvh(shared_data / rel, "human36m17", swing_correction=False, dtype=torch.float64)
    assert seq.meta["rig"] == rig
    raw = read_bvh(shared_data / rel)
    assert seq.num_frames == raw.num_frames and seq.fps == raw.fps
    sk = seq.skeleton
    limbs = list(sk.indices(LIMBS["human36m17"]))
    assert seq.bone_length_std()[limbs].max() < 1e-6  # rigid in the file: constant lengths
    assert seq.bone_length_std().max() < 10.0  # spine and clavicle bones: a few mm at most
    if rig.startswith("cmu"):  # every bone one rigid source segment, but the neck's
        others = [j for j in range(len(sk)) if sk.names[j] != "Neck/Nose"]
        assert seq.bone_length_std()[others].max() < 1e-6
    residual = seq.rotation_residual()
    assert residual[:, limbs].max() < math.radians(0.01)
    # Non-rigid bones, reported in the notes; the neck bone (base of the neck to the head
    # centre) spans the neck joints and carries the head's twist: up to 39 degrees on 01_01.
    neck = sk.index("Neck/Nose")
    assert residual[:, neck].max() < math.radians(45.0)
    assert residual[:, [j for j in range(len(sk)) if j != neck]].max() < math.radians(20.0)
    # The default swing correction puts every G r on its bone, leaving the limbs' G as they are.
    fixed = retarget(read_bvh(shared_data / rel, dtype=torch.float64), "human36m17")
    assert fixed.rotation_residual().max() < 1e-6
    assert (
        quat_geodesic(fixed.global_rotations[:, limbs], seq.global_rotations[:, limbs]).max() < 1e-6
    )
    reported = torch.tensor(list(fixed.meta["residual_max_deg"].values())).double()
    torch.testing.assert_close(reported, torch.rad2deg(residual.amax(0)))
    # Plausible standing height: the retargeted rest pose ankle -> head top plus an ankle height
    # close to the rig's own height at the first frame (subjects stand there).
    rest = seq.rest_pose()
    skel_h = float(rest[:, 2].max() - rest[:, 2].min())
    rig_h = float(raw.positions[0, :, 2].max() - raw.positions[0, :, 2].min())
    assert 0.85 < skel_h / rig_h < 1.0
    if rig.startswith("cmu"):
        assert 1250 < skel_h < 1900  # standing height 1.4-2.0 m less the ankle height
    # G relative to the rest pose: the knees flex about the subject's left-right axis (the rest
    # frame's x), as a procedural subject's do, in every rig (before, a FAIR clip starting
    # half a turn from its rest heading had them flex about +x instead of -x).
    for knee, ankle in (("LKnee", "LAnk"), ("RKnee", "RAnk")):
        L = quat_mul(
            quat_conj(fixed.global_rotations[:, sk.index(knee)]),
            fixed.global_rotations[:, sk.index(ankle)],
        )
        rv = quat_to_rotvec(L)
        bent = rv.norm(dim=-1) > math.radians(20.0)
        if bent.any():
            axis = torch.nn.functional.normalize(rv[bent], dim=-1).mean(0)
            assert axis[0] < -0.95, (knee, axis)
    # Total Capture's rate.
    at60 = seq.resample(60.0)
    assert at60.num_frames == frames60 and at60.fps == 60.0
    if seq.fps == 120.0:
        torch.testing.assert_close(at60.positions, seq.positions[::2])
