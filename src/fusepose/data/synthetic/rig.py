"""A Total-Capture-like camera rig for the synthetic studio.

Total Capture films a ~4 m x 6 m volume with 8 HD cameras on a ring around it; the paper (like
most work on the dataset) uses cameras 1, 3, 5 and 7 (1-based). This module builds such a rig:

- 8 cameras, 1920 x 1080 pixels, focal length about 1300 px (a ~73 degree horizontal field of
  view), evenly spaced in azimuth on a ring 4-6 m from the volume centre, 1.5-2.5 m high, every one
  looking at a point about 1 m above the floor at the centre;
- a z-up world in millimetres, the floor at ``z = 0``; camera frames are OpenCV's (x right, y down,
  z forward), ``x_cam = R x_world + t``;
- seeded jitter of the placement (azimuth, distance, height, aim point, roll) and of the intrinsics
  (focal length, principal point), so that no two views are exact mirror images of each other.

:data:`DEFAULT_VIEWS` ``= (0, 2, 4, 6)`` are the 0-based indices of Total Capture's cameras
1, 3, 5, 7 (1-based). Everything downstream accepts any ``list[Camera]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from fusepose.cameras import Camera

#: 0-based indices of the views used by default (Total Capture's cameras 1, 3, 5, 7, 1-based).
DEFAULT_VIEWS: tuple[int, ...] = (0, 2, 4, 6)


@dataclass(frozen=True)
class RingRigConfig:
    """Placement of a ring of cameras (lengths in mm, angles in degrees).

    Attributes:
        num_cameras: cameras on the ring, evenly spaced in azimuth.
        image_size: ``(width, height)`` pixels.
        focal_px: nominal focal length in pixels (fx = fy).
        distance_mm: range of horizontal distances from the volume centre; each camera draws one.
        height_mm: range of camera heights above the floor.
        target_mm: the aim point ``(x, y, z)`` (volume centre, ~1 m high).
        azimuth_offset_deg: azimuth of camera 0 (0: on the +x axis), counter-clockwise seen from above.
        azimuth_jitter_deg, target_jitter_mm, roll_jitter_deg: standard deviations of the jitter.
        focal_jitter: relative standard deviation of the focal length.
        principal_jitter_px: standard deviation of the principal point about the image centre.
        dist_k1: radial distortion ``k1`` of every camera (0: none, the default; Total Capture's
            lenses are close to that after its own calibration).
    """

    num_cameras: int = 8
    image_size: tuple[int, int] = (1920, 1080)
    focal_px: float = 1300.0
    distance_mm: tuple[float, float] = (4000.0, 6000.0)
    height_mm: tuple[float, float] = (1500.0, 2500.0)
    target_mm: tuple[float, float, float] = (0.0, 0.0, 1000.0)
    azimuth_offset_deg: float = 0.0
    azimuth_jitter_deg: float = 3.0
    target_jitter_mm: float = 100.0
    roll_jitter_deg: float = 0.5
    focal_jitter: float = 0.02
    principal_jitter_px: float = 8.0
    dist_k1: float = 0.0


def look_at(
    eye: torch.Tensor, target: torch.Tensor, up: torch.Tensor | None = None, roll: float = 0.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """World-to-camera ``R (3, 3)`` and ``t (3,)`` of an OpenCV camera at ``eye`` aimed at ``target``.

    Args:
        eye: ``(3,)`` camera centre in world mm.
        target: ``(3,)`` point on the optical axis.
        up: ``(3,)`` world up (default ``+z``); must not be parallel to the viewing direction.
        roll: rotation about the optical axis in radians (positive turns the image clockwise).

    Returns:
        ``R`` with rows (right, down, forward) in world coordinates, and ``t = -R eye``.
    """
    if eye.shape != (3,) or target.shape != (3,):
        raise ValueError(f"eye and target must be (3,), got {tuple(eye.shape)}, {tuple(target.shape)}")
    up = eye.new_tensor([0.0, 0.0, 1.0]) if up is None else up.to(eye)
    forward = target - eye
    forward = forward / forward.norm()
    right = torch.linalg.cross(forward, up)
    if float(right.norm()) < 1e-9:
        raise ValueError("up must not be parallel to the viewing direction (target - eye)")
    right = right / right.norm()
    down = torch.linalg.cross(forward, right)
    c, s = math.cos(roll), math.sin(roll)
    right, down = c * right + s * down, -s * right + c * down
    R = torch.stack([right, down, forward])
    return R, -(R @ eye)


def ring_rig(
    config: RingRigConfig | None = None,
    seed: int = 0,
    jitter: bool = True,
    dtype: torch.dtype = torch.float64,
) -> list[Camera]:
    """A ring of cameras around the capture volume (see the module docstring).

    Args:
        config: placement and intrinsics; :class:`RingRigConfig` defaults (Total-Capture-like).
        seed: seed of the jitter and of each camera's distance and height draw.
        jitter: draw distances/heights uniformly in their ranges and add the jitter; ``False`` puts
            every camera at the middle of the ranges, exactly on the nominal azimuths.
        dtype: dtype of the camera tensors.

    Returns:
        ``num_cameras`` cameras named ``cam1`` .. ``camN`` (1-based, as Total Capture names them).
    """
    cfg = config or RingRigConfig()
    if cfg.num_cameras < 2:
        raise ValueError(f"config.num_cameras must be >= 2, got {cfg.num_cameras}")
    n = cfg.num_cameras
    g = torch.Generator().manual_seed(int(seed))

    def uniform(lo_hi: tuple[float, float]) -> torch.Tensor:
        lo, hi = lo_hi
        if not jitter:
            return torch.full((n,), (lo + hi) / 2, dtype=dtype)
        return lo + (hi - lo) * torch.rand(n, generator=g, dtype=dtype)

    def normal(std: float, *shape: int) -> torch.Tensor:
        return std * torch.randn(n, *shape, generator=g, dtype=dtype) if jitter else torch.zeros(
            n, *shape, dtype=dtype
        )

    distance, height = uniform(cfg.distance_mm), uniform(cfg.height_mm)
    azimuth = torch.deg2rad(
        cfg.azimuth_offset_deg + 360.0 * torch.arange(n, dtype=dtype) / n
        + normal(cfg.azimuth_jitter_deg)
    )
    target = torch.tensor(cfg.target_mm, dtype=dtype) + normal(cfg.target_jitter_mm, 3)
    roll = torch.deg2rad(normal(cfg.roll_jitter_deg))
    focal = cfg.focal_px * (1 + normal(cfg.focal_jitter))
    principal = normal(cfg.principal_jitter_px, 2)
    w, h = cfg.image_size
    centre = torch.tensor(cfg.target_mm[:2], dtype=dtype)
    cameras = []
    for i in range(n):  # a handful of cameras: building each Camera object is the whole cost
        eye = torch.stack([
            centre[0] + distance[i] * torch.cos(azimuth[i]),
            centre[1] + distance[i] * torch.sin(azimuth[i]),
            height[i],
        ])
        R, t = look_at(eye, target[i], roll=float(roll[i]))
        K = torch.tensor(
            [[float(focal[i]), 0.0, (w - 1) / 2 + float(principal[i, 0])],
             [0.0, float(focal[i]), (h - 1) / 2 + float(principal[i, 1])],
             [0.0, 0.0, 1.0]],
            dtype=dtype,
        )
        dist = torch.tensor([cfg.dist_k1], dtype=dtype) if cfg.dist_k1 else torch.zeros(0, dtype=dtype)
        cameras.append(Camera(K=K, R=R, t=t, dist=dist, image_size=(w, h), name=f"cam{i + 1}"))
    return cameras


def studio_rig(
    seed: int = 0,
    views: Sequence[int] | None = DEFAULT_VIEWS,
    jitter: bool = True,
    dtype: torch.dtype = torch.float64,
) -> list[Camera]:
    """The default studio rig: the Total-Capture-like ring, restricted to ``views``.

    Args:
        seed: jitter seed (see :func:`ring_rig`).
        views: 0-based camera indices to keep (default :data:`DEFAULT_VIEWS`, i.e. Total Capture's
            cameras 1, 3, 5, 7); ``None`` keeps all 8.
        jitter: see :func:`ring_rig`.
        dtype: dtype of the camera tensors.

    Returns:
        The selected cameras, in the order of ``views``.
    """
    cameras = ring_rig(seed=seed, jitter=jitter, dtype=dtype)
    return cameras if views is None else select_views(cameras, views)


def select_views(cameras: Sequence[Camera], views: Sequence[int]) -> list[Camera]:
    """``[cameras[v] for v in views]`` with a ``ValueError`` naming a bad index."""
    out = []
    for v in views:
        if not -len(cameras) <= int(v) < len(cameras):
            raise ValueError(f"views: index {v} out of range for {len(cameras)} cameras")
        out.append(cameras[int(v)])
    return out
