"""FK / IK kernels in the batch-first layout ``(..., J, C)``: the few-op formulation.

The tree's path products and path sums by pointer jumping (``LevelIndex.jumps``: ``log2(depth)``
steps over every joint, a sentinel entry past the root), and rotations as quadratic forms of the
quaternions (one outer product, one matrix product). About 25 tensor ops whatever the batch: the
cheapest for small, dispatch-bound calls; :mod:`fusepose.kinematics._batch_last` takes over for
large batches. A NaN reaches only the joint it sits in and its descendants, as in the batch-last
level sweeps. The plain per-joint loops these compute are in :mod:`fusepose.kinematics.reference`.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from fusepose.rotations import antiparallel_tolerance, quat_mul, zero_tolerance
from fusepose.skeleton import LevelIndex


def _rotmat_form() -> torch.Tensor:
    """``M`` ``(16, 9)`` with ``R(q) = (q q^T).flatten() @ M`` (row-major 3x3) for unit xyzw ``q``:
    the rotation matrix as a quadratic form of the quaternion (polarised from the homogeneous
    formula, which holds for any scale of ``q``)."""

    def rot(q: torch.Tensor) -> torch.Tensor:
        x, y, z, w = q
        return torch.stack(
            [
                w * w + x * x - y * y - z * z,
                2 * (x * y - w * z),
                2 * (x * z + w * y),
                2 * (x * y + w * z),
                w * w - x * x + y * y - z * z,
                2 * (y * z - w * x),
                2 * (x * z - w * y),
                2 * (y * z + w * x),
                w * w - x * x - y * y + z * z,
            ]
        )

    eye = torch.eye(4, dtype=torch.float64)
    M = torch.zeros(4, 4, 9, dtype=torch.float64)
    for a in range(4):
        M[a, a] = rot(eye[a])
        for b in range(a + 1, 4):
            M[a, b] = M[b, a] = (rot(eye[a] + eye[b]) - rot(eye[a]) - rot(eye[b])) / 2
    return M.reshape(16, 9)


class _Forms(NamedTuple):
    """Constants of the few-op formulation, per dtype and device."""

    rotmat: torch.Tensor  # (16, 9): quaternion outer product -> rotation matrix
    rotation: torch.Tensor  # (3, 48): v -> (16, 3) form with R(q) v = (q q^T).flatten() @ form
    ident_quat: torch.Tensor  # (1, 4)
    ident_mat: torch.Tensor  # (1, 3, 3)
    zero: torch.Tensor  # (1, 3)


_FORMS: dict[tuple[torch.dtype, torch.device], _Forms] = {}


def _forms(dtype: torch.dtype, device: torch.device) -> _Forms:
    key = (dtype, device)
    if key not in _FORMS:
        M = _rotmat_form()
        _FORMS[key] = _Forms(
            rotmat=M.to(dtype=dtype, device=device),
            rotation=M.view(16, 3, 3)
            .permute(2, 0, 1)
            .reshape(3, 48)
            .to(dtype=dtype, device=device),
            ident_quat=torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=dtype, device=device),
            ident_mat=torch.eye(3, dtype=dtype, device=device)[None],
            zero=torch.zeros(1, 3, dtype=dtype, device=device),
        )
    return _FORMS[key]


def unit(q: torch.Tensor) -> torch.Tensor:
    return q * torch.rsqrt((q * q).sum(-1, keepdim=True))


def global_rotations(L: torch.Tensor, tree: LevelIndex) -> torch.Tensor:
    """``G_j = G_pa(j) L_j`` by pointer jumping: ``log2(depth)`` batched products, each over
    every joint (an identity sentinel stands past the root). ``(..., J, 4)`` unit -> same."""
    ident = _forms(L.dtype, L.device).ident_quat
    ext = torch.cat([L, ident.expand(*L.shape[:-2], 1, 4)], dim=-2)
    for jump in tree.jumps:
        ext = quat_mul(ext.index_select(-2, jump), ext)
    return ext[..., :-1, :]


def positions(G, rest_bones, root, tree: LevelIndex, valid=None) -> torch.Tensor:
    """``p_j = root + sum over the path of G_i r_i``: the rotations as one quadratic form, the
    path sums by pointer jumping (a NaN reaches only its descendants). ``G`` unit; where the
    optional bool mask ``valid`` ``(..., J)`` is False the offset is NaN."""
    quad = (rest_bones @ _forms(G.dtype, G.device).rotation).unflatten(
        -1, (16, 3)
    )  # (.., J, 16, 3)
    outer = (G[..., :, None] * G[..., None, :]).flatten(-2)[..., None, :]
    off = (outer @ quad).squeeze(-2)
    if valid is not None:
        off = torch.where(valid[..., None], off, torch.nan)
    return path_sums(off, root, tree)


def path_sums(off: torch.Tensor, root: torch.Tensor, tree: LevelIndex) -> torch.Tensor:
    """``root + sum of off over the path root -> j`` ``(..., J, 3)`` by pointer jumping (a zero
    sentinel past the root; a NaN reaches only its descendants)."""
    zero = _forms(off.dtype, off.device).zero
    ext = torch.cat([off, zero.expand(*off.shape[:-2], 1, 3)], dim=-2)
    for jump in tree.jumps:
        ext = ext + ext.index_select(-2, jump)
    return ext[..., :-1, :] + root[..., None, :]


def fk_positions(L, rest_bones, root, tree: LevelIndex) -> torch.Tensor:
    """FK positions only (no ``G`` asked for): rotation matrices from one quadratic form, chained
    by pointer jumping with 3x3 products; the fewest ops for one frame."""
    forms = _forms(L.dtype, L.device)
    q = unit(L)
    R = ((q[..., :, None] * q[..., None, :]).flatten(-2) @ forms.rotmat).unflatten(-1, (3, 3))
    ext = torch.cat([R, forms.ident_mat.expand(*R.shape[:-3], 1, 3, 3)], dim=-3)
    for jump in tree.jumps:
        ext = ext.index_select(-3, jump) @ ext
    return path_sums((ext[..., :-1, :, :] @ rest_bones[..., None])[..., 0], root, tree)


def rotations_of_bones(bones, u, half) -> torch.Tensor:
    """Canonical IK's ``G`` ``(..., J, 4)`` for every bone at once, as
    :func:`fusepose.rotations.quat_between` (rest bone, observed bone): observed bone vectors
    ``bones`` ``(..., J, 3)``, unit rest bones ``u`` ``(..., J, 3)`` (zero where degenerate) and
    their antiparallel half turns ``(..., J, 4)``. Unit, ``w >= 0``; the identity for a
    zero-length bone or rest bone."""
    sq = (bones * bones).sum(-1, keepdim=True)
    small = sq <= zero_tolerance(bones)  # a zero-length bone: v = 0, the identity, zero gradient
    v = torch.where(small, 0.0, bones * torch.rsqrt(torch.where(small, 1.0, sq)))
    if u.shape != v.shape:
        u, v = torch.broadcast_tensors(u, v)
    w = 1.0 + (u * v).sum(-1, keepdim=True)
    q = torch.cat([torch.linalg.cross(u, v, dim=-1), w], dim=-1)
    flip = w < antiparallel_tolerance(bones)  # the axis is lost to rounding
    q = torch.where(flip, half, q)
    return unit(q)  # |q| > 0 in every branch
