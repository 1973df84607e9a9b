"""How well ``fusepose.capture.camera_sync.camera_offsets`` finds cameras' frame offsets, on studio
detections (realistic noise, occlusions, left/right swaps; the studio rig's 4 cameras).

    python benchmarks/camera_sync.py --seeds 3 4 5 6 --frames 900   # 30 s at 30 fps
    python benchmarks/camera_sync.py --seeds 7 8 --frames 300       # 10 s

For each motion (walking, acting, freestyle) and seed: random offsets of -12..12 frames for
cameras 2-4 (none on the first seed), the detections shifted so, the offsets searched over
+-15 frames. Prints the offsets found against the true ones (relative to camera 1), the median
reprojection error before and after, and how many were exact. The method was designed on seeds
0-2 (30 s); other seeds are held out.
"""

from __future__ import annotations

import argparse

import torch

from fusepose.capture.camera_sync import camera_offsets
from fusepose.data.synthetic.detections import simulate_detections
from fusepose.data.synthetic.procedural import generate_sequence, make_subjects
from fusepose.data.synthetic.rig import studio_rig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 4, 5, 6])
    ap.add_argument("--frames", type=int, default=900)
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args()
    g = torch.Generator().manual_seed(0)
    exact = total = 0
    for kind in ("walking", "acting", "freestyle"):
        for seed in args.seeds:
            subject = make_subjects(1, seed=seed)[0]
            seq = generate_sequence(kind, subject, args.frames, args.fps, seed, torch.float64)
            cams = studio_rig(seed=seed)
            V = len(cams)
            true = torch.randint(-12, 13, (V,), generator=g)
            true[0] = 0
            if seed == args.seeds[0]:
                true[:] = 0
            det = simulate_detections(seq.positions, seq.skeleton, cams, seed=seed, fps=args.fps)
            T = det.points.shape[0]
            pts, conf = det.points.clone(), det.confidences.clone()
            for v in range(V):  # camera v's frame t + true[v] shows camera 1's moment t
                idx = (torch.arange(T) - int(true[v])).clamp(0, T - 1)
                pts[:, v], conf[:, v] = det.points[idx, v], det.confidences[idx, v]
            uv = torch.stack([c.undistort_points(pts[:, v]) for v, c in enumerate(cams)], 1)
            found, before, after = camera_offsets(uv, conf, cams, 15)
            rel = (found - found[0]).tolist()
            ok = rel == true.tolist()
            exact, total = exact + ok, total + 1
            print(
                f"{kind:9s} seed {seed}: true {true.tolist()}, found {rel}, "
                f"{before:.1f} -> {after:.1f} px {'exact' if ok else 'OFF'}"
            )
    print(f"{exact} of {total} exact")


if __name__ == "__main__":
    main()
