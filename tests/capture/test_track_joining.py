"""Joining one person's tracks across an absence: nearest first, within what walking allows,
never two tracks seen at once."""

from __future__ import annotations

import torch

from fusepose.capture.track_joining import body_sizes, join_tracks, size_differences


def _tracks(spans: list[tuple[int, int, tuple, tuple]]):
    start = torch.tensor([s for s, _, _, _ in spans])
    end = torch.tensor([e for _, e, _, _ in spans])
    first = torch.tensor([f for _, _, f, _ in spans], dtype=torch.float64)
    last = torch.tensor([l for _, _, _, l in spans], dtype=torch.float64)
    return first, last, start, end


def test_two_people_who_vanish_together_are_joined_by_where_they_come_back() -> None:
    first, last, start, end = _tracks(
        [
            (0, 99, (0, 0, 900), (0, 0, 900)),  # A, then gone 30 frames
            (0, 99, (3000, 0, 900), (3000, 0, 900)),  # B, gone as A is
            (130, 200, (2900, 100, 900), (2900, 0, 900)),  # B back, near where B went
            (130, 200, (150, 0, 900), (0, 0, 900)),  # A back
        ]
    )
    assert join_tracks(first, last, start, end) == [[0, 3], [1, 2]]
    assert join_tracks(first, last, start, end, max_rejoin_gap=0) == [[0], [1], [2], [3]]
    assert join_tracks(first, last, start, end, max_rejoin_gap=20) == [[0], [1], [2], [3]]


def test_out_of_reach_overlapping_and_unseen_tracks_stay_apart() -> None:
    nan = (float("nan"),) * 3
    first, last, start, end = _tracks(
        [
            (0, 50, (0, 0, 900), (0, 0, 900)),
            (60, 90, (2000, 0, 900), (2000, 0, 900)),  # 2 m in 10 frames: 500 + 50 x 10 mm allowed
            (40, 80, (100, 0, 900), (100, 0, 900)),  # overlaps track 0: someone else
            (95, 99, nan, nan),  # no centre triangulated: cannot be placed
        ]
    )
    assert join_tracks(first, last, start, end) == [[0], [1], [2], [3]]
    assert join_tracks(first, last, start, end, rejoin_mm_per_frame=200.0) == [[0, 1], [2], [3]]
    empty = torch.zeros(0, 3, dtype=torch.float64)
    assert (
        join_tracks(
            empty, empty, torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long)
        )
        == []
    )


def test_two_people_who_come_back_swapped_are_told_apart_by_their_build() -> None:
    """A and B vanish together and cross while away: each comes back nearer where the other left
    (position alone joins them swapped); B is 8 % smaller, which joins each to himself."""
    first, last, start, end = _tracks(
        [
            (0, 40, (0, 0, 900), (-360, 0, 900)),  # A, walking along +x
            (0, 40, (0, 150, 900), (360, 150, 900)),  # B, along -x
            (48, 90, (60, 0, 900), (300, 0, 900)),  # A back
            (48, 90, (-60, 150, 900), (-300, 150, 900)),  # B back
        ]
    )
    assert join_tracks(first, last, start, end) == [[0, 3], [1, 2]]  # by position: swapped
    g = torch.Generator().manual_seed(0)
    bones = torch.tensor([450.0, 420.0, 300.0, 260.0, 380.0])
    X = []
    for k in range(4):
        scale = 0.92 if k in (1, 3) else 1.0
        frames = 40
        joints = torch.zeros(frames, 6, 3, dtype=torch.float64)
        for j, length in enumerate(bones):  # a chain of bones, turning over the frames
            turn = torch.rand(frames, generator=g, dtype=torch.float64) * 3
            step = torch.stack([turn.cos(), turn.sin(), 0 * turn], -1) * length * scale
            joints[:, j + 1] = joints[:, j] + step + torch.randn(frames, 3, generator=g) * 3
        X.append(joints)
    sizes = body_sizes(X)
    assert sizes.shape == (4, 5)  # the chain's bones, not the pairs across it
    diff = size_differences(sizes)
    assert float(diff[0, 2]) < 0.01 and float(diff[1, 3]) < 0.01 and float(diff[0, 3]) > 0.06
    assert join_tracks(first, last, start, end, size_difference=diff) == [[0, 2], [1, 3]]
