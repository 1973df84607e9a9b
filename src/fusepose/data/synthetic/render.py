"""A small capsule-body renderer: per-view person crops for training the 2D network on the CPU.

Each crop is the square person box of :func:`~fusepose.data.synthetic.detections.person_boxes`
(the same box the simulated detector uses) resized to ``size x size`` pixels. The body is the
:class:`~fusepose.data.synthetic.body.CapsuleBody`; every capsule is drawn by its projection:

- the axis end points are projected (lens distortion included) into crop pixels, with depths
  ``z_a, z_b`` and projected radii ``f r / z``;
- a pixel ``p`` is inside the capsule when its distance ``d`` to the projected axis (closest point at
  parameter ``s``) is below the radius interpolated at ``s`` (``rho``): the silhouette of a capsule
  seen at a distance much larger than its radius, end caps included;
- its depth is that of the capsule's front surface, ``z(s) - r sqrt(1 - d^2 / rho^2)``, and a
  z-buffer (the minimum over capsules) decides which part a pixel shows;
- shading is Lambertian for a light at the camera: ``ambient + (1 - ambient) sqrt(1 - d^2/rho^2)``
  times the part colour (:data:`~fusepose.data.synthetic.body.PART_COLOURS`).

Everything is one tensor computation over (crops, views, capsules, pixels), in blocks of crops.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from fusepose._checks import check_floating
from fusepose.cameras import Camera
from fusepose.data.synthetic.body import CapsuleBody, capsule_body
from fusepose.data.synthetic.detections import person_boxes
from fusepose.skeleton import Skeleton


@dataclass
class RenderedCrops:
    """``N`` poses rendered in ``V`` views at ``H = W = size``.

    Attributes:
        images: ``(N, V, 3, H, W)`` uint8 (or float in ``[0, 1]`` with ``as_float=True``).
        parts: ``(N, V, H, W)`` long, the capsule index each pixel shows, ``-1`` for background.
        boxes: ``(N, V, 4)`` crop boxes ``(x0, y0, x1, y1)`` in the source images' pixels.
        K: ``(N, V, 3, 3)`` intrinsics of the crop cameras (the source ``K`` then the crop map).
        joints2d: ``(N, V, J, 2)`` joint projections in crop pixels (heatmap targets).
        cameras: the ``V`` source cameras.
    """

    images: torch.Tensor
    parts: torch.Tensor
    boxes: torch.Tensor
    K: torch.Tensor
    joints2d: torch.Tensor
    cameras: list[Camera]

    def crop_cameras(self, n: int) -> list[Camera]:
        """The ``V`` crop cameras of pose ``n`` (``Camera.crop_and_resize`` of each source camera)."""
        size = (self.images.shape[-1], self.images.shape[-2])
        return [
            cam.crop_and_resize(self.boxes[n, v].tolist(), size)
            for v, cam in enumerate(self.cameras)
        ]


def render_crops(
    positions: torch.Tensor,
    skeleton: Skeleton,
    cameras: Sequence[Camera],
    size: int = 128,
    body: CapsuleBody | None = None,
    margin: float = 0.25,
    background: tuple[float, float, float] | None = None,
    ambient: float = 0.35,
    as_float: bool = False,
    seed: int = 0,
    chunk: int = 8,
) -> RenderedCrops:
    """Render the capsule body of every pose in every camera, cropped around the person.

    Args:
        positions: ``(N, J, 3)`` joint positions in world mm.
        skeleton: the joint tree (for the default body).
        cameras: ``V`` source cameras.
        size: crop side ``H = W`` in pixels (e.g. 128 .. 320).
        body: the capsules (default :func:`capsule_body` of ``skeleton``).
        margin: person-box margin (as the simulated detector's ``crop_margin``).
        background: RGB in ``[0, 1]``; ``None`` draws a seeded random grey-ish colour per crop with
            a little pixel noise (so a network cannot key on one background value).
        ambient: shading floor in ``[0, 1]``.
        as_float: return float images in ``[0, 1]`` instead of uint8.
        seed: seed of the backgrounds.
        chunk: poses per block (memory: ``chunk * V * C * size^2`` floats per temporary).

    Returns:
        :class:`RenderedCrops`.
    """
    check_floating(positions, "positions")
    if positions.ndim != 3 or positions.shape[1:] != (skeleton.num_joints, 3):
        raise ValueError(
            f"positions must be (N, J={skeleton.num_joints}, 3), got {tuple(positions.shape)}"
        )
    if len(cameras) == 0:
        raise ValueError("cameras must not be empty")
    if size < 8:
        raise ValueError(f"size must be at least 8 pixels, got {size}")
    body = body or capsule_body(skeleton)
    x = positions.detach().to("cpu", torch.float64)
    cams = [c.to("cpu", torch.float64) for c in cameras]
    uv = torch.stack([c.project(x) for c in cams], dim=1)  # (N, V, J, 2)
    depth = torch.stack([c.world_to_camera(x)[..., 2] for c in cams], dim=1)  # (N, V, J)
    if not (depth > 0).all():
        raise ValueError("positions: every joint must be in front of every camera (depth > 0)")
    boxes = person_boxes(uv, margin)
    scale = size / (boxes[..., 2] - boxes[..., 0])  # (N, V) crop px per image px
    joints2d = (uv - boxes[..., None, :2]) * scale[..., None, None] - 0.5
    K = torch.stack([c.K for c in cams]).expand(*scale.shape, 3, 3).clone()
    A = torch.zeros_like(K)
    A[..., 0, 0] = A[..., 1, 1] = scale
    A[..., :2, 2] = -scale[..., None] * boxes[..., :2] - 0.5
    A[..., 2, 2] = 1.0
    K = A @ K
    focal = K[..., 0, 0]  # (N, V)

    g = torch.Generator().manual_seed(int(seed))
    N, V = scale.shape
    if background is None:
        bg = 0.25 + 0.5 * torch.rand(N, V, 3, 1, 1, generator=g)
        bg = (bg + 0.03 * torch.randn(N, V, 1, size, size, generator=g)).clamp(0, 1)
    else:
        bg = torch.tensor(background, dtype=torch.float32).view(1, 1, 3, 1, 1).expand(
            N, V, 3, size, size)
    ys, xs = torch.meshgrid(torch.arange(size, dtype=torch.float32),
                            torch.arange(size, dtype=torch.float32), indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=-1)  # (P, 2)
    images, parts = [], []
    for start in range(0, N, chunk):
        sl = slice(start, start + chunk)
        img, part = _draw(joints2d[sl].float(), depth[sl].float(), focal[sl].float(), body, pix,
                          bg[sl], ambient, size)
        images.append(img)
        parts.append(part)
    image = torch.cat(images)
    if not as_float:
        image = (image * 255).round().to(torch.uint8)
    return RenderedCrops(
        images=image, parts=torch.cat(parts), boxes=boxes.to(positions), K=K.to(positions),
        joints2d=joints2d.to(positions), cameras=list(cameras),
    )


def _draw(uv, z, focal, body: CapsuleBody, pix, bg, ambient: float, size: int):
    """One block: ``uv (n, V, J, 2)`` crop px, ``z (n, V, J)``, ``focal (n, V)``, ``pix (P, 2)``,
    ``bg (n, V, 3, H, W)`` -> images ``(n, V, 3, H, W)`` float and parts ``(n, V, H, W)``."""
    ia, ib = body.ends[:, 0], body.ends[:, 1]
    r = body.radii.float()
    a, b = uv[..., ia, :], uv[..., ib, :]  # (n, V, C, 2)
    za, zb = z[..., ia], z[..., ib]  # (n, V, C)
    ra, rb = focal[..., None] * r / za, focal[..., None] * r / zb
    ab = b - a
    ab2 = (ab * ab).sum(-1).clamp_min(1e-6)
    # (n, V, C, P) from per-capsule coefficients and the pixel grid by broadcasting
    px, py = pix[:, 0], pix[:, 1]
    dx, dy = px - a[..., 0:1], py - a[..., 1:2]
    s = ((dx * ab[..., 0:1] + dy * ab[..., 1:2]) / ab2[..., None]).clamp_(0, 1)
    ex, ey = dx - s * ab[..., 0:1], dy - s * ab[..., 1:2]
    d2 = ex * ex + ey * ey
    rho = ra[..., None] + s * (rb - ra)[..., None]
    cos2 = (1 - d2 / (rho * rho)).clamp_(min=0)
    inside = d2 < rho * rho
    zs = za[..., None] + s * (zb - za)[..., None] - r[:, None] * cos2.sqrt()
    zs = torch.where(inside, zs, torch.inf)
    zmin, winner = zs.min(dim=-2)  # (n, V, P)
    hit = torch.isfinite(zmin)
    shade = ambient + (1 - ambient) * cos2.gather(-2, winner[..., None, :]).squeeze(-2).sqrt()
    colour = body.colours.float()[winner]  # (n, V, P, 3)
    fg = (colour * shade[..., None]).movedim(-1, -2)  # (n, V, 3, P)
    shape = (*uv.shape[:2], 3, size, size)
    img = torch.where(hit[..., None, :], fg, bg.reshape(*shape[:3], -1)).reshape(shape)
    part = torch.where(hit, winner, -1).reshape(*uv.shape[:2], size, size)
    return img, part
