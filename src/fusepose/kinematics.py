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
``tests/test_fastkin.py``); neither loops over frames or joints:

- the few-op formulation of :mod:`fusepose._smallkin` (batch-first): the tree's path products and sums by pointer jumping
  (``log2(depth)`` steps, each over every joint; three for a human), rotations as quadratic forms
  of the quaternions (one outer product and one matrix product); about 25 tensor ops whatever the
  batch, the cheapest for small, dispatch-bound calls (one frame: ~70-80 us);
- the batch-last kernel of :mod:`fusepose._fastkin`: blocks of frames transposed to
  ``(joint, component, frame)``, swept one depth level at a time with fused multiply-adds over
  contiguous frame rows; memory-bound, from ``_LARGE_MIN`` frames up.

:func:`compiled_forward_kinematics` / :func:`compiled_inverse_kinematics` (and the layers'
``compile=True``) run the argument checks eagerly and the batch-last block kernel under
``torch.compile(dynamic=True)`` (no graph breaks; one graph per skeleton, seconds to compile on
first use). Small derived tensors of a rest pose (its bones, unit bones, half turns) are memoised
per rest-pose tensor (:func:`_from_rest`).
"""

from __future__ import annotations

import math
import weakref

import torch
from torch import nn

from fusepose import _fastkin, _smallkin
from fusepose._checks import check_floating, check_last_dims
from fusepose.rotations import (
    _antiparallel,
    _tiny,
    any_perpendicular,
    safe_normalize,
)
from fusepose.skeleton import LevelIndex, Skeleton

_REST: dict[int, tuple] = {}
_REST_MEMO_MAX = 3 * 4096  # elements: a shared rest pose or a few subjects', not one per frame


def _from_rest(rest_pose: torch.Tensor, tree: LevelIndex, name: str, fn):
    """``fn()``, a tensor derived from ``rest_pose`` alone, memoised per rest-pose tensor.

    Repeated calls with the same rest pose (a layer's buffer, a subject's estimate) then skip
    a few dispatch-bound ops (a one-frame call is ~1 us an op). The key is the tensor's
    identity, checked through a weak reference, and its version counter, so a new tensor or an
    in-place change recomputes. Not used when the rest pose needs gradients, is an inference
    tensor, or while compiling; entries are made outside inference mode, so a value made there
    can still serve autograd later.
    """
    if (rest_pose.requires_grad or rest_pose.is_inference() or torch.compiler.is_compiling()
            or rest_pose.numel() > _REST_MEMO_MAX):  # per-frame rest poses: not worth holding
        return fn()
    try:
        version = rest_pose._version
    except (AttributeError, RuntimeError):  # tensors without a version counter (subclasses)
        return fn()
    entry = _REST.get(id(rest_pose))
    if entry is None or entry[0]() is not rest_pose or entry[1] != version or entry[2] is not tree:
        for key in [k for k, e in _REST.items() if e[0]() is None]:  # rest poses since freed
            del _REST[key]
        if len(_REST) >= 64:
            _REST.clear()
        entry = (weakref.ref(rest_pose), version, tree, {})
        _REST[id(rest_pose)] = entry
    if name not in entry[3]:
        with torch.inference_mode(False):
            entry[3][name] = fn()
    return entry[3][name]


def _rest_bones(rest_pose: torch.Tensor, tree: LevelIndex) -> torch.Tensor:
    """``r_j = rest_j - rest_pa(j)`` ``(..., J, 3)`` (the root's zero)."""
    return _from_rest(
        rest_pose, tree, "bones", lambda: rest_pose - rest_pose.index_select(-2, tree.parents)
    )


def _check_pose(x: torch.Tensor, name: str, skeleton: Skeleton, last: int) -> None:
    check_last_dims(x, name, (skeleton.num_joints, last))
    check_floating(x, name)


def _fk_block(L, rest_bones, root, skeleton, need_global):
    """FK of one block of frames ``(c, J, 4)`` (rest bones ``(J, 3)`` or ``(c, J, 3)``)."""
    tree, block = skeleton.level_index(L.device), _fastkin.to_block
    P, G = _fastkin.fk(block(L, 2), block(rest_bones, 2), block(root, 1), tree, need_global)
    return _fastkin.from_block(P), _fastkin.from_block(G)


def _positions_block(G, rest_bones, root, skeleton):
    tree, block = skeleton.level_index(G.device), _fastkin.to_block
    Gb = _fastkin.unit(block(G, 2)).index_select(0, tree.order)
    rb = block(rest_bones, 2).index_select(0, tree.order)
    P = _fastkin.positions(Gb, rb, block(root, 1), tree)
    return (_fastkin.from_block(P.index_select(0, tree.inverse_order)),)


def _ik_block(pose, units, half, skeleton, local, need_global):
    """IK of one block ``(c, J, 3)`` (unit rest bones and half turns from :func:`_ik_rest`)."""
    tree, block = skeleton.level_index(pose.device), _fastkin.to_block
    L, G = _fastkin.ik(block(pose, 2), block(units, 2), block(half, 2), tree, _tiny(pose),
                       _antiparallel(pose), local)
    return _fastkin.from_block(L), (_fastkin.from_block(G) if need_global else None)


def _ik_rest(rest_pose, rest_bones, tree):
    """Unit rest bones (zero where degenerate) and their antiparallel half turns (memoised)."""

    def make():
        units = safe_normalize(rest_bones)
        zero = torch.zeros_like(units[..., :1])
        return units, torch.cat([any_perpendicular(units), zero], dim=-1)

    return _from_rest(rest_pose, tree, "ik", make)


_LARGE_MIN = 80  # frames from which the batch-last kernel beats the few-op one (eager, measured)


def _fk_kernel(L, rest_pose, root, skeleton, large: bool, need_global: bool = True):
    """FK on checked inputs; ``L`` need not be unit (FK keeps rest lengths even if ``|q| != 1``).
    Returns (P, G); G is None unless ``need_global``."""
    tree = skeleton.level_index(L.device)
    rest_bones = _rest_bones(rest_pose, tree)
    shape = _broadcast(L.shape[:-2], rest_bones.shape[:-2], root.shape[:-1])
    if not large and not need_global:
        return _smallkin.fk_positions(L, rest_bones, root, tree), None
    if not large:
        G = _smallkin.rotations(_smallkin.unit(L), tree)
        return _smallkin.positions(G, rest_bones, root, tree), G.expand(*shape, *G.shape[-2:])
    batch = shape or (1,)
    P, G = _fastkin.run_blocks(lambda L, r, root: _fk_block(L, r, root, skeleton, need_global),
                   (L.expand(*batch, *L.shape[-2:]), rest_bones, root.expand(*batch, 3)),
                   (2, 2, 1), batch)
    return _unflat(P, shape), _unflat(G, shape)


def _unflat(x, shape):
    return None if x is None else x.view(*shape, *x.shape[x.ndim - 2:])


def _positions_kernel(G, rest_bones, root, skeleton, large: bool):
    """The second half of FK from global rotations ``G`` ``(..., J, 4)`` (normalised here)."""
    tree = skeleton.level_index(G.device)
    if not large:
        return _smallkin.positions(_smallkin.unit(G), rest_bones, root, tree)
    shape = _broadcast(G.shape[:-2], rest_bones.shape[:-2], root.shape[:-1])
    batch = shape or (1,)
    (P,) = _fastkin.run_blocks(lambda G, r, root: _positions_block(G, r, root, skeleton),
                   (G.expand(*batch, *G.shape[-2:]), rest_bones, root.expand(*batch, 3)),
                   (2, 2, 1), batch)
    return _unflat(P, shape)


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

    Small batches run the few-op formulation, batches of at least ``_LARGE_MIN`` frames the
    batch-last kernel of :mod:`fusepose._fastkin` (same maths, faster at scale).
    """
    L, rest, root = _fk_args(local_rotations, rest_pose, skeleton, root_position)
    large = _numel(L.shape[:-2], rest.shape[:-2], root.shape[:-1]) >= _LARGE_MIN
    P, G = _fk_kernel(L, rest, root, skeleton, large, return_global)
    return (P, G) if return_global else P


def _ik_kernel(
    pose, rest_pose, skeleton, large: bool, local: bool = True, need_global: bool = True
):
    """IK on checked inputs -> (L, G); ``L`` is None unless ``local``, G unless ``need_global``."""
    tree = skeleton.level_index(pose.device)
    rest_bones = _rest_bones(rest_pose, tree)
    if not large:
        G = _smallkin.bone_rotations(pose, *_ik_rest(rest_pose, rest_bones, tree), tree)
        return (_smallkin.local_rotations(G, tree) if local else None), (G if need_global else None)
    shape = _broadcast(pose.shape[:-2], rest_bones.shape[:-2])
    batch = shape or (1,)
    units, half = _ik_rest(rest_pose, rest_bones, tree)
    L, G = _fastkin.run_blocks(lambda P, u, h: _ik_block(P, u, h, skeleton, local, need_global),
                   (pose.expand(*batch, *pose.shape[-2:]), units, half), (2, 2, 2), batch)
    return _unflat(L, shape), _unflat(G, shape)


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

    Like :func:`forward_kinematics`, large batches run the batch-last kernel.
    """
    pose, rest = _ik_args(pose, rest_pose, skeleton)
    large = _numel(pose.shape[:-2], rest.shape[:-2]) >= _LARGE_MIN
    L, G = _ik_kernel(pose, rest, skeleton, large, need_global=return_global)
    return (L, G) if return_global else L


_COMPILED: dict[str, object] = {}


def _compiled(name: str, fn):
    """``torch.compile(dynamic=True)`` of a block kernel, built on first use (compiling takes
    seconds; dynamo then caches one graph per skeleton and option set). The compiled kernel
    returns contiguous batch-first tensors: the transposition back from the batch-last layout is
    then fused into the kernel's stores (1.8x faster for KineFuse than a strided copy after)."""
    if name not in _COMPILED:

        def contiguous(*args):
            return tuple(None if x is None else x.contiguous() for x in fn(*args))

        _COMPILED[name] = torch.compile(contiguous, dynamic=True)
    return _COMPILED[name]


def run_chunked(call, tensors, tails, batch):
    """``call(*tensors)`` over blocks of ``_fastkin.BLOCK`` frames of the flattened ``batch``
    (a tensor without batch dims goes whole to every block), outputs concatenated back into
    ``batch + (...)``. One call when the batch fits one block."""
    if _numel(batch) <= _fastkin.BLOCK:
        return call(*tensors)
    return _fastkin.run_blocks(call, tensors, tails, batch)


def compiled_forward_kinematics(
    local_rotations, rest_pose, skeleton, root_position=None, return_global=False
):
    """:func:`forward_kinematics` with its batch-last block kernel compiled by ``torch.compile``
    (same arguments, same results). Argument checks run eagerly, so the compiled graph has no
    breaks. The first large call per skeleton compiles (seconds); use it for repeated calls.
    Calls under ``_LARGE_MIN`` frames run the eager few-op kernel, which starts faster than any
    graph."""
    L, rest, root = _fk_args(local_rotations, rest_pose, skeleton, root_position)
    shape = _broadcast(L.shape[:-2], rest.shape[:-2], root.shape[:-1])
    if math.prod(shape) < _LARGE_MIN:  # the eager few-op kernel launches faster than a graph
        P, G = _fk_kernel(L, rest, root, skeleton, False, return_global)
        return (P, G) if return_global else P
    rest_bones = _rest_bones(rest, skeleton.level_index(L.device))
    batch = shape or (1,)
    kernel = _compiled("fk", _fk_block)
    P, G = _fastkin.run_blocks(
        lambda L, r, root: kernel(L, r, root, skeleton, return_global),
        (L.expand(*batch, *L.shape[-2:]), rest_bones, root.expand(*batch, 3)), (2, 2, 1), batch,
    )
    P, G = _unflat(P, shape), _unflat(G, shape)
    return (P, G) if return_global else P


def compiled_inverse_kinematics(pose, rest_pose, skeleton, return_global=False):
    """:func:`inverse_kinematics` with its block kernel compiled (see
    :func:`compiled_forward_kinematics`)."""
    pose, rest = _ik_args(pose, rest_pose, skeleton)
    shape = _broadcast(pose.shape[:-2], rest.shape[:-2])
    if math.prod(shape) < _LARGE_MIN:  # the eager few-op kernel launches faster than a graph
        L, G = _ik_kernel(pose, rest, skeleton, False, need_global=return_global)
        return (L, G) if return_global else L
    tree = skeleton.level_index(pose.device)
    units, half = _ik_rest(rest, _rest_bones(rest, tree), tree)
    batch = shape or (1,)
    kernel = _compiled("ik", _ik_block)
    L, G = _fastkin.run_blocks(
        lambda P, u, h: kernel(P, u, h, skeleton, True, return_global),
        (pose.expand(*batch, *pose.shape[-2:]), units, half), (2, 2, 2), batch,
    )
    L, G = _unflat(L, shape), _unflat(G, shape)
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
