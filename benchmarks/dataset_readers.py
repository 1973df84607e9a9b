"""Total Capture readers' throughput against a plain, unchecked numpy parse of the same files.

    python benchmarks/dataset_readers.py [--frames 6000]

Writes one sequence's ``gt_skel_gbl_pos.txt`` and ``_Xsens.sensors`` of random numbers in the
exact formats into a temporary folder, then times :func:`read_gt_positions` and
:func:`read_sensors` (which check every line and name the file and line on an error) against
the reference: the whole file split on whitespace into one float array, no checks. Prints frames
per second and the ratio to the reference. DATASETS.md's run-time estimate comes from here.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from _timing import print_table, seconds_per_call
from fusepose.data.totalcapture import SENSOR_NAMES, VICON_JOINTS, read_gt_positions, read_sensors


def _write(folder: Path, frames: int) -> tuple[Path, Path]:
    rng = np.random.default_rng(0)
    pos = folder / "gt_skel_gbl_pos.txt"
    rows = ["\t".join(VICON_JOINTS) + "\t"]
    for row in rng.normal(0, 30, (frames, len(VICON_JOINTS), 3)):
        rows.append("\t".join(" ".join(f"{v:.6f}" for v in c) for c in row) + "\t")
    pos.write_text("\n".join(rows) + "\n")
    sensors = folder / "s1_walking2_Xsens.sensors"
    lines = [f"{len(SENSOR_NAMES)}\t{frames}"]
    for f in range(frames):
        lines.append(str(f + 1))
        for name, q in zip(SENSOR_NAMES, rng.normal(size=(len(SENSOR_NAMES), 7)), strict=True):
            q[:4] /= np.linalg.norm(q[:4])
            lines.append(name + "\t" + "\t".join(f"{v:.6f}" for v in q))
    sensors.write_text("\n".join(lines) + "\n")
    return pos, sensors


def _plain_positions(path: Path) -> np.ndarray:
    text = path.read_text()
    body = text.split("\n", 1)[1]
    return np.array(body.split(), dtype=np.float64)


def _plain_sensors(path: Path) -> np.ndarray:
    words = path.read_text().split()
    return np.array([w for w in words[2:] if not w[0].isalpha()], dtype=np.float64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        pos, sensors = _write(Path(tmp), args.frames)
        rows = []
        for name, ours, plain in (
            ("gt_skel_gbl_pos.txt", lambda: read_gt_positions(pos), lambda: _plain_positions(pos)),
            (".sensors", lambda: read_sensors(sensors), lambda: _plain_sensors(sensors)),
        ):
            t_ours = seconds_per_call(ours, min_time=0.2, repeats=3)
            t_plain = seconds_per_call(plain, min_time=0.2, repeats=3)
            rows.append(
                [
                    name,
                    f"{args.frames / t_ours:,.0f}",
                    f"{args.frames / t_plain:,.0f}",
                    f"{t_plain / t_ours:.2f}",
                ]
            )
        print_table(["file", "fusepose frames/s", "plain parse frames/s", "ratio"], rows)


if __name__ == "__main__":
    main()
