"""Small rotation helpers of the IMU fits (rotation matrices, headings, interpolation)."""

from __future__ import annotations

import torch


def rotmat(q: torch.Tensor) -> torch.Tensor:
    """``(..., 4)`` xyzw unit quaternions -> ``(..., 3, 3)`` rotation matrices."""
    x, y, z, w = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        -1,
    ).reshape(*q.shape[:-1], 3, 3)


def rz(psi: torch.Tensor) -> torch.Tensor:
    """Rotations about z by ``psi`` ``(...)`` rad -> ``(..., 3, 3)``."""
    c, s, o, i = torch.cos(psi), torch.sin(psi), torch.zeros_like(psi), torch.ones_like(psi)
    return torch.stack([c, -s, o, s, c, o, o, o, i], -1).reshape(*psi.shape, 3, 3)


def interp(x: torch.Tensor, xp: torch.Tensor, fp: torch.Tensor) -> torch.Tensor:
    """Linear interpolation, constant beyond the ends (``numpy.interp``)."""
    if xp.numel() == 1:
        return fp.expand_as(x).clone()
    i = torch.searchsorted(xp, x).clamp(1, xp.numel() - 1)
    x0, x1, f0, f1 = xp[i - 1], xp[i], fp[i - 1], fp[i]
    s = ((x - x0) / (x1 - x0)).clamp(0.0, 1.0)
    return f0 + s * (f1 - f0)
