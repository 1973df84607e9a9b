"""Heading drift of a sensor's reference: its heading re-estimated over sliding windows.

Used by :func:`fusepose.imu.calibrate_from_vision` (``window_s``): with the bone axis ``u`` fixed,
each window's heading correction is the closed-form ``atan2`` of the weighted fit of the
triangulated bones ``d`` to ``Rz(delta) R_ref R_sensor u``; window centres are a quarter window
apart, windows where the bone barely moved horizontally take their neighbours' value, and the
unwrapped headings are interpolated linearly to every frame.
"""

from __future__ import annotations

import math

import torch

from fusepose.imu._frames import interp


def heading_track(
    R_ref: torch.Tensor,
    R_s: torch.Tensor,
    u: torch.Tensor,
    d: torch.Tensor,
    wt: torch.Tensor,
    window_s: float,
    fps: float,
) -> torch.Tensor:
    """Heading correction ``(T, K)`` rad of each reference over sliding windows (module docstring).

    Args:
        R_ref: ``(K, 3, 3)`` the fixed reference offsets; ``R_s``: ``(T, K, 3, 3)`` the sensor
            orientations; ``u``: ``(K, 3)`` the bone axes in the sensor frames.
        d: ``(T, K, 3)`` unit triangulated bones; ``wt``: ``(T, K)`` their weights (0: unused).
        window_s: window length, s; fps: frames per second of ``d``.
    """
    T, K = wt.shape
    v = torch.einsum("kij,tkjl,kl->tki", R_ref, R_s, u)  # predicted bone, world, no drift
    t = torch.arange(T, dtype=d.dtype) / fps
    step = window_s / 4
    centres = torch.arange(0.0, float(t[-1]) + step, step, dtype=d.dtype)
    member = ((t[None] - centres[:, None]).abs() <= window_s / 2).to(d.dtype)  # (C, T)
    wd = wt[..., None] * d
    A = member @ (wd[..., 0] * v[..., 0] + wd[..., 1] * v[..., 1])  # (C, K)
    B = member @ (wd[..., 1] * v[..., 0] - wd[..., 0] * v[..., 1])
    horiz = member @ (wt * torch.linalg.vector_norm(v[..., :2], dim=-1))
    delta = torch.atan2(B, A)
    enough = horiz > 5.0  # windows where the bone moved: else keep the neighbours' heading
    delta = torch.where(enough, delta, torch.nan)
    track = torch.zeros(T, K, dtype=d.dtype)
    for k in range(K):
        ok = torch.isfinite(delta[:, k])
        if not bool(ok.any()):
            continue
        c, a = centres[ok], delta[ok, k]
        a = a[0] + torch.cumsum(
            torch.remainder(torch.diff(a, prepend=a[:1]) + math.pi, 2 * math.pi) - math.pi, 0
        )  # unwrap
        track[:, k] = interp(t, c, a)
    return track
