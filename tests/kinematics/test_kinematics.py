import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from fusepose import FKLayer, IKLayer, Skeleton, forward_kinematics, inverse_kinematics
from fusepose.rotations import quat_apply, quat_geodesic, swing_twist
from helpers import assert_close, quat_equal_up_to_sign, random_quats

PRESETS = ["totalcapture16", "human36m17"]


def _setup(preset, dtype=torch.float64):
    s = Skeleton.preset(preset)
    return s, s.rest_pose(s.default_bone_lengths(dtype))


def _random_pose(s, rest, seed, batch=(6,)):
    L = random_quats((*batch, s.num_joints), seed)
    root = (
        torch.randn(*batch, 3, generator=torch.Generator().manual_seed(seed), dtype=rest.dtype)
        * 500
    )
    return forward_kinematics(L, rest, s, root), L


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.sampled_from(PRESETS))
def test_fk_of_ik_is_identity_on_rest_length_poses(seed, preset):
    s, rest = _setup(preset)
    P, _ = _random_pose(s, rest, seed)
    L = inverse_kinematics(P, rest, s)
    assert_close(forward_kinematics(L, rest, s, P[..., s.root, :]), P, 1e-6, "FK(IK(P))")


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.sampled_from(PRESETS))
def test_ik_of_fk_reproduces_every_bone_direction_without_twist(seed, preset):
    s, rest = _setup(preset)
    P, L_true = _random_pose(s, rest, seed)
    L, G = inverse_kinematics(P, rest, s, return_global=True)
    rest_bones = s.bone_vectors(rest).expand_as(P)
    bones = s.bone_vectors(P)
    non_root = torch.arange(s.num_joints) != s.root
    assert_close(
        quat_apply(G, rest_bones)[..., non_root, :], bones[..., non_root, :], 1e-8, "G r = b"
    )
    # The IK rotation is minimal: no component about the rest bone (zero twist).
    _, twist = swing_twist(G, rest_bones)
    assert (
        quat_equal_up_to_sign(
            twist[..., non_root, :], torch.tensor([0, 0, 0, 1.0], dtype=P.dtype)
        ).max()
        < 1e-9
    )
    assert (
        quat_equal_up_to_sign(L[..., s.root, :], torch.tensor([0, 0, 0, 1.0], dtype=P.dtype)).max()
        == 0
    )
    # FK's global rotations reproduce IK's (same bones, same rotations).
    _, G_fk = forward_kinematics(L, rest, s, P[..., s.root, :], return_global=True)
    assert quat_equal_up_to_sign(G_fk, G).max() < 1e-9
    assert quat_geodesic(L_true, L_true).max() < 1e-6  # helper sanity


@pytest.mark.parametrize("preset", PRESETS)
def test_stretched_bones_get_rest_lengths_and_keep_directions(preset):
    s, rest = _setup(preset)
    P, _ = _random_pose(s, rest, 11)
    g = torch.Generator().manual_seed(2)
    stretch = 0.7 + 0.6 * torch.rand(6, s.num_joints, 1, generator=g, dtype=P.dtype)
    P_stretched = s.chain_sum(
        s.bone_vectors(P) * stretch + P * (torch.arange(s.num_joints) == s.root)[:, None]
    )
    fixed = forward_kinematics(inverse_kinematics(P_stretched, rest, s), rest, s, P[..., s.root, :])
    assert_close(s.bone_lengths(fixed), s.bone_lengths(rest).expand(6, -1), 1e-9, "bone lengths")
    b_fixed, b_obs = s.bone_vectors(fixed), s.bone_vectors(P_stretched)
    cos = torch.nn.functional.cosine_similarity(b_fixed, b_obs, dim=-1)[
        ..., torch.arange(s.num_joints) != s.root
    ]
    assert (1 - cos).abs().max() < 1e-12


def test_degenerate_bones_are_finite_with_finite_gradients():
    s, rest = _setup("totalcapture16")
    P, _ = _random_pose(s, rest, 1, batch=(3,))
    P = P.detach().clone()
    j, p = s.index("lelb"), s.index("lsho")
    P[0, j] = P[0, p]  # zero-length bone
    P[1, s.index("rkne")] = (
        P[1, s.index("rhip")] + s.bone_vectors(rest)[s.index("rkne")]
    )  # parallel
    P[2, s.index("rkne")] = (
        P[2, s.index("rhip")] - s.bone_vectors(rest)[s.index("rkne")]
    )  # antiparallel
    P.requires_grad_(True)
    out = forward_kinematics(inverse_kinematics(P, rest, s), rest, s, P[..., s.root, :])
    assert torch.isfinite(out).all()
    out.sum().backward()
    assert torch.isfinite(P.grad).all()
    # Antiparallel gives the half turn: the knee ends up above the hip, not below.
    assert out[2, s.index("rkne"), 2] > out[2, s.index("rhip"), 2]


def test_nan_joint_affects_only_itself_and_descendants():
    s, rest = _setup("totalcapture16")
    P, _ = _random_pose(s, rest, 4, batch=(2,))
    P = P.clone()
    j = s.index("lelb")
    P[0, j] = torch.nan
    out = forward_kinematics(inverse_kinematics(P, rest, s), rest, s, P[..., s.root, :])
    bad = {j, *s.descendants(j)}
    for k in range(16):
        assert torch.isnan(out[0, k]).any() == (k in bad), s.names[k]
    assert torch.isfinite(out[1]).all()


def test_gradcheck_fk_and_ik():
    s, rest = _setup("totalcapture16")
    L = random_quats((2, 16), 9).requires_grad_(True)
    root = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda q, r: forward_kinematics(q, rest, s, r), (L, root))
    P, _ = _random_pose(s, rest, 10, batch=(2,))
    P = P.detach().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: inverse_kinematics(p, rest, s), (P,))


def test_batch_dims_broadcast_and_dtypes():
    s, rest = _setup("totalcapture16", torch.float32)
    L = random_quats((2, 3, 16), 0, torch.float32)
    P = forward_kinematics(L, rest, s)
    assert P.shape == (2, 3, 16, 3) and P.dtype == torch.float32
    rests = torch.stack([rest, rest * 1.2])  # per-subject rest poses, broadcasting over (2, 3)
    P2 = forward_kinematics(L, rests[:, None], s)
    assert_close(P2[1], P[1] * 1.2, 1e-3, "scaled subject")
    assert inverse_kinematics(P2, rests[:, None], s).shape == (2, 3, 16, 4)
    single = forward_kinematics(L[0, 0], rest, s)
    assert single.shape == (16, 3)


def test_layers_hold_buffers_and_match_functions():
    s, rest = _setup("human36m17")
    fk, ik = FKLayer(s, rest), IKLayer(s, rest)
    assert "rest_pose" in dict(fk.named_buffers()) and "parents" in dict(ik.named_buffers())
    P, _ = _random_pose(s, rest, 3)
    L = ik(P)
    assert_close(fk(L, P[..., s.root, :]), P, 1e-6, "layers")
    fk_half = FKLayer(s, rest).to(torch.float32)
    assert fk_half.rest_pose.dtype == torch.float32


def test_shape_and_type_errors_name_the_argument():
    s, rest = _setup("totalcapture16")
    with pytest.raises(ValueError, match=r"local_rotations must have shape \(\.\.\., 16, 4\)"):
        forward_kinematics(torch.zeros(5, 17, 4), rest, s)
    with pytest.raises(ValueError, match=r"pose must have shape \(\.\.\., 16, 3\)"):
        inverse_kinematics(torch.zeros(5, 16, 2), rest, s)
    with pytest.raises(ValueError, match=r"rest_pose must have shape"):
        inverse_kinematics(torch.zeros(5, 16, 3), rest[:10], s)
    with pytest.raises(ValueError, match="root_position"):
        forward_kinematics(random_quats((16,), 0), rest, s, torch.zeros(2))
    with pytest.raises(ValueError, match="floating-point"):
        inverse_kinematics(torch.zeros(5, 16, 3, dtype=torch.long), rest, s)


def test_non_unit_quaternions_still_keep_rest_lengths():
    s, rest = _setup("totalcapture16")
    L = random_quats((4, 16), 1) * 3.0
    P = forward_kinematics(L, rest, s)
    assert_close(s.bone_lengths(P), s.bone_lengths(rest).expand(4, -1), 1e-9, "lengths")


def test_functorch_vmap_and_jacrev():
    """No data-dependent control flow: ``torch.func`` transforms work through FK and IK."""
    s = Skeleton.preset("totalcapture16")
    rest = s.rest_pose().double()
    L = random_quats((4, s.num_joints), 31)
    P = forward_kinematics(L, rest, s)
    L_ik = torch.func.vmap(lambda p: inverse_kinematics(p, rest, s))(P)
    assert torch.allclose(L_ik, inverse_kinematics(P, rest, s), atol=1e-12)
    P_fk = torch.func.vmap(lambda q: forward_kinematics(q, rest, s))(L)
    assert torch.allclose(P_fk, P, atol=1e-9)
    J = torch.func.jacrev(lambda p: inverse_kinematics(p, rest, s))(P[0])
    assert J.shape == (s.num_joints, 4, s.num_joints, 3) and torch.isfinite(J).all()
