"""Differentiable forward kinematics and canonical inverse kinematics (paper III-A, Alg. 1).

Model (DESIGN.md): joint ``j`` owns the bone ``pa(j) -> j`` with rest vector ``r_j`` (from the rest
pose). ``G_j`` is the rotation of bone ``j`` relative to rest (world frame), ``L_j = G_pa(j)^-1 G_j``
its local rotation.

- FK: ``G_j = G_pa(j) L_j``, ``p_root = T_1``, ``p_j = p_pa(j) + G_j r_j``. The root's own entry of
  ``local_rotations`` is applied as ``G_root`` (identity from IK, so FK(IK(P)) needs nothing more).
- Canonical IK: ``G_j`` is the minimal rotation taking ``r_j`` onto the observed bone
  ``b_j = p_j - p_pa(j)``; ``G_root`` is the identity. Every bone is solved at once (the minimal
  rotation of a bone does not depend on its parent), and ``L_j = G_pa(j)^-1 G_j`` is one gather.

Two formulations of the same maths, picked by batch size (tested to agree in float64,
``tests/test_fastkin.py``):

- the level sweep: the depth levels of the tree (about five for a human), each level one batched
  step over every frame and every joint of that level; a few dozen tensor ops whatever the batch,
  the cheapest for small (dispatch-bound) calls;
- the component kernel of :mod:`fusepose._fastkin`: every quaternion / vector component a tensor
  of the batch shape, the tree unrolled joint by joint; ~40 element-wise ops a joint, memory-bound
  and 2-3x faster from ``_UNROLL_MIN`` frames up, and one fused loop under ``torch.compile``.

:func:`compiled_forward_kinematics` / :func:`compiled_inverse_kinematics` (and the layers'
``compile=True``) run the argument checks eagerly and the kernel under
``torch.compile(dynamic=True)`` (no graph breaks; one graph per skeleton and formulation, seconds
to compile on first use), in blocks of ``_CHUNK`` frames.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from fusepose import _fastkin
from fusepose._checks import check_floating, check_last_dims
from fusepose.rotations import (
    _tiny,
    any_perpendicular,
    quat_between,
    quat_conj,
    quat_mul,
    safe_normalize,
)
from fusepose.skeleton import LevelIndex, Skeleton


def _quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate ``v`` ``(..., 3)`` by unit ``q`` ``(..., 4)`` of the same shape (few kernels)."""
    u, w = q[..., :3], q[..., 3:]
    t = torch.linalg.cross(u, v, dim=-1)
    t = t + t
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


def _rest_bones(rest_pose: torch.Tensor, tree: LevelIndex) -> torch.Tensor:
    return rest_pose - rest_pose[..., tree.parents, :]


def _check_pose(x: torch.Tensor, name: str, skeleton: Skeleton, last: int) -> None:
    check_last_dims(x, name, (skeleton.num_joints, last))
    check_floating(x, name)


_UNROLL_MIN = 2048  # frames from which the component kernel beats the level sweep (eager)


def _positions_levels(G, rest_bones, root, skeleton, batch):
    """Level sweep of ``p_j = p_pa(j) + G_j r_j`` (``G`` unit, ``(..., J, 4)``)."""
    tree = skeleton.level_index(G.device)
    J = skeleton.num_joints
    offsets = _quat_rotate(G.expand(*batch, J, 4), rest_bones.expand(*batch, J, 3))
    offsets = offsets.index_copy(-2, tree.root_index, root.expand(*batch, 3)[..., None, :])
    return tree.accumulate(offsets)


def _fk_levels(L, rest_bones, root, skeleton, batch):
    """The level sweep: ``L`` unit ``(..., J, 4)`` -> positions and global rotations."""
    tree = skeleton.level_index(L.device)
    J = skeleton.num_joints
    L = L.index_select(-2, tree.order)
    G_levels = [L[..., :1, :]]
    for start, stop, parent in tree.slices:
        G_levels.append(quat_mul(G_levels[-1].index_select(-2, parent), L[..., start:stop, :]))
    G = torch.cat(G_levels, dim=-2).index_select(-2, tree.inverse_order).expand(*batch, J, 4)
    return _positions_levels(G, rest_bones, root, skeleton, batch), G


def _fk_unrolled(L, rest_bones, root, skeleton, batch):
    return _fastkin.fk(L, rest_bones, root, skeleton.parents, skeleton.topological_order)


def _unit(q: torch.Tensor) -> torch.Tensor:
    return q * torch.rsqrt((q * q).sum(-1, keepdim=True))


def _fk_kernel(L, rest_pose, root, skeleton, unrolled: bool, need_global: bool = True):
    """FK on checked inputs; ``L`` need not be unit (FK keeps rest lengths even if ``|q| != 1``).
    Returns (P, G); G is None unless ``need_global`` (a compiled graph then never stores it)."""
    rest_bones = _rest_bones(rest_pose, skeleton.level_index(L.device))
    batch = torch.broadcast_shapes(L.shape[:-2], rest_bones.shape[:-2], root.shape[:-1])
    fk = _fk_unrolled if unrolled else _fk_levels
    P, G = fk(_unit(L), rest_bones, root, skeleton, batch)
    return P, (G if need_global else None)


def _positions_kernel(G, rest_bones, root, skeleton, unrolled: bool):
    """The second half of FK from global rotations ``G`` ``(..., J, 4)`` (normalised here)."""
    G = _unit(G)
    if unrolled:
        return _fastkin.positions(G, rest_bones, root, skeleton.parents, skeleton.topological_order)
    batch = torch.broadcast_shapes(G.shape[:-2], rest_bones.shape[:-2], root.shape[:-1])
    return _positions_levels(G, rest_bones, root, skeleton, batch)


def _fk_args(local_rotations, rest_pose, skeleton, root_position):
    """Checks (no tensor ops: they belong in the kernel, compiled or not); returns
    (L, rest pose in ``L``'s dtype, root position)."""
    _check_pose(local_rotations, "local_rotations", skeleton, 4)
    _check_pose(rest_pose, "rest_pose", skeleton, 3)
    rest_pose = rest_pose.to(local_rotations.dtype)
    if root_position is None:
        root_position = rest_pose[..., skeleton.root, :]
    else:
        check_last_dims(root_position, "root_position", (3,))
    return local_rotations, rest_pose, root_position


def _broadcast(*shapes) -> tuple[int, ...]:
    """``torch.broadcast_shapes`` in plain Python (that one costs ~8 us, too much for a
    one-frame call); the same ``ValueError`` on incompatible shapes."""
    n = max(len(s) for s in shapes)
    out = [1] * n
    for s in shapes:
        for i, d in enumerate(s, n - len(s)):
            if d != 1:
                if out[i] not in (1, d):
                    raise ValueError(f"shapes {[tuple(x) for x in shapes]} do not broadcast")
                out[i] = d
    return tuple(out)


def _numel(*shapes) -> int:
    """Number of frames of the broadcast batch shapes."""
    return math.prod(_broadcast(*shapes))


def forward_kinematics(
    local_rotations: torch.Tensor,
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    root_position: torch.Tensor | None = None,
    return_global: bool = False,
) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    """Joint positions from local rotations on a rest pose (paper Eq. 2-3).

    Args:
        local_rotations: ``(..., J, 4)`` unit quaternions ``L_j`` (xyzw); the root entry is its
            global rotation.
        rest_pose: ``(..., J, 3)`` rest T-pose in mm (``(J, 3)`` shared by the batch is fine).
        skeleton: the kinematic tree.
        root_position: ``(..., 3)`` position ``T_1`` of the root; the rest pose's root when None.
        return_global: also return the global rotations ``G`` ``(..., J, 4)``.

    Returns:
        ``(..., J, 3)`` positions in mm, and ``G`` when ``return_global``. Bone lengths are the
        rest pose's, always.

    Small batches run the level sweep, batches of at least ``_UNROLL_MIN`` frames the
    per-joint component kernel of :mod:`fusepose._fastkin` (same maths, faster at scale).
    """
    L, rest, root = _fk_args(local_rotations, rest_pose, skeleton, root_position)
    unrolled = _numel(L.shape[:-2], rest.shape[:-2], root.shape[:-1]) >= _UNROLL_MIN
    P, G = _fk_kernel(L, rest, root, skeleton, unrolled, return_global)
    return (P, G) if return_global else P


def _ik_levels(pose, rest_bones, skeleton):
    """All bones at once: ``G = quat_between(r, b)``, ``L = G_pa^-1 G`` as one gather."""
    tree = skeleton.level_index(pose.device)
    bones = pose - pose[..., tree.parents, :]
    G = quat_between(rest_bones, bones)  # root: zero -> identity
    L = quat_mul(quat_conj(G[..., tree.parents, :]), G)
    root_ident = torch.zeros_like(G[..., tree.root, :])
    root_ident[..., 3] = 1.0
    L = L.index_copy(-2, tree.root_index, root_ident[..., None, :])
    return L, G


def _ik_unrolled(pose, rest_bones, skeleton, local=True):
    units = safe_normalize(rest_bones)
    zero = (units * units).sum(-1) < 0.5
    half = torch.cat([any_perpendicular(units), torch.zeros_like(units[..., :1])], dim=-1)
    anti = 1e-12 if pose.dtype == torch.float64 else 1e-6
    return _fastkin.ik(
        pose, units, zero, half, skeleton.parents, skeleton.topological_order, _tiny(pose), anti,
        local,
    )


def _ik_kernel(
    pose, rest_pose, skeleton, unrolled: bool, local: bool = True, need_global: bool = True
):
    """IK on checked inputs -> (L, G); ``local=False`` lets the component kernel skip ``L``
    (None then; the level sweep returns it anyway); G is None unless ``need_global``."""
    rest_bones = _rest_bones(rest_pose, skeleton.level_index(pose.device))
    if unrolled:
        L, G = _ik_unrolled(pose, rest_bones, skeleton, local)
    else:
        L, G = _ik_levels(pose, rest_bones, skeleton)
    return L, (G if need_global else None)


def _ik_args(pose, rest_pose, skeleton):
    _check_pose(pose, "pose", skeleton, 3)
    _check_pose(rest_pose, "rest_pose", skeleton, 3)
    return pose, rest_pose.to(pose.dtype)


def inverse_kinematics(
    pose: torch.Tensor,
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    return_global: bool = False,
) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    """Canonical IK: local rotations that FK turns into ``pose``'s bone directions (Eq. 4, Alg. 1).

    Args:
        pose: ``(..., J, 3)`` observed joints in mm.
        rest_pose: ``(..., J, 3)`` rest T-pose in mm.
        skeleton: the kinematic tree.
        return_global: also return the global rotations ``G`` ``(..., J, 4)``.

    Returns:
        ``(..., J, 4)`` local rotations (root entry identity, ``w >= 0`` for every bone's ``G``),
        and ``G`` when ``return_global``. The root position ``T_1`` is ``pose[..., root, :]``.
        A zero-length observed bone gets ``G_j = I``; an antiparallel one a half turn about a
        stable perpendicular axis; a NaN joint makes NaN only the rotations it determines.

    Like :func:`forward_kinematics`, large batches run the component kernel.
    """
    pose, rest = _ik_args(pose, rest_pose, skeleton)
    unrolled = _numel(pose.shape[:-2], rest.shape[:-2]) >= _UNROLL_MIN
    L, G = _ik_kernel(pose, rest, skeleton, unrolled, need_global=return_global)
    return (L, G) if return_global else L


_COMPILED: dict[tuple[str, bool], object] = {}


# One function (so one code object, one dynamo cache) per formulation: a call then checks the
# guards of its own few graphs only.
def _fk_levels_kernel(L, rest, root, skeleton, need_global):
    return _fk_kernel(L, rest, root, skeleton, False, need_global)


def _fk_unrolled_kernel(L, rest, root, skeleton, need_global):
    return _fk_kernel(L, rest, root, skeleton, True, need_global)


def _ik_levels_kernel(pose, rest, skeleton, need_global):
    return _ik_kernel(pose, rest, skeleton, False, need_global=need_global)


def _ik_unrolled_kernel(pose, rest, skeleton, need_global):
    return _ik_kernel(pose, rest, skeleton, True, need_global=need_global)


_KERNELS = {
    ("fk", False): _fk_levels_kernel, ("fk", True): _fk_unrolled_kernel,
    ("ik", False): _ik_levels_kernel, ("ik", True): _ik_unrolled_kernel,
}


def _compiled_kernel(name: str, unrolled: bool):
    """``torch.compile(dynamic=True)`` of a kernel, built on first use (compiling takes seconds;
    dynamo then caches one graph per skeleton)."""
    key = (name, unrolled)
    if key not in _COMPILED:
        _COMPILED[key] = torch.compile(_KERNELS[key], dynamic=True)
    return _COMPILED[key]


_COMPILED_UNROLL_MIN = 256  # compiled: the level sweep graph is cheaper to launch below this
_CHUNK = 4096  # compiled: frames a call, so that a call's intermediates stay in cache


def run_chunked(call, tensors, tails, batch):
    """``call(*tensors)`` over blocks of ``_CHUNK`` frames of the flattened ``batch``, outputs
    concatenated (a kernel returns a tuple of tensors ``batch + (...)`` or None).

    ``tails`` gives each tensor's number of non-batch dims; a tensor without batch dims (a
    shared rest pose) goes whole to every block. Small batches make a single call. Compiled
    kernels run 1.5-2x faster this way at 65536 frames: 4096 frames of intermediates fit in
    the cache, 65536 do not.
    """
    n = _numel(batch)
    if n <= 2 * _CHUNK:
        return call(*tensors)
    flat = [
        x if x.ndim == t else x.expand(*batch, *x.shape[x.ndim - t:]).reshape(n, *x.shape[x.ndim - t:])
        for x, t in zip(tensors, tails, strict=True)
    ]
    shared = [x.ndim == t for x, t in zip(tensors, tails, strict=True)]
    outs = [
        call(*(x if sh else x[i:i + _CHUNK] for x, sh in zip(flat, shared, strict=True)))
        for i in range(0, n, _CHUNK)
    ]
    return tuple(
        None if parts[0] is None else torch.cat(parts).view(*batch, *parts[0].shape[1:])
        for parts in zip(*outs, strict=True)
    )


def compiled_forward_kinematics(
    local_rotations, rest_pose, skeleton, root_position=None, return_global=False
):
    """:func:`forward_kinematics` with its kernel compiled by ``torch.compile`` (same arguments,
    same results). Argument checks run eagerly, so the compiled graph has no breaks. The first
    call per skeleton compiles (seconds); use it for repeated calls (streaming, large batches)."""
    L, rest, root = _fk_args(local_rotations, rest_pose, skeleton, root_position)
    batch = _broadcast(L.shape[:-2], rest.shape[:-2], root.shape[:-1])
    kernel = _compiled_kernel("fk", _numel(batch) >= _COMPILED_UNROLL_MIN)
    P, G = run_chunked(
        lambda L, rest, root: kernel(L, rest, root, skeleton, return_global),
        (L, rest, root), (2, 2, 1), batch,
    )
    return (P, G) if return_global else P


def compiled_inverse_kinematics(pose, rest_pose, skeleton, return_global=False):
    """:func:`inverse_kinematics` with its kernel compiled (see
    :func:`compiled_forward_kinematics`)."""
    pose, rest = _ik_args(pose, rest_pose, skeleton)
    batch = _broadcast(pose.shape[:-2], rest.shape[:-2])
    kernel = _compiled_kernel("ik", _numel(batch) >= _COMPILED_UNROLL_MIN)
    L, G = run_chunked(
        lambda pose, rest: kernel(pose, rest, skeleton, return_global),
        (pose, rest), (2, 2), batch,
    )
    return (L, G) if return_global else L


class _TreeLayer(nn.Module):
    """A parameter-free layer holding a skeleton and its rest pose (and parents) as buffers."""

    def __init__(self, skeleton: Skeleton, rest_pose: torch.Tensor, fn, compiled_fn, compile: bool):
        super().__init__()
        _check_pose(rest_pose, "rest_pose", skeleton, 3)
        self.skeleton = skeleton
        self.register_buffer("parents", skeleton.parents_tensor())
        self.register_buffer("rest_pose", rest_pose.detach().clone())
        self._fn = compiled_fn if compile else fn


class FKLayer(_TreeLayer):
    """Parameter-free FK layer holding a skeleton and its rest pose as buffers.

    ``forward(local_rotations (..., J, 4), root_position (..., 3) | None) -> (..., J, 3)``.
    With ``compile=True`` it runs :func:`compiled_forward_kinematics` (fastest for repeated
    calls; the first call compiles).
    """

    def __init__(self, skeleton: Skeleton, rest_pose: torch.Tensor, compile: bool = False) -> None:
        super().__init__(skeleton, rest_pose, forward_kinematics, compiled_forward_kinematics, compile)

    def forward(
        self,
        local_rotations: torch.Tensor,
        root_position: torch.Tensor | None = None,
        return_global: bool = False,
    ):
        return self._fn(local_rotations, self.rest_pose, self.skeleton, root_position, return_global)


class IKLayer(_TreeLayer):
    """Parameter-free canonical IK layer holding a skeleton and its rest pose as buffers.

    ``forward(pose (..., J, 3)) -> (..., J, 4)`` local rotations (and ``G`` with
    ``return_global=True``). With ``compile=True`` it runs :func:`compiled_inverse_kinematics`.
    """

    def __init__(self, skeleton: Skeleton, rest_pose: torch.Tensor, compile: bool = False) -> None:
        super().__init__(skeleton, rest_pose, inverse_kinematics, compiled_inverse_kinematics, compile)

    def forward(self, pose: torch.Tensor, return_global: bool = False):
        return self._fn(pose, self.rest_pose, self.skeleton, return_global)
