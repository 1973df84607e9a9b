"""Orientation streams onto other sample times: :func:`resample_orientations` (slerp)."""

from __future__ import annotations

import torch

from fusepose._checks import check_last_dims
from fusepose.rotations import quat_slerp


def resample_orientations(
    times: torch.Tensor,
    quaternions: torch.Tensor,
    new_times: torch.Tensor,
    max_gap: float | None = None,
) -> torch.Tensor:
    """Slerp orientation streams onto other sample times (e.g. the camera frames).

    Args:
        times: ``(N,)`` increasing sample times, s.
        quaternions: ``(N, K, 4)`` xyzw, NaN where a reading is missing.
        new_times: ``(T,)`` times to sample at, s.
        max_gap: the longest interval (s) to interpolate across; default 2.5 times the median
            sample interval.

    Returns:
        ``(T, K, 4)``: NaN outside ``[times[0], times[-1]]``, where a bracketing reading is missing
        and across gaps longer than ``max_gap`` (a missing reading never gets invented).
    """
    check_last_dims(quaternions, "quaternions", (None, 4))
    if times.ndim != 1 or quaternions.ndim != 3 or quaternions.shape[0] != times.shape[0]:
        raise ValueError(
            f"times must be (N,) and quaternions (N, K, 4), got {tuple(times.shape)} "
            f"and {tuple(quaternions.shape)}"
        )
    if times.numel() < 1:
        raise ValueError("times must not be empty")
    t = times.to(torch.float64)
    s = new_times.to(torch.float64).reshape(-1)
    if max_gap is None:
        max_gap = 2.5 * float(t.diff().median()) if t.numel() > 1 else 0.0
    hi = torch.searchsorted(t, s, right=False).clamp(0, t.numel() - 1)
    lo = torch.where(t[hi] > s, (hi - 1).clamp_min(0), hi)
    inside = (s >= t[0]) & (s <= t[-1])
    span = t[hi] - t[lo]
    w = torch.where(span > 0, (s - t[lo]) / span.clamp_min(1e-300), 0.0)
    ok = inside & (span <= max_gap + 1e-12)
    q0, q1 = quaternions[lo], quaternions[hi]
    good = torch.isfinite(q0).all(-1) & torch.isfinite(q1).all(-1)
    safe0 = torch.where(good[..., None], q0, torch.tensor([0.0, 0, 0, 1], dtype=q0.dtype))
    safe1 = torch.where(good[..., None], q1, torch.tensor([0.0, 0, 0, 1], dtype=q0.dtype))
    out = quat_slerp(safe0, safe1, w[:, None].to(q0.dtype).expand(good.shape))
    keep = good & ok[:, None]
    return torch.where(keep[..., None], out, torch.nan).reshape(*new_times.shape, *out.shape[1:])
