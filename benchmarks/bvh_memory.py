"""Peak memory of ``read_bvh`` on a large generated BVH, as a ratio to the file size.

    .venv/bin/python benchmarks/bvh_memory.py [--mb 200] [--keep PATH]

Writes a BVH of about ``--mb`` MB (a 31-joint rig of the CMU layout: 96 channels, 6 decimals),
then reads it in a fresh process and reports that process's peak resident memory (``ru_maxrss``)
above the same process's resident memory just before the call (imports done), beside two plain
references measured in the same run: the size of the file and of the result tensors
(positions and rotations, float32). Memory, unlike time, does not depend on the machine's load.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

JOINTS = 31


def write_bvh(path: Path, megabytes: float, seed: int = 0) -> int:
    """A chain-and-branches rig of ``JOINTS`` joints, frames until the file reaches the size."""
    lines = [
        "HIERARCHY",
        "ROOT Hips",
        "{",
        "\tOFFSET 0 0 0",
        "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation",
    ]
    depth = 1
    for j in range(1, JOINTS):
        pad = "\t" * depth
        lines += [
            f"{pad}JOINT j{j}",
            pad + "{",
            f"{pad}\tOFFSET 0 {2.0 + j % 3} 0",
            f"{pad}\tCHANNELS 3 Zrotation Yrotation Xrotation",
        ]
        depth += 1
        if j % 6 == 0:  # close a limb: End Site, then back to the root
            lines += [f"{pad}\tEnd Site", pad + "\t{", f"{pad}\t\tOFFSET 0 1 0", pad + "\t}"]
            while depth > 1:
                depth -= 1
                lines.append("\t" * depth + "}")
    while depth > 1:
        depth -= 1
        lines.append("\t" * depth + "}")
    lines.append("}")
    channels = 6 + 3 * (JOINTS - 1)
    rng = np.random.default_rng(seed)
    row = " ".join(["%.6f"] * channels)
    block = rng.uniform(-40, 40, (1000, channels))
    line_bytes = len((row % tuple(block[0])).encode()) + 1
    frames = max(1, int(megabytes * 1e6 / line_bytes))
    with open(path, "w", newline="\n") as fh:
        fh.write("\n".join(lines) + f"\nMOTION\nFrames: {frames}\nFrame Time: 0.008333\n")
        for start in range(0, frames, len(block)):
            n = min(len(block), frames - start)
            fh.write("\n".join(row % tuple(r) for r in block[:n]) + "\n")
    return frames


_CHILD = """
import resource, sys, torch
from fusepose.data.bvh import read_bvh
def rss():  # resident now (Linux), else the peak so far
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
before = rss()
m = read_bvh(sys.argv[1])
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
out = (
    m.positions.numel() * m.positions.element_size()
    + m.rotations.numel() * m.rotations.element_size()
)
print(before, after, out, m.num_frames)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=200.0, help="size of the generated file, MB")
    ap.add_argument("--keep", type=Path, help="write the file here and keep it")
    args = ap.parse_args()
    folder = tempfile.mkdtemp()
    path = args.keep or Path(folder) / "large.bvh"
    try:
        frames = write_bvh(path, args.mb)
        size = path.stat().st_size
        res = subprocess.run(
            [sys.executable, "-c", _CHILD, str(path)],
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        before, after, out, n = (int(v) for v in res.stdout.split())
        assert n == frames
        peak = max(after - before, 0)
        print(f"file {size / 1e6:.0f} MB, {frames} frames x {6 + 3 * (JOINTS - 1)} channels")
        print(f"result tensors {out / 1e6:.0f} MB (float32 positions + rotations)")
        print(
            f"read_bvh peak above its start: {peak / 1e6:.0f} MB = {peak / size:.2f} x the file, "
            f"{peak / out:.2f} x the result"
        )
    finally:
        if args.keep is None:
            Path(path).unlink(missing_ok=True)
        os.rmdir(folder) if not os.listdir(folder) else None


if __name__ == "__main__":
    main()
