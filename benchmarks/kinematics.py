"""FK / IK throughput: fusepose's batched layers against per-joint-loop references.

The references do the same maths the way body-model libraries do it, joints visited one by one
in topological order: FK as SMPL-family models chain it (one 4x4 rigid transform and one batched
matrix product per joint; the "vs loop" column), and a leaner 3x3 loop (rotation and offset
products per joint; "vs 3x3 loop"); IK as Rodrigues' minimal rotation per bone. Both FK loops
are checked against fusepose's result first.

    python benchmarks/kinematics.py [--sizes 1 64 4096 65536] [--no-compile] [--device cpu]

Prints frames per second (16 joints, float32) for fusepose's variants and the references, and
the ratios:

- ``eager``: the public functions (the few-op batch-first formulation below ``_LARGE_MIN``
  frames, the batch-last kernel of ``fusepose._fastkin`` from there up);
- ``eager few-op`` / ``eager batch-last``: each formulation forced, to show the crossover;
- ``compiled``: ``compiled_forward_kinematics`` / ``compiled_inverse_kinematics`` (checks eager,
  the batch-last block kernel under ``torch.compile(dynamic=True)``).
"""

from __future__ import annotations

import argparse
import time

import roma
import torch

from _timing import print_table, seconds_per_call
from fusepose import Skeleton, forward_kinematics, inverse_kinematics
from fusepose import kinematics as K


def _rest_bones(rest, skeleton):
    return rest - rest[list(p if p >= 0 else i for i, p in enumerate(skeleton.parents))]


def reference_fk(L, rest, skeleton, root):
    """Per-joint loop as SMPL-family body models chain it: one 4x4 rigid transform per joint,
    one batched matrix product per joint. Joint ``j`` owns bone ``pa(j) -> j`` (DESIGN.md), so
    its transform is ``[L_j | L_j r_j]``: ``T_j = T_pa [L_j | L_j r_j]`` gives ``G_j`` and
    ``p_j = p_pa + G_j r_j``."""
    B, J = L.shape[:2]
    R = roma.unitquat_to_rotmat(L)
    T = torch.zeros(B, J, 4, 4, dtype=L.dtype, device=L.device)
    T[..., :3, :3] = R
    T[..., :3, 3] = (R @ _rest_bones(rest, skeleton)[..., None])[..., 0]
    T[:, skeleton.root, :3, 3] = root
    T[..., 3, 3] = 1.0
    chain = [None] * J
    for j in skeleton.topological_order:
        pa = skeleton.parents[j]
        chain[j] = T[:, j] if pa < 0 else chain[pa] @ T[:, j]
    return torch.stack(chain, 1)[..., :3, 3]


def reference_fk_3x3(L, rest, skeleton, root):
    """A leaner per-joint loop: ``G_j = G_pa R_j`` and ``p_j = p_pa + G_j r_j`` (3x3 products)."""
    R = roma.unitquat_to_rotmat(L)
    rest_bones = _rest_bones(rest, skeleton)
    G, P = [None] * skeleton.num_joints, [None] * skeleton.num_joints
    for j in skeleton.topological_order:
        pa = skeleton.parents[j]
        if pa < 0:
            G[j], P[j] = R[:, j], root
        else:
            G[j] = G[pa] @ R[:, j]
            P[j] = P[pa] + (G[j] @ rest_bones[j][:, None])[..., 0]
    return torch.stack(P, 1)


def reference_ik(P, rest, skeleton):
    """Per-joint loop: Rodrigues' minimal rotation for each bone, then ``L_j = G_pa^T G_j``."""
    B = P.shape[0]
    eye = torch.eye(3, dtype=P.dtype).expand(B, 3, 3)
    G, L = [None] * skeleton.num_joints, [None] * skeleton.num_joints
    for j in skeleton.topological_order:
        pa = skeleton.parents[j]
        if pa < 0:
            G[j] = L[j] = eye
            continue
        r = rest[j] - rest[pa]
        b = P[:, j] - P[:, pa]
        r = r / r.norm()
        b = b / b.norm(dim=-1, keepdim=True)
        axis = torch.linalg.cross(r.expand_as(b), b, dim=-1)
        s, c = axis.norm(dim=-1), (b * r).sum(-1)
        k = axis / s.clamp_min(1e-12)[:, None]
        K = torch.zeros(B, 3, 3, dtype=P.dtype)
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
        K = K - K.transpose(1, 2)
        G[j] = eye + s[:, None, None] * K + (1 - c)[:, None, None] * (K @ K)
        L[j] = G[pa].transpose(1, 2) @ G[j]
    return torch.stack(L, 1)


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
    for name, large in (("eager few-op", False), ("eager batch-last", True)):
        variants[name] = (
            lambda L, r, s, root, u=large: K._fk_kernel(*K._fk_args(L, r, s, root), s, u, False)[0],
            lambda P, r, s, u=large: K._ik_kernel(*K._ik_args(P, r, s), s, u, need_global=False)[0],
        )
    if not args.no_compile:
        start = time.perf_counter()
        cfk, cik = K.compiled_forward_kinematics, K.compiled_inverse_kinematics
        for B in (K._LARGE_MIN, 2 * K._LARGE_MIN):  # smaller calls run eagerly; two sizes: one dynamic graph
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
                "FK": seconds_per_call(lambda L=L, root=root: (reference_fk(L, rest, s, root), sync())),
                "IK": seconds_per_call(lambda P=P: (reference_ik(P, rest, s), sync())),
            }
            t_3x3 = seconds_per_call(lambda L=L, root=root: (reference_fk_3x3(L, rest, s, root), sync()))
            for name, (f, i) in variants.items():
                t = {
                    "FK": seconds_per_call(lambda f=f, L=L, root=root: (f(L, rest, s, root), sync())),
                    "IK": seconds_per_call(lambda i=i, P=P: (i(P, rest, s), sync())),
                }
                for op in ("FK", "IK"):
                    rows.append([
                        op, str(B), name, f"{B / t[op] / 1e6:.3f}", f"{t[op] * 1e6:.1f}",
                        f"{B / ref[op] / 1e6:.3f}", f"{ref[op] / t[op]:.1f}x",
                        f"{t_3x3 / t[op]:.1f}x" if op == "FK" else "",
                    ])
            if B == args.sizes[0]:
                for ref_fn in (reference_fk, reference_fk_3x3):
                    err = (ref_fn(L, rest, s, root) - P).abs().max().item()
                    assert err < 1e-2, f"{ref_fn.__name__} disagrees with fusepose by {err} mm"
            rows.append(["FK", str(B), "(3x3 loop)", f"{B / t_3x3 / 1e6:.3f}", f"{t_3x3 * 1e6:.1f}",
                         "", "", ""])
    rows.sort(key=lambda r: (r[0], int(r[1])))
    print(f"device: {dev}, threads: {torch.get_num_threads()}, torch {torch.__version__}")
    print_table(["op", "frames", "fusepose", "M frames/s", "us/call", "loop M frames/s", "vs loop",
                 "vs 3x3 loop"], rows)


if __name__ == "__main__":
    main()
