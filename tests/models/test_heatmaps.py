"""soft_argmax (pixel-centre convention) and the mapping from heatmaps back to image pixels."""

from __future__ import annotations

import pytest
import torch

from fusepose import Camera, soft_argmax
from fusepose.models.heatmaps import heatmap_to_image, image_to_heatmap

F64 = torch.float64


def gaussian_maps(centres: torch.Tensor, H: int, W: int, sigma: float = 1.5) -> torch.Tensor:
    """Log-Gaussian maps ``(..., J, H, W)`` centred at ``centres (..., J, 2)`` (x, y)."""
    ys = torch.arange(H, dtype=F64)[:, None]
    xs = torch.arange(W, dtype=F64)[None, :]
    dx = xs - centres[..., 0, None, None]
    dy = ys - centres[..., 1, None, None]
    return -(dx**2 + dy**2) / (2 * sigma**2)


def test_pixel_centre_convention() -> None:
    maps = torch.full((1, 8, 10), -50.0, dtype=F64)
    maps[0, 2, 5] = 50.0  # row 2, column 5
    assert torch.allclose(soft_argmax(maps), torch.tensor([[5.0, 2.0]], dtype=F64), atol=1e-9)


def test_subpixel_gaussian_centres_are_recovered() -> None:
    centres = torch.tensor([[[10.3, 9.6], [30.0, 20.25]], [[15.5, 15.5], [9.2, 36.9]]], dtype=F64)
    maps = gaussian_maps(centres, 48, 40)  # (2, 2, 48, 40)
    out = soft_argmax(maps)  # temperature 1 on log-probabilities: the Gaussian itself
    assert out.shape == (2, 2, 2) and out.dtype == F64
    assert (out - centres).abs().max() < 1e-6


def test_temperature_sharpens() -> None:
    maps = torch.randn(3, 16, 16, dtype=F64, generator=torch.Generator().manual_seed(0))
    hard = maps.flatten(-2).argmax(-1)
    maps.flatten(-2).scatter_add_(-1, hard[:, None], torch.ones(3, 1, dtype=F64))  # a clear peak
    expected = torch.stack([hard % 16, hard // 16], dim=-1).to(F64)
    assert (soft_argmax(maps, temperature=1e-3) - expected).abs().max() < 1e-6
    assert (soft_argmax(maps, temperature=1e3) - 7.5).abs().max() < 0.1  # uniform: the centre


def test_gradients() -> None:
    gen = torch.Generator().manual_seed(1)
    maps = torch.randn(2, 2, 4, 3, generator=gen, dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda m: soft_argmax(m, 0.7), (maps,))


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="heatmaps"):
        soft_argmax(torch.zeros(4, 4))
    with pytest.raises(ValueError, match="temperature"):
        soft_argmax(torch.zeros(1, 4, 4), temperature=0)
    with pytest.raises(ValueError, match="box"):
        heatmap_to_image(torch.zeros(3, 2), (64, 64), (0, 0, 1))


def test_heatmap_edges_map_onto_box_edges() -> None:
    box = (100.0, 50.0, 356.0, 306.0)
    edges = torch.tensor([[-0.5, -0.5], [63.5, 63.5]], dtype=F64)
    out = heatmap_to_image(edges, (64, 64), box)
    assert torch.allclose(out, torch.tensor([[100.0, 50.0], [356.0, 306.0]], dtype=F64))
    pts = torch.rand(5, 2, generator=torch.Generator().manual_seed(2), dtype=F64) * 60
    back = image_to_heatmap(heatmap_to_image(pts, (64, 48), box), (64, 48), box)
    assert torch.allclose(back, pts)


def test_per_view_boxes_broadcast() -> None:
    boxes = torch.tensor([[0.0, 0.0, 64.0, 64.0], [10.0, 20.0, 138.0, 148.0]], dtype=F64)  # (V, 4)
    coords = torch.full((2, 3, 2), 31.5, dtype=F64)  # (V, J, 2): the heatmap centre
    out = heatmap_to_image(coords, (64, 64), boxes)
    assert torch.allclose(out[0], torch.full((3, 2), 32.0, dtype=F64))
    assert torch.allclose(out[1], torch.tensor([74.0, 84.0], dtype=F64).expand(3, 2))


def test_consistent_with_camera_crop() -> None:
    """A joint projected by the cropped camera onto a stride-4 heatmap maps back to the image."""
    K = torch.tensor([[1000.0, 0, 640], [0, 1000.0, 360], [0, 0, 1]], dtype=F64)
    cam = Camera(K, torch.eye(3, dtype=F64), torch.tensor([0.0, 0.0, 3000.0], dtype=F64))
    box, net_in, hm = (400.0, 100.0, 912.0, 612.0), (256, 256), (64, 64)
    X = torch.tensor([[100.0, -50.0, 10.0], [-80.0, 120.0, -30.0]], dtype=F64)
    in_heatmap = cam.crop_and_resize(box, hm).project(X)
    assert torch.allclose(heatmap_to_image(in_heatmap, hm, box), cam.project(X), atol=1e-9)
    in_input = cam.crop_and_resize(box, net_in).project(X)  # stride 4 between input and heatmap
    assert torch.allclose((in_heatmap + 0.5) * 4 - 0.5, in_input, atol=1e-9)
