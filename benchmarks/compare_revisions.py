"""FK, IK, fusion and triangulation speed of this checkout against an earlier revision.

On a shared CPU wall-clock figures of separate runs differ by far more than the few per cent a
change must be checked against. This script imports the earlier revision's package next to the
current one (extracted with ``git archive`` and renamed ``fusepose_base``), times every case of
both alternately, as CPU time of the process, and keeps the best of several rounds: other
processes on the machine then cost both sides alike.

    python benchmarks/compare_revisions.py --base REV [--sizes 1 64 4096 65536] [--rounds 7]
        [--compile]

Prints microseconds per call (16 joints, float32, one thread advised: ``OMP_NUM_THREADS=1``)
before and after, and their ratio. ``--compile`` times the compiled variants instead of the
eager ones (each revision compiles its own kernels first).
"""

from __future__ import annotations

import argparse
import importlib
import io
import math
import re
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import roma
import torch

REPO = Path(__file__).resolve().parents[1]


def _extract(rev: str, into: Path) -> None:
    """The revision's ``src/fusepose`` as the package ``fusepose_base`` under ``into``."""
    data = subprocess.run(
        ["git", "archive", rev, "src/fusepose"], cwd=REPO, check=True, capture_output=True
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    package = into / "fusepose_base"
    (into / "src" / "fusepose").rename(package)
    for path in package.rglob("*.py"):
        text = path.read_text()
        text = re.sub(r"\bfusepose\.", "fusepose_base.", text)
        text = re.sub(r"\b(from|import) fusepose\b(?!_)", r"\1 fusepose_base", text)
        path.write_text(text)


def _cpu_seconds_per_call(fn, min_time: float = 0.05) -> float:
    fn()
    start, n = time.process_time(), 0
    while True:
        fn()
        n += 1
        spent = time.process_time() - start
        if spent >= min_time:
            return spent / n


def _ring_projections(views: int = 4) -> torch.Tensor:
    """``(V, 3, 4)`` float64 pinhole cameras on a 3.5 m ring, 1.6 m high, aimed at 1 m height."""
    out = []
    for v in range(views):
        a = 2 * math.pi * v / views + 0.3
        eye = torch.tensor([3500 * math.cos(a), 3500 * math.sin(a), 1600.0], dtype=torch.float64)
        fwd = torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64) - eye
        fwd = fwd / fwd.norm()
        right = torch.linalg.cross(fwd, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        right = right / right.norm()
        R = torch.stack([right, torch.linalg.cross(fwd, right), fwd])
        K = torch.tensor([[1500.0, 0, 960], [0, 1500.0, 540], [0, 0, 1]], dtype=torch.float64)
        out.append(K @ torch.cat([R, (-R @ eye)[:, None]], dim=1))
    return torch.stack(out)


def _cases(package, sizes, compiled: bool) -> dict:
    name = package.__name__
    kinematics = importlib.import_module(f"{name}.kinematics")
    fusion = importlib.import_module(f"{name}.fusion.kinematic")
    joints = importlib.import_module(f"{name}.imu").resolve_imu_joints
    s = package.Skeleton.preset("totalcapture16")
    rest, imu_joints = s.rest_pose(), joints(s, "limbs8")
    naive = torch.compile(package.naive_fuse, dynamic=True) if compiled else package.naive_fuse
    cams = _ring_projections()
    cases = {}
    for frames in sizes:
        torch.manual_seed(frames)
        L, root = roma.random_unitquat((frames, 16)), torch.randn(frames, 3)
        P, G = package.forward_kinematics(L, rest, s, return_global=True)
        P_vis, G_imu = P + 20 * torch.randn(P.shape), G[:, list(imu_joints)]
        fk = kinematics.compiled_forward_kinematics if compiled else package.forward_kinematics
        ik = kinematics.compiled_inverse_kinematics if compiled else package.inverse_kinematics
        kf = fusion.compiled_kine_fuse if compiled else package.kine_fuse
        variant = "compiled" if compiled else "eager"
        cases[(f"FK {variant}", frames)] = lambda L=L, r=root, fk=fk: fk(L, rest, s, r)
        if not compiled:
            cases[("FK eager, G too", frames)] = lambda L=L, r=root: package.forward_kinematics(
                L, rest, s, r, return_global=True
            )
        cases[(f"IK {variant}", frames)] = lambda P=P, ik=ik: ik(P, rest, s)
        cases[(f"KineFuse {variant}", frames)] = lambda P=P_vis, Q=G_imu, kf=kf: kf(
            P, Q, imu_joints, rest, s
        )
        cases[(f"NaiveFuse {variant}", frames)] = lambda P=P_vis, Q=G_imu: naive(
            P, Q, imu_joints, rest, s
        )
        if not compiled:  # triangulation (float64 DLT, 4 views) of as many points as FK's joints
            X = P.double() + torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64)
            Xh = torch.cat([X, torch.ones_like(X[..., :1])], -1)
            x = torch.einsum("vij,fkj->fvki", cams, Xh)
            uv = x[..., :2] / x[..., 2:] + 2 * torch.randn(*x.shape[:-1], 2, dtype=torch.float64)
            conf = 0.3 + 0.7 * torch.rand(uv.shape[:-1], dtype=torch.float64)
            cases[("triangulate", frames)] = lambda uv=uv, c=conf: package.triangulate(uv, cams, c)
    return cases


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the git revision to compare against")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 4096, 65536])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--compile", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        _extract(args.base, Path(tmp))
        sys.path.insert(0, tmp)
        import fusepose_base

        import fusepose

        with torch.inference_mode():
            sides = [_cases(p, args.sizes, args.compile) for p in (fusepose_base, fusepose)]
            for cases in sides:
                for fn in cases.values():
                    fn()  # compile, warm up
            best = {key: [float("inf")] * 2 for key in sides[0]}
            for r in range(args.rounds):
                order = (0, 1) if r % 2 == 0 else (1, 0)
                for key in best:
                    for i in order:
                        best[key][i] = min(best[key][i], _cpu_seconds_per_call(sides[i][key]))
    print(f"base {args.base}, threads: {torch.get_num_threads()}, torch {torch.__version__}")
    print("| case | frames | before us | after us | after / before |")
    print("|---|---:|---:|---:|---:|")
    for (case, frames), (before, after) in best.items():
        print(
            f"| {case} | {frames} | {before * 1e6:.1f} | {after * 1e6:.1f} | {after / before:.3f} |"
        )


if __name__ == "__main__":
    main()
