"""The batch-last kernels agree with the batch-first ones (and both with the loops of
``fusepose.kinematics.reference``, ``test_reference.py``).

Both layouts are reachable through the internal API ``fusepose.kinematics.fk`` /
``canonical_ik`` (``large=False/True``); the public functions pick one by batch size, at
``fusepose._tuning.LARGE_MIN``.
"""

import gc
import os
import weakref

import pytest
import torch

import fusepose._tuning as tuning
from fusepose import Skeleton, forward_kinematics, inverse_kinematics
from fusepose import kinematics as K
from helpers import assert_close, random_quats


def _setup(preset="totalcapture16"):
    s = Skeleton.preset(preset)
    return s, s.rest_pose(s.default_bone_lengths(torch.float64))


def _both_fk(L, rest, s, root=None):
    root = rest[..., s.root, :] if root is None else root
    return K.fk(L, rest, root, s, False), K.fk(L, rest, root, s, True)


def _both_ik(P, rest, s):
    return K.canonical_ik(P, rest, s, False), K.canonical_ik(P, rest, s, True)


def _degenerate_pose(s, rest):
    """Random pose with a zero-length, a parallel and an antiparallel bone, and a NaN joint."""
    g = torch.Generator().manual_seed(3)
    P = forward_kinematics(random_quats((5, s.num_joints), 3), rest, s) + 20 * torch.randn(
        5, s.num_joints, 3, generator=g, dtype=rest.dtype
    )
    bones = s.bone_vectors(rest)
    j1, j2, j3 = 2, 5, 11
    P[0, j1] = P[0, s.parents[j1]]  # zero-length bone
    P[1, j2] = P[1, s.parents[j2]] + 2.0 * bones[j2]  # parallel to rest
    P[2, j3] = P[2, s.parents[j3]] - 0.5 * bones[j3]  # antiparallel
    return P


@pytest.mark.parametrize("preset", ["totalcapture16", "human36m17"])
def test_fk_formulations_agree_in_float64(preset):
    s, rest = _setup(preset)
    L = random_quats((2, 3, s.num_joints), 1) * 1.3  # non-unit too: both normalise
    root = torch.randn(3, 3, dtype=torch.float64)  # broadcasts against (2, 3)
    rests = torch.stack([rest, rest * 1.1])[:, None]  # one rest pose per subject, (2, 1, J, 3)
    for args in [(L, rest, s), (L, rests, s, root), (L[0, 0], rest, s, root)]:
        (P0, G0), (P1, G1) = _both_fk(*args)
        assert P0.shape == P1.shape and G0.shape == G1.shape
        assert_close(P1, P0, 1e-9, "positions")
        assert_close(G1, G0, 1e-12, "global rotations")


@pytest.mark.parametrize("preset", ["totalcapture16", "human36m17"])
def test_ik_formulations_agree_on_degenerate_bones_and_nan(preset):
    s, rest = _setup(preset)
    P = _degenerate_pose(s, rest)
    P[3, 7] = float("nan")
    (L0, G0), (L1, G1) = _both_ik(P, rest, s)
    assert torch.equal(L0.isnan(), L1.isnan()) and torch.equal(G0.isnan(), G1.isnan())
    assert_close(torch.nan_to_num(L1), torch.nan_to_num(L0), 1e-12, "local rotations")
    assert_close(torch.nan_to_num(G1), torch.nan_to_num(G0), 1e-12, "global rotations")
    rests = torch.stack([rest, rest * 0.9])[:, None]
    (L0, _), (L1, _) = _both_ik(P[:3], rests, s)
    assert L1.shape == (2, 3, s.num_joints, 4)
    assert_close(L1, L0, 1e-12, "per-subject rest poses")


def test_gradients_agree_and_stay_finite_on_degenerate_bones():
    s, rest = _setup()
    P = _degenerate_pose(s, rest).requires_grad_()
    w = torch.randn(5, s.num_joints, 4, dtype=torch.float64)
    grads = []
    for large in (False, True):
        L, G = K.canonical_ik(P, rest, s, large)
        Pk, _ = K.fk(L, rest, P[..., s.root, :], s, large)
        (g,) = torch.autograd.grad((L * w).sum() + (G * w).sum() + Pk.square().sum() * 1e-6, P)
        grads.append(g)
    assert torch.isfinite(grads[1]).all()
    assert_close(grads[1], grads[0], 1e-8, "d/dP")


def test_gradcheck_large():
    s, rest = _setup()
    L = random_quats((2, s.num_joints), 5).requires_grad_()
    root = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
    torch.autograd.gradcheck(lambda L, r: K.fk(L, rest, r, s, True), (L, root))
    P = _degenerate_pose(s, rest)[3:].requires_grad_()
    torch.autograd.gradcheck(lambda P: K.canonical_ik(P, rest, s, True), (P,))


def test_nan_locality_large():
    s, rest = _setup()
    L = random_quats((2, s.num_joints), 7)
    j = s.index("relb")
    L[0, j] = float("nan")
    P, _ = _both_fk(L, rest, s)[1]
    desc = {j} | {k for k in range(s.num_joints) if j in _ancestors(s, k)}
    bad = P[0].isnan().any(-1)
    assert set(torch.nonzero(bad).flatten().tolist()) == desc
    assert not P[1].isnan().any()


def _ancestors(s, k):
    out = []
    while s.parents[k] >= 0:
        k = s.parents[k]
        out.append(k)
    return out


def test_public_functions_switch_formulation_by_batch_size(monkeypatch):
    s, rest = _setup()
    L = random_quats((4, s.num_joints), 9)
    P_small, G_small = forward_kinematics(L, rest, s, return_global=True)
    Lik_small = inverse_kinematics(P_small, rest, s)
    monkeypatch.setattr(tuning, "LARGE_MIN", 1)
    P_big, G_big = forward_kinematics(L, rest, s, return_global=True)
    assert_close(P_big, P_small, 1e-9, "FK")
    assert_close(G_big, G_small, 1e-12, "G")
    assert_close(inverse_kinematics(P_small, rest, s), Lik_small, 1e-12, "IK")


@pytest.mark.parametrize(
    "options",
    [{}, {"imu_twist": True}, {"soft": 0.05}, {"keep_local": ["rank", "lank"], "threshold": 0.0}],
)
def test_kine_fuse_formulations_agree(monkeypatch, options):
    from fusepose import kine_fuse

    s, rest = _setup()
    joints = ["rkne", "rank", "lkne", "lank", "lelb", "lwri", "relb", "rwri"]
    index = s.indices(joints)
    P, G = forward_kinematics(random_quats((6, s.num_joints), 11), rest, s, return_global=True)
    P_vis = P + 30 * torch.randn(P.shape, generator=torch.Generator().manual_seed(1), dtype=P.dtype)
    P_vis[0, s.index("lwri")] = float("nan")
    imu = G[:, list(index)].clone()
    imu[1, 2] = float("nan")  # a missing reading
    small = kine_fuse(P_vis, imu, joints, rest, s, **options)
    monkeypatch.setattr(tuning, "LARGE_MIN", 1)
    big = kine_fuse(P_vis, imu, joints, rest, s, **options)
    for name in ("pose", "local_rotations", "global_rotations", "angles", "weights"):
        a, b = getattr(big, name), getattr(small, name)
        assert torch.equal(a.isnan(), b.isnan()), name
        assert_close(torch.nan_to_num(a), torch.nan_to_num(b), 1e-9, name)


def test_quat_mul_formulations_agree_and_broadcast(monkeypatch):
    import roma

    from fusepose import rotations

    p, q = random_quats((3, 1, 5), 1), random_quats((4, 5), 2)
    expected = roma.quat_product(*torch.broadcast_tensors(p, q))
    small = rotations.quat_mul(p, q)
    monkeypatch.setattr(tuning, "BILINEAR_MAX", 0)
    large = rotations.quat_mul(p, q)
    assert small.shape == large.shape == (3, 4, 5, 4)
    assert_close(small, expected, 1e-15, "bilinear")
    assert_close(large, expected, 1e-15, "components")


def test_run_chunked_matches_one_call(monkeypatch):
    s, rest = _setup()
    monkeypatch.setattr(tuning, "BLOCK", 2)
    L = random_quats((3, 5, s.num_joints), 13)
    root = torch.randn(5, 3, dtype=torch.float64)
    for r in (rest, torch.stack([rest, rest * 1.1, rest * 0.9])[:, None]):
        batch = torch.broadcast_shapes(L.shape[:-2], r.shape[:-2], root.shape[:-1])
        expected = K.fk(L, r, root, s, True)
        got = K.run_chunked(lambda *a: K.fk(*a, s, True), (L, r, root), (2, 2, 1), batch)
        for a, b in zip(got, expected, strict=True):
            assert a.shape == b.shape
            assert_close(a, b, 1e-12, "chunked")
    no_g = lambda *a: K.fk(*a, s, True, False)  # noqa: E731
    got = K.run_chunked(no_g, (L, rest, root), (2, 2, 1), batch)
    assert got[1] is None


@pytest.mark.skipif(
    not os.environ.get("FUSEPOSE_TEST_COMPILE"),
    reason="compiles 4 graphs (~30 s on 2 cores); set FUSEPOSE_TEST_COMPILE=1 to run",
)
def test_compiled_wrappers_match_eager(monkeypatch):
    """One small skeleton, both formulations and chunking, through torch.compile."""
    s = Skeleton(names=("root", "a", "b", "c"), parents=(-1, 0, 1, 1))
    rest = torch.tensor([[0.0, 0, 0], [0, 100, 0], [0, 200, 0], [50, 100, 0]], dtype=torch.float64)
    monkeypatch.setattr(tuning, "BLOCK", 3)
    monkeypatch.setattr(tuning, "LARGE_MIN", 1)  # small calls through the graph too
    for B in (2, 11):
        L = random_quats((B, 4), B)
        P, G = K.compiled_forward_kinematics(L, rest, s, return_global=True)
        P0, G0 = forward_kinematics(L, rest, s, return_global=True)
        assert_close(P, P0, 1e-9, "compiled FK")
        assert_close(G, G0, 1e-12, "compiled FK G")
        L_ik = K.compiled_inverse_kinematics(P0, rest, s)
        assert_close(L_ik, inverse_kinematics(P0, rest, s), 1e-12, "compiled IK")
    from fusepose.fusion.kinematic import compiled_kine_fuse, kine_fuse

    P0[1, 2] = float("nan")  # a missing vision joint
    imu = G0[:, [2, 3]].clone()
    imu[0, 1] = float("nan")  # a missing reading
    got, expected = (
        compiled_kine_fuse(P0, imu, ["b", "c"], rest, s, threshold=0.1),
        kine_fuse(P0, imu, ["b", "c"], rest, s, threshold=0.1),
    )
    for name in ("pose", "local_rotations", "global_rotations", "angles", "weights"):
        a, b = getattr(got, name), getattr(expected, name)
        assert torch.equal(a.isnan(), b.isnan()), name
        assert_close(torch.nan_to_num(a), torch.nan_to_num(b), 1e-9, f"compiled KineFuse {name}")


def test_positions_only_fk_matches_the_quaternion_path():
    """Without ``return_global`` small calls chain rotation matrices (fewest ops): same positions,
    rest lengths kept for non-unit quaternions, NaN confined to the joint's descendants."""
    s, rest = _setup()
    L = random_quats((3, s.num_joints), 21) * 1.7
    j = s.index("lelb")
    L[2, j] = float("nan")
    root = torch.randn(3, 3, dtype=torch.float64)
    P = forward_kinematics(L, rest, s, root)
    P_q, _ = forward_kinematics(L, rest, s, root, return_global=True)
    assert torch.equal(P.isnan(), P_q.isnan())
    assert_close(torch.nan_to_num(P), torch.nan_to_num(P_q), 1e-9, "positions")
    desc = {j} | {k for k in range(s.num_joints) if j in _ancestors(s, k)}
    assert set(torch.nonzero(P[2].isnan().any(-1)).flatten().tolist()) == desc
    assert_close(s.bone_lengths(P[:2]), s.bone_lengths(rest).expand(2, -1), 1e-9, "lengths")


def test_rest_pose_memo_follows_in_place_changes_and_new_tensors():
    s, rest = _setup()
    rest = rest.clone()
    P = forward_kinematics(random_quats((2, s.num_joints), 23), rest, s)
    L0 = inverse_kinematics(P, rest, s)
    rest[s.index("lwri")] *= 1.5  # in place: the memoised rest bones must not be reused
    L1 = inverse_kinematics(P, rest, s)
    L_fresh = inverse_kinematics(P, rest.clone(), s)
    assert_close(L1, L_fresh, 1e-12, "after an in-place change")
    assert not torch.allclose(L0, L1)
    P1 = forward_kinematics(L1, rest, s, P[..., s.root, :])
    assert_close(s.bone_lengths(P1), s.bone_lengths(rest).expand(2, -1), 1e-9, "new lengths")
    fresh = rest.clone()
    with torch.inference_mode():  # memoised inside inference mode, then used with autograd
        inverse_kinematics(P, fresh, s)
        forward_kinematics(L1, fresh, s)
    P_grad = P.clone().requires_grad_()
    inverse_kinematics(P_grad, fresh, s).sum().backward()
    L_grad = L1.clone().requires_grad_()
    forward_kinematics(L_grad, fresh, s).sum().backward()
    assert torch.isfinite(L_grad.grad).all()
    assert torch.isfinite(P_grad.grad).all()


def test_blocks_write_in_place_without_autograd_and_concatenate_with_it(monkeypatch):
    s, rest = _setup()
    L = random_quats((7, s.num_joints), 29)
    P_one, G_one = K.fk(L, rest, rest[s.root].expand(7, 3), s, True)
    L_grad = L.clone().requires_grad_()
    (g_one,) = torch.autograd.grad(K.fk(L_grad, rest, rest[s.root], s, True)[0].sum(), L_grad)
    monkeypatch.setattr(tuning, "BLOCK", 3)  # 3 blocks, the last one short
    with torch.no_grad():
        P, G = K.fk(L, rest, rest[s.root].expand(7, 3), s, True)
    assert P.is_contiguous() and G.is_contiguous()
    assert_close(P, P_one, 1e-12, "blocks, no autograd")
    assert_close(G, G_one, 1e-12, "blocks, no autograd")
    P_grad, _ = K.fk(L_grad, rest, rest[s.root], s, True)
    (g,) = torch.autograd.grad(P_grad.sum(), L_grad)
    assert_close(g, g_one, 1e-12, "gradient through blocks")


def test_kine_fuse_block_gradients_match_the_generic_kernel(monkeypatch):
    from fusepose import kine_fuse

    s, rest = _setup()
    joints = ["rkne", "rank", "lkne", "lank", "lelb", "lwri", "relb", "rwri"]
    P, G = forward_kinematics(random_quats((5, s.num_joints), 41), rest, s, return_global=True)
    noise = 30 * torch.randn(P.shape, generator=torch.Generator().manual_seed(2), dtype=P.dtype)
    imu = G[:, list(s.indices(joints))].clone().requires_grad_()
    grads = []
    for large_min in (10**9, 1):  # the generic kernel, then the batch-last block
        monkeypatch.setattr(tuning, "LARGE_MIN", large_min)
        P_vis = (P + noise).requires_grad_()
        out = kine_fuse(P_vis, imu, joints, rest, s, threshold=0.1)
        loss = out.pose.square().sum() * 1e-4 + out.local_rotations.sum() + out.angles.sum()
        grads.append(torch.autograd.grad(loss, (P_vis, imu)))
    for a, b in zip(*grads, strict=True):
        assert torch.isfinite(a).all()
        assert_close(a, b, 1e-9, "d/d inputs")


def test_rest_pose_memo_keeps_no_rest_pose_alive():
    s, rest = _setup()
    P = forward_kinematics(random_quats((2, s.num_joints), 3), rest, s)
    keep = rest.clone()
    expected = inverse_kinematics(P, keep, s)
    ref = weakref.ref(keep)
    assert_close(inverse_kinematics(P, keep, s), expected, 0.0, "a second call, memoised")
    del keep
    gc.collect()
    assert ref() is None  # the memo's entry went with its rest pose
    per_frame = rest.expand(1000, *rest.shape).clone()  # a rest pose per frame
    L = inverse_kinematics(
        forward_kinematics(random_quats((1000, s.num_joints), 4), rest, s), per_frame, s
    )
    assert L.shape == (1000, s.num_joints, 4)


def test_blocks_split_the_batch_on_the_cpu_only():
    calls = []

    def block(x):
        calls.append(x.shape[0])
        return (x * 2,)

    for device, expected in (("cpu", [4096, 4096, 1808]), ("meta", [10000])):
        calls.clear()
        x = torch.ones(10000, 3, device=device)
        (out,) = K.run_blocks(block, (x,), (1,), (10000,))
        assert calls == expected and out.shape == (10000, 3) and out.device.type == device
