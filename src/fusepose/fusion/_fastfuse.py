"""KineFuse (paper Alg. 1, hard switch) in the batch-last layout of :mod:`fusepose._fastkin`.

One block of frames: canonical IK of the vision pose, the IMU screening and FK on the rest
pose, every step an element-wise pass over ``(m, c)`` slabs of the block's frames, the IMU bones
gathered and written back as whole rows (in the batch-first layout these gathers and the
``index_copy`` cost about as much as IK itself). Same maths as
:func:`fusepose.fusion.kinematic._fuse_kernel` with the paper's options (no twist transfer, no
soft blend, no keep-local), tested to agree with it.
"""

from __future__ import annotations

import torch

from fusepose import _fastkin
from fusepose.rotations import _antiparallel, _tiny

_INDEX: dict[tuple[tuple[int, ...], torch.device], torch.Tensor] = {}


def _index(joints: tuple[int, ...], device: torch.device) -> torch.Tensor:
    key = (joints, device)
    if key not in _INDEX:
        _INDEX[key] = torch.tensor(joints, dtype=torch.long, device=device)
    return _INDEX[key]


def _angle(a, b, tiny: float) -> torch.Tensor:
    """Angle between vectors given as components ``(m, c)``: ``atan2(|a x b|, a.b)``, accurate
    near 0 and pi, zero gradient for a zero cross product, NaN where either is NaN."""
    ax, ay, az = a
    bx, by, bz = b
    cx = torch.addcmul(ay * bz, az, by, value=-1)
    cy = torch.addcmul(az * bx, ax, bz, value=-1)
    cz = torch.addcmul(ax * by, ay, bx, value=-1)
    sq = torch.addcmul(torch.addcmul(cx * cx, cy, cy), cz, cz)
    small = sq <= tiny
    norm = torch.where(small, 0.0, torch.sqrt(torch.where(small, 1.0, sq)))
    return torch.atan2(norm, torch.addcmul(torch.addcmul(ax * bx, ay, by), az, bz))


def fuse_block(pose_vis, q_imu, rest_bones, units, half, skeleton, joints, threshold: float):
    """KineFuse of one block of ``c`` frames.

    Args:
        pose_vis: ``(c, J, 3)`` vision pose.
        q_imu: ``(c, K, 4)`` unit IMU rotations relative to rest, NaN where missing.
        rest_bones, units, half: ``(J, 3)`` / ``(J, 3)`` / ``(J, 4)`` (or with a ``c`` dim in
            front): rest bones, their unit vectors and antiparallel half turns.
        skeleton, joints: the tree and the K IMU joints.
        threshold: screening angle in radians.

    Returns:
        batch-first views ``pose (c, J, 3), L (c, J, 4), G (c, J, 4), angles (c, K),
        weights (c, K)``.
    """
    device, dtype = pose_vis.device, pose_vis.dtype
    tree = skeleton.level_index(device)
    index = _index(joints, device)
    tiny = _tiny(pose_vis)
    P = _fastkin.to_block(pose_vis)  # (J, 3, c)
    r = _fastkin.to_block(rest_bones, 2)
    units, half = _fastkin.to_block(units, 2), _fastkin.to_block(half, 2)
    bones = P - P.index_select(0, tree.parents)
    G_vis = _fastkin.rotations_of_bones(bones, units, half, tiny, _antiparallel(pose_vis))
    Q = _fastkin.to_block(q_imu)  # (K, 4, c)
    b_imu = _fastkin.rotate(Q.unbind(1), r.index_select(0, index).unbind(1))
    b_vis = bones.index_select(0, index)
    angles = _angle(b_imu, b_vis.unbind(1), tiny)  # (K, c)
    weights = (angles > threshold).to(dtype)  # NaN angle: 0
    # A unit reading is NaN in all components or none (missing readings are NaN, normalised).
    imu_ok = Q[:, 3] == Q[:, 3]
    # With the reading present, a NaN angle means a missing vision bone: take the IMU.
    weights = torch.where(imu_ok & (angles != angles), 1.0, weights)
    G_vis_k = G_vis.index_select(0, index)
    q = torch.where(imu_ok[:, None], Q, G_vis_k)  # a missing reading falls back to vision
    vis_ok = G_vis_k[:, 3:] == G_vis_k[:, 3:]  # G is NaN in all components or none
    base = torch.where(vis_ok, G_vis_k, q)
    G = G_vis.index_copy(0, index, torch.where(weights[:, None] > 0.5, q, base))
    L = _fastkin.local_rotations(G, tree)
    order = tree.order
    pose = _fastkin.positions(  # G is unit: IK's rotations and normalised readings
        G.index_select(0, order), r.index_select(0, order), P[tree.root], tree
    ).index_select(0, tree.inverse_order)
    return tuple(_fastkin.from_block(x) for x in (pose, L, G, angles, weights))
