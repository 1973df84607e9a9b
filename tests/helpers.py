"""Assertion helpers and random generators shared by the tests."""

from __future__ import annotations

import roma
import torch


def assert_close(actual: torch.Tensor, expected: torch.Tensor, atol: float, what: str = "") -> None:
    """Fail with the largest difference and where it is."""
    diff = (actual - expected).abs()
    diff = torch.where(torch.isnan(diff), torch.inf, diff)
    worst = float(diff.max()) if diff.numel() else 0.0
    if not worst <= atol:
        where = tuple(int(i) for i in torch.unravel_index(torch.argmax(diff), diff.shape))
        raise AssertionError(f"{what}: max |difference| {worst:.3g} > {atol:.3g} at index {where}")


def random_quats(shape: tuple[int, ...], seed: int, dtype=torch.float64) -> torch.Tensor:
    """Uniform random unit quaternions ``shape + (4,)``, exactly unit in ``dtype``."""
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(*shape, 4, generator=g, dtype=dtype)
    return q / q.norm(dim=-1, keepdim=True)


def quat_equal_up_to_sign(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """``(...)`` max abs difference between p and the nearer of q, -q."""
    return torch.minimum((p - q).abs().amax(-1), (p + q).abs().amax(-1))


__all__ = ["assert_close", "quat_equal_up_to_sign", "random_quats", "roma"]
