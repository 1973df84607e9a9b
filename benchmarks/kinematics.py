"""FK / IK throughput: fusepose's batched layers against per-joint-loop references.

The references are the loops of ``fusepose.kinematics.reference``, joints visited one by one in
topological order: FK as SMPL-family models chain it (one 4x4 rigid transform and one batched
matrix product per joint; the "vs loop" column), the plain 3x3 loop (rotation and offset
products per joint; "vs 3x3 loop"); IK as Rodrigues' minimal rotation per bone. Both FK loops
are checked against fusepose's result first.

    python benchmarks/kinematics.py [--sizes 1 64 4096 65536] [--no-compile] [--device cpu]

Prints frames per second (16 joints, float32) for fusepose's variants and the references, and
the ratios:

- ``eager``: the public functions (the batch-first kernels below ``fusepose._tuning.LARGE_MIN``
  frames, the batch-last ones from there up);
- ``eager batch-first`` / ``eager batch-last``: each layout forced, to show the crossover (it
  sets ``LARGE_MIN``; ``BLOCK`` is set by the 65536-frame rows);
- ``compiled``: ``compiled_forward_kinematics`` / ``compiled_inverse_kinematics`` (checks eager,
  the batch-last block kernel under ``torch.compile(dynamic=True)``).

Measured figures, with the commands that gave them, are in ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import time

import roma
import torch

import fusepose._tuning as tuning
from _timing import print_table, seconds_per_call
from fusepose import Skeleton, forward_kinematics, inverse_kinematics
from fusepose import kinematics as K
from fusepose.kinematics import reference


def reference_fk(L, rest, skeleton, root):
    return reference.forward_kinematics_rigid(L, rest, skeleton, root)


def reference_fk_3x3(L, rest, skeleton, root):
    return reference.forward_kinematics(L, rest, skeleton, root)[0]


def reference_ik(P, rest, skeleton):
    return reference.inverse_kinematics(P, rest, skeleton)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 4096, 65536])
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    dev = torch.device(args.device)
    torch.manual_seed(0)
    s = Skeleton.preset("totalcapture16")
    rest = s.rest_pose().to(dev)
    fk, ik = forward_kinematics, inverse_kinematics
    variants = {"eager": (fk, ik)}
    for name, large in (("eager batch-first", False), ("eager batch-last", True)):
        variants[name] = (
            lambda L, r, s, root, u=large: K.fk(L, r, root, s, u, need_global=False)[0],
            lambda P, r, s, u=large: K.canonical_ik(P, r, s, u, need_global=False)[0],
        )
    if not args.no_compile:
        start = time.perf_counter()
        cfk, cik = K.compiled_forward_kinematics, K.compiled_inverse_kinematics
        # smaller calls run eagerly; two sizes: one dynamic graph
        for B in (tuning.LARGE_MIN, 2 * tuning.LARGE_MIN):
            L = roma.random_unitquat((B, 16), device=dev)
            cik(cfk(L, rest, s), rest, s)
        print(f"torch.compile warm-up: {time.perf_counter() - start:.1f} s (once per process)")
        variants["compiled"] = (cfk, cik)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    rows = []
    with torch.inference_mode():
        for B in args.sizes:
            L = roma.random_unitquat((B, 16), device=dev)
            root = torch.randn(B, 3, device=dev)
            P = fk(L, rest, s, root)
            ref = {
                "FK": seconds_per_call(
                    lambda L=L, root=root: (reference_fk(L, rest, s, root), sync())
                ),
                "IK": seconds_per_call(lambda P=P: (reference_ik(P, rest, s), sync())),
            }
            t_3x3 = seconds_per_call(
                lambda L=L, root=root: (reference_fk_3x3(L, rest, s, root), sync())
            )
            for name, (f, i) in variants.items():
                t = {
                    "FK": seconds_per_call(
                        lambda f=f, L=L, root=root: (f(L, rest, s, root), sync())
                    ),
                    "IK": seconds_per_call(lambda i=i, P=P: (i(P, rest, s), sync())),
                }
                for op in ("FK", "IK"):
                    rows.append(
                        [
                            op,
                            str(B),
                            name,
                            f"{B / t[op] / 1e6:.3f}",
                            f"{t[op] * 1e6:.1f}",
                            f"{B / ref[op] / 1e6:.3f}",
                            f"{ref[op] / t[op]:.1f}x",
                            f"{t_3x3 / t[op]:.1f}x" if op == "FK" else "",
                        ]
                    )
            if B == args.sizes[0]:
                for ref_fn in (reference_fk, reference_fk_3x3):
                    err = (ref_fn(L, rest, s, root) - P).abs().max().item()
                    assert err < 1e-2, f"{ref_fn.__name__} disagrees with fusepose by {err} mm"
            rows.append(
                [
                    "FK",
                    str(B),
                    "(3x3 loop)",
                    f"{B / t_3x3 / 1e6:.3f}",
                    f"{t_3x3 * 1e6:.1f}",
                    "",
                    "",
                    "",
                ]
            )
    rows.sort(key=lambda r: (r[0], int(r[1])))
    print(f"device: {dev}, threads: {torch.get_num_threads()}, torch {torch.__version__}")
    print_table(
        [
            "op",
            "frames",
            "fusepose",
            "M frames/s",
            "us/call",
            "loop M frames/s",
            "vs loop",
            "vs 3x3 loop",
        ],
        rows,
    )


if __name__ == "__main__":
    main()
