"""Soft-argmax of joint heatmaps and the mapping of heatmap coordinates back to image pixels.

Pixel-centre convention (the same as :mod:`fusepose.cameras`): the centre of heatmap pixel
(row ``i``, column ``j``) is at ``(x=j, y=i)``; pixel ``j`` covers ``[j - 0.5, j + 0.5]``, so a
``W x H`` heatmap spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``. A heatmap covering the crop box
``(x0, y0, x1, y1)`` (outer edges, image pixels) maps its edges onto the box edges, whatever the
network stride or input size:  ``x_image = x0 + (x + 0.5) * (x1 - x0) / W``.
"""

from __future__ import annotations

import torch

from fusepose._checks import check_floating, check_last_dims


def soft_argmax(heatmaps: torch.Tensor, temperature: float = 1.0) -> torch.Tensor:
    """Expected pixel position under ``softmax(heatmaps / temperature)`` over each map.

    Args:
        heatmaps: ``(..., J, H, W)`` scores (logits).
        temperature: > 0; smaller values sharpen the distribution towards the hard argmax.

    Returns:
        ``(..., J, 2)`` coordinates ``(x, y)`` in heatmap pixels (pixel (i, j) centred at x=j, y=i).
    """
    check_last_dims(heatmaps, "heatmaps", [None, None, None])
    check_floating(heatmaps, "heatmaps")
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    H, W = heatmaps.shape[-2:]
    p = torch.softmax(heatmaps.flatten(-2) / temperature, dim=-1).unflatten(-1, (H, W))
    xs = torch.arange(W, dtype=heatmaps.dtype, device=heatmaps.device)
    ys = torch.arange(H, dtype=heatmaps.dtype, device=heatmaps.device)
    return torch.stack([(p.sum(-2) * xs).sum(-1), (p.sum(-1) * ys).sum(-1)], dim=-1)


def heatmap_to_image(coords: torch.Tensor, heatmap_size: tuple[int, int],
                     box: torch.Tensor | tuple[float, float, float, float]) -> torch.Tensor:
    """Heatmap pixels -> image pixels through the crop the heatmap was computed on.

    Args:
        coords: ``(..., J, 2)`` heatmap coordinates (e.g. from :func:`soft_argmax`).
        heatmap_size: ``(W, H)`` of the heatmap.
        box: crop ``(x0, y0, x1, y1)`` in image pixels (outer edges), or a tensor ``(..., 4)`` with
            one box per leading index (e.g. per view), broadcast against ``coords[..., 0, :]``.

    Returns:
        ``(..., J, 2)`` image pixel coordinates.
    """
    check_last_dims(coords, "coords", [None, 2])
    box = torch.as_tensor(box, dtype=coords.dtype, device=coords.device)
    check_last_dims(box, "box", [4])
    size = coords.new_tensor([float(heatmap_size[0]), float(heatmap_size[1])])
    origin, extent = box[..., None, :2], box[..., None, 2:] - box[..., None, :2]
    return origin + (coords + 0.5) * extent / size


def image_to_heatmap(uv: torch.Tensor, heatmap_size: tuple[int, int],
                     box: torch.Tensor | tuple[float, float, float, float]) -> torch.Tensor:
    """Inverse of :func:`heatmap_to_image`: ``(..., J, 2)`` image pixels -> heatmap pixels."""
    check_last_dims(uv, "uv", [None, 2])
    box = torch.as_tensor(box, dtype=uv.dtype, device=uv.device)
    check_last_dims(box, "box", [4])
    size = uv.new_tensor([float(heatmap_size[0]), float(heatmap_size[1])])
    origin, extent = box[..., None, :2], box[..., None, 2:] - box[..., None, :2]
    return (uv - origin) * size / extent - 0.5
