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
of its own.

Where they are cannot tell apart two people who vanish together and come back swapped; their
build can. :func:`body_sizes` gives each track its lengths between keypoints that keep their
distance (the bones, found from the data: the keypoint pairs whose distance varies least within
the tracks, so any layout works), :func:`size_differences` the relative difference of two
tracks' lengths, and a join then costs its distance plus :data:`SIZE_COST_MM` for each 1 % of
difference (50 mm: a person is matched to himself, a few tenths of a percent apart over his
frames, before a neighbour a few percent taller who stands nearer).
"""

from __future__ import annotations

import torch

#: What 1 % of difference in build adds to a join's cost, mm (:func:`size_differences`).
SIZE_COST_MM = 50.0
#: Frames of a track whose keypoints give its build (evenly spread over the track).
SIZE_SAMPLES = 64
#: A keypoint pair is a bone when its distance's spread within the tracks (median absolute
#: deviation over the median) is under this.
RIGID_SPREAD = 0.05


def spread_rows(n: int, most: int = SIZE_SAMPLES) -> list[int]:
    """At most ``most`` of the row indices ``range(n)``, evenly spread from the first to the last:
    the frames of a track :func:`body_sizes` is given."""
    return torch.linspace(0, n - 1, min(n, most)).round().long().unique().tolist() if n else []


def body_sizes(keypoints: list[torch.Tensor]) -> torch.Tensor:
    """``(N, P)`` each track's median distance (mm) between the keypoint pairs that keep it,
    NaN where the track does not give it; ``keypoints`` holds per track ``(n, K, 3)`` world mm
    triangulated keypoints of some of its frames (NaN where missing; :func:`spread_rows` picks
    them). ``P`` is 0 where no pair is rigid enough (:data:`RIGID_SPREAD`)."""
    if not keypoints:
        return torch.zeros(0, 0, dtype=torch.float64)
    K = keypoints[0].shape[1]
    i, j = torch.triu_indices(K, K, 1)
    medians, spreads = [], []
    for X in keypoints:
        d = (X[:, i] - X[:, j]).double().norm(dim=-1)  # (n, pairs)
        m = d.nanmedian(dim=0).values
        medians.append(m)
        spread = (d - m).abs().nanmedian(dim=0).values / m
        spreads.append(spread if len(X) >= 5 else torch.full_like(m, torch.nan))
    spread = torch.stack(spreads).nanmedian(dim=0).values  # (pairs,) over the tracks
    rigid = spread < RIGID_SPREAD
    return torch.stack(medians)[:, rigid]


def size_differences(sizes: torch.Tensor) -> torch.Tensor:
    """``(N, N)`` the median over the pairs two tracks both give of their lengths' relative
    difference ``|a - b| / ((a + b) / 2)``; 0 where they share none."""
    a, b = sizes[:, None, :], sizes[None, :, :]
    rel = (a - b).abs() / ((a + b) / 2)
    out = rel.nanmedian(dim=-1).values if sizes.shape[1] else torch.zeros(len(sizes), len(sizes))
    return out.nan_to_num(0.0).double()


def join_tracks(
    first: torch.Tensor,
    last: torch.Tensor,
    start: torch.Tensor,
    end: torch.Tensor,
    max_rejoin_gap: int = 90,
    rejoin_mm_per_frame: float = 50.0,
    max_jump_mm: float = 500.0,
    size_difference: torch.Tensor | None = None,
) -> list[list[int]]:
    """The tracks as chains of one person each (module docstring).

    Args:
        first, last: ``(N, 3)`` mm, each track's first and last triangulated centre (NaN: none,
            the track is then joined to nothing).
        start, end: ``(N,)`` the frame indices of those centres.
        max_rejoin_gap: the longest absence joined, frames (0: none).
        rejoin_mm_per_frame, max_jump_mm: the distance allowed over a gap of ``g`` frames is
            ``max_jump_mm + rejoin_mm_per_frame * g``.
        size_difference: ``(N, N)`` the tracks' relative difference in build
            (:func:`size_differences`), which adds :data:`SIZE_COST_MM` per 1 % to a join's
            cost; None: by distance alone.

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
    cost = dist[a_idx, b_idx]
    if size_difference is not None:
        cost = cost + 100.0 * SIZE_COST_MM * size_difference.double()[a_idx, b_idx]
    order = cost.argsort(stable=True).tolist()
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
