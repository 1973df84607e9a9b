"""Writing a capture's JSON exports: ``fusepose.io.text.array_json`` against a plain reference.

    python benchmarks/capture_save.py [--minutes 1] [--fps 60]

A capture of ``--minutes`` at ``--fps``, 16 joints (``(T, 16, 3)`` float64 poses, 2 % of the
joints missing), encoded as the JSON ``capture.json`` and the viewer hold: the library's
``array_json`` (the json module's C encoder on nested lists, the non-finite tokens replaced
after) against the plain way, a Python walk turning every non-finite number into ``None`` and
``json.dumps(indent=1)`` (which runs json's pure-Python encoder). Both give the same values
(checked). Prints the seconds (process CPU time) and the ratio.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from _timing import cpu_seconds_per_call, print_table
from fusepose.io.text import array_json


def plain_json(poses: np.ndarray) -> str:
    """The reference: every number visited in Python, then json with an indent."""

    def clean(x):
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x if math.isfinite(x) else None

    return json.dumps(clean(poses.tolist()), indent=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=1.0)
    ap.add_argument("--fps", type=float, default=60.0)
    args = ap.parse_args()
    T = int(args.minutes * 60 * args.fps)
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(T, 16, 3)) * 300 + np.array([0.0, 0.0, 900.0])
    poses[rng.random((T, 16)) < 0.02] = np.nan
    assert json.loads(array_json(poses)) == json.loads(plain_json(poses))
    fast = cpu_seconds_per_call(lambda: array_json(poses), min_time=0.0, repeats=3)
    plain = cpu_seconds_per_call(lambda: plain_json(poses), min_time=0.0, repeats=3)
    print(f"{T} frames x 16 joints, float64; process CPU seconds, median of 3")
    print_table(
        ["encoder", "s", "ratio"],
        [
            ["plain (Python walk + indent)", f"{plain:.3f}", "1.0"],
            ["array_json", f"{fast:.3f}", f"{plain / fast:.1f}x faster"],
        ],
    )


if __name__ == "__main__":
    main()
