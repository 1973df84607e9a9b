import numpy as np
import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from fusepose.rotations import (
    quat_angle,
    quat_apply,
    quat_between,
    quat_canonical,
    quat_conj,
    quat_geodesic,
    quat_mul,
    quat_slerp,
    safe_norm,
    swing_twist,
    vector_angle,
)
from helpers import quat_equal_up_to_sign, random_quats

vec3 = st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=3, max_size=3)


def _scipy(q: torch.Tensor) -> Rotation:
    return Rotation.from_quat(q.numpy())


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_product_apply_inverse_agree_with_scipy(seed):
    p, q = random_quats((8,), seed), random_quats((8,), seed + 1)
    v = torch.randn(8, 3, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    expected = (_scipy(p) * _scipy(q)).as_quat()
    assert quat_equal_up_to_sign(quat_mul(p, q), torch.from_numpy(expected)).max() < 1e-12
    np.testing.assert_allclose(quat_apply(p, v).numpy(), _scipy(p).apply(v.numpy()), atol=1e-9)
    assert (
        quat_equal_up_to_sign(quat_conj(p), torch.from_numpy(_scipy(p).inv().as_quat())).max()
        < 1e-12
    )
    np.testing.assert_allclose(quat_angle(p).numpy(), _scipy(p).magnitude(), atol=1e-9)
    np.testing.assert_allclose(
        quat_geodesic(p, q).numpy(), (_scipy(p).inv() * _scipy(q)).magnitude(), atol=1e-9
    )


@settings(max_examples=100, deadline=None)
@given(vec3, vec3)
@example([0.0, 0.0, -1.0], [0.0, 1e-4, 71.0])  # 1.4e-6 rad from antiparallel: not a half turn
def test_quat_between_is_the_minimal_rotation(u, v):
    u, v = torch.tensor(u, dtype=torch.float64), torch.tensor(v, dtype=torch.float64)
    if u.norm() < 1e-3 or v.norm() < 1e-3:
        return
    q = quat_between(u, v)
    assert q[3] >= 0 and abs(q.norm() - 1) < 1e-12
    np.testing.assert_allclose(
        quat_apply(q, u / u.norm()).numpy(), (v / v.norm()).numpy(), atol=1e-7
    )
    # Minimal: its angle is the angle between the vectors, its axis perpendicular to both.
    assert abs(quat_angle(q) - vector_angle(u, v)) < 1e-6
    assert abs(torch.dot(q[:3], u / u.norm())) < 1e-6


def test_quat_between_degenerate_cases_are_finite_with_finite_gradients():
    u = torch.tensor([[1.0, 0, 0], [0, 1, 0], [0, 0, 3], [1, 2, 3], [0, 0, 0]], dtype=torch.float64)
    v = torch.tensor(
        [[2.0, 0, 0], [0, -5, 0], [0, 0, -1], [0, 0, 0], [1, 1, 1]], dtype=torch.float64
    )
    u.requires_grad_(True)
    v.requires_grad_(True)
    q = quat_between(u, v)
    assert torch.isfinite(q).all()
    torch.testing.assert_close(q[0], torch.tensor([0.0, 0, 0, 1], dtype=torch.float64))
    # Antiparallel: a half turn about an axis perpendicular to u, not the identity.
    for i in (1, 2):
        assert abs(q[i, 3]) < 1e-12 and abs(torch.dot(q[i, :3], u[i].detach())) < 1e-12
        rotated = quat_apply(q[i].detach(), u[i].detach())
        torch.testing.assert_close(rotated, -u[i].detach())
    torch.testing.assert_close(q[3], torch.tensor([0.0, 0, 0, 1], dtype=torch.float64))
    torch.testing.assert_close(q[4], torch.tensor([0.0, 0, 0, 1], dtype=torch.float64))
    q.sum().backward()
    assert torch.isfinite(u.grad).all() and torch.isfinite(v.grad).all()


def test_quat_between_gradcheck_generic():
    g = torch.Generator().manual_seed(3)
    u = torch.randn(5, 3, generator=g, dtype=torch.float64, requires_grad=True)
    v = torch.randn(5, 3, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(quat_between, (u, v))


def test_safe_norm_gradient_at_zero():
    x = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    safe_norm(x).backward()
    assert torch.equal(x.grad, torch.zeros(3, dtype=torch.float64))


def test_canonical_sign_and_slerp():
    q = random_quats((50,), 1)
    c = quat_canonical(q)
    assert (c[:, 3] >= 0).all() and quat_equal_up_to_sign(c, q).max() == 0
    p = random_quats((50,), 2)
    assert quat_equal_up_to_sign(quat_slerp(p, q, 0.0), p).max() < 1e-12
    assert quat_equal_up_to_sign(quat_slerp(p, q, 1.0), q).max() < 1e-12
    half = quat_slerp(p, q, torch.full((50,), 0.5, dtype=torch.float64))
    torch.testing.assert_close(quat_geodesic(p, half), quat_geodesic(half, q))


def test_swing_twist_recomposes_and_separates():
    q = random_quats((40,), 5)
    axis = torch.randn(40, 3, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    swing, twist = swing_twist(q, axis)
    assert quat_equal_up_to_sign(quat_mul(swing, twist), q).max() < 1e-12
    a = axis / axis.norm(dim=-1, keepdim=True)
    # The twist turns about the axis; the swing moves the axis as q does.
    torch.testing.assert_close(quat_apply(twist, a), a)
    torch.testing.assert_close(quat_apply(swing, a), quat_apply(q, a))
    assert torch.allclose(
        torch.linalg.cross(twist[:, :3], a, dim=-1), torch.zeros_like(a), atol=1e-12
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_vector_angle_accurate_near_zero_and_pi(dtype):
    u = torch.tensor([[1.0, 0, 0], [1.0, 0, 0]], dtype=dtype)
    v = torch.tensor([[1.0, 1e-4, 0], [-1.0, 1e-4, 0]], dtype=dtype)
    a = vector_angle(u, v)
    torch.testing.assert_close(
        a, torch.tensor([1e-4, torch.pi - 1e-4], dtype=dtype), rtol=1e-3, atol=0
    )


def test_cross_formulations_agree_and_broadcast(monkeypatch):
    import fusepose._tuning as tuning
    from fusepose import rotations

    g = torch.Generator().manual_seed(5)
    u = torch.randn(6, 1, 3, dtype=torch.float64, generator=g)
    v = torch.randn(4, 3, dtype=torch.float64, generator=g)
    expected = torch.linalg.cross(*torch.broadcast_tensors(u, v), dim=-1)
    small = rotations.cross(u, v)
    monkeypatch.setattr(tuning, "CROSS_COMPONENTS_MIN", 0)  # the large-batch form
    large = rotations.cross(u, v)
    assert small.shape == large.shape == (6, 4, 3)
    assert torch.allclose(small, expected, atol=1e-15) and torch.allclose(
        large, expected, atol=1e-15
    )
    q = torch.nn.functional.normalize(
        torch.randn(6, 4, 4, dtype=torch.float64, generator=g), dim=-1
    )
    R = torch.from_numpy(Rotation.from_quat(q.reshape(-1, 4).numpy()).as_matrix()).view(6, 4, 3, 3)
    assert torch.allclose(rotations.quat_apply(q, v), (R @ v[..., None])[..., 0], atol=1e-12)


@pytest.mark.parametrize("large", [False, True])
def test_products_match_scipy_in_both_forms_and_on_any_component_dim(monkeypatch, large):
    """quat_mul, quat_conj_mul (the one ``p^-1 q``), quat_apply and vector_angle against scipy,
    in the bilinear / linalg form and the component form, with the components on the last dim
    and on dim 1 (the batch-last blocks of the FK kernels)."""
    import fusepose._tuning as tuning
    from fusepose.rotations import quat_conj_mul

    if large:
        monkeypatch.setattr(tuning, "BILINEAR_MAX", 0)
        monkeypatch.setattr(tuning, "CROSS_COMPONENTS_MIN", 0)
    p, q = random_quats((5, 3), 31), random_quats((5, 3), 32)
    v = torch.randn(5, 3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(33))
    P, Q = _scipy(p.reshape(-1, 4)), _scipy(q.reshape(-1, 4))
    expected = {
        "mul": (P * Q).as_quat(),
        "conj_mul": (P.inv() * Q).as_quat(),
        "apply": P.apply(v.reshape(-1, 3).numpy()),
    }
    for dim in (-1, 1):
        move = (lambda x: x) if dim == -1 else (lambda x: x.movedim(-1, 1))  # noqa: E731
        back = (lambda x: x) if dim == -1 else (lambda x: x.movedim(1, -1))  # noqa: E731
        got = {
            "mul": back(quat_mul(move(p), move(q), dim=dim)),
            "conj_mul": back(quat_conj_mul(move(p), move(q), dim=dim)),
            "apply": back(quat_apply(move(p), move(v), dim=dim)),
        }
        for name, value in got.items():
            ref = torch.from_numpy(expected[name]).view(value.shape)
            if name == "apply":
                assert torch.allclose(value, ref, atol=1e-12), (name, dim)
            else:
                assert float(quat_equal_up_to_sign(value, ref).max()) < 1e-12, (name, dim)
        angle = vector_angle(move(v), move(p[..., :3]), dim=dim)
        cos = (v * p[..., :3]).sum(-1) / (v.norm(dim=-1) * p[..., :3].norm(dim=-1))
        assert torch.allclose(angle, torch.arccos(cos), atol=1e-9), dim
