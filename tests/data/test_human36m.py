"""Human3.6M readers on fixtures in the exact formats: the learnable-triangulation labels and
VideoPose3D's npz (tests/benchmark_fixtures.py)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from benchmark_fixtures import H36M_CAMERAS, write_h36m_tree
from fusepose.data.human36m import (
    MPII_ORDER,
    MPII_TO_PRESET,
    eval_sequences,
    load_split,
    read_labels,
    read_videopose3d,
)
from fusepose.data.protocols import HUMAN36M
from fusepose.fusion import kine_fuse
from fusepose.io.errors import FormatError
from fusepose.io.safe_pickle import UnsafePickleError
from fusepose.rotations import quat_apply
from fusepose.skeleton import Skeleton
from helpers import assert_close

SK = Skeleton.preset("human36m17")


def test_mpii_order_is_mapped_by_name():
    assert sorted(MPII_TO_PRESET.values()) == sorted(SK.names)
    assert [MPII_TO_PRESET[m] for m in MPII_ORDER][6] == "Pelvis"


def test_labels_return_what_was_written(tmp_path):
    truth = write_h36m_tree(tmp_path)
    lab = read_labels(tmp_path / "human36m-multiview-labels-GTbboxes.npy")
    assert lab.camera_names == H36M_CAMERAS and lab.subjects[-1] == "S11"
    rows = (lab.subject_idx == lab.subjects.index("S9")) & (lab.action_idx == 0)
    kp = torch.from_numpy(lab.keypoints[rows][np.argsort(lab.frame_idx[rows])])
    assert_close(kp, truth[("S9", "Directions-1")], 1e-3, "keypoints (float32 in the file)")
    cam = lab.cameras["S9"][1]
    assert cam.name == H36M_CAMERAS[1] and float(cam.t[2]) == 5000.0
    assert lab.boxes.shape[1:] == (4, 4)


def test_videopose3d_npz_metres_to_mm(tmp_path):
    truth = write_h36m_tree(tmp_path, fmt="npz")
    pos = read_videopose3d(tmp_path / "data_3d_h36m.npz")
    assert_close(pos["S11"]["Walking-1"], truth[("S11", "Walking-1")], 1e-9, "positions")


def test_protocol_skips_damaged_sequences_and_strides(tmp_path):
    write_h36m_tree(tmp_path)
    seqs, notes = load_split(tmp_path, HUMAN36M.test_subjects, HUMAN36M)
    got = {(s.subject, s.sequence) for s in seqs}
    assert ("S9", "Greeting-2") not in got and ("S11", "Directions-2") not in got
    assert ("S11", "Greeting-2") in got and ("S9", "Directions-2") in got
    assert any("S11 Directions-2 skipped: camera 54138969" in n for n in notes)
    assert all(s.frames.tolist() == [0, 8, 16] for s in seqs)
    assert not any(s.seen for s in seqs)


def test_virtual_imus_exact_and_noisy(tmp_path):
    write_h36m_tree(tmp_path, fmt="npz")
    seq = eval_sequences(tmp_path)[0]
    joints = list(seq.imu_joints)
    rest = SK.bone_vectors(seq.rest_pose)[joints]
    bones = SK.bone_vectors(seq.gt)[:, joints]
    b = quat_apply(seq.imu_rotations, rest.expand_as(bones))
    cos = (b * bones).sum(-1) / (b.norm(dim=-1) * bones.norm(dim=-1))
    assert float((1 - cos).abs().max()) < 1e-9  # exact directions
    out = kine_fuse(
        seq.gt + 30.0 * (torch.arange(17) % 3 == 0)[:, None],
        seq.imu_rotations,
        "limbs8",
        seq.rest_pose,
        SK,
        0.0,
    ).pose
    assert torch.isfinite(out).all()
    noisy = eval_sequences(tmp_path, imu_noise=True)[0]
    diff = (noisy.imu_rotations - seq.imu_rotations).abs().max()
    assert 1e-4 < float(diff) < 0.5  # the studio's few-degree errors


def test_object_pickle_and_missing_fields_are_clear_errors(tmp_path):
    path = tmp_path / "human36m-multiview-labels-GTbboxes.npy"

    class Evil:
        def __reduce__(self):
            return (os.getcwd, ())

    np.save(path, {"subject_names": ["S9"], "table": Evil()}, allow_pickle=True)
    with pytest.raises(UnsafePickleError, match="labels-GTbboxes.npy: the pickle refers to"):
        read_labels(path)
    np.save(path, {"subject_names": ["S9"]}, allow_pickle=True)
    with pytest.raises(FormatError, match="no field 'camera_names'"):
        read_labels(path)


def test_no_source_names_what_was_looked_for(tmp_path):
    with pytest.raises(FileNotFoundError, match="data_3d_h36m.npz"):
        eval_sequences(tmp_path)
