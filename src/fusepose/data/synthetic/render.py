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

Everything is one tensor computation over (crops, views, capsules, pixels), in blocks of crops;
by default only the (crop, 16 x 16 tile, capsule) triples whose boxes overlap are evaluated and
the z-buffer is a scatter-min (``method="dense"`` tests every capsule at every pixel: the same
image, several times slower).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from fusepose.cameras import Camera
from fusepose.data.synthetic.body import CapsuleBody, capsule_body, check_motion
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
    chunk: int = 32,
    method: str = "tiled",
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
        chunk: poses per block (memory: ``chunk * V * C * size^2`` floats per temporary at most).
        method: ``"tiled"`` (default: each capsule only against the 16 x 16 pixel tiles its box
            touches) or ``"dense"`` (every capsule against every pixel; the reference).

    Returns:
        :class:`RenderedCrops`.
    """
    check_motion(positions, skeleton, cameras)
    if method not in ("tiled", "dense"):
        raise ValueError(f"method must be 'tiled' or 'dense', got {method!r}")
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
    images, parts = [], []
    flat_uv, flat_z, flat_f = joints2d.flatten(0, 1).float(), depth.flatten(0, 1).float(), \
        focal.reshape(-1).float()
    flat_bg = bg.flatten(0, 1)
    step = max(1, chunk * V)
    for start in range(0, N * V, step):
        sl = slice(start, start + step)
        winner, cos2 = _draw(flat_uv[sl], flat_z[sl], flat_f[sl], body, size, method == "tiled")
        images.append(_compose(winner, cos2, body, flat_bg[sl], ambient))
        parts.append(winner.view(-1, size, size))
    image = torch.cat(images).view(N, V, 3, size, size)
    if not as_float:
        image = (image * 255).round().to(torch.uint8)
    return RenderedCrops(
        images=image, parts=torch.cat(parts).view(N, V, size, size), boxes=boxes.to(positions), K=K.to(positions),
        joints2d=joints2d.to(positions), cameras=list(cameras),
    )


TILE = 16  # pixels per tile side for the culling of capsules that cannot touch a tile


def _capsule_eval(px, py, cap):
    """Front depth (inf outside) and ``cos^2`` of the surface normal to the view ray at pixels
    ``px, py`` for the capsules ``cap`` (tuple of tensors broadcasting against the pixels)."""
    ax, ay, abx, aby, ab2, za, dz, ra, dr, r = cap
    dx, dy = px - ax, py - ay
    s = ((dx * abx + dy * aby) / ab2).clamp_(0, 1)
    ex, ey = dx - s * abx, dy - s * aby
    d2 = ex * ex + ey * ey
    rho2 = (ra + s * dr).square_()
    cos2 = (1 - d2 / rho2).clamp_(min=0)
    zs = za + s * dz - r * cos2.sqrt()
    return torch.where(d2 < rho2, zs, torch.inf), cos2


def _draw(uv, z, focal, body: CapsuleBody, size: int, tiled: bool = True):
    """Z-buffer of one block: ``uv (M, J, 2)`` crop px, ``z (M, J)``, ``focal (M,)`` ->
    winning capsule ``(M, P)`` (-1 background) and its ``cos^2`` ``(M, P)``, ``P = size^2``."""
    ia, ib = body.ends[:, 0], body.ends[:, 1]
    r = body.radii.float()
    a, b = uv[:, ia], uv[:, ib]  # (M, C, 2)
    za, zb = z[:, ia], z[:, ib]
    ra, rb = focal[:, None] * r / za, focal[:, None] * r / zb
    ab = b - a
    cap = (a[..., 0], a[..., 1], ab[..., 0], ab[..., 1], (ab * ab).sum(-1).clamp_min(1e-6), za,
           zb - za, ra, rb - ra, r.expand_as(za))  # each (M, C)
    M, P = uv.shape[0], size * size
    if not tiled:  # dense reference: every capsule against every pixel
        ys, xs = torch.meshgrid(torch.arange(size, dtype=torch.float32),
                                torch.arange(size, dtype=torch.float32), indexing="ij")
        zs, cos2 = _capsule_eval(xs.reshape(-1), ys.reshape(-1), tuple(c[..., None] for c in cap))
        zmin, winner = zs.min(dim=-2)  # (M, P)
        cos2 = cos2.gather(-2, winner[:, None]).squeeze(-2)
        return torch.where(torch.isfinite(zmin), winner, -1), cos2
    # Tiled: only (crop, tile, capsule) triples whose boxes overlap are evaluated.
    nt = -(-size // TILE)
    reach = torch.maximum(ra, rb) + 1
    lo, hi = torch.minimum(a, b) - reach[..., None], torch.maximum(a, b) + reach[..., None]
    t0 = torch.arange(nt, dtype=torch.float32) * TILE - 0.5
    ox = (hi[..., None, 0] >= t0) & (lo[..., None, 0] <= t0 + TILE)  # (M, C, nt) columns
    oy = (hi[..., None, 1] >= t0) & (lo[..., None, 1] <= t0 + TILE)
    m, c, ty, tx = (ox[:, :, None, :] & oy[..., None]).nonzero(as_tuple=True)
    ly, lx = torch.meshgrid(torch.arange(TILE), torch.arange(TILE), indexing="ij")
    gx, gy = tx[:, None] * TILE + lx.reshape(-1), ty[:, None] * TILE + ly.reshape(-1)  # (K, T^2)
    zs, cos2 = _capsule_eval(gx.float(), gy.float(), tuple(q[m, c][:, None] for q in cap))
    zs = torch.where((gx < size) & (gy < size), zs, torch.inf)
    flat = m[:, None] * P + gy.clamp(max=size - 1) * size + gx.clamp(max=size - 1)
    zbuf = torch.full((M * P,), torch.inf).scatter_reduce_(0, flat.reshape(-1), zs.reshape(-1),
                                                           "amin")
    win = torch.isfinite(zs) & (zs == zbuf[flat])
    target = torch.where(win, flat, M * P).reshape(-1)  # losers write to a spare slot
    winner = torch.full((M * P + 1,), -1, dtype=torch.long)
    winner.scatter_(0, target, c[:, None].expand_as(flat).reshape(-1))
    shade = torch.zeros(M * P + 1).scatter_(0, target, cos2.reshape(-1))
    return winner[:-1].view(M, P), shade[:-1].view(M, P)


def _compose(winner, cos2, body: CapsuleBody, bg, ambient: float):
    """Images ``(M, 3, H, W)`` from winners/``cos^2`` ``(M, P)`` over backgrounds ``bg (M, 3, H, W)``."""
    shade = ambient + (1 - ambient) * cos2.sqrt()
    fg = (body.colours.float()[winner.clamp_min(0)] * shade[..., None]).movedim(-1, -2)
    img = torch.where(winner[:, None] >= 0, fg, bg.flatten(-2))
    return img.view(bg.shape)
