"""KineFuse (paper Alg. 1): fuse IMU rotations with vision in kinematic space.

Canonical IK of the vision pose gives every bone's rotation relative to rest ``G_j^vis``. Each IMU
bone whose vision direction is more than ``threshold`` from the IMU's takes the IMU's rotation;
FK on the subject's rest pose then rebuilds the skeleton with constant bone lengths. (Alg. 1 as
printed compares the IMU bone with the rest bone; like Eq. 7 we compare it with the vision bone.)

Options beyond the paper, all off by default:

- ``imu_twist``: bones under the threshold keep the vision direction but take the IMU's twist
  about the bone (canonical IK cannot see twist): ``G = G^vis (x) twist(G^imu)``.
- ``soft``: slerp between vision and IMU rotations by a weight growing with the angle.
- ``keep_local``: joints whose bones have no trustworthy observation of their own (e.g. an
  occluded ankle) keep their *local* vision rotation under the fused parent, so a corrected
  parent (a thigh's twist through a bent knee) carries them along.
- Where a vision bone is missing (NaN) and the IMU reading is present, the IMU is used.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from fusepose.fusion.result import (
    FusionResult,
    all_finite,
    check_threshold,
    joint_index,
    prepare_inputs,
    screening_weights,
)
from fusepose.kinematics import (
    BATCH_LAST,
    Layout,
    batch_first_layout,
    batch_shape,
    compiled_kernel,
    large_batch,
    local_from_global,
    rest_bones,
    rest_directions,
    run_blocks,
    run_chunked,
    to_batch_first,
    to_batch_last,
)
from fusepose.rotations import quat_apply, quat_mul, quat_slerp, swing_twist, vector_angle
from fusepose.skeleton import Skeleton


def _keep_local_mask(
    keep_local: torch.Tensor | Sequence[str | int] | None, skeleton: Skeleton, like: torch.Tensor
) -> torch.Tensor | None:
    if keep_local is None:
        return None
    if isinstance(keep_local, torch.Tensor) and keep_local.dtype == torch.bool:
        if keep_local.shape[-1] != skeleton.num_joints:
            raise ValueError(
                f"keep_local mask must have shape (..., {skeleton.num_joints}), got "
                f"{tuple(keep_local.shape)}"
            )
        return keep_local.to(like.device)
    mask = torch.zeros(skeleton.num_joints, dtype=torch.bool, device=like.device)
    mask[list(skeleton.indices(keep_local))] = True
    return mask


def _sweep_keep_local(G, valid, L_vis, L_vis_ok, keep, skeleton: Skeleton):
    """Level by level: ``G_j = G_pa(j) (x) L_j^vis`` where ``keep`` else the fused ``G_j``
    (batch-first); ``valid`` (if not None) follows: a kept joint is valid where its parent and
    its vision local rotation (``L_vis_ok``) are."""
    tree = skeleton.level_index(G.device)
    keep = keep.expand(G.shape[:-1]).index_select(-1, tree.order)
    Gs, Ls = G.index_select(-2, tree.order), L_vis.expand_as(G).index_select(-2, tree.order)
    if valid is None:
        Vs = Ls_ok = torch.ones_like(keep)
    else:
        Vs = valid.index_select(-1, tree.order)
        Ls_ok = L_vis_ok.expand_as(valid).index_select(-1, tree.order)
    levels, oks = [Gs[..., :1, :]], [Vs[..., :1]]
    for start, stop, parent in tree.slices:
        kept = keep[..., start:stop]
        carried = quat_mul(levels[-1].index_select(-2, parent), Ls[..., start:stop, :])
        levels.append(torch.where(kept[..., None], carried, Gs[..., start:stop, :]))
        carried_ok = oks[-1].index_select(-1, parent) & Ls_ok[..., start:stop]
        oks.append(torch.where(kept, carried_ok, Vs[..., start:stop]))
    inv = tree.inverse_order
    G = torch.cat(levels, dim=-2).index_select(-2, inv)
    return G, (None if valid is None else torch.cat(oks, -1).index_select(-1, inv))


def kine_fuse(
    pose_vis: torch.Tensor,
    imu_rotations: torch.Tensor,
    imu_joints: str | Sequence[str | int],
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    threshold: float = 0.25,
    imu_valid: torch.Tensor | None = None,
    soft: float | None = None,
    imu_twist: bool = False,
    keep_local: torch.Tensor | Sequence[str | int] | None = None,
) -> FusionResult:
    """KineFuse (Alg. 1).

    Args:
        pose_vis: ``(..., J, 3)`` vision pose in mm.
        imu_rotations: ``(..., K, 4)`` IMU bones' rotations relative to rest ``G_j^imu`` (xyzw).
        imu_joints: the K joints owning the IMU bones (set name, names or indices).
        rest_pose: ``(..., J, 3)`` the subject's rest T-pose (known or estimated bone lengths).
        skeleton: the kinematic tree.
        threshold: screening angle in radians (paper: 0.25); 0 always takes the IMU, pi never;
            a negative or NaN one is a ``ValueError``.
        imu_valid: optional ``(..., K)`` mask of readings present (readings with a NaN or
            infinite component are missing too).
        soft: None (hard switch) or the width in radians of a soft blend.
        imu_twist: take the IMU's twist also for bones under the threshold.
        keep_local: joints (names/indices, or a bool mask ``(..., J)``) whose bones keep their
            vision local rotation under the fused parent.

    Returns:
        :class:`FusionResult` with the fused pose, fused local and global rotations and the
        per-bone screening diagnostics. Bone lengths are the rest pose's in every frame.
        float16 / bfloat16 inputs are computed in float32. Missing inputs have exactly zero
        gradients, and send none that are not finite to the others.
    """
    return _kine_fuse(
        pose_vis,
        imu_rotations,
        imu_joints,
        rest_pose,
        skeleton,
        threshold,
        imu_valid,
        soft,
        imu_twist,
        keep_local,
        compiled=False,
    )


def compiled_kine_fuse(
    pose_vis,
    imu_rotations,
    imu_joints,
    rest_pose,
    skeleton,
    threshold=0.25,
    imu_valid=None,
    soft=None,
    imu_twist=False,
    keep_local=None,
) -> FusionResult:
    """:func:`kine_fuse` with IK, screening and FK compiled into one ``torch.compile`` graph
    (same arguments and results; the checks and the non-unit warning run eagerly, outside it).
    The first call per skeleton and option set compiles (slow); use it for repeated calls."""
    return _kine_fuse(
        pose_vis,
        imu_rotations,
        imu_joints,
        rest_pose,
        skeleton,
        threshold,
        imu_valid,
        soft,
        imu_twist,
        keep_local,
        compiled=True,
    )


def _kine_fuse(
    pose_vis,
    imu_rotations,
    imu_joints,
    rest_pose,
    skeleton,
    threshold,
    imu_valid,
    soft,
    imu_twist,
    keep_local,
    compiled: bool,
) -> FusionResult:
    dtype = pose_vis.dtype
    pose_vis, q_imu, joints, rest_pose, threshold = prepare_inputs(
        pose_vis, imu_rotations, imu_joints, rest_pose, skeleton, imu_valid, threshold
    )
    keep = _keep_local_mask(keep_local, skeleton, pose_vis)
    large = large_batch(pose_vis.shape[:-2], q_imu.shape[:-2], rest_pose.shape[:-2])
    bones = rest_bones(rest_pose, skeleton)
    units, half = rest_directions(rest_pose, skeleton)
    tensors, tails = (pose_vis, q_imu, bones, units, half), (2, 2, 2, 2, 2)
    safe = torch.is_grad_enabled() and any(x.requires_grad for x in tensors)
    if soft is None and not imu_twist and keep is None and (large or compiled):
        # The paper's KineFuse on blocks of frames in the batch-last layout.
        block = compiled_kernel("kinefuse", _fuse_block) if compiled else _fuse_block
        shape = batch_shape(pose_vis.shape[:-2], q_imu.shape[:-2], bones.shape[:-2])
        batch = shape or (1,)
        outs = run_blocks(
            lambda *xs: block(*xs, skeleton, joints, threshold, safe),
            tuple(x if x.ndim == 2 else x.expand(*batch, *x.shape[-2:]) for x in tensors),
            tails,
            batch,
        )
        pose, L, G, angles, weights = (x.view(*shape, *x.shape[len(batch) :]) for x in outs)
    else:
        layout = batch_first_layout(large)
        kernel = compiled_kernel("kinefuse-options", fuse_kernel) if compiled else fuse_kernel

        def call(*xs):
            return kernel(*xs, skeleton, joints, threshold, layout, safe, soft, imu_twist, keep)

        if compiled and (keep is None or keep.ndim == 1):
            shape = batch_shape(pose_vis.shape[:-2], q_imu.shape[:-2], bones.shape[:-2])
            pose, L, G, angles, weights = run_chunked(call, tensors, tails, shape)
        else:
            pose, L, G, angles, weights = call(*tensors)
    if dtype != pose.dtype:  # half inputs, computed in float32
        pose, L, G, angles, weights = (x.to(dtype) for x in (pose, L, G, angles, weights))
    return FusionResult(
        pose=pose,
        replaced=weights > 0.5,
        angles=angles,
        weights=weights,
        imu_joints=joints,
        local_rotations=L,
        global_rotations=G,
    )


def _fuse_block(pose_vis, q_imu, rest_bones, units, half, skeleton, joints, threshold, safe):
    """:func:`fuse_kernel` (paper options) of one block of frames, batch-first in and out."""
    blocks = (to_batch_last(x, 2) for x in (pose_vis, q_imu, rest_bones, units, half))
    outs = fuse_kernel(*blocks, skeleton, joints, threshold, BATCH_LAST, safe)
    return tuple(to_batch_first(x) for x in outs)


def fuse_kernel(
    pose_vis: torch.Tensor,
    q_imu: torch.Tensor,
    rest_bones: torch.Tensor,
    units: torch.Tensor,
    half: torch.Tensor,
    skeleton: Skeleton,
    joints: tuple[int, ...],
    threshold: float,
    layout: Layout,
    safe: bool = False,
    soft: float | None = None,
    imu_twist: bool = False,
    keep: torch.Tensor | None = None,
):
    """KineFuse (Alg. 1) on checked inputs: canonical IK, the IMU screening, FK.

    The one KineFuse kernel, for every path (eager or compiled, small or large batches); it runs
    on the tensors of ``layout`` (:class:`fusepose.kinematics.Layout`): batch-first
    ``pose_vis (..., J, 3)``, ``q_imu (..., K, 4)``, or a batch-last block ``(J, 3, c)``,
    ``(K, 4, c)``.

    Args:
        pose_vis: the vision pose.
        q_imu: the K IMU bones' unit rotations relative to rest, NaN (in at least one
            component) where missing, no infinity: as ``prepare_inputs`` normalises them.
        rest_bones, units, half: the rest pose's bones and
            :func:`~fusepose.kinematics.rest_directions`
            (without a frame dim, or with one of size 1, when shared).
        skeleton, joints: the tree and the K IMU joints.
        threshold: screening angle in radians.
        layout: where the joints and components are, and the IK / FK steps on them.
        safe: keep NaN out of the arithmetic, for autograd (below).
        soft, imu_twist, keep: the options of :func:`kine_fuse` (batch-first layouts only).

    Returns:
        ``(pose, L, G, angles, weights)`` in ``layout``: fused pose, local and global rotations,
        the screening angles and the IMU's weights ``(..., K)`` (``(K, c)`` batch-last).

    A vision bone or a reading is missing where any of its components is not finite. Without
    ``safe`` NaN then propagates by itself to the outputs the missing input determines. With it
    (the inputs need gradients) the missing inputs are replaced by finite stand-ins (the rest
    bone; the vision rotation) and those outputs set to NaN at the end, so that no NaN enters the
    arithmetic: in a backward pass ``0 x NaN`` is NaN, here the gradients of missing inputs are
    exactly zero and those of the others finite. The outputs are the same either way.
    """
    dim, comp = layout.joint_dim, layout.joint_dim + 1
    mdim = dim + 1 if dim < 0 else dim  # the joint dim of the masks (no component dim)
    tree = skeleton.level_index(pose_vis.device)
    index = joint_index(joints, pose_vis.device)
    bones = pose_vis - pose_vis.index_select(dim, tree.parents)
    if safe:
        vis_ok = all_finite(bones, comp)  # (..., J) / (J, c)
        bones = torch.where(vis_ok.unsqueeze(comp), bones, rest_bones)
    G_vis = layout.rotations_of_bones(bones, units, half)
    G_vis_k = G_vis.index_select(dim, index)
    q_sum = q_imu.sum(comp)  # normalised readings: NaN in a component where missing, no inf
    imu_ok = q_sum == q_sum  # (..., K) / (K, c)
    q = torch.where(imu_ok.unsqueeze(comp), q_imu, G_vis_k)  # a missing reading: vision
    rest_k, bones_k = rest_bones.index_select(dim, index), bones.index_select(dim, index)
    angles = vector_angle(quat_apply(q, rest_k, comp), bones_k, comp)
    # Without stand-ins a missing vision bone (NaN or inf) makes its angle NaN.
    vis_ok_k = vis_ok.index_select(mdim, index) if safe else angles == angles
    angles = torch.where(imu_ok & vis_ok_k, angles, torch.nan)
    weights = screening_weights(angles, threshold, soft)  # NaN angle: 0
    # With the reading present, a missing vision bone takes the IMU.
    weights = torch.where(imu_ok & ~vis_ok_k, 1.0, weights)
    base = G_vis_k
    if imu_twist:
        _, twist = swing_twist(q, rest_k)
        base = torch.where(imu_ok.unsqueeze(comp), quat_mul(G_vis_k, twist), G_vis_k)
    base = torch.where(vis_ok_k.unsqueeze(comp), base, q)
    if soft is None:
        G_k = torch.where(weights.unsqueeze(comp) > 0.5, q, base)
    else:
        G_k = quat_slerp(base, q, weights)
    if dim == -2:  # the batch of the readings may be larger than the vision pose's
        G_vis = G_vis.expand(*G_k.shape[:-2], *G_vis.shape[-2:])
    G = G_vis.index_copy(dim, index, G_k)
    valid = None  # where G is determined (for safe: without it NaN marks that)
    if safe:
        vis_all = vis_ok.expand(G.shape[:-1]) if dim == -2 else vis_ok
        valid = vis_all.index_copy(mdim, index, vis_ok_k | imu_ok)
    if keep is not None:
        L_vis_ok = vis_ok & vis_ok.index_select(-1, tree.parents) if safe else None
        L_vis = local_from_global(G_vis, skeleton)
        G, valid = _sweep_keep_local(G, valid, L_vis, L_vis_ok, keep, skeleton)
    L = local_from_global(G, skeleton, dim)
    root = pose_vis.select(dim, tree.root)
    if not safe:
        # FK of L on the rest pose: its global rotations are G again, so only the positions remain.
        return layout.positions(G, rest_bones, root, skeleton), L, G, angles, weights
    L = torch.where((valid & valid.index_select(mdim, tree.parents)).unsqueeze(comp), L, torch.nan)
    pose = layout.positions(G, rest_bones, root, skeleton, valid)
    return pose, L, torch.where(valid.unsqueeze(comp), G, torch.nan), angles, weights


class KineFuse(nn.Module):
    """:func:`kine_fuse` as a module holding the skeleton, rest pose, IMU set and options.

    ``forward(pose_vis (..., J, 3), imu_rotations (..., K, 4), imu_valid=None) -> FusionResult``.
    With ``compile=True`` it runs :func:`compiled_kine_fuse` (fastest for repeated calls; the first
    call compiles).
    """

    def __init__(
        self,
        skeleton: Skeleton,
        rest_pose: torch.Tensor,
        imu_joints: str | Sequence[str | int] = "limbs8",
        threshold: float = 0.25,
        soft: float | None = None,
        imu_twist: bool = False,
        keep_local: Sequence[str | int] | None = None,
        compile: bool = False,
    ) -> None:
        super().__init__()
        self._fuse = compiled_kine_fuse if compile else kine_fuse
        self.skeleton = skeleton
        self.imu_joints = (
            imu_joints if isinstance(imu_joints, str) else skeleton.indices(imu_joints)
        )
        self.threshold, self.soft = check_threshold(threshold), soft
        self.imu_twist = imu_twist
        self.keep_local = None if keep_local is None else skeleton.indices(keep_local)
        self.register_buffer("rest_pose", rest_pose.detach().clone())

    def forward(self, pose_vis, imu_rotations, imu_valid=None) -> FusionResult:
        return self._fuse(
            pose_vis,
            imu_rotations,
            self.imu_joints,
            self.rest_pose,
            self.skeleton,
            self.threshold,
            imu_valid,
            self.soft,
            self.imu_twist,
            self.keep_local,
        )
