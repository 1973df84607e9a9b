"""Argument checks shared by the public functions: errors that name the argument and the shape."""

from __future__ import annotations

from collections.abc import Sequence

import torch


def check_last_dims(x: torch.Tensor, name: str, dims: Sequence[int | None]) -> None:
    """Raise ``ValueError`` unless ``x`` is a tensor whose trailing dims are ``dims``.

    ``None`` in ``dims`` accepts any size at that position.
    """
    if not isinstance(x, torch.Tensor):
        raise ValueError(
            f"{name} must be a torch.Tensor of shape {_shape_text(dims)}, got {type(x).__name__}"
        )
    shape = x.shape
    n = len(dims)
    if len(shape) < n or any(d is not None and s != d for s, d in zip(shape[len(shape) - n:], dims, strict=True)):
        raise ValueError(f"{name} must have shape {_shape_text(dims)}, got {tuple(shape)}")


def _shape_text(dims: Sequence[int | None]) -> str:
    return "(..., " + ", ".join("*" if d is None else str(d) for d in dims) + ")"


def check_floating(x: torch.Tensor, name: str) -> None:
    """Raise ``ValueError`` unless ``x`` has a floating dtype."""
    if not torch.is_floating_point(x):
        raise ValueError(f"{name} must be a floating-point tensor, got dtype {x.dtype}")
