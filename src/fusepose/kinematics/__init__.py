"""Differentiable forward kinematics and canonical inverse kinematics (paper III-A, Alg. 1).

Model (``docs/conventions.md``): joint ``j`` owns the bone ``pa(j) -> j`` with rest vector ``r_j``
(from the rest pose). ``G_j`` is the rotation of bone ``j`` relative to rest (world frame),
``L_j = G_pa(j)^-1 G_j`` its local rotation.

- FK: ``G_j = G_pa(j) L_j``, ``p_root = T_1``, ``p_j = p_pa(j) + G_j r_j``. The root's own entry of
  ``local_rotations`` is applied as ``G_root`` (identity from IK, so FK(IK(P)) needs nothing more).
- Canonical IK: ``G_j`` is the minimal rotation taking ``r_j`` onto the observed bone
  ``b_j = p_j - p_pa(j)``; ``G_root`` is the identity. Every bone is solved at once (the minimal
  rotation of a bone does not depend on its parent), and ``L_j = G_pa(j)^-1 G_j`` is one gather.

The plain per-joint loops that compute the same are in :mod:`fusepose.kinematics.reference`. The
kernels run the same maths in one of two tensor layouts, picked by the number of frames
(:data:`fusepose._tuning.LARGE_MIN`) and tested to agree with each other and with the reference;
neither loops over frames or joints:

- batch-first ``(..., J, C)`` (:mod:`._batch_first`): the tree's path products and sums by pointer
  jumping, rotations as quadratic forms of the quaternions; a few dozen ops whatever the batch,
  the cheapest for small, dispatch-bound calls;
- batch-last ``(J, C, c)`` (:mod:`._batch_last`): blocks of frames swept one depth level at a time
  with fused multiply-adds over contiguous frame rows; memory-bound, for large batches.

:func:`compiled_forward_kinematics` / :func:`compiled_inverse_kinematics` (and the layers'
``compile=True``) run the argument checks eagerly and the batch-last block kernel under
``torch.compile(dynamic=True)`` (no graph breaks; one graph per skeleton).

The internal kernel API used by :mod:`fusepose.fusion` and :mod:`fusepose.models` (inputs already
checked, dtypes matching): :func:`rest_bones`, :func:`rest_directions`, :func:`fk`,
:func:`canonical_ik`, :func:`local_from_global`, :func:`positions_from_global`, the layouts
(:class:`Layout`, :func:`batch_first_layout`, :data:`BATCH_LAST`), :func:`large_batch`,
:func:`batch_shape`, :func:`working_dtype` and the block drivers (:func:`run_blocks`,
:func:`to_batch_last`, :func:`to_batch_first`, :func:`run_chunked`, :func:`compiled_kernel`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import nn
from torch.utils.weak import WeakIdKeyDictionary

import fusepose._tuning as tuning
import fusepose.kinematics._batch_first as _batch_first
import fusepose.kinematics._batch_last as _batch_last
from fusepose._checks import check_floating, check_last_dims
from fusepose.rotations import any_perpendicular, quat_conj_mul, safe_normalize
from fusepose.skeleton import LevelIndex, Skeleton

__all__ = [
    "FKLayer",
    "IKLayer",
    "compiled_forward_kinematics",
    "compiled_inverse_kinematics",
    "forward_kinematics",
    "inverse_kinematics",
]

run_blocks = _batch_last.run_blocks
to_batch_last = _batch_last.to_block
to_batch_first = _batch_last.from_block

# -- quantities of a rest pose --------------------------------------------------------------------

# rest pose -> (its version counter, the tree, {name: derived tensor}); weak keys: an entry goes
# with its rest pose.
_REST_MEMO: WeakIdKeyDictionary = WeakIdKeyDictionary()


def _memo(rest_pose: torch.Tensor, tree: LevelIndex, name: str, make: Callable[[], object]):
    """``make()``, a value derived from a shared ``(J, 3)`` rest pose alone, kept while that
    tensor lives (a layer's buffer, a subject's rest pose): a one-frame call is dispatch-bound
    and would otherwise redo these ops every time. An in-place change of the rest pose (its
    version counter) recomputes. Not kept for per-frame rest poses, rest poses that need
    gradients or are inference tensors, or while compiling. Entries are made outside inference
    mode, so one made there can still serve autograd later."""
    if (
        rest_pose.ndim != 2
        or rest_pose.requires_grad
        or rest_pose.is_inference()
        or torch.compiler.is_compiling()
    ):
        return make()
    entry = _REST_MEMO.get(rest_pose)
    if entry is None or entry[0] != rest_pose._version or entry[1] is not tree:
        entry = _REST_MEMO[rest_pose] = (rest_pose._version, tree, {})
    if name not in entry[2]:
        with torch.inference_mode(False):
            entry[2][name] = make()
    return entry[2][name]


def rest_bones(rest_pose: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """Rest bones ``r_j = rest_j - rest_pa(j)`` ``(..., J, 3)`` (the root's zero)."""
    tree = skeleton.level_index(rest_pose.device)
    return _memo(
        rest_pose, tree, "bones", lambda: rest_pose - rest_pose.index_select(-2, tree.parents)
    )


def rest_directions(rest_pose: torch.Tensor, skeleton: Skeleton):
    """Canonical IK's inputs from the rest pose: unit rest bones ``(..., J, 3)`` (zero where
    degenerate, as at the root) and the half turns ``(..., J, 4)`` taken for an antiparallel bone
    (about a stable axis perpendicular to the rest bone)."""
    tree = skeleton.level_index(rest_pose.device)

    def make():
        units = safe_normalize(rest_bones(rest_pose, skeleton))
        zero = torch.zeros_like(units[..., :1])
        return units, torch.cat([any_perpendicular(units), zero], dim=-1)

    return _memo(rest_pose, tree, "directions", make)


# -- layouts --------------------------------------------------------------------------------------


def local_from_global(G: torch.Tensor, skeleton: Skeleton, dim: int = -2) -> torch.Tensor:
    """``L_j = G_pa(j)^-1 G_j`` for unit ``G``: the one computation of local rotations.

    ``(..., J, 4) -> (..., J, 4)``; ``dim`` is the joint dim (``0`` for the batch-last
    ``(J, 4, c)`` blocks), the components follow it. The root has no parent: its entry is
    ``G_root^-1 G_root``, the identity, as IK's ``G_root`` is (FK applies the root's entry as
    ``G_root``: set it to ``G_root`` where that is not the identity).
    """
    parents = skeleton.level_index(G.device).parents  # the root's "parent" is itself
    return quat_conj_mul(G.index_select(dim, parents), G, dim=dim + 1)


class Layout(NamedTuple):
    """Where a kernel's tensors hold their joints, and canonical IK's and FK's steps on them.

    ``joint_dim`` is the joint dim (the component dim follows it): ``-2`` batch-first
    ``(..., J, C)``, ``0`` batch-last ``(J, C, c)``. ``rotations_of_bones(bones, rest_units,
    half_turns)`` is canonical IK's unit ``G`` from observed bone vectors and
    :func:`rest_directions`; ``positions(G, rest_bones, root, skeleton, valid=None)`` FK's
    positions from unit global rotations, NaN from each joint where the bool mask ``valid``
    (``(..., J)``, ``(J, c)`` batch-last) is False and below it (gradients stay finite: no NaN
    enters the arithmetic). A kernel written against a layout (KineFuse) runs on every layout.
    """

    joint_dim: int
    rotations_of_bones: Callable
    positions: Callable


def _positions_first(G, rest_bones, root, skeleton, valid=None):
    return _batch_first.positions(G, rest_bones, root, skeleton.level_index(G.device), valid)


def _positions_last(G, rest_bones, root, skeleton, valid=None):
    return _batch_last.positions(G, rest_bones, root, skeleton.level_index(G.device), valid)


def _bones_in_blocks(bones, units, half):
    """Batch-first tensors, the batch-last kernel in blocks of frames."""
    batch = batch_shape(bones.shape[:-2], units.shape[:-2])

    def block(b, u, h):
        G = _batch_last.rotations_of_bones(
            to_batch_last(b, 2), to_batch_last(u, 2), to_batch_last(h, 2)
        )
        return (to_batch_first(G),)

    (G,) = run_blocks(
        block, (bones.expand(*batch, *bones.shape[-2:]), units, half), (2, 2, 2), batch or (1,)
    )
    return G.view(*batch, *G.shape[-2:])


def _positions_in_blocks(G, rest_bones, root, skeleton, valid=None):
    shape = batch_shape(G.shape[:-2], rest_bones.shape[:-2], root.shape[:-1])
    batch = shape or (1,)

    def block(G, r, root, valid=None):
        valid = None if valid is None else to_batch_last(valid, 1)
        P = _positions_last(
            to_batch_last(G, 2), to_batch_last(r, 2), to_batch_last(root, 1), skeleton, valid
        )
        return (to_batch_first(P),)

    tensors = (G.expand(*batch, *G.shape[-2:]), rest_bones, root.expand(*batch, 3))
    if valid is None:
        (P,) = run_blocks(block, tensors, (2, 2, 1), batch)
    else:
        tensors += (valid.expand(*batch, valid.shape[-1]),)
        (P,) = run_blocks(block, tensors, (2, 2, 1, 1), batch)
    return P.view(*shape, *P.shape[-2:])


_BATCH_FIRST = Layout(-2, _batch_first.rotations_of_bones, _positions_first)
_BATCH_FIRST_IN_BLOCKS = Layout(-2, _bones_in_blocks, _positions_in_blocks)
#: The batch-last layout of a block of frames ``(J, C, c)`` (see :func:`run_blocks`).
BATCH_LAST = Layout(0, _batch_last.rotations_of_bones, _positions_last)


def batch_first_layout(large: bool) -> Layout:
    """The batch-first layout ``(..., J, C)``: the few-op kernels, or (``large``) the batch-last
    kernels run in blocks of frames and transposed back."""
    return _BATCH_FIRST_IN_BLOCKS if large else _BATCH_FIRST


def working_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype FK, IK and the fusions compute in for inputs of ``dtype``: float32 for float16
    and bfloat16 (squared millimetres overflow float16; their results are cast back), else
    ``dtype`` itself."""
    return torch.float32 if dtype in (torch.float16, torch.bfloat16) else dtype


def batch_shape(*batch_shapes) -> torch.Size:
    """The broadcast of batch shapes (``torch.broadcast_shapes``); equal or empty ones, the
    common case, without its cost (about a tenth of a one-frame call)."""
    given = {tuple(s) for s in batch_shapes if len(s)}
    if len(given) <= 1:
        return torch.Size(given.pop() if given else ())
    return torch.broadcast_shapes(*batch_shapes)


def large_batch(*batch_shapes) -> bool:
    """Whether a call with inputs of these batch shapes takes the batch-last kernels: its frames
    (the largest input's batch) reach :data:`fusepose._tuning.LARGE_MIN`."""
    return max(math.prod(s) for s in batch_shapes) >= tuning.LARGE_MIN


# -- FK and IK on checked inputs ------------------------------------------------------------------


def _fk_block(L, rest_bones, root, skeleton, need_global):
    """FK of one block of frames ``(c, J, 4)`` (rest bones ``(J, 3)`` or ``(c, J, 3)``)."""
    tree = skeleton.level_index(L.device)
    P, G = _batch_last.fk(
        to_batch_last(L, 2), to_batch_last(rest_bones, 2), to_batch_last(root, 1), tree, need_global
    )
    return to_batch_first(P), to_batch_first(G)


def _ik_block(pose, units, half, skeleton, local, need_global):
    """Canonical IK of one block ``(c, J, 3)`` (unit rest bones and half turns from
    :func:`rest_directions`) -> batch-first ``L`` (None unless ``local``) and ``G``."""
    tree = skeleton.level_index(pose.device)
    P = to_batch_last(pose, 2)
    G = _batch_last.rotations_of_bones(
        P - P.index_select(0, tree.parents), to_batch_last(units, 2), to_batch_last(half, 2)
    )
    L = local_from_global(G, skeleton, dim=0) if local else None
    return to_batch_first(L), (to_batch_first(G) if need_global else None)


def _unflat(x, shape):
    return None if x is None else x.view(*shape, *x.shape[x.ndim - 2 :])


def fk(L, rest_pose, root, skeleton: Skeleton, large: bool, need_global: bool = True):
    """FK on checked inputs (:func:`forward_kinematics` without the checks); ``large`` picks the
    batch-last kernel. ``L`` need not be unit (FK keeps rest lengths even if ``|q| != 1``).
    Returns ``(P, G)``; ``G`` is None unless ``need_global``."""
    tree = skeleton.level_index(L.device)
    bones = rest_bones(rest_pose, skeleton)
    if not large:
        if not need_global:
            return _batch_first.fk_positions(L, bones, root, tree), None
        G = _batch_first.global_rotations(_batch_first.unit(L), tree)
        P = _batch_first.positions(G, bones, root, tree)
        return P, G.expand(*P.shape[:-2], *G.shape[-2:])
    shape = batch_shape(L.shape[:-2], bones.shape[:-2], root.shape[:-1])
    batch = shape or (1,)
    P, G = run_blocks(
        lambda L, r, root: _fk_block(L, r, root, skeleton, need_global),
        (L.expand(*batch, *L.shape[-2:]), bones, root.expand(*batch, 3)),
        (2, 2, 1),
        batch,
    )
    return _unflat(P, shape), _unflat(G, shape)


def positions_from_global(
    G, rest_bones, root, skeleton: Skeleton, large: bool, valid=None
) -> torch.Tensor:
    """FK's positions from unit global rotations ``G`` ``(..., J, 4)``, rest bones
    ``(..., J, 3)`` (:func:`rest_bones`) and the root position ``(..., 3)`` -> ``(..., J, 3)``;
    NaN from each joint where the optional bool mask ``valid`` ``(..., J)`` is False down."""
    return batch_first_layout(large).positions(G, rest_bones, root, skeleton, valid)


def canonical_ik(
    pose, rest_pose, skeleton: Skeleton, large: bool, local: bool = True, need_global: bool = True
):
    """Canonical IK on checked inputs (:func:`inverse_kinematics` without the checks) ->
    ``(L, G)``; ``L`` is None unless ``local``, ``G`` unless ``need_global``."""
    tree = skeleton.level_index(pose.device)
    units, half = rest_directions(rest_pose, skeleton)
    if not large:
        G = _batch_first.rotations_of_bones(pose - pose.index_select(-2, tree.parents), units, half)
        return (local_from_global(G, skeleton) if local else None), (G if need_global else None)
    shape = batch_shape(pose.shape[:-2], units.shape[:-2])
    batch = shape or (1,)
    L, G = run_blocks(
        lambda P, u, h: _ik_block(P, u, h, skeleton, local, need_global),
        (pose.expand(*batch, *pose.shape[-2:]), units, half),
        (2, 2, 2),
        batch,
    )
    return _unflat(L, shape), _unflat(G, shape)


# -- public FK and IK -----------------------------------------------------------------------------


def _check_pose(x: torch.Tensor, name: str, skeleton: Skeleton, last: int) -> None:
    check_last_dims(x, name, (skeleton.num_joints, last))
    check_floating(x, name)


def _fk_args(local_rotations, rest_pose, skeleton, root_position):
    """Checks (no tensor ops: they belong in the kernel, compiled or not); returns
    (L, rest pose in ``L``'s dtype, root position)."""
    _check_pose(local_rotations, "local_rotations", skeleton, 4)
    _check_pose(rest_pose, "rest_pose", skeleton, 3)
    dtype = working_dtype(local_rotations.dtype)
    local_rotations, rest_pose = _to(local_rotations, dtype), _to(rest_pose, dtype)
    if root_position is None:
        root_position = rest_pose[..., skeleton.root, :]
    else:
        check_last_dims(root_position, "root_position", (3,))
        root_position = _to(root_position, dtype)
    return local_rotations, rest_pose, root_position


def _ik_args(pose, rest_pose, skeleton):
    _check_pose(pose, "pose", skeleton, 3)
    _check_pose(rest_pose, "rest_pose", skeleton, 3)
    dtype = working_dtype(pose.dtype)
    return _to(pose, dtype), _to(rest_pose, dtype)


def _to(x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    return x if x.dtype == dtype else x.to(dtype)  # no dispatch when it is one already


def _cast(outputs, dtype):
    """``outputs`` (tensors or None) in ``dtype``: half inputs get half results."""
    return tuple(None if x is None else _to(x, dtype) for x in outputs)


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
        rest pose's, always. float16 / bfloat16 inputs are computed in float32.
    """
    L, rest, root = _fk_args(local_rotations, rest_pose, skeleton, root_position)
    large = large_batch(L.shape[:-2], rest.shape[:-2], root.shape[:-1])
    P, G = _cast(fk(L, rest, root, skeleton, large, return_global), local_rotations.dtype)
    return (P, G) if return_global else P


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
        float16 / bfloat16 inputs are computed in float32.
    """
    dtype = pose.dtype
    pose, rest = _ik_args(pose, rest_pose, skeleton)
    large = large_batch(pose.shape[:-2], rest.shape[:-2])
    L, G = _cast(canonical_ik(pose, rest, skeleton, large, need_global=return_global), dtype)
    return (L, G) if return_global else L


# -- compiled variants ----------------------------------------------------------------------------

_COMPILED: dict[str, Callable] = {}


def compiled_kernel(name: str, fn: Callable) -> Callable:
    """``torch.compile(dynamic=True)`` of a block kernel returning a tuple of tensors (or None),
    built on first use and kept under ``name`` (dynamo then caches one graph per skeleton and
    option set). The compiled kernel returns contiguous tensors: a transposition back from the
    batch-last layout is then fused into the kernel's stores."""
    if name not in _COMPILED:

        def contiguous(*args):
            return tuple(None if x is None else x.contiguous() for x in fn(*args))

        _COMPILED[name] = torch.compile(contiguous, dynamic=True)
    return _COMPILED[name]


def run_chunked(call, tensors, tails, batch):
    """``call(*tensors)`` over blocks of :data:`fusepose._tuning.BLOCK` frames of the flattened
    ``batch`` (a tensor without batch dims goes whole to every block), outputs concatenated back
    into ``batch + (...)``. One call when the batch fits one block."""
    if math.prod(batch) <= tuning.BLOCK:
        return call(*tensors)
    return run_blocks(call, tensors, tails, batch)


def compiled_forward_kinematics(
    local_rotations, rest_pose, skeleton, root_position=None, return_global=False
):
    """:func:`forward_kinematics` with its batch-last block kernel compiled by ``torch.compile``
    (same arguments, same results). Argument checks run eagerly, so the compiled graph has no
    breaks. The first large call per skeleton compiles (seconds); use it for repeated calls.
    Calls under :data:`fusepose._tuning.LARGE_MIN` frames run the eager batch-first kernel,
    which starts faster than any graph."""
    L, rest, root = _fk_args(local_rotations, rest_pose, skeleton, root_position)
    if not large_batch(L.shape[:-2], rest.shape[:-2], root.shape[:-1]):
        P, G = _cast(fk(L, rest, root, skeleton, False, return_global), local_rotations.dtype)
        return (P, G) if return_global else P
    bones = rest_bones(rest, skeleton)
    shape = batch_shape(L.shape[:-2], rest.shape[:-2], root.shape[:-1])
    batch = shape or (1,)
    kernel = compiled_kernel("fk", _fk_block)
    P, G = run_blocks(
        lambda L, r, root: kernel(L, r, root, skeleton, return_global),
        (L.expand(*batch, *L.shape[-2:]), bones, root.expand(*batch, 3)),
        (2, 2, 1),
        batch,
    )
    P, G = _cast((_unflat(P, shape), _unflat(G, shape)), local_rotations.dtype)
    return (P, G) if return_global else P


def compiled_inverse_kinematics(pose, rest_pose, skeleton, return_global=False):
    """:func:`inverse_kinematics` with its block kernel compiled (see
    :func:`compiled_forward_kinematics`)."""
    dtype = pose.dtype
    pose, rest = _ik_args(pose, rest_pose, skeleton)
    if not large_batch(pose.shape[:-2], rest.shape[:-2]):
        L, G = _cast(canonical_ik(pose, rest, skeleton, False, need_global=return_global), dtype)
        return (L, G) if return_global else L
    units, half = rest_directions(rest, skeleton)
    shape = batch_shape(pose.shape[:-2], rest.shape[:-2])
    batch = shape or (1,)
    kernel = compiled_kernel("ik", _ik_block)
    L, G = run_blocks(
        lambda P, u, h: kernel(P, u, h, skeleton, True, return_global),
        (pose.expand(*batch, *pose.shape[-2:]), units, half),
        (2, 2, 2),
        batch,
    )
    L, G = _cast((_unflat(L, shape), _unflat(G, shape)), dtype)
    return (L, G) if return_global else L


# -- layers ---------------------------------------------------------------------------------------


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
        super().__init__(
            skeleton, rest_pose, forward_kinematics, compiled_forward_kinematics, compile
        )

    def forward(
        self,
        local_rotations: torch.Tensor,
        root_position: torch.Tensor | None = None,
        return_global: bool = False,
    ):
        return self._fn(
            local_rotations, self.rest_pose, self.skeleton, root_position, return_global
        )


class IKLayer(_TreeLayer):
    """Parameter-free canonical IK layer holding a skeleton and its rest pose as buffers.

    ``forward(pose (..., J, 3)) -> (..., J, 4)`` local rotations (and ``G`` with
    ``return_global=True``). With ``compile=True`` it runs :func:`compiled_inverse_kinematics`.
    """

    def __init__(self, skeleton: Skeleton, rest_pose: torch.Tensor, compile: bool = False) -> None:
        super().__init__(
            skeleton, rest_pose, inverse_kinematics, compiled_inverse_kinematics, compile
        )

    def forward(self, pose: torch.Tensor, return_global: bool = False):
        return self._fn(pose, self.rest_pose, self.skeleton, return_global)
