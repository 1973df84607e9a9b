"""FK and canonical IK in batch-last layout: the large-batch kernels.

Same maths as the few-op kernels of :mod:`fusepose._smallkin` (the path for small calls), laid
out for throughput. A block of ``c`` frames is transposed once into ``(J, C, c)``
tensors (joint, component, frame): every quaternion or vector component of a set of joints is then
a ``(m, c)`` slab whose frames are contiguous, so each step is a plain element-wise pass
(``addcmul`` fuses a product and a sum) and gathering joints (parents, a depth level, IMU bones) is
a copy of whole rows. The tree is swept one depth level at a time, all joints of a level in one
step; nothing loops over joints or frames. The block driver :func:`run_blocks` runs blocks of
``BLOCK`` frames so that a block's intermediates stay in cache, and writes the results back
batch-first.

Why two formulations: the batch-first one is a few dozen ops whatever the batch, the cheapest at
one frame (dispatch-bound); this one is memory-bound and several times faster at large batch.
Both are tested to agree in float64 (``tests/test_fastkin.py``).
"""

from __future__ import annotations

import math

import torch

Comp = tuple[torch.Tensor, ...]

BLOCK = 4096  # frames per block: a block's (J, C, c) intermediates fit in a core's L2 cache


def qmul(a: Comp, b: Comp) -> Comp:
    """Hamilton product ``a b`` of xyzw components (any broadcastable shapes)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    x = torch.addcmul(torch.addcmul(torch.addcmul(aw * bx, ax, bw), ay, bz), az, by, value=-1)
    y = torch.addcmul(torch.addcmul(torch.addcmul(aw * by, ax, bz, value=-1), ay, bw), az, bx)
    z = torch.addcmul(torch.addcmul(torch.addcmul(aw * bz, ax, by), ay, bx, value=-1), az, bw)
    w = torch.addcmul(torch.addcmul(torch.addcmul(aw * bw, ax, bx, value=-1), ay, by, value=-1),
                      az, bz, value=-1)
    return x, y, z, w


def conj_mul(a: Comp, b: Comp) -> Comp:
    """``a^-1 b`` for unit ``a`` (the conjugate folded into the signs)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    x = torch.addcmul(torch.addcmul(torch.addcmul(aw * bx, ax, bw, value=-1), ay, bz, value=-1), az, by)
    y = torch.addcmul(torch.addcmul(torch.addcmul(aw * by, ax, bz), ay, bw, value=-1), az, bx, value=-1)
    z = torch.addcmul(torch.addcmul(torch.addcmul(aw * bz, ax, by, value=-1), ay, bx), az, bw, value=-1)
    w = torch.addcmul(torch.addcmul(torch.addcmul(aw * bw, ax, bx), ay, by), az, bz)
    return x, y, z, w


def rotate(g: Comp, v: Comp) -> Comp:
    """``g v g^-1`` for unit ``g``: ``t = 2 u x v``, ``v + w t + u x t`` (u = g's vector part)."""
    gx, gy, gz, gw = g
    vx, vy, vz = v
    tx = 2 * torch.addcmul(gy * vz, gz, vy, value=-1)
    ty = 2 * torch.addcmul(gz * vx, gx, vz, value=-1)
    tz = 2 * torch.addcmul(gx * vy, gy, vx, value=-1)
    ox = torch.addcmul(torch.addcmul(torch.addcmul(vx, gw, tx), gy, tz), gz, ty, value=-1)
    oy = torch.addcmul(torch.addcmul(torch.addcmul(vy, gw, ty), gz, tx), gx, tz, value=-1)
    oz = torch.addcmul(torch.addcmul(torch.addcmul(vz, gw, tz), gx, ty), gy, tx, value=-1)
    return ox, oy, oz


def _stack(c: Comp) -> torch.Tensor:
    """Components ``(m, c)`` (or broadcastable) -> ``(m, C, c)``."""
    return torch.stack(torch.broadcast_tensors(*c), dim=1)


def unit(q: torch.Tensor) -> torch.Tensor:
    """Normalise ``(m, 4, c)`` quaternions along the component dim."""
    x, y, z, w = q.unbind(1)
    sq = torch.addcmul(torch.addcmul(torch.addcmul(x * x, y, y), z, z), w, w)
    return q * torch.rsqrt(sq)[:, None]


def _qmul_rows(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return _stack(qmul(a.unbind(1), b.unbind(1)))


def sweep_rotations(L: torch.Tensor, tree) -> torch.Tensor:
    """``G_j = G_pa(j) L_j`` level by level: ``(J, 4, c)`` joint order -> ``G`` in *level* order
    (``tree.order``)."""
    Lo = L.index_select(0, tree.order)
    levels = [Lo[:1]]
    for start, stop, parent in tree.slices:
        levels.append(_qmul_rows(levels[-1].index_select(0, parent), Lo[start:stop]))
    return torch.cat(levels, 0)


def positions(G, rest_bones, root, tree) -> torch.Tensor:
    """``p_root = root``, ``p_j = p_pa(j) + G_j r_j``; everything in level order.

    Args: unit ``G`` ``(J, 4, c)``, rest bones ``(J, 3, c or 1)`` (the root's zero), root
    position ``(3, c)``. Returns ``(J, 3, c)``; a NaN reaches only the joint and its descendants.
    """
    off = _stack(rotate(G.unbind(1), rest_bones.unbind(1)))
    levels = [off[:1] + root]
    for start, stop, parent in tree.slices:
        levels.append(levels[-1].index_select(0, parent) + off[start:stop])
    return torch.cat(levels, 0)


def fk(L, rest_bones, root, tree, need_global: bool = True):
    """FK of local rotations ``(J, 4, c)`` (normalised here; rest bones and root as in
    :func:`positions`, joint order) -> positions ``(J, 3, c)`` and global rotations
    ``(J, 4, c)`` (None unless ``need_global``), joint order."""
    G = sweep_rotations(unit(L), tree)
    P = positions(G, rest_bones.index_select(0, tree.order), root, tree)
    inv = tree.inverse_order
    return P.index_select(0, inv), (G.index_select(0, inv) if need_global else None)


def bone_rotations(pose, rest_units, half_turns, tree, tiny: float, antiparallel: float):
    """Canonical IK's ``G_j`` as :func:`fusepose.rotations.quat_between` (rest bone, bone).

    Args:
        pose: ``(J, 3, c)`` joints.
        rest_units: ``(J, 3, c or 1)`` unit rest bones, zero where degenerate (the root).
        half_turns: ``(J, 4, c or 1)`` the half turn used for an antiparallel bone.
        tiny, antiparallel: the zero-length and antiparallel thresholds of ``quat_between``.

    Returns ``(J, 4, c)`` unit, ``w >= 0``; identity for a zero-length bone or rest bone.
    """
    return rotations_of_bones(pose - pose.index_select(0, tree.parents), rest_units, half_turns,
                              tiny, antiparallel)


def rotations_of_bones(bones, rest_units, half_turns, tiny: float, antiparallel: float):
    """:func:`bone_rotations` from the bone vectors ``(J, 3, c)`` themselves."""
    bx, by, bz = bones.unbind(1)
    sq = torch.addcmul(torch.addcmul(bx * bx, by, by), bz, bz)
    small = sq <= tiny  # a zero-length bone: v = 0 (so the identity), with zero gradient
    inv = torch.where(small, 0.0, torch.rsqrt(torch.where(small, 1.0, sq)))
    vx, vy, vz = bx * inv, by * inv, bz * inv
    ux, uy, uz = rest_units.unbind(1)
    w = torch.addcmul(torch.addcmul(1 + ux * vx, uy, vy), uz, vz)
    q = _stack((torch.addcmul(uy * vz, uz, vy, value=-1), torch.addcmul(uz * vx, ux, vz, value=-1),
                torch.addcmul(ux * vy, uy, vx, value=-1), w))
    q = torch.where((w < antiparallel)[:, None], half_turns, q)
    return unit(q)  # |q| > 0 in every branch


def local_rotations(G: torch.Tensor, tree) -> torch.Tensor:
    """``L_j = G_pa(j)^-1 G_j`` ``(J, 4, c)`` (the root's ``G_root^-1 G_root = I``)."""
    return _stack(conj_mul(G.index_select(0, tree.parents).unbind(1), G.unbind(1)))


def ik(pose, rest_units, half_turns, tree, tiny, antiparallel, need_local=True):
    """Canonical IK ``(J, 3, c)`` -> local (None unless ``need_local``) and global rotations."""
    G = bone_rotations(pose, rest_units, half_turns, tree, tiny, antiparallel)
    return (local_rotations(G, tree) if need_local else None), G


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
    ``size`` defaults to :data:`BLOCK` on the CPU and to the whole batch on other devices.
    """
    n = math.prod(batch)
    # On the CPU blocks keep the intermediates in cache; an accelerator wants one launch per op.
    size = size or (BLOCK if tensors[0].device.type == "cpu" else max(n, 1))
    shared = [x.ndim == t for x, t in zip(tensors, tails, strict=True)]
    flat = [
        x if sh else x.expand(*batch, *x.shape[x.ndim - t:]).reshape(n, *x.shape[x.ndim - t:])
        for x, t, sh in zip(tensors, tails, shared, strict=True)
    ]
    starts = range(0, max(n, 1), size)
    args = lambda i: (x if sh else x[i:i + size] for x, sh in zip(flat, shared, strict=True))  # noqa: E731
    if len(starts) > 1 and not (torch.is_grad_enabled() and any(x.requires_grad for x in tensors)):
        # No autograd: each block's results go straight into the outputs while still in cache.
        results: list = []
        for i in starts:
            for k, part in enumerate(block(*args(i))):
                if i == 0:
                    results.append(None if part is None else part.new_empty(n, *part.shape[1:]))
                if part is not None:
                    results[k][i:i + size].copy_(part)
        return tuple(None if r is None else r.view(*batch, *r.shape[1:]) for r in results)
    outs = [block(*args(i)) for i in starts]
    join = torch.cat if len(outs) > 1 else (lambda parts: parts[0].contiguous())  # noqa: E731
    return tuple(
        None if parts[0] is None else join(parts).view(*batch, *parts[0].shape[1:])
        for parts in zip(*outs, strict=True)
    )
