"""Associating people across views on a long capture: time of the one-person shortcut against the
frame-by-frame matching on the same detections, and the memory of the tracks kept on the frames
they were seen against the dense ``T x N`` arrays (the reference layout), in the same run.

    python benchmarks/association.py [--frames 6000] [--cameras 4]

The capture: a skeleton walking in circles in a ring of cameras, 1 px of noise, seen by every
camera. One person: every frame one detection a camera (the shortcut), and the same with one
extra detection in one frame (every frame then goes through the matching). Two people on opposite
sides of the circle, both out of view 11 frames in every 60, so that each comes back as a new
track (not joined again, as with many people coming and going): the tracks' bytes against the
dense arrays of every track over the whole capture.
"""

from __future__ import annotations

import argparse
import math
import time

import torch

from _timing import print_table
from fusepose.capture.association import associate_people
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.io.people import PeopleFrames
from fusepose.kinematics import forward_kinematics
from fusepose.rotations import rotvec_to_quat
from fusepose.skeleton import Skeleton

SKEL = Skeleton.preset("totalcapture16")


def walking(T: int, phase: float = 0.0) -> torch.Tensor:
    """``(T, J, 3)`` mm: a subject walking a 1.5 m circle from ``phase`` (rad), limbs swinging."""
    t = torch.arange(T, dtype=torch.float64) / 30.0
    rest = SKEL.rest_pose(SKEL.default_bone_lengths(torch.float64))
    rv = torch.zeros(T, SKEL.num_joints, 3, dtype=torch.float64)
    for j in range(SKEL.num_joints):
        rv[:, j, 0] = 0.4 * torch.sin(2 * math.pi * 0.8 * t + j)
    rv[:, SKEL.root, 2] = 0.5 * t + phase
    a = 0.5 * t + phase
    root = torch.stack([1500 * torch.cos(a), 1500 * torch.sin(a), torch.full_like(t, 950.0)], -1)
    return forward_kinematics(rotvec_to_quat(rv), rest, SKEL, root_position=root)


def views_of(people: list[torch.Tensor], cams, gone=None) -> list[PeopleFrames]:
    g = torch.Generator().manual_seed(0)
    T, J = people[0].shape[:2]
    out = []
    for v, cam in enumerate(cams):
        dets = []
        for X in people:
            uv = cam.project(X) + torch.randn(T, J, 2, generator=g, dtype=torch.float64)
            dets.append(torch.cat([uv, torch.full((T, J, 1), 0.9, dtype=torch.float64)], -1))
        both = torch.stack(dets, 1)  # (T, P, J, 3)
        frames = [both[t, :0] if gone is not None and gone[t] else both[t] for t in range(T)]
        out.append(PeopleFrames(list(range(T)), frames, None, f"cam{v + 1}"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6000)
    ap.add_argument("--cameras", type=int, default=4)
    args = ap.parse_args()
    T = args.frames
    cams = ring_rig(RingRigConfig(num_cameras=args.cameras), seed=0)
    cams = [c.to(torch.float64) for c in cams]
    one = views_of([walking(T)], cams)
    extra = [PeopleFrames(v.frames, list(v.people), None, v.source) for v in one]
    junk = torch.tensor([[[5000.0, 5000.0, 0.05]] * SKEL.num_joints], dtype=torch.float64)
    extra[0].people[0] = torch.cat([extra[0].people[0], junk])  # two detections in one frame
    start = time.perf_counter()
    fast = associate_people(one, cams, SKEL.names)
    t_fast = time.perf_counter() - start
    start = time.perf_counter()
    slow = associate_people(extra, cams, SKEL.names)
    t_slow = time.perf_counter() - start
    same = torch.allclose(fast.points.nan_to_num(-1), slow.points.nan_to_num(-1))
    gone = [t % 60 < 11 for t in range(T)]
    two_views = views_of([walking(T), walking(T, math.pi)], cams, gone)
    # not joined again (max_rejoin_gap=0): the many tracks of people coming and going
    two = associate_people(two_views, cams, SKEL.names, max_rejoin_gap=0)
    sparse = sum(
        sum(x.numel() * x.element_size() for x in (k.rows, k.points, k.confidences, k.centres))
        for k in two.tracks
    )
    dense = sum(x.numel() * x.element_size() for x in (two.points, two.confidences, two.centres))
    print(f"{T} frames, {args.cameras} cameras ({SKEL.num_joints} keypoints)\n")
    print_table(
        ["", "this", "reference", "ratio"],
        [
            [
                "one person: association, s",
                f"{t_fast:.2f}",
                f"{t_slow:.1f} (matching)",
                f"{t_slow / t_fast:.0f}x faster" + ("" if same else " (results differ!)"),
            ],
            [
                f"two people, {two.num_tracks} tracks: MB kept",
                f"{sparse / 1e6:.1f}",
                f"{dense / 1e6:.1f} (dense T x N)",
                f"{dense / sparse:.0f}x less",
            ],
        ],
    )


if __name__ == "__main__":
    main()
