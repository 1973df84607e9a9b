"""One person's tracks joined across an absence longer than the frame-to-frame tracking bridges.

:func:`fusepose.capture.association.associate_people` continues a track only over gaps of at
most ``max_gap`` frames: a person hidden from all cameras but one for longer (walking behind
another, or out of the volume and back) comes back as a new track, and "the person seen
longest" is then only the longer piece of the subject. :func:`join_tracks` joins a track to
one that ended before it began, at most ``max_rejoin_gap`` frames earlier, where the person
could have gone from the one's last centre to the other's first in that time:
``max_jump_mm + rejoin_mm_per_frame x gap`` (50 mm a frame: 1.5 m/s at 30 fps, a brisk walk).
Pairs are taken nearest first, each track continuing at most one and continued by at most one.
Tracks that overlap in time are never joined (two people seen at once are two people), so a
bystander seen during the subject's absence can take the subject's place only if it is there
when the subject could have been, and then the subject's return, overlapping it, stays a track
of its own. Two people who vanish together and come back swapped cannot be told apart by where
they are; nothing here tries.
"""

from __future__ import annotations

import torch


def join_tracks(
    first: torch.Tensor,
    last: torch.Tensor,
    start: torch.Tensor,
    end: torch.Tensor,
    max_rejoin_gap: int = 90,
    rejoin_mm_per_frame: float = 50.0,
    max_jump_mm: float = 500.0,
) -> list[list[int]]:
    """The tracks as chains of one person each (module docstring).

    Args:
        first, last: ``(N, 3)`` mm, each track's first and last triangulated centre (NaN: none,
            the track is then joined to nothing).
        start, end: ``(N,)`` the frame indices of those centres.
        max_rejoin_gap: the longest absence joined, frames (0: none).
        rejoin_mm_per_frame, max_jump_mm: the distance allowed over a gap of ``g`` frames is
            ``max_jump_mm + rejoin_mm_per_frame * g``.

    Returns:
        Chains of track indices, each in time order; every track in exactly one, chains in the
        order of their first track.
    """
    N = first.shape[0]
    gap = start[None, :] - end[:, None]  # (N, N): frames from track a's end to track b's start
    dist = torch.cdist(last.double(), first.double()).nan_to_num(torch.inf)
    reach = max_jump_mm + rejoin_mm_per_frame * gap.double()
    ok = (gap > 0) & (gap <= max_rejoin_gap) & (dist <= reach)
    a_idx, b_idx = ok.nonzero(as_tuple=True)
    order = dist[a_idx, b_idx].argsort(stable=True).tolist()
    after: dict[int, int] = {}
    before: dict[int, int] = {}
    for i in order:
        a, b = int(a_idx[i]), int(b_idx[i])
        if a not in after and b not in before:
            after[a], before[b] = b, a
    chains = []
    for k in range(N):
        if k in before:
            continue
        chain = [k]
        while chain[-1] in after:
            chain.append(after[chain[-1]])
        chains.append(chain)
    return chains
