"""Degenerate triangulations: coincident or nearly coincident cameras are flagged invalid, an
infinite confidence is refused, a huge one cannot wreck the point, and invalid points send
exactly zero gradients."""

from __future__ import annotations

import math

import pytest
import roma
import torch

from fusepose.geometry.cameras import Camera, stack_projections
from fusepose.geometry.triangulation import MAX_CONFIDENCE_RATIO, triangulate
from helpers import studio_camera

F64 = torch.float64
X = torch.tensor([[100.0, 50, 1000], [0, 0, 900], [-200, 100, 1200]], dtype=F64)


def _turned(cam: Camera, angle: float) -> Camera:
    """The same camera centre, looking ``angle`` rad to the side."""
    R = roma.rotvec_to_rotmat(torch.tensor([0.0, angle, 0.0], dtype=F64)) @ cam.R
    return Camera(K=cam.K, R=R, t=-(R @ cam.center), image_size=cam.image_size)


def _views(cams, noise=0.5, seed=0):
    g = torch.Generator().manual_seed(seed)
    uv = torch.stack([c.project(X) for c in cams])
    return uv + noise * torch.randn(uv.shape, generator=g, dtype=F64), stack_projections(cams)


A = studio_camera([3000.0, 0, 1500])
B = studio_camera([0, 3000.0, 1500])


@pytest.mark.parametrize(
    "other, noise",
    [
        (A, 0.0),
        (A, 0.5),  # the same camera twice
        (_turned(A, 0.05), 0.0),
        (_turned(A, 0.05), 0.5),  # one centre, two directions
        (studio_camera([3000.0, 1.0, 1500]), 0.5),  # a 1 mm baseline
        (studio_camera([3000.0, 40.0, 1500]), 0.5),  # 40 mm at 3 m: rays 0.76 degrees apart
    ],
)
def test_degenerate_baselines_are_invalid(other, noise) -> None:
    uv, P = _views([A, other], noise)
    r = triangulate(uv, P, return_details=True)
    assert not r.valid.any() and torch.isnan(r.points).all()


def test_a_wide_enough_baseline_and_the_option() -> None:
    near = studio_camera([3000.0, 200.0, 1500])  # about 3.8 degrees
    uv, P = _views([A, near], 0.0)
    r = triangulate(uv, P, return_details=True)
    assert r.valid.all() and float((r.points - X).norm(dim=-1).max()) < 1e-6
    assert not triangulate(uv, P, return_details=True, min_ray_angle=5.0).valid.any()
    uv, P = _views([A, studio_camera([3000.0, 40.0, 1500])], 0.0)
    assert triangulate(uv, P, return_details=True, min_ray_angle=0.0).valid.all()


def test_a_coincident_pair_plus_a_real_view_is_fine() -> None:
    uv, P = _views([A, A, B], 0.0)
    r = triangulate(uv, P, return_details=True)
    assert r.valid.all() and float((r.points - X).norm(dim=-1).max()) < 1e-6


@pytest.mark.parametrize("bad", [math.inf, math.nan, -1.0])
def test_non_finite_or_negative_confidences_are_refused(bad) -> None:
    uv, P = _views([A, B])
    conf = torch.ones(2, 3, dtype=F64)
    conf[0, 1] = bad
    with pytest.raises(ValueError, match="confidences must be finite"):
        triangulate(uv, P, conf)


def test_a_huge_confidence_is_clipped_to_the_documented_ratio() -> None:
    uv, P = _views([A, B, studio_camera([-3000.0, 0, 1500])], 0.5)
    conf = torch.ones(3, 3, dtype=F64)
    conf[0] = 1e6
    clipped = conf.clone()
    clipped[0] = MAX_CONFIDENCE_RATIO
    got = triangulate(uv, P, conf)
    assert torch.allclose(got, triangulate(uv, P, clipped), atol=1e-9)
    assert float((got - X).norm(dim=-1).max()) < 5.0  # unclipped, 1e12 in the normal matrix: 1.5 m


@pytest.mark.parametrize("case", ["one view", "identical", "coincident", "one point one view"])
def test_gradients_of_invalid_points_are_exactly_zero(case) -> None:
    cams = {
        "one view": [A],
        "identical": [A, A],
        "coincident": [A, _turned(A, 0.05)],
        "one point one view": [A, B],
    }[case]
    uv, P = _views(cams)
    if case == "one point one view":
        uv[1, 0] = math.nan
    uv.requires_grad_(True)
    P.requires_grad_(True)
    conf = torch.ones(uv.shape[:-1], dtype=F64, requires_grad=True)
    r = triangulate(uv, P, conf, return_details=True)
    torch.nan_to_num(r.points).sum().backward()
    for g in (uv.grad, P.grad, conf.grad):
        assert torch.isfinite(g).all()
    invalid = ~r.valid
    assert invalid.any()
    assert (uv.grad[:, invalid] == 0).all() and (conf.grad[:, invalid] == 0).all()
    if case == "one point one view":  # the valid points still get their gradients
        assert (uv.grad[:, 1:] != 0).any()
    else:
        assert (P.grad == 0).all()


def _half_angle_reference(points, cams, used):
    """Per point, the largest angle (degrees) between a used ray and the mean used direction."""
    centres = torch.stack([c.center for c in cams])  # (V, 3)
    rays = points[..., None, :, :] - centres[:, None, :]  # (..., V, J, 3)
    u = rays / rays.norm(dim=-1, keepdim=True)
    m = (u * used[..., None]).sum(dim=-3)
    m = m / m.norm(dim=-1, keepdim=True)
    cos = (u * m[..., None, :, :]).sum(-1).clamp(-1, 1)
    return torch.where(used, torch.rad2deg(torch.acos(cos)), 0.0).amax(dim=-2)


@pytest.mark.parametrize("shared", [True, False])
def test_the_ray_angle_test_matches_its_definition(shared) -> None:
    """Both stages of the test (a wide camera pair first, the mean direction for the rest): rigs
    with cameras close together, missing views, angles around the boundary."""
    g = torch.Generator().manual_seed(3)
    cams = [A, studio_camera([3000.0, 60.0, 1500]), studio_camera([3000.0, 0, 1560]), B]
    X = torch.tensor([0.0, 0, 1000]) + 800 * torch.randn(100, 4, 3, generator=g, dtype=F64)
    uv = torch.stack([c.project(X) for c in cams], dim=-3)
    uv = uv + 0.3 * torch.randn(uv.shape, generator=g, dtype=F64)
    conf = torch.rand(100, 4, 4, generator=g, dtype=F64)
    conf[:, 3][conf[:, 3] < 0.7] = 0  # the far camera mostly unused: near-degenerate points
    P = stack_projections(cams)
    if not shared:
        P = P.expand(100, 4, 3, 4)
    free = triangulate(uv, P, conf, return_details=True, min_ray_angle=0.0)
    half = _half_angle_reference(free.points, cams, free.views_used)
    mixed = 0
    for angle in (0.5, 1.0, 2.0, 20.0):
        got = triangulate(uv, P, conf, return_details=True, min_ray_angle=angle).valid
        clear = (half - angle / 2).abs() > 1e-6  # away from the boundary by more than rounding
        assert clear.float().mean() > 0.95
        want = free.valid & (half > angle / 2)
        assert (got == want)[clear].all()
        mixed += 0 < int(want.sum()) < int(free.valid.sum())
    assert mixed >= 2  # the angles do split the points
