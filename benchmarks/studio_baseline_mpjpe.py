"""AlgTri baseline of the synthetic studio against the paper's Table III (calibration check).

Simulates detections (:mod:`fusepose.data.synthetic.detections`, default config) of the studio
motion in the default views of the studio rig, triangulates them with the confidences as weights
and prints the per-joint MPJPE next to the paper's Total Capture baseline, with ratios.

    .venv/bin/python benchmarks/studio_baseline_mpjpe.py [--seconds 60] [--subjects 2] [--seed 0]
        [--quick-motion] [--stride N] [--bvh FILE ...] [--headings N]

``--bvh`` films real clips instead (whole clips at 60 fps, centred as in the demo's studio, each
at ``--headings`` headings over a quarter turn from the file's own, as the demo: 4; 1 films the
file's heading only);
``--stride N`` films every n-th frame only, as the demo's splits (test: 8), which must give the
same figures up to sampling (the error model's blur and correlation are in seconds).

Uses the procedural generator (:mod:`fusepose.data.synthetic.procedural`) when it is installed, else
(or with ``--quick-motion``) a small built-in walking/acting motion.
"""

from __future__ import annotations

import argparse
import math

import roma
import torch

from fusepose.data.synthetic.detections import simulate_detections
from fusepose.data.synthetic.rig import studio_rig
from fusepose.geometry.cameras import stack_projections
from fusepose.geometry.triangulation import triangulate
from fusepose.skeleton import Skeleton

PAPER = {  # Table III, baseline column (mm)
    "belly": 9.9,
    "neck": 26.2,
    "nose": 28.5,
    "rhip": 11.2,
    "lhip": 10.2,
    "rsho": 36.9,
    "lsho": 38.4,
    "rkne": 25.3,
    "rank": 27.7,
    "lkne": 26.3,
    "lank": 26.9,
    "relb": 39.9,
    "rwri": 45.8,
    "lelb": 43.8,
    "lwri": 48.4,
}
PAPER_AVERAGE = 25.9


def _smooth(T: int, n: int, g: torch.Generator, sigma: float) -> torch.Tensor:
    white = torch.randn(n, 1, T + 6 * int(sigma), generator=g, dtype=torch.float64)
    k = torch.exp(-0.5 * (torch.arange(-3 * int(sigma), 3 * int(sigma) + 1) / sigma) ** 2)
    k = (k / k.norm()).to(torch.float64)
    return torch.nn.functional.conv1d(white, k.view(1, 1, -1))[:, 0].T  # (T, n), unit variance


def quick_motion(skeleton: Skeleton, T: int, fps: float, seed: int) -> torch.Tensor:
    """``(T, J, 3)`` walking on a circle with smooth random arm/trunk 'acting' on top."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(T, dtype=torch.float64) / fps
    n = _smooth(T, 16, g, sigma=0.4 * fps)
    idx = skeleton.index
    gait = 2 * math.pi * 0.9 * t
    heading = 0.35 * t + n[:, 0] * 0.5
    hip = {s: math.radians(25) * torch.sin(gait + ph) for s, ph in (("r", 0.0), ("l", math.pi))}
    knee = {
        s: math.radians(35) * (1 + torch.sin(gait + ph + 1.2)) / 2
        for s, ph in (("r", 0.0), ("l", math.pi))
    }
    G = torch.zeros(T, skeleton.num_joints, 3, dtype=torch.float64)  # rotation vectors

    def rx(a: torch.Tensor) -> torch.Tensor:
        return torch.stack([a, 0 * a, 0 * a], -1)

    def compose(*rv: torch.Tensor) -> torch.Tensor:
        q = roma.rotvec_to_unitquat(rv[0])
        for r in rv[1:]:
            q = roma.quat_product(q, roma.rotvec_to_unitquat(r))
        return roma.unitquat_to_rotvec(q)

    for k, (s, sign) in enumerate((("r", 1.0), ("l", -1.0))):
        G[:, idx(f"{s}kne")] = rx(hip[s] + 0.1 * n[:, 1 + k])
        G[:, idx(f"{s}ank")] = rx(hip[s] - knee[s])
        down = torch.stack([0 * t, 0 * t, 0 * t + sign * math.radians(80)], -1)[:, [1, 2, 0]]
        swing = -0.7 * hip[s] + 0.6 * n[:, 3 + k] + 0.3
        adduct = torch.stack([0 * t, 0 * t, -sign * 0.5 * (n[:, 5 + k] + 0.3)], -1)
        elbow = math.radians(30) + 0.8 * n[:, 7 + k].abs()
        G[:, idx(f"{s}elb")] = compose(adduct, rx(swing), down)
        G[:, idx(f"{s}wri")] = compose(adduct, rx(swing + elbow), down)
    trunk = torch.stack([0.1 * n[:, 9], 0.08 * n[:, 10], 0.15 * n[:, 11]], -1)
    for name in ("belly", "neck", "nose", "lsho", "rsho"):
        G[:, idx(name)] = trunk
    yaw = torch.stack([0 * t, 0 * t, heading], -1)
    q = roma.quat_product(roma.rotvec_to_unitquat(yaw)[:, None], roma.rotvec_to_unitquat(G))
    rest = skeleton.rest_pose().to(torch.float64)
    bones = rest - rest[list(p if p >= 0 else 0 for p in skeleton.parents)]
    offsets = roma.quat_action(q, bones.expand(T, -1, -1), is_normalized=True)
    radius = 1500.0
    root = torch.stack(
        [
            radius * torch.cos(heading - math.pi / 2) * 0 + radius * torch.sin(heading),
            -radius * torch.cos(heading),
            0 * t + 920.0,
        ],
        -1,
    )
    offsets[:, skeleton.root] = root
    return skeleton.chain_sum(offsets)


def studio_motions(seconds: float, seed: int, quick: bool, subjects: int = 2):
    """``[(name, positions (T, J, 3), skeleton, fps)]``: every subject doing walking, acting and
    freestyle (the procedural generator), or the quick motion."""
    sk = Skeleton.preset("totalcapture16")
    if not quick:
        try:
            from fusepose.data.synthetic import motion as gen  # another engineer's generator

            out = []
            for subject in range(1, subjects + 1):
                for i, kind in enumerate(("walking", "acting", "freestyle")):
                    m = gen.generate_sequence(
                        kind,
                        subject=seed * 100 + subject,
                        n_frames=int(seconds * 60),
                        seed=seed * 100 + i,
                        dtype=torch.float64,
                    )
                    out.append((kind, m.positions, m.skeleton, m.fps))
            return out
        except (ImportError, AttributeError, TypeError) as err:
            print(f"(procedural generator unavailable: {err}; using the quick motion)")
    fps = 60.0
    return [("quick", quick_motion(sk, int(seconds * fps), fps, seed), sk, fps)]


def clip_motions(paths: list[str], headings: int = 1):
    """``[(name, positions (T, J, 3), skeleton, fps)]`` of real clips at 60 fps, centred, each
    at ``headings`` headings spread over a quarter turn (the 4-view ring's period)."""
    from pathlib import Path

    from fusepose.data import load_bvh
    from fusepose.data.synthetic.studio import centred, turned

    out = []
    for p in paths:
        clip = load_bvh(p, "totalcapture16", subject=Path(p).stem)
        clip = centred(clip.resample(60.0) if clip.fps != 60.0 else clip)
        for h in range(headings):
            placed = turned(clip, 90.0 * h / headings)
            out.append((Path(p).stem, placed.positions, clip.skeleton, clip.fps))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--subjects", type=int, default=2)
    ap.add_argument("--quick-motion", action="store_true")
    ap.add_argument("--stride", type=int, default=1, help="film every n-th frame (demo test: 8)")
    ap.add_argument("--bvh", action="append", default=[], help="a real clip (repeat per file)")
    ap.add_argument("--headings", type=int, default=4, help="headings per clip (1: the file's)")
    args = ap.parse_args()
    cams = studio_rig(seed=args.seed)
    P = stack_projections(cams)
    by_kind: dict[str, list[torch.Tensor]] = {}
    all_err = []
    if args.bvh:
        motions = clip_motions(args.bvh, args.headings)
    else:
        motions = studio_motions(args.seconds, args.seed, args.quick_motion, args.subjects)
    motions = [(n, x[:: args.stride], sk, fps / args.stride) for n, x, sk, fps in motions]
    for name, x, sk, fps in motions:
        det = simulate_detections(x, sk, cams, seed=args.seed, fps=fps)
        X = triangulate(det.points, P, det.confidences)
        err = (X - x).norm(dim=-1)  # (T, J)
        all_err.append(err)
        occ = det.occluded.double().mean().item()
        swp = det.swapped.double().mean().item()
        print(
            f"{name}: {x.shape[0]} frames, MPJPE {err.nanmean():.1f} mm, occluded {occ:.1%}, "
            f"swapped {swp:.2%}"
        )
        by_kind.setdefault(name, []).append(err)
    print(
        "per sequence kind: "
        + ", ".join(f"{k} {torch.cat(v).nanmean():.1f} mm" for k, v in by_kind.items())
    )
    print("paper AlgTri (seen/unseen): walking 9.6/24.1, acting 15.3/30.6, freestyle 30.9/61.3")
    err = torch.cat(all_err)
    sk = motions[0][2]
    kinds = {k: torch.cat(v) for k, v in by_kind.items()}
    head = " ".join(f"{k:>9}" for k in kinds)
    print(f"\n{'joint':>6} {head} {'studio':>8} {'paper':>7} {'ratio':>6}")
    for j, n in enumerate(sk.names):
        ours = err[:, j].nanmean().item()
        ref = PAPER.get(n)
        cols = " ".join(f"{e[:, j].nanmean().item():9.1f}" for e in kinds.values())
        print(
            f"{n:>6} {cols} {ours:8.1f} {ref if ref else float('nan'):7.1f} "
            f"{ours / ref if ref else float('nan'):6.2f}"
        )
    joints = [sk.index(n) for n in PAPER]
    ours = err[:, joints].nanmean().item()
    pad = " " * (10 * len(kinds))
    print(
        f"{'mean15':>6} {pad}{ours:8.1f} {sum(PAPER.values()) / len(PAPER):7.1f}  "
        "(paper's 15 joints)"
    )
    print(
        f"{'all':>6} {pad}{err.nanmean().item():8.1f} {PAPER_AVERAGE:7.1f}  (paper's 'Average' row)"
    )


if __name__ == "__main__":
    main()
