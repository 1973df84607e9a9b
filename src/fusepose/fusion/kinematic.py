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

import math
from collections.abc import Sequence

import torch
from torch import nn

from fusepose import _fastkin
from fusepose.fusion import _fastfuse
from fusepose.fusion.result import FusionResult, prepare_inputs, screening_weights
from fusepose.kinematics import (
    _LARGE_MIN,
    _broadcast,
    _compiled,
    _ik_kernel,
    _ik_rest,
    _positions_kernel,
    _rest_bones,
    run_chunked,
)
from fusepose.rotations import (
    quat_apply,
    quat_conj,
    quat_mul,
    quat_slerp,
    swing_twist,
    vector_angle,
)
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


def _sweep_keep_local(
    G: torch.Tensor, L_vis: torch.Tensor, keep: torch.Tensor, skeleton: Skeleton
) -> torch.Tensor:
    """Level by level: ``G_j = G_pa(j) (x) L_j^vis`` where ``keep`` else the fused ``G_j``."""
    tree = skeleton.level_index(G.device)
    keep = keep.expand(G.shape[:-1]).index_select(-1, tree.order)
    Gs, Ls = G.index_select(-2, tree.order), L_vis.expand_as(G).index_select(-2, tree.order)
    levels = [Gs[..., :1, :]]
    for start, stop, parent in tree.slices:
        carried = quat_mul(levels[-1].index_select(-2, parent), Ls[..., start:stop, :])
        levels.append(torch.where(keep[..., start:stop, None], carried, Gs[..., start:stop, :]))
    return torch.cat(levels, dim=-2).index_select(-2, tree.inverse_order)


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
        threshold: screening angle in radians (paper: 0.25); 0 always takes the IMU, pi never.
        imu_valid: optional ``(..., K)`` mask of readings present (NaN readings are missing too).
        soft: None (hard switch) or the width in radians of a soft blend.
        imu_twist: take the IMU's twist also for bones under the threshold.
        keep_local: joints (names/indices, or a bool mask ``(..., J)``) whose bones keep their
            vision local rotation under the fused parent.

    Returns:
        :class:`FusionResult` with the fused pose, fused local and global rotations and the
        per-bone screening diagnostics. Bone lengths are the rest pose's in every frame.
    """
    return _kine_fuse(
        pose_vis, imu_rotations, imu_joints, rest_pose, skeleton, threshold, imu_valid, soft,
        imu_twist, keep_local, compiled=False,
    )


def compiled_kine_fuse(
    pose_vis, imu_rotations, imu_joints, rest_pose, skeleton, threshold=0.25, imu_valid=None,
    soft=None, imu_twist=False, keep_local=None,
) -> FusionResult:
    """:func:`kine_fuse` with IK, screening and FK compiled into one ``torch.compile`` graph
    (same arguments and results; the checks and the non-unit warning run eagerly, outside it).
    The first call per skeleton and option set compiles (tens of seconds on 2 cores)."""
    return _kine_fuse(
        pose_vis, imu_rotations, imu_joints, rest_pose, skeleton, threshold, imu_valid, soft,
        imu_twist, keep_local, compiled=True,
    )


def _kine_fuse(
    pose_vis, imu_rotations, imu_joints, rest_pose, skeleton, threshold, imu_valid, soft,
    imu_twist, keep_local, compiled: bool,
) -> FusionResult:
    q_imu, joints, rest_pose = prepare_inputs(
        pose_vis, imu_rotations, imu_joints, rest_pose, skeleton, imu_valid
    )
    keep = _keep_local_mask(keep_local, skeleton, pose_vis)
    shape = _broadcast(pose_vis.shape[:-2], q_imu.shape[:-2], rest_pose.shape[:-2])
    large, threshold = math.prod(shape) >= _LARGE_MIN, float(threshold)
    if soft is None and not imu_twist and keep is None and (large or compiled):
        # The paper's KineFuse in the batch-last layout, in blocks of frames.
        tree = skeleton.level_index(pose_vis.device)
        rest_bones = _rest_bones(rest_pose, tree)
        units, half = _ik_rest(rest_pose, rest_bones, tree)
        block = _compiled("kinefuse-block", _fastfuse.fuse_block) if compiled else _fastfuse.fuse_block
        batch = shape or (1,)
        outs = _fastkin.run_blocks(
            lambda P, Q, r, u, h: block(P, Q, r, u, h, skeleton, joints, threshold),
            (pose_vis.expand(*batch, *pose_vis.shape[-2:]), q_imu.expand(*batch, *q_imu.shape[-2:]),
             rest_bones, units, half),
            (2, 2, 2, 2, 2), batch,
        )
        pose, L, G, angles, weights = (x.view(*shape, *x.shape[len(batch):]) for x in outs)
    else:
        kernel = _compiled("kinefuse-kernel", _fuse_kernel) if compiled else _fuse_kernel

        def call(pose_vis, q_imu, rest_pose):
            return kernel(
                pose_vis, q_imu, rest_pose, skeleton, joints, threshold, soft, imu_twist, keep, large
            )

        if compiled and (keep is None or keep.ndim == 1):
            pose, L, G, angles, weights = run_chunked(
                call, (pose_vis, q_imu, rest_pose), (2, 2, 2), shape
            )
        else:
            pose, L, G, angles, weights = call(pose_vis, q_imu, rest_pose)
    return FusionResult(
        pose=pose, replaced=weights > 0.5, angles=angles, weights=weights, imu_joints=joints,
        local_rotations=L, global_rotations=G,
    )


def _fuse_kernel(pose_vis, q_imu, rest_pose, skeleton, joints, threshold, soft, imu_twist, keep,
                 large):
    """Alg. 1 on checked inputs: IK, screening, FK -> (pose, L, G, angles, weights)."""
    tree = skeleton.level_index(pose_vis.device)
    index = _fastfuse._index(joints, pose_vis.device)
    parents_k = _fastfuse._index(tuple(skeleton.parents[j] for j in joints), pose_vis.device)
    rest_bones = _rest_bones(rest_pose, tree)
    L_vis, G_vis = _ik_kernel(pose_vis, rest_pose, skeleton, large, local=keep is not None)
    batch = _broadcast(G_vis.shape[:-2], q_imu.shape[:-2])
    G_vis = G_vis.expand(*batch, *G_vis.shape[-2:])
    q_imu = q_imu.expand(*batch, *q_imu.shape[-2:])
    rest_k = rest_bones.index_select(-2, index).expand(*batch, len(joints), 3)
    G_vis_k = G_vis.index_select(-2, index)
    b_vis = pose_vis.index_select(-2, index) - pose_vis.index_select(-2, parents_k)
    angles = vector_angle(quat_apply(q_imu, rest_k), b_vis.expand_as(rest_k))
    weights = screening_weights(angles, threshold, soft)
    imu_ok = q_imu[..., 3] == q_imu[..., 3]  # normalised readings: NaN in all components or none
    # With the reading present, a NaN angle means a missing vision bone: take the IMU.
    weights = torch.where(imu_ok & (angles != angles), 1.0, weights)
    q_imu = torch.where(imu_ok[..., None], q_imu, G_vis_k)  # a missing reading falls back to vision
    base = G_vis_k
    if imu_twist:
        _, twist = swing_twist(q_imu, rest_k)
        base = torch.where(imu_ok[..., None], quat_mul(G_vis_k, twist), G_vis_k)
    base = torch.where(base[..., 3:] == base[..., 3:], base, q_imu)  # NaN in all comps or none
    if soft is None:
        G_k = torch.where(weights[..., None] > 0.5, q_imu, base)
    else:
        G_k = quat_slerp(base, q_imu, weights)
    G = G_vis.index_copy(-2, index, G_k)
    if keep is not None:
        G = _sweep_keep_local(G, L_vis, keep, skeleton)
    L = quat_mul(quat_conj(G.index_select(-2, tree.parents)), G)  # G_root = I: L_root = I
    # FK of L on the rest pose: its global rotations are G again, so only the positions remain.
    pose = _positions_kernel(G, rest_bones, pose_vis[..., tree.root, :], skeleton, large)
    return pose, L, G, angles, weights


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
        self.imu_joints = imu_joints if isinstance(imu_joints, str) else skeleton.indices(imu_joints)
        self.threshold, self.soft, self.imu_twist = threshold, soft, imu_twist
        self.keep_local = None if keep_local is None else skeleton.indices(keep_local)
        self.register_buffer("rest_pose", rest_pose.detach().clone())

    def forward(self, pose_vis, imu_rotations, imu_valid=None) -> FusionResult:
        return self._fuse(
            pose_vis, imu_rotations, self.imu_joints, self.rest_pose, self.skeleton,
            self.threshold, imu_valid, self.soft, self.imu_twist, self.keep_local,
        )
