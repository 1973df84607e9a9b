"""Every FK / IK kernel against the per-joint loops of ``fusepose.kinematics.reference`` and
against scipy's ``Rotation`` (a third, independent computation), in both layouts."""

import numpy as np
import pytest
import roma
import torch
from scipy.spatial.transform import Rotation

from fusepose import Skeleton
from fusepose import kinematics as K
from fusepose.kinematics import reference
from helpers import assert_close, random_quats


def _setup(preset):
    s = Skeleton.preset(preset)
    return s, s.rest_pose(s.default_bone_lengths(torch.float64))


def _scipy_fk(L, rest, s, root):
    """FK with scipy rotations, one joint at a time: positions (B, J, 3), G as quaternions."""
    G, P = [None] * s.num_joints, [None] * s.num_joints
    for j in s.topological_order:
        pa = s.parents[j]
        R = Rotation.from_quat(L[:, j].numpy())
        if pa < 0:
            G[j], P[j] = R, root.numpy()
        else:
            G[j] = G[pa] * R
            P[j] = P[pa] + G[j].apply((rest[j] - rest[pa]).numpy())
    return torch.from_numpy(np.stack(P, 1)), torch.from_numpy(np.stack([g.as_quat() for g in G], 1))


def _scipy_ik(P, rest, s):
    """Canonical IK with scipy: each bone's minimal rotation as a rotation vector along
    ``r x b``, then ``L_j = G_pa^-1 G_j``. Returns (L, G) quaternions (B, J, 4)."""
    B = P.shape[0]
    G = [Rotation.identity(B)] * s.num_joints
    L = [Rotation.identity(B)] * s.num_joints
    for j in s.topological_order:
        pa = s.parents[j]
        if pa < 0:
            continue
        r = (rest[j] - rest[pa]).numpy()[None].repeat(B, 0)
        b = (P[:, j] - P[:, pa]).numpy()
        axis = np.cross(r, b)
        sin = np.linalg.norm(axis, axis=-1, keepdims=True)
        angle = np.arctan2(sin, (r * b).sum(-1, keepdims=True))
        G[j] = Rotation.from_rotvec(axis / sin * angle)
        L[j] = G[pa].inv() * G[j]
    quats = lambda rs: torch.from_numpy(np.stack([x.as_quat() for x in rs], 1))  # noqa: E731
    return quats(L), quats(G)


def _same_rotation(q, R, atol, what):
    """Quaternions ``(..., 4)`` against rotation matrices ``(..., 3, 3)``."""
    assert_close(roma.unitquat_to_rotmat(q), R, atol, what)


@pytest.mark.parametrize("preset", ["totalcapture16", "human36m17"])
@pytest.mark.parametrize("large", [False, True])
def test_fk_kernels_match_the_loop_and_scipy(preset, large):
    s, rest = _setup(preset)
    L = random_quats((6, s.num_joints), 1)
    root = torch.randn(6, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    P, G = K.fk(L, rest, root, s, large)
    P_ref, G_ref = reference.forward_kinematics(L, rest, s, root)
    assert_close(P, P_ref, 1e-9, "positions vs loop")
    _same_rotation(G, G_ref, 1e-12, "G vs loop")
    P_sp, G_sp = _scipy_fk(L, rest, s, root)
    assert_close(P, P_sp, 1e-9, "positions vs scipy")
    _same_rotation(G, roma.unitquat_to_rotmat(G_sp), 1e-12, "G vs scipy")
    P_only, _ = K.fk(L, rest, root, s, large, need_global=False)
    assert_close(P_only, P_ref, 1e-9, "positions-only path")
    P_rigid = reference.forward_kinematics_rigid(L, rest, s, root)
    assert_close(P_rigid, P_ref, 1e-9, "the two loops")


@pytest.mark.parametrize("preset", ["totalcapture16", "human36m17"])
@pytest.mark.parametrize("large", [False, True])
def test_canonical_ik_kernels_match_the_loop_and_scipy(preset, large):
    s, rest = _setup(preset)
    g = torch.Generator().manual_seed(4)
    P = reference.forward_kinematics(random_quats((5, s.num_joints), 3), rest, s)[0]
    P = P + 15 * torch.randn(P.shape, generator=g, dtype=P.dtype)  # bone lengths off the rest's
    L, G = K.canonical_ik(P, rest, s, large)
    L_ref, G_ref = reference.inverse_kinematics(P, rest, s)
    _same_rotation(G, G_ref, 1e-10, "G vs loop")
    _same_rotation(L, L_ref, 1e-10, "L vs loop")
    L_sp, G_sp = _scipy_ik(P, rest, s)
    _same_rotation(G, roma.unitquat_to_rotmat(G_sp), 1e-10, "G vs scipy")
    _same_rotation(L, roma.unitquat_to_rotmat(L_sp), 1e-10, "L vs scipy")
    assert (G[..., 3] >= 0).all()


@pytest.mark.parametrize("dim", [-2, 0])
def test_local_from_global_matches_scipy_and_inverts_fk(dim):
    s, rest = _setup("totalcapture16")
    G = random_quats((4, s.num_joints), 5)
    G[:, s.root] = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=G.dtype)  # as IK gives it
    moved = G if dim == -2 else G.permute(1, 2, 0)  # batch-last (J, 4, c)
    L = K.local_from_global(moved, s, dim=dim)
    L = L if dim == -2 else L.permute(2, 0, 1)
    for j, pa in enumerate(s.parents):
        R = Rotation.from_quat(G[:, j].numpy())
        expected = R if pa < 0 else Rotation.from_quat(G[:, pa].numpy()).inv() * R
        _same_rotation(L[:, j], torch.from_numpy(expected.as_matrix()), 1e-12, f"joint {j}")
    _, G_back = K.fk(L, rest, rest[s.root], s, False)
    _same_rotation(G_back, roma.unitquat_to_rotmat(G), 1e-12, "FK of L gives G back")


@pytest.mark.parametrize("large", [False, True])
def test_positions_from_global_match_the_loop(large):
    s, rest = _setup("human36m17")
    G = random_quats((3, s.num_joints), 6)
    G[:, s.root] = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=G.dtype)
    root = torch.randn(3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(7))
    P = K.positions_from_global(G, K.rest_bones(rest, s), root, s, large)
    P_ref, _ = reference.forward_kinematics(K.local_from_global(G, s), rest, s, root)
    assert_close(P, P_ref, 1e-9, "positions")
