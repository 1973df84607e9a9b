"""Short gaps of a capture filled in kinematic space, and a lost root recovered.

- :func:`fill_gaps`: a bone rotation (or the root position) missing for at most ``max_gap``
  frames between two frames that have it is interpolated: slerp for rotations, linear for the
  root. Longer gaps and gaps at the ends stay missing. Filling rotations, not positions, keeps
  every bone at its rest length.
- :func:`recover_root`: a frame whose root joint is lost (the mid-hip is the mean of both hips:
  one lost hip loses it) no longer loses every joint through FK. The root is put back from the
  root's children that are seen (hips, belly), each minus its rest bone turned by the pelvis
  orientation, taken from (in this order) a pelvis IMU, both hips seen (the swing between
  their rest and observed offsets) or the children's bone rotations interpolated over a gap of
  at most ``max_gap`` frames.
"""

from __future__ import annotations

import torch

from fusepose.capture.filtering import from_kinematic, to_kinematic
from fusepose.rotations import quat_apply, quat_between, quat_slerp
from fusepose.skeleton import Skeleton


def _short_gaps(ok: torch.Tensor, max_gap: int) -> list[tuple[int, int]]:
    """Interior runs of False in ``ok (T,)`` of at most ``max_gap`` frames, as ``(start, stop)``."""
    if max_gap <= 0:
        return []
    x = ok.to(torch.int8).tolist()
    out, t, T = [], 0, len(x)
    while t < T:
        if x[t]:
            t += 1
            continue
        a = t
        while t < T and not x[t]:
            t += 1
        if a > 0 and t < T and t - a <= max_gap:
            out.append((a, t))
    return out


def fill_gaps(
    root: torch.Tensor, rotations: torch.Tensor, max_gap: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Interpolate short gaps of a kinematic state (module docstring).

    Args:
        root: ``(T, 3)`` root positions, NaN where lost.
        rotations: ``(T, J, 4)`` unit quaternions, NaN where undetermined.
        max_gap: the longest gap (frames) filled; 0 fills nothing.

    Returns:
        The filled ``root`` and ``rotations``, and ``(T,)`` / ``(T, J)`` masks of what was filled.
    """
    if max_gap < 0:
        raise ValueError(f"max_gap must be >= 0 frames, got {max_gap}")
    root, rot = root.clone(), rotations.clone()
    root_filled = torch.zeros(root.shape[0], dtype=torch.bool, device=root.device)
    rot_filled = torch.zeros(rot.shape[:2], dtype=torch.bool, device=rot.device)
    for a, b in _short_gaps(torch.isfinite(root).all(-1), max_gap):
        w = (torch.arange(1, b - a + 1, dtype=root.dtype, device=root.device) / (b - a + 1))[
            :, None
        ]
        root[a:b] = root[a - 1] + w * (root[b] - root[a - 1])
        root_filled[a:b] = True
    for j in range(rot.shape[1]):
        for a, b in _short_gaps(torch.isfinite(rot[:, j]).all(-1), max_gap):
            w = torch.arange(1, b - a + 1, dtype=rot.dtype, device=rot.device) / (b - a + 1)
            rot[a:b, j] = quat_slerp(rot[a - 1, j].expand(b - a, 4), rot[b, j].expand(b - a, 4), w)
            rot_filled[a:b, j] = True
    return root, rot, root_filled, rot_filled


def fill_pose_gaps(
    poses: torch.Tensor, rest_pose: torch.Tensor, skeleton: Skeleton, max_gap: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Poses ``(T, J, 3)`` -> poses with short gaps filled (FK on the rest pose) and ``(T, J)``
    the joints that were missing and are now filled. Joints present keep their positions when the
    poses already have the rest pose's bone lengths (a KineFuse output)."""
    root, G = to_kinematic(poses, rest_pose, skeleton)
    root, G, _, _ = fill_gaps(root, G, max_gap)
    out = from_kinematic(root, G, rest_pose, skeleton)
    filled = ~torch.isfinite(poses).all(-1) & torch.isfinite(out).all(-1)
    return out, filled


def recover_root(
    poses: torch.Tensor,
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    pelvis: torch.Tensor | None = None,
    max_gap: int = 10,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Put a lost root back from its seen children (module docstring).

    Args:
        poses: ``(T, J, 3)`` mm, NaN where lost.
        rest_pose: ``(J, 3)`` the subject's rest pose.
        pelvis: optional ``(T, 4)`` the pelvis rotation relative to rest (a pelvis IMU through
            Eq. 5), NaN where it has no reading.
        max_gap: the longest run of frames (without root) the children's rotations are
            interpolated across.

    Returns:
        ``(T, J, 3)`` poses with the root filled where it could be, and ``(T,)`` the frames whose
        root was recovered.
    """
    r = skeleton.root
    kids = [j for j, p in enumerate(skeleton.parents) if p == r]
    lost = ~torch.isfinite(poses[:, r]).all(-1)
    out = poses.clone()
    recovered = torch.zeros_like(lost)
    if not bool(lost.any()) or not kids:
        return out, recovered
    rest = rest_pose.to(poses)
    offsets = rest[kids] - rest[r]  # (C, 3) rest bones of the root's children
    seen = torch.isfinite(poses[:, kids]).all(-1)  # (T, C)
    # the children's rotations: IK where the root is seen, interpolated over short root gaps
    _, G = to_kinematic(poses, rest, skeleton)
    _, G_kids, _, _ = fill_gaps(poses[:, r], G[:, kids], max_gap)
    if pelvis is not None:
        ok = torch.isfinite(pelvis).all(-1)
        G_kids = torch.where(ok[:, None, None], pelvis.to(poses)[:, None, :], G_kids)
    hips = [i for i, j in enumerate(kids) if "hip" in skeleton.names[j].lower()]
    two = seen[:, hips].all(-1) if len(hips) == 2 else torch.zeros_like(lost)
    for t in (lost & (two | torch.isfinite(G_kids).all(-1).any(-1))).nonzero()[:, 0].tolist():
        idx = seen[t].nonzero()[:, 0]
        if len(idx) == 0:
            continue
        if bool(two[t]) and (pelvis is None or not bool(torch.isfinite(pelvis[t]).all())):
            a, b = hips  # both hips: the swing between their rest and observed offsets
            q = quat_between(offsets[a] - offsets[b], poses[t, kids[a]] - poses[t, kids[b]])
            est = poses[t, [kids[i] for i in (a, b)]] - quat_apply(q, offsets[[a, b]])
        else:
            if pelvis is not None and bool(torch.isfinite(pelvis[t]).all()) and hips:
                idx = idx[torch.isin(idx, torch.tensor(hips))]  # the pelvis turns the hips only
            ok = idx[torch.isfinite(G_kids[t, idx]).all(-1)]
            if len(ok) == 0:
                continue
            est = poses[t, [kids[i] for i in ok]] - quat_apply(G_kids[t, ok], offsets[ok])
        out[t, r] = est.mean(0)
        recovered[t] = True
    return out, recovered
