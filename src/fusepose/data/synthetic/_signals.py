"""Smooth random signals for the procedural motion: sums of sinusoids, soft limits, mode weights.

Everything is a closed-form function of the time vector, so a whole sequence is a handful of
tensor operations (no loop over frames) and the derivatives of every trajectory are bounded by
the amplitudes and frequencies chosen: ``|x''| <= sum_k a_k (2 pi f_k)^2``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


class Signals:
    """A seeded source of smooth trajectories over the time stamps ``t`` ``(T,)`` seconds.

    Args:
        t: ``(T,)`` float64 time stamps in seconds.
        generator: the ``torch.Generator`` (CPU) every random draw comes from, in call order.
    """

    def __init__(self, t: torch.Tensor, generator: torch.Generator) -> None:
        self.t = t
        self.g = generator

    def uniform(self, lo: float, hi: float, shape: tuple[int, ...] = ()) -> torch.Tensor:
        """Uniform draws in ``[lo, hi)`` of ``shape`` (float64)."""
        return lo + (hi - lo) * torch.rand(shape, generator=self.g, dtype=torch.float64)

    def normal(self, shape: tuple[int, ...] = ()) -> torch.Tensor:
        """Standard normal draws of ``shape`` (float64)."""
        return torch.randn(shape, generator=self.g, dtype=torch.float64)

    def noise(self, f_lo: float, f_hi: float, n: int = 1, k: int = 6) -> torch.Tensor:
        """``(n, T)`` band-limited noise: ``k`` sinusoids with frequencies in ``[f_lo, f_hi]`` Hz,
        random phases and weights, scaled to unit RMS (zero mean over a long window)."""
        f = self.uniform(f_lo, f_hi, (n, k, 1))
        phase = self.uniform(0.0, 2.0 * math.pi, (n, k, 1))
        w = self.uniform(0.5, 1.0, (n, k, 1))
        w = w * math.sqrt(2.0) / torch.linalg.vector_norm(w, dim=1, keepdim=True)
        return (w * torch.sin(2.0 * math.pi * f * self.t + phase)).sum(1)

    def schedule(
        self, n_modes: int, duration_s: tuple[float, float], ramp_s: float, rest_between: bool
    ) -> torch.Tensor:
        """``(n_modes, T)`` weights of a random schedule of actions, summing to 1 per frame.

        Segments last ``duration_s`` (uniform range) and cross-fade over ``ramp_s`` seconds (a
        raised cosine, so the weights are smooth); the actions ``1..n_modes-1`` come in random
        permutations (each one before any repeats), with mode 0 (idle) between them when
        ``rest_between``. The weights form a partition of unity: ``w_k = h(t - b_k) - h(t - b_k+1)``
        for segment boundaries ``b`` and a smooth step ``h``.
        """
        span = float(self.t[-1] - self.t[0]) + 2.0 * duration_s[1]
        n_seg = int(span / duration_s[0]) + 2
        dur = self.uniform(max(duration_s[0], ramp_s), duration_s[1], (n_seg,))
        bounds = self.t[0] - self.uniform(0.0, 1.0) * dur[0] + torch.cumsum(dur, 0) - dur[0]
        n_perm = n_seg // max(n_modes - 1, 1) + 1
        perms = [torch.randperm(n_modes - 1, generator=self.g) + 1 for _ in range(n_perm)]
        actions = torch.cat(perms) if n_modes > 1 else torch.zeros(n_seg, dtype=torch.long)
        if rest_between:
            actions = torch.stack([torch.zeros_like(actions), actions], 1).flatten()
        modes = actions[: n_seg - 1]
        x = ((self.t[None, :] - bounds[:, None]) / ramp_s).clamp(-0.5, 0.5)
        h = 0.5 + 0.5 * torch.sin(math.pi * x)  # (n_seg, T): 0 before b_k, 1 after
        w = h[:-1] - h[1:]
        out = torch.zeros(n_modes, self.t.shape[0], dtype=torch.float64)
        return out.index_add_(0, modes, w)

    def integrate(self, rate: torch.Tensor) -> torch.Tensor:
        """Cumulative integral of ``rate`` ``(..., T)`` over time (trapezoid rule), 0 at
        ``t[0]``."""
        dt = torch.diff(self.t)
        steps = 0.5 * (rate[..., 1:] + rate[..., :-1]) * dt
        return torch.cat([torch.zeros_like(rate[..., :1]), torch.cumsum(steps, dim=-1)], dim=-1)


def bump(x: torch.Tensor, power: float) -> torch.Tensor:
    """A smooth periodic pulse ``((1 + cos x) / 2) ** power``: 1 at ``x = 0``, 0 at ``x = pi``."""
    return (0.5 * (1.0 + torch.cos(x))) ** power


def soft_clamp(x: torch.Tensor, lo: float, hi: float, margin: float) -> torch.Tensor:
    """A smooth clamp into ``[lo, hi]``: about the identity farther than ``margin`` from the
    bounds, saturating smoothly (softplus) within it. Slope in ``(0, 1]``, so trajectories are
    never sped up; a final hard clamp removes the last ``~exp(-(hi - lo) / margin)`` overshoot."""
    m = margin
    y = lo + m * F.softplus((x - lo) / m)
    y = hi - m * F.softplus((hi - y) / m)
    return y.clamp(lo, hi)
