"""Several people per frame: detections matched across the cameras, then tracked over time.

:func:`associate_people` takes one :class:`~fusepose.io.people.PeopleFrames` per camera (any
number of people per frame) and returns :class:`PeopleDetections`, ``N`` people tracked through
the capture, each with its detection in each camera (or none).

1. **Across views, per frame.** Every pair of detections in two different cameras gets a cost:
   the median, over the keypoints both see (at least ``min_common``), of the symmetric epipolar
   distance in pixels (undistorted points, the fundamental matrix of the two calibrated cameras).
   Detections are then matched by optimal assignment (:func:`match_views`): the cameras are
   taken in turn (most detections first) and each camera's detections are assigned to the
   groups formed so far by :func:`scipy.optimize.linear_sum_assignment`, a group's cost being
   the mean cost to its members, with leaving a detection unmatched costing
   ``max_epipolar_px`` (so no match costs more). With two cameras this is the least-total-cost
   matching; with more, each camera's step is, and passes then re-assign each camera's
   detections to the groups of all the other cameras until nothing changes (a camera matched
   early, when two people looked alike in the first pair, is matched again with the evidence
   of the cameras after it). Groups are then merged by average linkage (least
   mean cost first, under ``max_epipolar_px``) where every two detections of one camera they
   would hold are disjoint parts of a person (no confident keypoint in common: a detector may
   split a person in two, as OpenPose does on the Pose2Sim demo; each keypoint then comes from
   the more confident part), so two people of one camera are never merged.
   A group seen by at least two cameras is a person in this frame; it is triangulated
   (:func:`fusepose.triangulate`) for its 3D centre (the mean of its keypoints).
2. **Over time.** A frame's people continue the tracks by optimal assignment of the distances
   between their centres and the tracks' last centres (pairs further than ``max_jump_mm`` or
   last seen more than ``max_gap`` frames ago excluded); the others start new tracks. A track
   that begins after another ended, where its person could have walked in between, continues
   it (:mod:`fusepose.capture.track_joining`).

Tracks are numbered by the number of frames they cover, most first (person 0 is the one seen
longest), ties by first appearance.

Where no camera has more than one detection in any frame (a capture of one person, as a
FreeMoCap array or a single-person detector gives it), there is nothing to match: each frame's
detections seen by at least two cameras are the one person, one track over the capture
(:func:`_one_person`, all frames at once: a 10-minute capture at 30 fps is associated in a
fraction of a second where matching frame by frame takes minutes). Unlike the matching, this
keeps a camera whose detection disagrees with the others' in a frame: the robust triangulation
of :func:`fusepose.capture.fuse_capture` then leaves it out, as it does for one person's OpenPose
folders.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from fusepose.capture.keypoints import CaptureDetections
from fusepose.capture.track_joining import (
    body_sizes,
    join_tracks,
    size_differences,
    spread_rows,
)
from fusepose.geometry.cameras import Camera, stack_projections
from fusepose.geometry.triangulation import triangulate
from fusepose.io.people import PeopleFrames


@dataclass(frozen=True)
class Track:
    """One tracked person, on the frames where a group of cameras saw them.

    Attributes:
        rows: ``(n,)`` indices into the capture's frames, increasing.
        points: ``(n, V, K, 2)`` pixels as detected (distorted), NaN where missing.
        confidences: ``(n, V, K)``, 0 where missing.
        centres: ``(n, 3)`` world mm, the triangulated centre.
    """

    rows: torch.Tensor
    points: torch.Tensor
    confidences: torch.Tensor
    centres: torch.Tensor


@dataclass
class PeopleDetections:
    """``N`` tracked people over ``T`` frames and ``V`` cameras, ``K`` keypoints.

    Each person is kept on the frames they were seen (:class:`Track`): a long capture whose
    people split into many tracks (someone out of view for more than ``max_gap`` frames starts
    a new one) costs memory by its detections, not by ``T x N``. :meth:`person` gives one person
    over the whole capture; ``points``, ``confidences`` and ``centres`` everyone at once, dense.

    Attributes:
        tracks: the ``N`` people, person 0 first.
        frames: ``(T,)`` frame numbers.
        num_people: ``(T, V)`` detections in each camera's frame.
        layout: the ``K`` keypoint names; ``cameras`` the camera (source) names.
    """

    tracks: tuple[Track, ...]
    frames: torch.Tensor
    num_people: torch.Tensor
    layout: tuple[str, ...]
    cameras: tuple[str, ...]
    #: Each camera's whole-frame offset applied to its frame numbers before the association
    #: (:func:`fusepose.capture.sources.read_people`); zeros when none.
    frame_offsets: tuple[int, ...] = ()

    @property
    def num_tracks(self) -> int:
        return len(self.tracks)

    def _dense(self, field: str, fill: float, tail: tuple[int, ...]) -> torch.Tensor:
        out = torch.full((len(self.frames), self.num_tracks, *tail), fill, dtype=torch.float64)
        for n, track in enumerate(self.tracks):
            out[track.rows, n] = getattr(track, field)
        return out

    @property
    def points(self) -> torch.Tensor:
        """``(T, N, V, K, 2)`` pixels as detected (distorted), NaN where missing."""
        return self._dense("points", torch.nan, (self.num_people.shape[1], len(self.layout), 2))

    @property
    def confidences(self) -> torch.Tensor:
        """``(T, N, V, K)``, 0 where missing."""
        return self._dense("confidences", 0.0, (self.num_people.shape[1], len(self.layout)))

    @property
    def centres(self) -> torch.Tensor:
        """``(T, N, 3)`` world mm, each person's triangulated centre (NaN: not seen)."""
        return self._dense("centres", torch.nan, (3,))

    def keypoints_seen(self) -> torch.Tensor:
        """``(N,)`` each person's detected keypoints over the capture and the cameras."""
        return torch.tensor([int((t.confidences > 0).sum()) for t in self.tracks])

    def person(self, n: int) -> CaptureDetections:
        """Person ``n``'s detections over the whole capture, for
        :func:`fusepose.capture.fuse_capture`."""
        if not 0 <= n < self.num_tracks:
            raise ValueError(
                f"person {n} does not exist: {self.num_tracks} people were tracked "
                f"(0 to {self.num_tracks - 1})"
            )
        track, T = self.tracks[n], len(self.frames)
        points = torch.full((T, *track.points.shape[1:]), torch.nan, dtype=torch.float64)
        conf = torch.zeros(T, *track.confidences.shape[1:], dtype=torch.float64)
        points[track.rows], conf[track.rows] = track.points, track.confidences
        return CaptureDetections(
            points,
            conf,
            self.frames,
            ~(conf > 0).any(-1),
            self.num_people,
            self.layout,
            self.cameras,
        )


def fundamental_matrix(a: Camera, b: Camera) -> torch.Tensor:
    """``(3, 3)`` F with ``x_b^T F x_a = 0`` for undistorted homogeneous pixels of one point."""
    a, b = a.to(torch.float64), b.to(torch.float64)
    R = b.R @ a.R.T
    t = b.t - R @ a.t
    tx = torch.zeros(3, 3, dtype=torch.float64)
    tx[0, 1], tx[0, 2], tx[1, 2] = -t[2], t[1], -t[0]
    tx = tx - tx.T
    return torch.linalg.inv(b.K).T @ tx @ R @ torch.linalg.inv(a.K)


def epipolar_costs(
    xa: torch.Tensor,
    ca: torch.Tensor,
    xb: torch.Tensor,
    cb: torch.Tensor,
    F: torch.Tensor,
    min_common: int = 3,
) -> torch.Tensor:
    """Costs ``(..., Pa, Pb)``: median symmetric epipolar distance (px) over the keypoints both
    see, batched over any leading dims (frames).

    Args:
        xa, xb: ``(..., Pa, K, 2)``, ``(..., Pb, K, 2)`` undistorted pixels; ``ca``, ``cb``
            ``(..., P, K)`` > 0 where seen. Pairs with fewer than ``min_common`` common
            keypoints cost inf.
    """
    xa_, xb_, F_ = (
        np.asarray(x.detach() if isinstance(x, torch.Tensor) else x) for x in (xa, xb, F)
    )
    ca_, cb_ = (np.asarray(c.detach() if isinstance(c, torch.Tensor) else c) for c in (ca, cb))
    ha = np.concatenate([xa_, np.ones_like(xa_[..., :1])], -1)  # (..., Pa, K, 3)
    hb = np.concatenate([xb_, np.ones_like(xb_[..., :1])], -1)
    lb = ha @ F_.T  # epipolar lines in b of a's points (..., Pa, K, 3)
    la = hb @ F_  # lines in a of b's points (..., Pb, K, 3)
    num = np.abs(np.einsum("...bkc,...akc->...abk", hb, lb))  # (..., Pa, Pb, K)
    with np.errstate(invalid="ignore", divide="ignore"):
        na = np.maximum(np.hypot(la[..., 0], la[..., 1]), 1e-12)[..., None, :, :]
        nb = np.maximum(np.hypot(lb[..., 0], lb[..., 1]), 1e-12)[..., :, None, :]
        d = 0.5 * (num / na + num / nb)
    both = (ca_ > 0)[..., :, None, :] & (cb_ > 0)[..., None, :, :] & np.isfinite(d)
    count = both.sum(-1)
    d = np.sort(np.where(both, d, np.inf), axis=-1)  # the keypoints both see first
    lo = np.take_along_axis(d, np.maximum(count - 1, 0)[..., None] // 2, -1)[..., 0]
    hi = np.take_along_axis(d, np.maximum(count, 1)[..., None] // 2, -1)[..., 0]
    med = 0.5 * (lo + hi) if d.shape[-1] else np.zeros(count.shape)
    return torch.from_numpy(np.where(count >= min_common, med, np.inf))


def _pair_costs(
    clean: list[dict[int, torch.Tensor]],
    frames: list[int],
    F: dict[tuple[int, int], torch.Tensor],
    min_common: int,
    budget: int = 4_000_000,
) -> dict[tuple[int, int], list[np.ndarray]]:
    """:func:`epipolar_costs` of every camera pair's detections, frames batched:
    ``{(a, b): [(Pa_t, Pb_t) per frame]}``. The frames go in chunks of about ``budget`` keypoint
    pairs, each view's detections padded to its most in the chunk (a crowded frame costs its
    chunk, not the capture)."""
    K = next((u.shape[1] for view in clean for u in view.values() if u.shape[0]), 0)
    out: dict[tuple[int, int], list[np.ndarray]] = {pair: [] for pair in F}
    start = 0
    while start < len(frames):
        stop, most = start, [0] * len(clean)
        while stop < len(frames):  # grow the chunk while its padded pairs fit the budget
            grown = [max(m, v[frames[stop]].shape[0]) for m, v in zip(most, clean, strict=True)]
            pairs = max((grown[a] * grown[b] for a, b in F), default=0)
            if stop > start and (stop - start + 1) * pairs * max(K, 1) > budget:
                break
            most, stop = grown, stop + 1
        chunk = frames[start:stop]
        padded = []
        for v, view in enumerate(clean):
            U = np.zeros((len(chunk), most[v], K, 3))
            for t, n in enumerate(chunk):
                u = view[n]
                if u.shape[0]:
                    U[t, : u.shape[0]] = u.numpy()
            padded.append(U)
        for (a, b), Fab in F.items():
            Ua, Ub = padded[a], padded[b]
            c = np.full((len(chunk), Ua.shape[1], Ub.shape[1]), np.inf)
            if Ua.shape[1] and Ub.shape[1]:
                c = epipolar_costs(
                    Ua[..., :2], Ua[..., 2], Ub[..., :2], Ub[..., 2], Fab, min_common
                ).numpy()
            out[(a, b)].extend(c)
        start = stop
    return out


def _assign(cost: torch.Tensor | np.ndarray, limit: float) -> list[tuple[int, int]]:
    """The least-total-cost matching of rows to columns of ``cost (R, C)`` where leaving a row
    or a column unmatched costs ``limit`` / 2 each (a pair is matched only under ``limit``);
    inf entries are never matched."""
    c = cost.detach().cpu().numpy() if isinstance(cost, torch.Tensor) else np.asarray(cost)
    c = c.astype(np.float64, copy=False)
    R, C = c.shape
    if R == 0 or C == 0:
        return []
    finite = c[np.isfinite(c)]
    if not math.isfinite(limit):  # every finite pair may match
        limit = 2.0 * float(np.abs(finite).max()) + 1.0 if len(finite) else 1.0
    big = 1e6 * (1.0 + limit)
    # (R + C) x (C + R): real pairs, then each row's and each column's "unmatched" slot
    full = np.full((R + C, C + R), big)
    full[:R, :C] = np.where(np.isfinite(c) & (c < limit), c, big)
    full[:R, C:][np.diag_indices(R)] = limit / 2
    full[R:, :C][np.diag_indices(C)] = limit / 2
    full[R:, C:] = 0.0
    rows, cols = linear_sum_assignment(full)
    return [(int(r), int(k)) for r, k in zip(rows, cols, strict=True) if r < R and k < C]


def match_views(
    nodes: list[tuple[int, int]],
    cost: torch.Tensor,
    seen: list[torch.Tensor],
    limit: float,
    max_sweeps: int = 10,
) -> list[list[int]]:
    """Detections ``nodes = [(view, person)]`` grouped into people (module docstring, step 1).

    Args:
        cost: ``(n, n)`` pairwise costs (px), inf for pairs of one view or not comparable.
        seen: per view ``(P, K)`` bool, the confident keypoints of its detections.
        limit: a group's mean cost to a detection it takes is under it.
        max_sweeps: after the cameras' first pass, at most this many passes re-assigning each
            camera's detections to the groups of all the others (block coordinate descent: a
            camera matched early, before the others could tell two people apart, is matched
            again with their evidence), stopped as soon as a pass changes nothing.

    Returns:
        groups of node indices (a single detection is a group of one).
    """
    views = sorted({v for v, _ in nodes}, key=lambda v: (-sum(w == v for w, _ in nodes), v))
    groups: list[list[int]] = []
    cost_ = cost.detach().numpy()  # small arrays, many steps: NumPy's per-call cost is lower

    def group_cost(g: list[int], i: int) -> float:
        c = cost_[[k for k in g if nodes[k][0] != nodes[i][0]], i]
        return float(c.mean()) if len(c) and bool(np.isfinite(c).all()) else float("inf")

    def assign_view(v: int, groups: list[list[int]]) -> list[list[int]]:
        """View ``v``'s detections assigned afresh to the groups of the other views."""
        mine = [i for i, (w, _) in enumerate(nodes) if w == v]
        others = [kept for g in groups if (kept := [k for k in g if nodes[k][0] != v])]
        table = np.array([[group_cost(g, i) for i in mine] for g in others], dtype=np.float64)
        matched = _assign(table.reshape(len(others), len(mine)), limit)
        taken = {k for _, k in matched}
        for g, k in matched:
            others[g].append(mine[k])
        return others + [[i] for k, i in enumerate(mine) if k not in taken]

    for v in views:  # the cameras in turn, each onto the groups so far
        groups = assign_view(v, groups)
    for _ in range(max_sweeps):  # then each again onto all the others' groups, until stable
        before = sorted(sorted(g) for g in groups)
        for v in views:
            groups = assign_view(v, groups)
        if sorted(sorted(g) for g in groups) == before:
            break
    return _merge_parts(nodes, cost_, [x.numpy() for x in seen], limit, groups)


def _merge_parts(
    nodes: list[tuple[int, int]],
    cost: np.ndarray,
    seen: list[np.ndarray],
    limit: float,
    groups: list[list[int]],
) -> list[list[int]]:
    """Average linkage from ``groups``: the two groups of least mean cost (pairs in different
    views, all finite) are merged while it is under ``limit`` and every two detections of one
    view they would hold are disjoint parts of a person (no confident keypoint in common). After
    the assignment only such parts (or one person's groups of different views) can merge."""
    groups = [list(g) for g in groups]

    def parts(a: list[int], b: list[int]) -> bool:
        for i in a:
            for j in b:
                (v, p), (w, q) = nodes[i], nodes[j]
                if v == w and bool((seen[v][p] & seen[v][q]).any()):
                    return False
        return True

    while len(groups) > 1:
        best, pair = limit, None
        for gi in range(len(groups)):
            for gj in range(gi + 1, len(groups)):
                a, b = groups[gi], groups[gj]
                pairs = [(i, j) for i in a for j in b if nodes[i][0] != nodes[j][0]]
                if not pairs:
                    continue
                c = cost[[i for i, _ in pairs], [j for _, j in pairs]]
                if not bool(np.isfinite(c).all()) or float(c.mean()) >= best:
                    continue
                if parts(a, b):
                    best, pair = float(c.mean()), (gi, gj)
        if pair is None:
            break
        gi, gj = pair
        groups[gi] = groups[gi] + groups.pop(gj)
    return groups


def associate_people(
    views: Sequence[PeopleFrames],
    cameras: Sequence[Camera],
    layout: Sequence[str],
    *,
    min_confidence: float = 0.3,
    max_epipolar_px: float = 40.0,
    min_common: int = 3,
    max_jump_mm: float = 500.0,
    max_gap: int = 10,
    max_rejoin_gap: int = 90,
    rejoin_mm_per_frame: float = 50.0,
    max_people: int | None = None,
) -> PeopleDetections:
    """Match detections across cameras and track people over time (module docstring).

    Args:
        views: one per camera, in the rig's order; their ``K`` keypoints in the order of
            ``layout``.
        cameras: the ``V`` calibrated cameras.
        layout: the ``K`` keypoint names.
        min_confidence: keypoints below it take no part in the matching.
        max_epipolar_px: the largest mean epipolar cost of two merged groups.
        min_common: keypoints two detections must share to be compared.
        max_jump_mm, max_gap: how far (mm) and how many frames later a track may continue.
        max_rejoin_gap, rejoin_mm_per_frame: a track that begins at most ``max_rejoin_gap``
            frames after another ended, within ``max_jump_mm + rejoin_mm_per_frame`` mm per
            frame of the gap, is the same person (:mod:`fusepose.capture.track_joining`; 0:
            never).
        max_people: keep only this many tracks (the longest).

    Returns:
        :class:`PeopleDetections` over the union of the views' frame numbers.
    """
    V, K = len(views), len(layout)
    if V != len(cameras):
        raise ValueError(
            f"{V} detection sources for {len(cameras)} cameras in the rig; give one "
            "per camera, in the rig's order"
        )
    if V < 2:
        raise ValueError("associating people needs at least two cameras")
    for v in views:
        k = v.num_keypoints
        if k is not None and k != K:
            raise ValueError(f"{v.source}: {k} keypoints per person, the layout has {K}")
    cams = [c.to(torch.float64) for c in cameras]
    F = {(a, b): fundamental_matrix(cams[a], cams[b]) for a in range(V) for b in range(a + 1, V)}
    P = stack_projections(cams)
    frames = sorted(set().union(*(v.frames for v in views)))
    empty = torch.zeros(0, K, 3, dtype=torch.float64)
    # a frame where a camera saw nobody may come as (0, 0, 3) (OpenPose's empty "people")
    index = [
        {n: p if p.shape[0] else empty for n, p in zip(v.frames, v.people, strict=True)}
        for v in views
    ]
    per_frame: list[list[torch.Tensor]] = []  # per frame: per person (V, K, 3) raw or NaN rows
    groups: list[torch.Tensor] = []  # per frame: (G, V, K, 3) its groups, undistorted
    empty_groups = torch.zeros(0, V, K, 3, dtype=torch.float64)
    counts = torch.zeros(len(frames), V, dtype=torch.long)
    # every detection of a camera undistorted at once: (x, y) undistorted, confidence (or 0)
    clean: list[dict[int, torch.Tensor]] = []
    for v in range(V):
        dets = [index[v].get(n, empty) for n in frames]
        flat = torch.cat([empty, *dets])
        ok = (flat[..., 2] >= min_confidence) & torch.isfinite(flat).all(-1)
        uv = cams[v].undistort_points(torch.where(ok[..., None], flat[..., :2], 0.0))
        fine = torch.isfinite(uv).all(-1)  # NaN past a lens model's fold: missing
        ok, uv = ok & fine, torch.where(fine[..., None], uv, 0.0)
        und = torch.cat([uv, torch.where(ok, flat[..., 2], 0.0)[..., None]], -1)
        clean.append(dict(zip(frames, und.split([d.shape[0] for d in dets]), strict=True)))
    names = tuple(
        view.source or c.name or f"cam{v + 1}"
        for v, (view, c) in enumerate(zip(views, cameras, strict=True))
    )  # the sources, not the rig's names: fuse_capture checks the camera order against them
    if all(p.shape[0] <= 1 for v in views for p in v.people):
        return _one_person(views, P, frames, clean, tuple(layout), names)
    pair_costs = _pair_costs(clean, frames, F, min_common)
    for t, n in enumerate(frames):
        dets = [index[v].get(n, empty) for v in range(V)]
        und = [clean[v][n] for v in range(V)]
        conf = [u[..., 2] for u in und]
        nodes = [(v, p) for v, d in enumerate(dets) for p in range(d.shape[0])]
        counts[t] = torch.tensor([d.shape[0] for d in dets])
        cost = torch.full((len(nodes), len(nodes)), torch.inf, dtype=torch.float64)
        start = [0]
        for d in dets:
            start.append(start[-1] + d.shape[0])
        for a, b in F:
            na, nb = dets[a].shape[0], dets[b].shape[0]
            if na and nb:
                c = torch.from_numpy(pair_costs[(a, b)][t][:na, :nb])
                cost[start[a] : start[a + 1], start[b] : start[b + 1]] = c
                cost[start[b] : start[b + 1], start[a] : start[a + 1]] = c.T
        seen = [c > 0 for c in conf]
        people = [
            g
            for g in match_views(nodes, cost, seen, max_epipolar_px)
            if len({nodes[i][0] for i in g}) >= 2
        ]
        frame_people, frame_clean = [], []
        for g in people:
            full = torch.full((V, K, 3), torch.nan, dtype=torch.float64)
            full[..., 2] = 0.0
            good = torch.zeros(V, K, 3, dtype=torch.float64)
            for i in g:  # parts of one person in a view: each keypoint from the more confident
                v, p = nodes[i]
                take = conf[v][p] > good[v, :, 2]
                full[v] = torch.where(take[:, None], dets[v][p], full[v])
                good[v] = torch.where(take[:, None], und[v][p], good[v])
            frame_people.append(full)
            frame_clean.append(good)
        groups.append(torch.stack(frame_clean) if frame_clean else empty_groups)
        per_frame.append(frame_people)
    # every frame's groups triangulated at once, for their centres
    everyone = torch.cat([empty_groups, *groups])  # (sum G, V, K, 3)
    X = torch.zeros(0, K, 3, dtype=torch.float64)
    if len(everyone):
        X = triangulate(everyone[..., :2], P, everyone[..., 2])
    centres = list(X.nanmean(dim=-2).split([len(g) for g in groups]))
    keypoints = list(X.split([len(g) for g in groups]))
    # tracking: optimal assignment of the centres to the tracks' last centres
    track_of: list[list[int]] = []
    last: list[tuple[int, torch.Tensor]] = []  # per track: (frame index, centre)
    for t, cs in enumerate(centres):
        dist = torch.full((len(cs), len(last)), torch.inf, dtype=torch.float64)
        for k, (tk, ck) in enumerate(last):
            if t - tk <= max_gap:
                dist[:, k] = (cs - ck).norm(dim=-1).nan_to_num(torch.inf)
        ids = [-1] * len(cs)
        for i, k in _assign(dist, max_jump_mm * (1 + 1e-9)):
            ids[i] = k
        for i in range(len(cs)):
            if ids[i] < 0:
                ids[i] = len(last)
                last.append((t, cs[i]))
            elif bool(torch.isfinite(cs[i]).all()):
                last[ids[i]] = (t, cs[i])
        track_of.append(ids)
    pieces: list[list[tuple[int, int]]] = [[] for _ in last]  # per track: (frame, group)
    for t, ids in enumerate(track_of):
        for i, k in enumerate(ids):
            pieces[k].append((t, i))
    rows = [
        sorted(r for k in chain for r in pieces[k])
        for chain in _joined(
            pieces, centres, keypoints, max_rejoin_gap, rejoin_mm_per_frame, max_jump_mm
        )
    ]
    order = sorted(range(len(rows)), key=lambda k: (-len(rows[k]), rows[k][0][0]))
    if max_people is not None:
        order = order[:max_people]
    tracks = []
    for k in order:
        d = torch.stack([per_frame[t][i] for t, i in rows[k]])  # (n, V, K, 3)
        ok = (d[..., 2] > 0) & torch.isfinite(d).all(-1) & (d[..., :2] != 0).all(-1)
        tracks.append(
            Track(
                torch.tensor([t for t, _ in rows[k]]),
                torch.where(ok[..., None], d[..., :2], torch.nan),
                torch.where(ok, d[..., 2], 0.0),
                torch.stack([centres[t][i] for t, i in rows[k]]),
            )
        )
    return PeopleDetections(tuple(tracks), torch.tensor(frames), counts, tuple(layout), names)


def _joined(pieces, centres, keypoints, max_rejoin_gap: int, per_frame_mm: float, jump_mm: float):
    """:func:`fusepose.capture.track_joining.join_tracks` of the tracks ``pieces`` (per track,
    its ``(frame, group)``), by their first and last finite centres and their build
    (:func:`~fusepose.capture.track_joining.body_sizes` of their triangulated ``keypoints``)."""
    nan = torch.full((3,), torch.nan, dtype=torch.float64)
    ends = []
    for rows in pieces:
        finite = [(t, centres[t][i]) for t, i in rows if bool(torch.isfinite(centres[t][i]).all())]
        ends.append((finite[0], finite[-1]) if finite else ((rows[0][0], nan), (rows[-1][0], nan)))
    first = torch.stack([c for (_, c), _ in ends]) if ends else torch.zeros(0, 3)
    last = torch.stack([c for _, (_, c) in ends]) if ends else torch.zeros(0, 3)
    start = torch.tensor([t for (t, _), _ in ends], dtype=torch.long)
    end = torch.tensor([t for _, (t, _) in ends], dtype=torch.long)
    if max_rejoin_gap <= 0 or len(pieces) < 2:
        return join_tracks(first, last, start, end, max_rejoin_gap, per_frame_mm, jump_mm)
    picked = [[rows[k] for k in spread_rows(len(rows))] for rows in pieces]
    sizes = body_sizes([torch.stack([keypoints[t][i] for t, i in rows]) for rows in picked])
    return join_tracks(
        first, last, start, end, max_rejoin_gap, per_frame_mm, jump_mm, size_differences(sizes)
    )


def _one_person(
    views: Sequence[PeopleFrames],
    P: torch.Tensor,
    frames: list[int],
    clean: list[dict[int, torch.Tensor]],
    layout: tuple[str, ...],
    names: tuple[str, ...],
) -> PeopleDetections:
    """Views of at most one detection a frame as one person (module docstring), with what the
    matching would give such views: the person in the frames two cameras see, its keypoints
    where their confidence is positive, finite and not OpenPose's ``(0, 0)``."""
    T, V, K = len(frames), len(views), len(layout)
    row = {n: t for t, n in enumerate(frames)}
    raw = torch.full((T, V, K, 3), torch.nan, dtype=torch.float64)
    raw[..., 2] = 0.0
    und = torch.zeros(T, V, K, 3, dtype=torch.float64)
    counts = torch.zeros(T, V, dtype=torch.long)
    for v, view in enumerate(views):
        rows = [row[n] for n, p in zip(view.frames, view.people, strict=True) if p.shape[0]]
        if rows:
            at = torch.tensor(rows)
            raw[at, v] = torch.cat([p for p in view.people if p.shape[0]])
            und[at, v] = torch.cat([clean[v][frames[t]] for t in rows])
            counts[at, v] = 1
    person = counts.sum(-1) >= 2  # (T,): a person where two cameras saw one
    at = person.nonzero()[:, 0]
    if not len(at):
        return PeopleDetections((), torch.tensor(frames), counts, layout, names)
    X = triangulate(und[at, ..., :2], P, und[at, ..., 2])  # (n, K, 3)
    d = raw[at]
    ok = (d[..., 2] > 0) & torch.isfinite(d).all(-1) & (d[..., :2] != 0).all(-1)
    track = Track(
        at,
        torch.where(ok[..., None], d[..., :2], torch.nan),
        torch.where(ok, d[..., 2], 0.0),
        X.nanmean(dim=-2),
    )
    return PeopleDetections((track,), torch.tensor(frames), counts, layout, names)
