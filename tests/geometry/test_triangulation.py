"""Batched confidence-weighted DLT: exactness, parity with a per-point loop, weights, gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fusepose import triangulate
from fusepose.geometry.cameras import Camera, stack_projections
from fusepose.geometry.triangulation import TriangulationResult

F64 = torch.float64


def look_at(centre: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """World-to-camera rotation of a camera at ``centre`` looking at ``target`` (z forward)."""
    z = target - centre
    z = z / z.norm()
    x = torch.linalg.cross(z, torch.tensor([0.0, 0.0, 1.0], dtype=z.dtype))
    x = x / x.norm()
    return torch.stack([x, torch.linalg.cross(z, x), z])


def random_cameras(V: int, gen: torch.Generator, dist_scale: float = 0.0) -> list[Camera]:
    """``V`` cameras on a ring of radius 3-5 m around a subject near (0, 0, 1000) mm."""
    cams = []
    for v in range(V):
        u = torch.rand(6, generator=gen, dtype=F64)
        ang = 2 * torch.pi * (v + 0.5 * u[0]) / V
        r = 3000 + 2000 * u[1]
        centre = torch.stack([r * torch.cos(ang), r * torch.sin(ang), 800 + 1500 * u[2]])
        R = look_at(centre, torch.tensor([0.0, 0.0, 1000.0], dtype=F64) + 200 * (u[3:] - 0.5))
        f = 1000 + 800 * u[3]
        K = torch.tensor([[f, 0.0, 960 + 40 * u[4]], [0.0, f * (1 + 0.01 * u[5]), 540], [0, 0, 1]])
        dist = dist_scale * torch.tensor([-0.2, 0.05, 0.001, -0.002, 0.01], dtype=F64)
        cams.append(Camera(K.to(F64), R, -R @ centre, dist, (1920, 1080), f"cam{v}"))
    return cams


def subject_points(
    shape: tuple[int, ...], gen: torch.Generator, size: float = 500.0
) -> torch.Tensor:
    """Random points in a ``size`` mm cube around (0, 0, 1000) mm, ``shape + (3,)``."""
    centre = torch.tensor([0.0, 0.0, 1000.0], dtype=F64)
    return centre + size * (torch.rand(*shape, 3, generator=gen, dtype=F64) - 0.5)


def project_all(cams: list[Camera], X: torch.Tensor, distort: bool = False) -> torch.Tensor:
    """``X (..., J, 3)`` -> ``(..., V, J, 2)``."""
    return torch.stack([c.project(X, distort=distort) for c in cams], dim=-3)


def reference_loop(points2d: np.ndarray, P: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Plain per-point reference of the documented formulation: one SVD per point, numpy float64.

    ``points2d (N, V, J, 2)``, ``P (V, 3, 4)``, ``w (N, V, J)`` -> ``(N, J, 3)``. Each view is
    normalised (unit third row, positive determinant, pixels to normalised coordinates); each
    point's world frame is centred on the mean centre of the cameras it uses and scaled by their
    mean distance to it.
    """
    Pn, pps, fs, centres = [], [], [], []
    for Pv in P:
        Pv = Pv * np.sign(np.linalg.det(Pv[:, :3])) / np.linalg.norm(Pv[2, :3])
        cx, cy = Pv[0, :3] @ Pv[2, :3], Pv[1, :3] @ Pv[2, :3]
        f = np.sqrt(
            (np.sum((Pv[0, :3] - cx * Pv[2, :3]) ** 2) + np.sum((Pv[1, :3] - cy * Pv[2, :3]) ** 2))
            / 2
        )
        Pn.append(np.array([[1 / f, 0, -cx / f], [0, 1 / f, -cy / f], [0, 0, 1]]) @ Pv)
        pps.append((cx, cy))
        fs.append(f)
        c = np.linalg.svd(Pv)[2][-1]
        centres.append(c[:3] / c[3])
    N, V, J, _ = points2d.shape
    out = np.full((N, J, 3), np.nan)
    for n in range(N):
        for j in range(J):
            views = [v for v in range(V) if w[n, v, j] > 0]
            if len(views) < 2:
                continue
            c0 = np.mean([centres[v] for v in views], axis=0)
            s = np.mean([np.linalg.norm(centres[v] - c0) for v in views])
            H = np.eye(4)
            H[:3, :3] *= s
            H[:3, 3] = c0
            rows = []
            for v in views:
                x = (points2d[n, v, j] - pps[v]) / fs[v]
                rows.append(w[n, v, j] * (x[0] * Pn[v][2] - Pn[v][0]) @ H)
                rows.append(w[n, v, j] * (x[1] * Pn[v][2] - Pn[v][1]) @ H)
            Xh = np.linalg.svd(np.array(rows))[2][-1]
            out[n, j] = Xh[:3] / Xh[3] * s + c0
    return out


@pytest.mark.parametrize("V", range(2, 9))
def test_noise_free_round_trip(V: int) -> None:
    gen = torch.Generator().manual_seed(V)
    cams = random_cameras(V, gen)
    X = subject_points((5, 17), gen)
    Y = triangulate(project_all(cams, X), stack_projections(cams))
    assert Y.shape == X.shape and Y.dtype == F64
    rel = (Y - X).norm(dim=-1).max() / X.norm(dim=-1).max()
    assert rel < 1e-6, f"largest relative error {rel:.3g}"


@pytest.mark.parametrize("V", [2, 4, 8])
def test_round_trip_with_distortion_after_undistort(V: int) -> None:
    gen = torch.Generator().manual_seed(10 + V)
    cams = random_cameras(V, gen, dist_scale=1.0)
    X = subject_points((4, 17), gen, size=2000.0)
    uv = project_all(cams, X, distort=True)
    assert (uv - project_all(cams, X)).abs().max() > 1.0  # the distortion is not negligible
    und = torch.stack([c.undistort_points(uv[..., v, :, :]) for v, c in enumerate(cams)], dim=-3)
    Y = triangulate(und, stack_projections(cams))
    rel = (Y - X).norm(dim=-1).max() / X.norm(dim=-1).max()
    assert rel < 1e-6, f"largest relative error {rel:.3g}"


def noisy_problem(seed: int, N: int = 6, V: int = 4, J: int = 17, noise: float = 3.0):
    gen = torch.Generator().manual_seed(seed)
    cams = random_cameras(V, gen)
    X = subject_points((N, J), gen)
    uv = project_all(cams, X) + noise * torch.randn(N, V, J, 2, generator=gen, dtype=F64)
    conf = 0.1 + torch.rand(N, V, J, generator=gen, dtype=F64)
    return cams, stack_projections(cams), X, uv, conf


def test_parity_with_per_point_reference_loop() -> None:
    _, P, _, uv, conf = noisy_problem(1, V=5)
    gen = torch.Generator().manual_seed(100)
    # some views unused, some points left with fewer than two views
    conf[:2] *= torch.rand(2, 5, 17, generator=gen, dtype=F64) > 0.4
    Y = triangulate(uv, P, conf)
    ref = torch.from_numpy(reference_loop(uv.numpy(), P.numpy(), conf.numpy()))
    assert torch.equal(torch.isnan(Y), torch.isnan(ref)) and torch.isnan(Y).any()
    err = (Y - ref).norm(dim=-1).nan_to_num(0.0)
    where = np.unravel_index(err.argmax().item(), err.shape)
    assert err.max() < 1e-4, f"max {err.max():.3g} mm at {where}"


@pytest.mark.parametrize("method", ["eigh", "svd"])
def test_solvers_agree(method: str) -> None:
    _, P, _, uv, conf = noisy_problem(2, noise=20.0)
    d = (triangulate(uv, P, conf) - triangulate(uv, P, conf, method=method)).norm(dim=-1)
    assert d.max() < 1e-6


def test_float32_agrees_with_float64_svd_to_a_hundredth_of_a_mm() -> None:
    _, P, _, uv, conf = noisy_problem(3, N=50)
    ref = triangulate(uv, P, conf, method="svd")
    Y = triangulate(uv.float(), P.float(), conf.float())
    assert Y.dtype == torch.float32
    # float32 inputs round the pixels to ~6e-5 px, i.e. a few micrometres in 3D
    assert (Y.double() - ref).norm(dim=-1).max() < 0.01


def test_scaling_the_confidences_of_a_point_changes_nothing() -> None:
    _, P, _, uv, conf = noisy_problem(4)
    gen = torch.Generator().manual_seed(101)
    scale = torch.rand(conf.shape[0], 1, conf.shape[2], generator=gen, dtype=F64) * 100 + 0.01
    d = (triangulate(uv, P, conf) - triangulate(uv, P, conf * scale)).norm(dim=-1)
    assert d.max() < 1e-8


def test_a_zero_confidence_view_has_no_influence() -> None:
    _, P, _, uv, conf = noisy_problem(5)
    conf[:, 0] = 0
    wild = uv.clone()
    gen = torch.Generator().manual_seed(103)
    wild[:, 0] += 500 * torch.randn(wild[:, 0].shape, generator=gen, dtype=F64)
    without = triangulate(uv[:, 1:], P[1:], conf[:, 1:])
    for pts in (uv, wild):
        r = triangulate(pts, P, conf, return_details=True)
        assert (r.points - without).norm(dim=-1).max() < 1e-8
        assert not r.views_used[:, 0].any() and r.views_used[:, 1:].all()


def test_nan_points_are_missing_detections() -> None:
    _, P, _, uv, conf = noisy_problem(6)
    uv[0, 1, 3] = float("nan")
    c0 = conf.clone()
    c0[0, 1, 3] = 0
    r = triangulate(uv, P, conf, return_details=True)
    assert torch.isfinite(r.points).all()
    uv2 = uv.clone()
    uv2[0, 1, 3] = 0
    assert (r.points - triangulate(uv2, P, c0)).abs().max() < 1e-9
    assert not r.views_used[0, 1, 3] and torch.isnan(r.reprojection_error[0, 1, 3])


def test_fewer_than_two_views_gives_nan_and_mask() -> None:
    _, P, _, uv, conf = noisy_problem(7)
    conf[0, :3, 2] = 0  # one view left
    conf[1, :, 5] = 0  # none left
    r = triangulate(uv, P, conf, return_details=True)
    assert isinstance(r, TriangulationResult)
    assert not r.valid[0, 2] and not r.valid[1, 5] and r.valid.sum() == r.valid.numel() - 2
    assert torch.isnan(r.points[0, 2]).all() and torch.isnan(r.points[1, 5]).all()
    assert r.num_views[0, 2] == 1 and r.num_views[1, 5] == 0
    assert r.reprojection_error.shape == conf.shape and r.views_used.shape == conf.shape


def test_a_point_behind_a_used_camera_is_invalid() -> None:
    gen = torch.Generator().manual_seed(8)
    cams = random_cameras(3, gen)
    X = subject_points((2, 4), gen)
    away = Camera(
        cams[0].K,
        -cams[0].R * torch.tensor([[1.0], [-1.0], [1.0]], dtype=F64),
        cams[0].t * torch.tensor([-1.0, 1.0, -1.0], dtype=F64),
    )  # turned to face away
    cams = [away, *cams[1:]]
    P = stack_projections(cams)
    assert (cams[0].world_to_camera(X)[..., 2] < 0).all()
    uv = project_all(cams, X)  # algebraic projections of points behind camera 0
    r = triangulate(uv, P, return_details=True)
    assert not r.valid.any() and torch.isnan(r.points).all()
    conf = torch.ones(2, 3, 4, dtype=F64)
    conf[:, 0] = 0  # without the camera facing away the points are fine
    assert (triangulate(uv, P, conf) - X).norm(dim=-1).max() < 1e-6


def test_bad_input_raises() -> None:
    _, P, _, uv, conf = noisy_problem(9)
    with pytest.raises(ValueError, match="V=4"):
        triangulate(uv, P[:3])
    with pytest.raises(ValueError, match="confidences"):
        triangulate(uv, P, -conf)
    bad = conf.clone()
    bad[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="confidences"):
        triangulate(uv, P, bad)
    with pytest.raises(ValueError, match="confidences"):
        triangulate(uv, P, conf[:, :, :3])
    with pytest.raises(ValueError, match="projections"):
        triangulate(uv, P * float("inf"))
    with pytest.raises(ValueError, match="points2d"):
        triangulate(uv[..., :1], P)
    flat = P.clone()
    flat[1, :, :3] = 0  # a camera at infinity / degenerate matrix
    with pytest.raises(ValueError, match="invertible"):
        triangulate(uv, flat)
    with pytest.raises(ValueError, match="method"):
        triangulate(uv, P, method="qr")


def test_leading_dims_and_per_frame_projections() -> None:
    _, P, _, uv, conf = noisy_problem(10, N=6)
    Y = triangulate(uv, P, conf)
    Yb = triangulate(uv.reshape(2, 3, 4, 17, 2), P, conf.reshape(2, 3, 4, 17))
    assert Yb.shape == (2, 3, 17, 3) and (Yb.reshape(6, 17, 3) - Y).abs().max() < 1e-9
    gen = torch.Generator().manual_seed(102)
    scale = torch.rand(6, 4, 1, 1, generator=gen, dtype=F64).add(0.5)
    Pf = P.expand(6, 4, 3, 4) * scale  # the scale of a projection matrix is irrelevant
    assert (triangulate(uv, Pf, conf) - Y).abs().max() < 1e-8
    assert triangulate(uv[0], P, conf[0]).shape == (17, 3)
    assert triangulate(uv[:0], P, conf[:0]).shape == (0, 17, 3)  # empty batches are fine
    assert triangulate(uv[:, :, :0], P).shape == (6, 0, 3)


def test_gradcheck_points_and_confidences() -> None:
    _, P, _, uv, conf = noisy_problem(11, N=2, V=3, J=2)
    uv.requires_grad_(True)
    conf.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, b: triangulate(a, P, b), (uv, conf))
    conf = conf.detach().clone()
    conf[0, 0, 1] = 0  # the per-point frame path too
    P = P.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: triangulate(uv.detach(), p, conf), (P,))


def test_gradients_are_finite_next_to_invalid_points() -> None:
    _, P, _, uv, conf = noisy_problem(12, N=2)
    conf[0, 1:, 0] = 0
    uv[1, 2, 3] = float("nan")
    uv.requires_grad_(True)
    conf.requires_grad_(True)
    Y = triangulate(uv, P, conf)
    Y.nan_to_num(0.0).sum().backward()
    assert torch.isfinite(uv.grad).all() and torch.isfinite(conf.grad).all()


def test_robust_option_excludes_outlier_views() -> None:
    gen = torch.Generator().manual_seed(13)
    cams = random_cameras(5, gen)
    P = stack_projections(cams)
    X = subject_points((20, 17), gen)
    uv = project_all(cams, X) + torch.randn(20, 5, 17, 2, generator=gen, dtype=F64)
    outlier = torch.rand(20, 17, generator=gen) < 0.3
    uv[:, 2] += outlier[..., None] * 150.0
    plain = triangulate(uv, P, return_details=True)
    robust = triangulate(uv, P, return_details=True, robust=True)
    assert (robust.views_used[:, 2] == ~outlier).all()
    assert robust.views_used.sum(1).min() >= 2
    oracle_conf = torch.ones(20, 5, 17, dtype=F64)
    oracle_conf[:, 2] = (~outlier).to(F64)  # what a user who knew the outliers would do
    assert (robust.points - triangulate(uv, P, oracle_conf)).norm(dim=-1).max() < 1e-8
    err_plain = (plain.points - X).norm(dim=-1)[outlier]
    err_robust = (robust.points - X).norm(dim=-1)[outlier]
    assert err_robust.median() * 5 < err_plain.median()
    kept = robust.views_used
    assert robust.reprojection_error[kept].mean() < plain.reprojection_error[kept].mean()


def test_robust_option_with_per_frame_projections_and_float32() -> None:
    gen = torch.Generator().manual_seed(14)
    cams = random_cameras(4, gen)
    P = stack_projections(cams)
    X = subject_points((6, 5), gen)
    uv = project_all(cams, X) + 0.5 * torch.randn(6, 4, 5, 2, generator=gen, dtype=F64)
    uv[:, 1, 0] += 200.0
    shared = triangulate(uv, P, return_details=True, robust=True)
    per_frame = triangulate(uv, P.expand(6, 4, 3, 4), return_details=True, robust=True)
    assert torch.equal(shared.views_used, per_frame.views_used)
    assert not shared.views_used[:, 1, 0].any() and shared.views_used[:, :, 1:].all()
    assert (shared.points - per_frame.points).abs().max() < 1e-9
    r32 = triangulate(uv.float(), P.float(), return_details=True, robust=True)
    assert r32.points.dtype == r32.reprojection_error.dtype == torch.float32
    assert torch.equal(r32.views_used, shared.views_used)
