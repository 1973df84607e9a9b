"""The rest-length skeleton fitted to triangulated joints by least squares.

Canonical IK (the paper's) points each bone along its observed direction, one bone after the
other from the root: with constant bone lengths, a bone observed too long or too short moves
every joint below it, and the errors add up along the chain (ankles, wrists).
:func:`fit_skeleton` instead chooses the root position and every bone direction to minimise
the summed squared distance of all seen joints to their observations,
``sum_j |FK_j(root, d) - o_j|^2`` with the rest pose's bone lengths. It runs block coordinate
descent: for one bone ``k`` with the others fixed the optimum is closed form,
``d_k = normalise(sum over the seen joints j below k (o_j - a_j))`` where ``a_j`` is joint
``j``'s position without bone ``k``; the root moves by the mean residual. Each step lowers the
sum; all frames are solved at once.

A bone canonical IK cannot determine (a lost joint) stays undetermined (NaN), as do the joints
below it: the fit moves nothing into a gap (:mod:`fusepose.capture.gaps` fills those).
"""

from __future__ import annotations

import torch

from fusepose.capture.filtering import to_kinematic
from fusepose.rotations import quat_apply
from fusepose.skeleton import Skeleton


def ancestors(skeleton: Skeleton) -> torch.Tensor:
    """``(J, J)`` float: ``[j, k] = 1`` where bone ``k`` is on the path from the root to ``j``
    (``k = j`` included, the root's own entry 0): positions are ``root + A @ bones``."""
    J = skeleton.num_joints
    A = torch.zeros(J, J, dtype=torch.float64)
    for j in range(J):
        k = j
        while k >= 0 and k != skeleton.root:
            A[j, k] = 1.0
            k = skeleton.parents[k]
    return A


def fit_skeleton(
    poses: torch.Tensor, rest_pose: torch.Tensor, skeleton: Skeleton, iterations: int = 10
) -> torch.Tensor:
    """Least-squares fit of the rest-length skeleton to ``poses (T, J, 3)`` mm (module doc).

    Returns ``(T, J, 3)`` poses with the rest pose's bone lengths; NaN where canonical IK leaves
    a bone undetermined (and below it) or the root is missing.
    """
    rest = rest_pose.to(poses)
    root, G = to_kinematic(poses, rest, skeleton)
    bones = rest - rest[[max(p, 0) for p in skeleton.parents]]
    bones[skeleton.root] = 0.0
    lengths = bones.norm(dim=-1)  # (J,)
    d = quat_apply(G, bones / lengths.clamp_min(1e-12)[:, None])  # (T, J, 3) unit directions
    d[:, skeleton.root] = 0.0
    A = ancestors(skeleton).to(poses)
    seen = torch.isfinite(poses).all(-1)  # (T, J)
    obs = torch.where(seen[..., None], poses, 0.0)
    order = skeleton.level_index(poses.device).order.tolist()
    movable = [k for k in order if k != skeleton.root and float(lengths[k]) > 0]
    below = {k: A[:, k] > 0 for k in movable}  # joints under bone k (k included)

    undetermined = ~torch.isfinite(d).all(-1)  # (T, J): bones canonical IK could not set
    lost = (undetermined.to(poses.dtype) @ A.T) > 0  # joints below such a bone

    def positions() -> torch.Tensor:
        dz = torch.where(undetermined[..., None], 0.0, d)
        p = root[:, None, :] + torch.einsum("jk,tkc->tjc", A, dz * lengths[None, :, None])
        return torch.where(lost[..., None], torch.nan, p)

    for _ in range(iterations):
        for k in movable:
            p = positions()
            use = seen & below[k][None, :] & torch.isfinite(p).all(-1)  # (T, J)
            a = p - lengths[k] * d[:, k : k + 1, :]
            s = torch.where(use[..., None], obs - a, 0.0).sum(1)  # (T, 3)
            n = s.norm(dim=-1, keepdim=True)
            ok = use.any(-1, keepdim=True) & (n > 1e-12) & torch.isfinite(d[:, k]).all(-1, True)
            d[:, k] = torch.where(ok, s / n.clamp_min(1e-12), d[:, k])
        p = positions()
        use = seen & torch.isfinite(p).all(-1)
        shift = torch.where(use[..., None], obs - p, 0.0).sum(1) / use.sum(-1, True).clamp_min(1)
        root = root + torch.where(use.any(-1, keepdim=True), shift, 0.0)
    return positions()
