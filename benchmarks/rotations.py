"""The crossovers of ``fusepose.rotations``: each product in both of its forms, by input size.

``quat_mul`` / ``quat_conj_mul``: one outer product and one ``(16, 4)`` matrix product (fewest
dispatches) against the component form (fused multiply-adds, no ``(..., 16)`` intermediate);
``cross``: ``torch.linalg.cross`` against the component form. The form each size gets is set by
``fusepose._tuning.BILINEAR_MAX`` and ``CROSS_COMPONENTS_MIN``: the ratio column crosses 1 there.

    python benchmarks/rotations.py [--sizes 1 256 1024 4096 16384 65536]

Prints microseconds per call (float32, CPU) of both forms and the ratio small-form / component
form, for inputs of ``size`` quaternions or vectors.
"""

from __future__ import annotations

import argparse

import torch

import fusepose._tuning as tuning
from _timing import print_table, seconds_per_call
from fusepose import rotations


def _timed(fn, crossover: str, value: int) -> float:
    """Seconds per call of ``fn`` with the crossover constant forced to ``value``."""
    saved = getattr(tuning, crossover)
    setattr(tuning, crossover, value)
    try:
        return seconds_per_call(fn)
    finally:
        setattr(tuning, crossover, saved)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 256, 1024, 4096, 16384, 65536])
    args = ap.parse_args()
    torch.manual_seed(0)
    rows = []
    with torch.inference_mode():
        for n in args.sizes:
            p, q = torch.randn(n, 4), torch.randn(n, 4)
            u, v = torch.randn(n, 3), torch.randn(n, 3)
            cases = {
                "quat_mul": (
                    lambda p=p, q=q: rotations.quat_mul(p, q),
                    "BILINEAR_MAX",
                    1 << 62,
                    -1,
                ),
                "quat_conj_mul": (
                    lambda p=p, q=q: rotations.quat_conj_mul(p, q),
                    "BILINEAR_MAX",
                    1 << 62,
                    -1,
                ),
                "cross": (
                    lambda u=u, v=v: rotations.cross(u, v),
                    "CROSS_COMPONENTS_MIN",
                    1 << 62,
                    0,
                ),
            }
            for name, (fn, crossover, small, components) in cases.items():
                t_small = _timed(fn, crossover, small)
                t_comp = _timed(fn, crossover, components)
                elements = 4 * n if name != "cross" else 3 * n
                rows.append([
                    name, str(n), str(elements), f"{t_small * 1e6:.1f}", f"{t_comp * 1e6:.1f}",
                    f"{t_small / t_comp:.2f}",
                ])  # fmt: skip
    print(f"threads: {torch.get_num_threads()}, torch {torch.__version__}")
    print_table(
        ["op", "size", "elements", "small form us", "component form us", "small / component"],
        rows,
    )


if __name__ == "__main__":
    main()
