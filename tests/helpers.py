"""Assertion helpers and random generators shared by the tests."""

from __future__ import annotations

import os
from pathlib import Path

import roma
import torch

#: The real recordings: ``../shared/data`` beside the checkout, or ``FUSEPOSE_SHARED_DATA``.
SHARED_DATA = Path(
    os.environ.get("FUSEPOSE_SHARED_DATA")
    or Path(__file__).resolve().parents[1].parent / "shared" / "data"
)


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


def studio_camera(eye) -> Camera:  # noqa: F821
    """A 1920x1080, f = 1300 px camera at ``eye`` (mm) aimed at the point (0, 0, 1000)."""
    from fusepose.data.synthetic.rig import look_at
    from fusepose.geometry.cameras import Camera

    eye = torch.tensor(eye, dtype=torch.float64)
    R, t = look_at(eye, torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64))
    K = torch.tensor([[1300.0, 0, 959.5], [0, 1300.0, 539.5], [0, 0, 1]], dtype=torch.float64)
    return Camera(K=K, R=R, t=t, image_size=(1920, 1080))


__all__ = ["assert_close", "quat_equal_up_to_sign", "random_quats", "roma", "studio_camera"]
