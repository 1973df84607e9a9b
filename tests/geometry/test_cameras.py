"""Camera: projection, distortion and its inverse, projection matrices, crop/resize bookkeeping."""

from __future__ import annotations

import pytest
import roma
import torch

from fusepose import Camera
from fusepose.geometry.cameras import crop_to_image, image_to_crop, stack_projections

F64 = torch.float64


def make_camera(dist=(), dtype=F64, seed: int = 0) -> Camera:
    gen = torch.Generator().manual_seed(seed)
    R = roma.rotvec_to_rotmat(0.3 * torch.randn(3, generator=gen, dtype=F64))
    centre = torch.tensor([100.0, -200.0, -3000.0], dtype=F64)
    K = torch.tensor([[1200.0, 0.5, 950.0], [0.0, 1210.0, 530.0], [0.0, 0.0, 1.0]], dtype=F64)
    return Camera(K, R, -R @ centre, torch.tensor(dist, dtype=F64), (1920, 1080), "c").to(dtype)


def scene(n: int = 50, seed: int = 1) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return 800 * (torch.rand(n, 3, generator=gen, dtype=F64) - 0.5)


OPENCV = (-0.25, 0.08, 0.001, -0.0015, -0.01)


def test_projection_is_pinhole_without_distortion() -> None:
    cam = make_camera()
    X = scene()
    xc = X @ cam.R.T + cam.t
    expected = (xc @ cam.K.T)[:, :2] / xc[:, 2:]
    assert torch.allclose(cam.project(X), expected, rtol=0, atol=1e-9)
    Ph = torch.cat([X, torch.ones(50, 1, dtype=F64)], 1) @ cam.projection_matrix().T
    assert torch.allclose(Ph[:, :2] / Ph[:, 2:], expected, rtol=0, atol=1e-9)
    assert cam.distortion_model == "none"


def test_center_and_world_to_camera() -> None:
    cam = make_camera()
    assert torch.allclose(cam.center, torch.tensor([100.0, -200.0, -3000.0], dtype=F64))
    assert cam.world_to_camera(cam.center).abs().max() < 1e-9
    assert (cam.world_to_camera(scene())[:, 2] > 0).all()


@pytest.mark.parametrize(
    "dist,model", [((-0.2,), "radial1"), (OPENCV, "opencv"), ((-0.2, 0.05, 0.001, 0.002), "opencv")]
)
def test_undistort_inverts_distortion(dist, model: str) -> None:
    cam = make_camera(dist)
    assert cam.distortion_model == model and cam.dist.shape == (5,)
    gen = torch.Generator().manual_seed(3)
    X = 2500 * (torch.rand(4, 30, 3, generator=gen, dtype=F64) - 0.5)  # to the corners, batched
    distorted, ideal = cam.project(X), cam.project(X, distort=False)
    inside = ((distorted >= 0) & (distorted < torch.tensor([1920.0, 1080.0], dtype=F64))).all(-1)
    xc = cam.world_to_camera(X)
    inside &= xc[..., :2].norm(dim=-1) < xc[..., 2]  # beyond r = 1 the model can fold over
    assert inside.sum() > 30
    assert (distorted - ideal)[inside].abs().max() > 5.0
    assert (cam.undistort_points(distorted) - ideal)[inside].abs().max() < 1e-8


def test_single_radial_coefficient_is_k1_on_normalised_coordinates() -> None:
    cam = make_camera((-0.2,))
    X = scene()
    xc = cam.world_to_camera(X)
    xn = xc[:, :2] / xc[:, 2:]
    xd = xn * (1 - 0.2 * (xn**2).sum(-1, keepdim=True))
    assert torch.allclose(cam.project(X), cam.normalized_to_pixels(xd), atol=1e-9, rtol=0)


def test_dtype_and_device_follow() -> None:
    cam32 = make_camera(OPENCV, dtype=torch.float32)
    assert cam32.dtype == torch.float32 and cam32.project(scene().float()).dtype == torch.float32
    P = stack_projections([make_camera(), make_camera(seed=2)])
    assert P.shape == (2, 3, 4) and P.dtype == F64
    assert stack_projections([cam32]).dtype == torch.float32


def test_crop_and_resize_matches_point_mapping() -> None:
    cam = make_camera(OPENCV)
    box, size = (600.5, 200.0, 1100.5, 700.0), (256, 256)
    crop = cam.crop_and_resize(box, size)
    X = scene()
    expected = image_to_crop(cam.project(X), box, size)
    assert torch.allclose(crop.project(X), expected, atol=1e-9, rtol=0)
    assert crop.image_size == size and torch.equal(crop.R, cam.R)
    assert torch.allclose(crop_to_image(expected, box, size), cam.project(X), atol=1e-9, rtol=0)


def test_crop_edges_and_identity() -> None:
    box, size = (10.0, 20.0, 110.0, 70.0), (50, 25)
    corners = torch.tensor([[10.0, 20.0], [110.0, 70.0]], dtype=F64)
    out = image_to_crop(corners, box, size)  # outer edges map onto outer edges
    assert torch.allclose(out, torch.tensor([[-0.5, -0.5], [49.5, 24.5]], dtype=F64))
    cam = make_camera()
    same = cam.crop_and_resize((-0.5, -0.5, 1919.5, 1079.5), (1920, 1080))
    assert torch.allclose(same.K, cam.K, atol=1e-12)


def test_projection_gradcheck() -> None:
    cam = make_camera(OPENCV)
    X = scene(4).requires_grad_(True)
    assert torch.autograd.gradcheck(cam.project, (X,))
    uv = cam.project(scene(4)).requires_grad_(True)
    assert torch.autograd.gradcheck(cam.undistort_points, (uv,))


def test_bad_input_raises() -> None:
    cam = make_camera()
    with pytest.raises(ValueError, match="K and R"):
        Camera(torch.eye(2, dtype=F64), cam.R, cam.t)
    with pytest.raises(ValueError, match="dist"):
        Camera(cam.K, cam.R, cam.t, torch.zeros(3, dtype=F64))
    with pytest.raises(ValueError, match="points"):
        cam.project(torch.zeros(4, 2, dtype=F64))
    with pytest.raises(ValueError, match="box"):
        cam.crop_and_resize((10, 10, 5, 20), (64, 64))
    with pytest.raises(ValueError, match="empty"):
        stack_projections([])
