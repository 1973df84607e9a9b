"""Triangulation throughput: fusepose's batched solvers beside a per-point loop, in the same run.

    .venv/bin/python benchmarks/triangulation.py [--frames 1 64 1024 16384] [--device cpu|cuda]

Realistic data: 4 cameras 3-5 m from a subject, 1920x1080 pixels (~1e3), joints within a metre
(mm ~1e3), 3 px noise, confidences in [0.3, 1]; float32 in and out. Columns:

- ``loop``: plain per-point reference, one ``torch.linalg.svd`` of the confidence-weighted DLT rows
  per point (float64, pixels and mm as given, as the public AlgTri code does); timed on at most
  ``--loop-points`` points, its rate is per point so it does not depend on the batch size.
- ``svd`` / ``eigh`` / ``newton``: ``triangulate(..., method=...)``, all frames x joints at once.
- ``x loop``: newton rate / loop rate. ``err``: largest distance of the float32 newton result to
  the float64 batched SVD of the same system, and of the loop's (unconditioned) SVD to it.

Times are the best of several repeats (the machine is shared), in points per second.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial

import torch

from fusepose import Camera, triangulate
from fusepose.geometry.cameras import stack_projections
from fusepose.geometry.triangulation import (
    CHUNK_POINTS,
    MIN_RAY_ANGLE,
    _normal_matrix,
    _normalizers,
    _ray_test,
    _solve,
    _solve_newton,
)

J, V = 17, 4


def rig(gen: torch.Generator) -> list[Camera]:
    cams = []
    for v in range(V):
        ang = 2 * torch.pi * (v + 0.3 * torch.rand(1, generator=gen).item()) / V
        r = 3000 + 2000 * torch.rand(1, generator=gen).item()
        centre = torch.tensor(
            [r * torch.cos(torch.tensor(ang)), r * torch.sin(torch.tensor(ang)), 1500.0],
            dtype=torch.float64,
        )
        z = torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64) - centre
        z = z / z.norm()
        x = torch.linalg.cross(z, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        x = x / x.norm()
        R = torch.stack([x, torch.linalg.cross(z, x), z])
        K = torch.tensor([[1400.0, 0, 960], [0, 1400, 540], [0, 0, 1]], dtype=torch.float64)
        cams.append(Camera(K, R, -R @ centre, name=f"cam{v}"))
    return cams


def data(frames: int, cams: list[Camera], gen: torch.Generator):
    X = torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64) + 1000 * (
        torch.rand(frames, J, 3, generator=gen, dtype=torch.float64) - 0.5
    )
    uv = torch.stack([c.project(X) for c in cams], dim=-3)
    uv = uv + 3 * torch.randn(uv.shape, generator=gen, dtype=torch.float64)
    conf = 0.3 + 0.7 * torch.rand(frames, V, J, generator=gen, dtype=torch.float64)
    return uv, conf


def loop_reference(uv: torch.Tensor, P: torch.Tensor, conf: torch.Tensor) -> torch.Tensor:
    """One SVD a point: ``uv (N, V, J, 2)``, ``P (V, 3, 4)``, ``conf (N, V, J)`` -> ``(N, J, 3)``"""
    out = torch.empty(uv.shape[0], uv.shape[2], 3, dtype=torch.float64)
    for n in range(uv.shape[0]):
        for j in range(uv.shape[2]):
            A = torch.cat(
                [
                    conf[n, v, j] * (uv[n, v, j, :, None] * P[v, 2:3] - P[v, :2])
                    for v in range(uv.shape[1])
                ]
            )
            Xh = torch.linalg.svd(A)[2][-1]
            out[n, j] = Xh[:3] / Xh[3]
    return out


def best_time(fn: Callable[[], object], sync: Callable[[], None], budget: float = 1.0) -> float:
    fn()
    sync()
    best, start = float("inf"), time.perf_counter()
    for i in range(100):
        t0 = time.perf_counter()
        fn()
        sync()
        best = min(best, time.perf_counter() - t0)
        if time.perf_counter() - start > budget and i >= 2:
            break
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, nargs="+", default=[1, 64, 1024, 16384])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    ap.add_argument("--loop-points", type=int, default=1024)
    ap.add_argument(
        "--dense-max-points",
        type=int,
        default=17408,
        help="skip the slow svd/eigh columns above this many points",
    )
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    gen = torch.Generator().manual_seed(0)
    cams = rig(gen)
    P64 = stack_projections(cams)
    print(
        f"device {dev}, torch {torch.__version__}, {torch.get_num_threads()} CPU threads; "
        f"{V} views x {J} joints; points/s (best of repeats)"
    )
    head = (
        f"{'frames':>7} {'points':>8} {'loop':>9} {'svd':>10} {'eigh':>10} {'newton':>10} "
        f"{'x loop':>7} {'err newton':>11} {'err loop':>9}"
    )
    print(head)
    print("-" * len(head))
    loop_rate = None
    for frames in args.frames:
        uv64, conf64 = data(frames, cams, gen)
        n = frames * J
        if loop_rate is None:
            k = max(1, min(frames, args.loop_points // J))
            run = partial(loop_reference, uv64[:k], P64, conf64[:k])
            t = best_time(run, sync, budget=0.5)
            loop_rate = k * J / t
        uv, conf, P = uv64.float().to(dev), conf64.float().to(dev), P64.float().to(dev)
        rates = {}
        for method in ("svd", "eigh", "newton"):
            if method != "newton" and n > args.dense_max_points:
                rates[method] = float("nan")
                continue
            t = best_time(partial(triangulate, uv, P, conf, method=method), sync)
            rates[method] = n / t
        ref = triangulate(uv.double(), P.double(), conf.double(), method="svd").cpu()
        ours = triangulate(uv, P, conf).cpu()
        assert ours.dtype == torch.float32
        err = (ours.double() - ref).norm(dim=-1).max().item()
        k = max(1, min(frames, 64))
        err_loop = (loop_reference(uv64[:k], P64, conf64[:k]) - ref[:k]).norm(dim=-1).max().item()
        print(
            f"{frames:>7} {n:>8} {loop_rate:>9.3g} {rates['svd']:>10.3g} {rates['eigh']:>10.3g} "
            f"{rates['newton']:>10.3g} {rates['newton'] / loop_rate:>7.0f} {err:>9.4f}mm "
            f"{err_loop:>7.3f}mm"
        )

    breakdown(uv, P, conf, sync)


def breakdown(uv: torch.Tensor, P: torch.Tensor, conf: torch.Tensor, sync) -> None:
    """Where the time of ``triangulate`` goes: the stages on one block of ``CHUNK_POINTS``."""
    frames = max(1, CHUNK_POINTS // J)
    uv, conf = uv[:frames], conf[:frames]
    n = uv.shape[0] * J
    x = uv.double()
    w = conf.double()
    Pn, pp, f, sim, centres = _normalizers(P.double())
    xn = (x - pp[..., None, :]) / f[..., None, None]
    M = _normal_matrix(xn, w, Pn)
    used = w > 0
    stages = {
        "triangulate (whole call)": partial(triangulate, uv, P, conf),
        "float32 -> float64, normalised pixels": lambda: (
            (uv.double() - pp[:, None]) / f[:, None, None]
        ),
        "normal matrices A^T A (one GEMM)": partial(_normal_matrix, xn, w, Pn),
        "Newton solve (closed-form 3x3)": partial(_solve_newton, M),
        "normal matrices + solve + validity": partial(
            _solve, xn, w, Pn, sim, centres, used, "newton", _ray_test(MIN_RAY_ANGLE, centres)
        ),
    }
    print(f"\nwhere the time goes, one block of {n} points:")
    for name, fn in stages.items():
        t = best_time(fn, sync)
        print(f"  {name:<40} {t * 1e3:8.2f} ms")


if __name__ == "__main__":
    main()
