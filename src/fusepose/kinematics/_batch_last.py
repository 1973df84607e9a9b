"""FK / IK kernels in the batch-last layout ``(J, C, c)``: the large-batch formulation.

Same maths as :mod:`fusepose.kinematics._batch_first` (the path for small calls), laid out for
throughput. A block of ``c`` frames is transposed once into ``(J, C, c)`` tensors (joint,
component, frame): every quaternion or vector component of a set of joints is then a ``(m, c)``
slab whose frames are contiguous, so each step is a plain element-wise pass (the component forms
of :mod:`fusepose.rotations` with ``dim=1``: ``addcmul`` fuses a product and a sum) and gathering
joints (parents, a depth level, IMU bones) is a copy of whole rows. The tree is swept one depth
level at a time, all joints of a level in one step; nothing loops over joints or frames. The
block driver :func:`run_blocks` runs blocks of :data:`fusepose._tuning.BLOCK` frames so that a
block's intermediates stay in cache, and writes the results back batch-first.
"""

from __future__ import annotations

import math

import torch

import fusepose._tuning as tuning
from fusepose.rotations import antiparallel_tolerance, quat_apply, quat_mul, zero_tolerance
from fusepose.skeleton import LevelIndex


def unit(q: torch.Tensor) -> torch.Tensor:
    """Normalise ``(m, 4, c)`` quaternions along the component dim."""
    x, y, z, w = q.unbind(1)
    sq = torch.addcmul(torch.addcmul(torch.addcmul(x * x, y, y), z, z), w, w)
    return q * torch.rsqrt(sq)[:, None]


def global_rotations(L: torch.Tensor, tree: LevelIndex) -> torch.Tensor:
    """``G_j = G_pa(j) L_j`` level by level: unit ``(J, 4, c)`` -> same, both in *level* order
    (``tree.order``)."""
    levels = [L[:1]]
    for start, stop, parent in tree.slices:
        levels.append(quat_mul(levels[-1].index_select(0, parent), L[start:stop], dim=1))
    return torch.cat(levels, 0)


def _level_positions(G, rest_bones, root, tree: LevelIndex, valid=None) -> torch.Tensor:
    """``p_root = root``, ``p_j = p_pa(j) + G_j r_j``, everything in level order (``valid``:
    NaN offsets where False)."""
    off = quat_apply(G, rest_bones, dim=1)
    if valid is not None:
        off = torch.where(valid[:, None], off, torch.nan)
    levels = [off[:1] + root]
    for start, stop, parent in tree.slices:
        levels.append(levels[-1].index_select(0, parent) + off[start:stop])
    return torch.cat(levels, 0)


def positions(G, rest_bones, root, tree: LevelIndex, valid=None) -> torch.Tensor:
    """FK positions from global rotations: unit ``G`` ``(J, 4, c)``, rest bones ``(J, 3, c or 1)``
    (the root's zero), root position ``(3, c)`` -> ``(J, 3, c)``, joint order. A NaN reaches only
    the joint and its descendants; so does a False in the optional bool mask ``valid`` ``(J, c)``
    (NaN offsets)."""
    order = tree.order
    valid = None if valid is None else valid.index_select(0, order)
    P = _level_positions(
        G.index_select(0, order), rest_bones.index_select(0, order), root, tree, valid
    )
    return P.index_select(0, tree.inverse_order)


def fk(L, rest_bones, root, tree: LevelIndex, need_global: bool = True):
    """FK of local rotations ``(J, 4, c)`` (normalised here; rest bones and root as in
    :func:`positions`) -> positions ``(J, 3, c)`` and global rotations ``(J, 4, c)`` (None
    unless ``need_global``), joint order."""
    order, inv = tree.order, tree.inverse_order
    G = global_rotations(unit(L).index_select(0, order), tree)
    P = _level_positions(G, rest_bones.index_select(0, order), root, tree)
    return P.index_select(0, inv), (G.index_select(0, inv) if need_global else None)


def rotations_of_bones(bones, rest_units, half_turns) -> torch.Tensor:
    """Canonical IK's ``G_j`` as :func:`fusepose.rotations.quat_between` (rest bone, bone).

    Args:
        bones: ``(J, 3, c)`` observed bone vectors.
        rest_units: ``(J, 3, c or 1)`` unit rest bones, zero where degenerate (the root).
        half_turns: ``(J, 4, c or 1)`` the half turn used for an antiparallel bone.

    Returns ``(J, 4, c)`` unit, ``w >= 0``; identity for a zero-length bone or rest bone.
    """
    bx, by, bz = bones.unbind(1)
    sq = torch.addcmul(torch.addcmul(bx * bx, by, by), bz, bz)
    small = sq <= zero_tolerance(
        bones
    )  # a zero-length bone: v = 0 (so the identity), zero gradient
    inv = torch.where(small, 0.0, torch.rsqrt(torch.where(small, 1.0, sq)))
    vx, vy, vz = bx * inv, by * inv, bz * inv
    ux, uy, uz = rest_units.unbind(1)
    w = torch.addcmul(torch.addcmul(1 + ux * vx, uy, vy), uz, vz)
    q = torch.stack(torch.broadcast_tensors(
        torch.addcmul(uy * vz, uz, vy, value=-1), torch.addcmul(uz * vx, ux, vz, value=-1),
        torch.addcmul(ux * vy, uy, vx, value=-1), w,
    ), dim=1)  # fmt: skip
    q = torch.where((w < antiparallel_tolerance(bones))[:, None], half_turns, q)
    return unit(q)  # |q| > 0 in every branch


def to_block(x: torch.Tensor, tail: int | None = None) -> torch.Tensor:
    """Batch-first ``(c, J, C)`` / ``(c, C)`` -> batch-last ``(J, C, c)`` / ``(C, c)``. With
    ``tail`` (the non-batch dims), a tensor without a frame dim (shared by the block, e.g. a rest
    pose) gets a trailing frame dim of 1 instead."""
    if tail is not None and x.ndim == tail:
        return x[..., None]
    return x.movedim(0, -1).contiguous()


def from_block(x: torch.Tensor | None) -> torch.Tensor | None:
    """Inverse of :func:`to_block` as a view (the driver's concatenation makes it contiguous)."""
    return None if x is None else x.movedim(-1, 0)


def run_blocks(block, tensors, tails, batch, size: int | None = None):
    """``block(*tensors)`` over blocks of ``size`` frames of the flattened ``batch``.

    ``tails`` gives each tensor's number of non-batch dims. A tensor without batch dims (a shared
    rest pose) goes whole to every block; the others in ``(c, ...)`` blocks. ``block`` returns a
    tuple of batch-first ``(c, ...)`` tensors (or None), concatenated here into ``batch + (...)``.
    ``size`` defaults to :data:`fusepose._tuning.BLOCK` on the CPU and to the whole batch on other
    devices (an accelerator wants one launch per op).
    """
    n = math.prod(batch)
    size = size or (tuning.BLOCK if tensors[0].device.type == "cpu" else max(n, 1))
    shared = [x.ndim == t for x, t in zip(tensors, tails, strict=True)]
    flat = [
        x if sh else x.expand(*batch, *x.shape[x.ndim - t :]).reshape(n, *x.shape[x.ndim - t :])
        for x, t, sh in zip(tensors, tails, shared, strict=True)
    ]
    starts = range(0, max(n, 1), size)

    def args(i):
        return (x if sh else x[i : i + size] for x, sh in zip(flat, shared, strict=True))

    if len(starts) > 1 and not (torch.is_grad_enabled() and any(x.requires_grad for x in tensors)):
        # No autograd: each block's results go straight into the outputs while still in cache.
        results: list = []
        for i in starts:
            for k, part in enumerate(block(*args(i))):
                if i == 0:
                    results.append(None if part is None else part.new_empty(n, *part.shape[1:]))
                if part is not None:
                    results[k][i : i + size].copy_(part)
        return tuple(None if r is None else r.view(*batch, *r.shape[1:]) for r in results)
    outs = [block(*args(i)) for i in starts]
    return tuple(
        None
        if parts[0] is None
        else (torch.cat(parts) if len(parts) > 1 else parts[0].contiguous()).view(
            *batch, *parts[0].shape[1:]
        )
        for parts in zip(*outs, strict=True)
    )
