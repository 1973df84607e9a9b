"""Crops per second of the capsule renderer: tiled (default) against the dense reference.

    .venv/bin/python benchmarks/render_throughput.py [--poses 64] [--sizes 128 192 256 320]

Renders ``poses`` frames of a procedural motion in the 4 default studio views at each crop size,
once with ``method="tiled"`` and once with the plain ``method="dense"`` (every capsule tested at
every pixel), checks that both give the same part map, and prints crops/s with the ratio.
"""

from __future__ import annotations

import argparse
import time

import torch

from fusepose.data.synthetic.procedural import generate_sequence
from fusepose.data.synthetic.render import render_crops
from fusepose.data.synthetic.rig import studio_rig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=64)
    ap.add_argument("--sizes", type=int, nargs="+", default=[128, 192, 256, 320])
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    seq = generate_sequence("freestyle", n_frames=args.poses, seed=0, dtype=torch.float64)
    cams = studio_rig()
    n_crops = args.poses * len(cams)
    print(
        f"{n_crops} crops per run ({args.poses} poses x {len(cams)} views), "
        f"{torch.get_num_threads()} threads"
    )
    print(f"{'size':>5} {'tiled crops/s':>14} {'dense crops/s':>14} {'ratio':>6} {'same':>6}")
    for size in args.sizes:
        rates, outs = {}, {}
        for method in ("tiled", "dense"):
            render_crops(seq.positions[:2], seq.skeleton, cams, size=size, method=method)  # warm
            t0 = time.perf_counter()
            outs[method] = render_crops(seq.positions, seq.skeleton, cams, size=size, method=method)
            rates[method] = n_crops / (time.perf_counter() - t0)
        same = (outs["tiled"].parts == outs["dense"].parts).double().mean().item()
        print(
            f"{size:>5} {rates['tiled']:14.0f} {rates['dense']:14.0f} "
            f"{rates['tiled'] / rates['dense']:6.1f} {same:6.2%}"
        )


if __name__ == "__main__":
    main()
