"""FK and canonical IK unrolled per joint in component form: the large-batch kernels.

Same maths as the level sweeps of :mod:`fusepose.kinematics` (which stay the formulation for small
eager calls), laid out for throughput: every quaternion and vector component is its own tensor
of the batch shape, and the tree is unrolled joint by joint in topological order. Each step is
then a contiguous element-wise pass over the batch (``addcmul`` fuses a product and a sum), with
no gathers, no concatenations and no ``(..., 4)`` inner dims that defeat vectorisation. The cost
is a fixed ~40 tensor ops a joint, so this wins from a few thousand frames up, and under
``torch.compile`` the whole tree becomes one loop over the batch.

Why two formulations: the level sweep is a few dozen ops whatever the tree, the cheapest at one
frame (dispatch-bound); this kernel is memory-bound and 3-6x faster at large batch. Both are
tested to agree in float64 (``tests/test_fastkin.py``).

Inputs are ``(..., J, C)`` tensors that broadcast against each other (a ``(J, 3)`` rest pose
shared by the batch is split into 0-d components). Outputs have the broadcast batch shape.
"""

from __future__ import annotations

import torch

Comp = tuple[torch.Tensor, ...]


def split(x: torch.Tensor) -> list[Comp]:
    """``(..., J, C)`` -> per joint a tuple of ``C`` contiguous tensors of shape ``(...)``."""
    J, C = x.shape[-2:]
    flat = x.reshape(*x.shape[:-2], J * C).movedim(-1, 0).contiguous().unbind(0)
    return [tuple(flat[j * C:(j + 1) * C]) for j in range(J)]


def join(parts: list[Comp], batch: torch.Size) -> torch.Tensor:
    """Inverse of :func:`split`: per joint ``C`` tensors -> ``batch + (J, C)``."""
    flat = [c if c.shape == batch else c.expand(batch) for comp in parts for c in comp]
    return torch.stack(flat, dim=-1).view(*batch, len(parts), len(parts[0]))


def qmul(a: Comp, b: Comp) -> Comp:
    """Hamilton product ``a b`` of xyzw components."""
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


def rotate_add(g: Comp, v: Comp, p: Comp) -> Comp:
    """``p + g v g^-1`` for unit ``g``: ``t = 2 u x v``, ``v + w t + u x t`` (u = g's vector part)."""
    gx, gy, gz, gw = g
    vx, vy, vz = v
    tx = 2 * torch.addcmul(gy * vz, gz, vy, value=-1)
    ty = 2 * torch.addcmul(gz * vx, gx, vz, value=-1)
    tz = 2 * torch.addcmul(gx * vy, gy, vx, value=-1)
    px, py, pz = p
    ox = torch.addcmul(torch.addcmul(torch.addcmul(px + vx, gw, tx), gy, tz), gz, ty, value=-1)
    oy = torch.addcmul(torch.addcmul(torch.addcmul(py + vy, gw, ty), gz, tx), gx, tz, value=-1)
    oz = torch.addcmul(torch.addcmul(torch.addcmul(pz + vz, gw, tz), gx, ty), gy, tx, value=-1)
    return ox, oy, oz


def _positions(G: list[Comp], rc: list[Comp], root: Comp, parents, order) -> list[Comp]:
    P: list[Comp] = [()] * len(parents)
    for j in order:
        pa = parents[j]
        P[j] = root if pa < 0 else rotate_add(G[j], rc[j], P[pa])
    return P


def _split_root(root: torch.Tensor) -> Comp:
    return tuple(root.movedim(-1, 0).contiguous().unbind(0))


def positions(
    G: torch.Tensor,
    rest_bones: torch.Tensor,
    root: torch.Tensor,
    parents: tuple[int, ...],
    order: tuple[int, ...],
) -> torch.Tensor:
    """``p_root = root``, ``p_j = p_pa(j) + G_j r_j``: unit global rotations ``(..., J, 4)``,
    rest bones ``(..., J, 3)``, root position ``(..., 3)`` -> positions ``(..., J, 3)``."""
    batch = torch.broadcast_shapes(G.shape[:-2], rest_bones.shape[:-2], root.shape[:-1])
    P = _positions(split(G), split(rest_bones), _split_root(root), parents, order)
    return join(P, batch)


def fk(
    L: torch.Tensor,
    rest_bones: torch.Tensor,
    root: torch.Tensor,
    parents: tuple[int, ...],
    order: tuple[int, ...],
) -> tuple[torch.Tensor, torch.Tensor]:
    """FK: unit local rotations ``L`` ``(..., J, 4)``, rest bones ``(..., J, 3)``, root position
    ``(..., 3)`` -> positions ``(..., J, 3)`` and global rotations ``(..., J, 4)``."""
    batch = torch.broadcast_shapes(L.shape[:-2], rest_bones.shape[:-2], root.shape[:-1])
    Lc = split(L)
    G: list[Comp] = [()] * len(parents)
    for j in order:
        pa = parents[j]
        G[j] = Lc[j] if pa < 0 else qmul(G[pa], Lc[j])
    P = _positions(G, split(rest_bones), _split_root(root), parents, order)
    return join(P, batch), join(G, batch)


def _safe_unit(b: Comp, tiny: float) -> tuple[Comp, torch.Tensor]:
    """``b / |b|`` (zero below ``tiny``, finite gradients) and the is-zero mask."""
    bx, by, bz = b
    sq = torch.addcmul(torch.addcmul(bx * bx, by, by), bz, bz)
    small = sq <= tiny
    inv = torch.rsqrt(torch.where(small, 1.0, sq))
    zero = torch.zeros((), dtype=sq.dtype, device=sq.device)
    return tuple(torch.where(small, zero, c * inv) for c in b), small


def ik(
    pose: torch.Tensor,
    rest_units: torch.Tensor,
    rest_zero: torch.Tensor,
    half_turns: torch.Tensor,
    parents: tuple[int, ...],
    order: tuple[int, ...],
    tiny: float,
    antiparallel: float,
    local: bool = True,
) -> tuple[torch.Tensor | None, torch.Tensor]:
    """Canonical IK, as :func:`fusepose.rotations.quat_between` bone by bone then ``G_pa^-1 G``.

    Args:
        pose: ``(..., J, 3)`` observed joints.
        rest_units: ``(..., J, 3)`` unit rest bones (zero where degenerate).
        rest_zero: ``(..., J)`` bool, rest bone of zero length (the root's included).
        half_turns: ``(..., J, 4)`` the half turn used for an antiparallel bone.
        tiny, antiparallel: the zero-length and antiparallel thresholds of ``quat_between``.
        local: compute the local rotations (else None is returned in their place).

    Returns:
        local and global rotations ``(..., J, 4)``; the root's both identity.
    """
    batch = torch.broadcast_shapes(pose.shape[:-2], rest_units.shape[:-2], half_turns.shape[:-2])
    pc, uc, hc = split(pose), split(rest_units), split(half_turns)
    zc = rest_zero.movedim(-1, 0).unbind(0)
    one = torch.ones((), dtype=pose.dtype, device=pose.device)
    zero = torch.zeros((), dtype=pose.dtype, device=pose.device)
    ident = (zero, zero, zero, one)
    J = len(parents)
    G: list[Comp] = [ident] * J
    L: list[Comp] = [ident] * J
    for j in order:
        pa = parents[j]
        if pa < 0:
            continue
        bone = tuple(c - q for c, q in zip(pc[j], pc[pa], strict=True))
        (vx, vy, vz), v_zero = _safe_unit(bone, tiny)
        ux, uy, uz = uc[j]
        w = 1.0 + torch.addcmul(torch.addcmul(ux * vx, uy, vy), uz, vz)
        q = (torch.addcmul(uy * vz, uz, vy, value=-1), torch.addcmul(uz * vx, ux, vz, value=-1),
             torch.addcmul(ux * vy, uy, vx, value=-1), w)
        flip = w < antiparallel
        q = tuple(torch.where(flip, h, c) for h, c in zip(hc[j], q, strict=True))
        degenerate = v_zero | zc[j]
        q = tuple(torch.where(degenerate, i, c) for i, c in zip(ident, q, strict=True))
        inv = torch.rsqrt(sum(c * c for c in q))  # |q| > 0 in every branch
        G[j] = tuple(c * inv for c in q)
        if local:
            L[j] = G[j] if parents[pa] < 0 else conj_mul(G[pa], G[j])
    return (join(L, batch) if local else None), join(G, batch)
