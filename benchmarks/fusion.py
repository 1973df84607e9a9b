"""NaiveFuse / KineFuse throughput against a per-frame loop reference.

The reference fuses one frame at a time with the same library calls (what a straightforward
port of Alg. 1 does); fusepose fuses the whole batch in one call.

    python benchmarks/fusion.py [--sizes 1 64 4096 65536] [--no-compile]

16 joints, 8 IMUs (limbs8), float32, CPU. Prints frames per second and the ratio to the loop.
Variants: ``eager`` (the public functions; from ``fusepose._tuning.LARGE_MIN`` frames KineFuse
runs its one kernel, IK, screening and FK, on batch-last blocks of frames) and ``compiled``
(``compiled_kine_fuse``: that block kernel under ``torch.compile``, checks outside it; NaiveFuse
under plain ``torch.compile``).
"""

from __future__ import annotations

import argparse
import time

import roma
import torch

from _timing import print_table, seconds_per_call
from fusepose import Skeleton, forward_kinematics, kine_fuse, naive_fuse
from fusepose.fusion.kinematic import compiled_kine_fuse
from fusepose.imu import resolve_imu_joints


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 4096, 65536])
    ap.add_argument("--loop-frames", type=int, default=64, help="frames timed for the loop")
    ap.add_argument("--no-compile", action="store_true")
    args = ap.parse_args()
    torch.manual_seed(0)
    s = Skeleton.preset("totalcapture16")
    rest = s.rest_pose()
    joints = resolve_imu_joints(s, "limbs8")
    fusions = {"NaiveFuse": naive_fuse, "KineFuse": kine_fuse}
    variants = {"eager": fusions}
    if not args.no_compile:
        start = time.perf_counter()
        compiled = {
            "NaiveFuse": torch.compile(naive_fuse, dynamic=True),
            "KineFuse": compiled_kine_fuse,
        }
        for B in (1, 8):  # sizes 1 and >1: two graphs under dynamic shapes
            L = roma.random_unitquat((B, 16))
            P, G = forward_kinematics(L, rest, s, return_global=True)
            for f in compiled.values():
                f(P, G[:, list(joints)], joints, rest, s)
        print(f"torch.compile warm-up: {time.perf_counter() - start:.1f} s (once per process)")
        variants["compiled"] = compiled
    rows = []
    with torch.inference_mode():
        n = args.loop_frames
        L = roma.random_unitquat((n, 16))
        P, G = forward_kinematics(L, rest, s, return_global=True)
        P_vis, G_imu = P + torch.randn_like(P) * 20, G[:, list(joints)]
        ref = {
            name: seconds_per_call(
                lambda f=f: [f(P_vis[i], G_imu[i], joints, rest, s) for i in range(n)]
            )
            / n
            for name, f in fusions.items()
        }
        for B in args.sizes:
            L = roma.random_unitquat((B, 16))
            P, G = forward_kinematics(L, rest, s, return_global=True)
            P_vis, G_imu = P + torch.randn_like(P) * 20, G[:, list(joints)]
            for variant, fs in variants.items():
                for name, f in fs.items():
                    t = seconds_per_call(lambda f=f, P=P_vis, G=G_imu: f(P, G, joints, rest, s))
                    rows.append(
                        [
                            name,
                            str(B),
                            variant,
                            f"{B / t / 1e6:.3f}",
                            f"{t * 1e6:.1f}",
                            f"{1 / ref[name] / 1e6:.4f}",
                            f"{ref[name] * B / t:.1f}x",
                        ]
                    )
    rows.sort(key=lambda r: (r[0], int(r[1])))
    print(f"threads: {torch.get_num_threads()}, torch {torch.__version__}")
    print_table(
        ["fusion", "frames", "fusepose", "M frames/s", "us/call", "loop M frames/s", "vs loop"],
        rows,
    )


if __name__ == "__main__":
    main()
